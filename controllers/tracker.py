"""The tactile-feedback tracker as a plain object (paper Sec. II-C, App. F): one call per tick.

``Tracker.step`` takes the newest plan, joint state and tactile reading and returns the joint
command, degrading safely on bad input (each degradation is recorded in ``events`` for the node
to log and count):

- no plan yet, or the plan is older than ``plan_max_age``: hold the pose held at the start of
  the hold (the last command, else the measured joints);
- tactile reading missing, older than ``tactile_max_age`` or not finite: joint-space motion
  alone ("joints"), forces ignored;
- joint state not finite: hold the last command (no command before the first one).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field, replace

import numpy as np
from numba import njit

from inhand.controllers import force_motion
from inhand.controllers.mpc import (
    MpcParams,
    TrackerMPC,
    jsc_joint_weight,
    linear_model,
    state_weight,
    table3_weights,
)
from inhand.controllers.references import FORCE_SOFT_K, FORCE_SOFT_L, PlanReference
from inhand.core.errors import UserError
from inhand.core.plan import BETA2
from inhand.core.scene_params import per_joint
from inhand.core.tactile import Tactile


@dataclass
class Kinematics:
    """Hand kinematics at one configuration (hand frame).

    p_tip (nc, 3) fingertip sphere centres; J_tip (nc, 6, nq) their Jacobians (linear; angular);
    center (3,) the object's reference point; motion_basis (6, m) the object's allowed twists
    at ``center`` (free: 6, ball: 3 rotations, hinge: 1, fixed: 0 columns; the scene's
    ``held_joints`` left out).
    """

    p_tip: np.ndarray
    J_tip: np.ndarray
    center: np.ndarray
    motion_basis: np.ndarray


class HandKinematics:
    """Fingertip kinematics of a scene with Pinocchio (``Scene.pin_model()``)."""

    def __init__(self, scene) -> None:
        import pinocchio as pin

        self._pin = pin
        self.model, gmodel = scene.pin_model()
        self.data = self.model.createData()
        self.nq_u, self.nv_u, self.nq = scene.nq_u, scene.nv_u, scene.nq_a
        self.tip_frames = [self.model.getFrameId(g) for g in scene.fingertip_geoms]
        self.tip_radius = np.array(
            [gmodel.geometryObjects[gmodel.getGeometryId(g)].geometry.radius
             for g in scene.fingertip_geoms]
        )  # fmt: skip
        self.nc = len(self.tip_frames)
        # joints that move each fingertip: the supports of its parent joint (kinematic tree)
        self.J_mask = np.zeros((self.nc, self.nq), bool)
        for i, fid in enumerate(self.tip_frames):
            for jid in self.model.supports[self.model.frames[fid].parentJoint]:
                if jid == 0:
                    continue
                j = self.model.joints[jid]
                cols = np.arange(j.idx_v, j.idx_v + j.nv) - self.nv_u
                self.J_mask[i, cols[cols >= 0]] = True
        # the object's child-most joint carries its motion (none: fixed object)
        self._obj_joint = 0
        for jid in range(1, self.model.njoints):
            if self.model.joints[jid].idx_v < self.nv_u:
                self._obj_joint = jid
        self._x = pin.neutral(self.model)
        # the object's dofs the tracker's force model lets move: all but the held joints
        held = set(getattr(scene, "held_joints", ()))
        self._free_dofs = np.array([v for j in range(1, self.model.njoints)
                                    for v in range(self.model.joints[j].idx_v,
                                                   self.model.joints[j].idx_v
                                                   + self.model.joints[j].nv)
                                    if v < self.nv_u and self.model.names[j] not in held],
                                   dtype=int)

    def update(self, q: np.ndarray, x_u: np.ndarray | None = None) -> Kinematics:
        """Kinematics at hand joints q (nq,) and object configuration x_u (nq_u,) (None: the
        object's neutral configuration; only a free object's position depends on it)."""
        pin = self._pin
        if x_u is not None:
            self._x[: self.nq_u] = x_u
        self._x[self.nq_u :] = q
        pin.computeJointJacobians(self.model, self.data, self._x)
        pin.updateFramePlacements(self.model, self.data)
        frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        p_tip = np.array([self.data.oMf[f].translation for f in self.tip_frames])
        J_tip = np.array(
            [pin.getFrameJacobian(self.model, self.data, f, frame)[:, self.nv_u :]
             for f in self.tip_frames]
        )  # fmt: skip
        if self._obj_joint:
            center = self.data.oMi[self._obj_joint].translation.copy()
            basis = pin.getJointJacobian(self.model, self.data, self._obj_joint, frame)
            basis = basis[:, self._free_dofs]
        else:
            center, basis = np.zeros(3), np.zeros((6, 0))
        return Kinematics(p_tip, J_tip, center, basis)


def contact_jacobians(kin: Kinematics, points: np.ndarray) -> np.ndarray:
    """Linear Jacobians (nc, 3, nq) of the fingertip points ``points`` (nc, 3):
    ``J_v - [p - p_tip]_x J_w`` (the points move rigidly with their fingertips)."""
    return _point_jacobians(kin.J_tip, np.ascontiguousarray(points - kin.p_tip))


@njit(cache=True)
def _point_jacobians(J_tip: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``J_v - [r]_x J_w`` per fingertip: J_tip (nc, 6, nq), r (nc, 3) offsets from the tips."""
    J = J_tip[:, :3].copy()
    for i in range(J_tip.shape[0]):
        Jw = J_tip[i, 3:]
        J[i, 0] -= r[i, 1] * Jw[2] - r[i, 2] * Jw[1]
        J[i, 1] -= r[i, 2] * Jw[0] - r[i, 0] * Jw[2]
        J[i, 2] -= r[i, 0] * Jw[1] - r[i, 1] * Jw[0]
    return J


FORCE_REFERENCE_KEYS = ("force_soft_k", "force_soft_L", "force_ref_cap")   # eq. (24)
PER_JOINT = ("K_P", "K_D")   # tracker settings that may be one number per hand joint


def _is_number(value) -> bool:
    return isinstance(value, (int, float, np.number)) and not isinstance(value, bool)


@dataclass
class TrackerConfig:
    """Tracker settings besides the MPC's (times in s)."""

    mpc: MpcParams = field(default_factory=MpcParams)
    mode: str = "hfmc"  # "hfmc" or "jsc"
    plan_max_age: float = 1.0  # hold when the newest plan started longer ago than this
    tactile_max_age: float = 0.2  # JSC when the newest tactile reading is older than this
    beta2: float = BETA2
    force_soft_k: float = FORCE_SOFT_K
    force_soft_cap: float = FORCE_SOFT_L  # eq. (24) L [N]: the reference force cap
    lead: float = 0.0  # the plan is followed this far ahead of the clock (references.py)

    @classmethod
    def from_scene_params(cls, params: dict, **overrides) -> TrackerConfig:
        """From a scene's ``params`` (its ``tracker`` block and ``beta2``), then overrides.

        ``K_e`` is the isotropic contact stiffness (``K_e I``, docs/paper.md): it sets the normal
        and, unless ``K_t`` is given, the tangential stiffness of MpcParams."""
        block = params.get("tracker") or {}
        if not isinstance(block, dict):
            raise UserError(f"tracker settings: a mapping of names to numbers, got {block!r}")
        t = dict(block)
        if "K_e" in t:
            t.setdefault("K_t", t["K_e"])
        names = {"K_P": "K_P", "K_D": "K_D", "K_e": "k_e", "K_t": "k_t", "T": "horizon",
                 "dt": "dt", "force_threshold": "force_threshold", "Qf": "Q_f", "Qp": "Q_p",
                 "Qp_orientation": "Q_p_ori", "Qq": "Q_q", "Qq_normal": "Q_q_normal", "Qu": "Q_u",
                 "du_max": "du_max"}  # fmt: skip
        unknown = sorted(set(t) - set(names) - set(FORCE_REFERENCE_KEYS) - {"lead"})
        if unknown:
            valid = ", ".join([*names, *FORCE_REFERENCE_KEYS, "lead"])
            raise UserError(f"tracker settings: unknown {', '.join(unknown)}; valid: {valid}")
        bad = [k for k, v in t.items() if not (_is_number(v) or (
            k in PER_JOINT and isinstance(v, list | tuple) and v and all(map(_is_number, v))))]
        if bad or not _is_number(params.get("beta2", BETA2)):
            raise UserError(f"tracker settings: numbers expected, got "
                            f"{ {k: t[k] for k in bad} or {'beta2': params.get('beta2')} }")
        mpc = replace(MpcParams(), **{names[k]: tuple(map(float, v)) if isinstance(
            v, list | tuple) else float(v) for k, v in t.items() if k in names})
        cfg = cls(mpc=mpc, beta2=float(params.get("beta2", BETA2)),
                  force_soft_k=float(t.get("force_soft_k", FORCE_SOFT_K)),
                  force_soft_cap=min(float(t.get("force_soft_L", FORCE_SOFT_L)),
                                     float(t.get("force_ref_cap", np.inf))),
                  lead=float(t.get("lead", 0.0)))
        cfg = replace(cfg, **overrides)
        if not (np.isfinite(cfg.lead) and cfg.lead >= 0):
            raise UserError(f"tracker lead: a time >= 0 [s], got {cfg.lead!r}")
        return cfg


class Tracker:
    """HFMC/JSC tracking MPC of one hand (plain object; the node is a thin wrapper).

    kinematics: a :class:`HandKinematics` (or any object with ``nq``, ``nc``, ``J_mask``,
    ``tip_radius``, ``nq_u`` and ``update(q, x_u)``); q_lower, q_upper (nq,) joint limits.
    """

    def __init__(self, kinematics, q_lower: np.ndarray, q_upper: np.ndarray,
                 config: TrackerConfig | None = None) -> None:
        self.cfg = config or TrackerConfig()
        if self.cfg.mode not in ("hfmc", "jsc"):
            raise UserError(f"tracker mode {self.cfg.mode!r} is not one of: hfmc, jsc")
        self.kin = kinematics
        self.nq, self.nc = kinematics.nq, kinematics.nc
        self.q_lower, self.q_upper = np.asarray(q_lower, float), np.asarray(q_upper, float)
        for key in PER_JOINT:       # a list of another length, or a gain <= 0: an error now
            if not np.all(per_joint(getattr(self.cfg.mpc, key), self.nq, f"tracker.{key}") > 0):
                raise UserError(f"tracker settings: {key} must be > 0 on every joint")
        if self.cfg.mpc.Q_q_normal is not None and not self.cfg.mpc.Q_q_normal >= 0:
            raise UserError(f"tracker settings: Qq_normal must be >= 0, got "
                            f"{self.cfg.mpc.Q_q_normal}")
        self.mpc = TrackerMPC(self.nq, self.nc, self.q_lower, self.q_upper, self.cfg.mpc,
                              kinematics.J_mask)
        self.plan: PlanReference | None = None
        self.x_u: np.ndarray | None = None
        self.last_command: np.ndarray | None = None
        self._hold: np.ndarray | None = None
        self.events: Counter[str] = Counter()
        self.last_event = ""  # the degradation of the last tick ("" = none)
        self.last_weights = None  # Table III weights of the last solve
        self.last_force_ref: np.ndarray | None = None  # its reference forces (nc,) at t + lead + dt
        self._weights_key: tuple | None = None
        self._weights = None

    @classmethod
    def from_scene(cls, scene, **overrides) -> Tracker:
        cfg = TrackerConfig.from_scene_params(scene.params, **overrides)
        if scene.wrist:   # the arm's servos, as the scene's wrist gives them (N/m, N s/m):
            # these replace any wrist entries of per-joint tracker K_P, K_D
            K_P = per_joint(cfg.mpc.K_P, scene.nq_a, "tracker.K_P")
            K_D = per_joint(cfg.mpc.K_D, scene.nq_a, "tracker.K_D")
            for i, joint in zip(scene.wrist_indices, scene.wrist, strict=True):
                K_P[i], K_D[i] = joint["kp"], joint["kv"]
            cfg = replace(cfg, mpc=replace(cfg.mpc, K_P=tuple(K_P), K_D=tuple(K_D)))
        plan_length = scene.planning.horizon * scene.planning.h
        if cfg.lead + cfg.mpc.horizon >= plan_length:
            raise UserError(f"tracker lead {cfg.lead:g} s: the lead plus the MPC horizon "
                            f"({cfg.mpc.horizon:g} s) must stay within a plan "
                            f"({plan_length:g} s), or the reference is the plan's last knot")
        return cls(HandKinematics(scene), scene.q_lower, scene.q_upper, cfg)

    def initial_grasp(self, scene) -> tuple[np.ndarray, Kinematics, np.ndarray]:
        """The scene's initial grasp: x0 = ``scene.x_init()`` (nq,), the kinematics there and
        the unit normals (nc, 3) from the object's centre to the fingertips (the synthetic
        contacts of :meth:`compile_kernels` and of ``inhand bench tracker``)."""
        x0 = scene.x_init()
        kin = self.kin.update(x0[scene.nq_u :], x0[: scene.nq_u])
        normals = kin.p_tip - kin.center
        normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-9)
        return x0, kin, normals

    def compile_kernels(self, scene) -> None:
        """One throwaway tick at the scene's initial grasp, every contact force-tracked, so
        that numba compiles (or loads from its cache) the kernels of a tick. Leaves this
        tracker with a plan: use a tracker of its own."""
        x0, kin, normals = self.initial_grasp(scene)
        N = scene.planning.horizon
        self.set_plan(0, scene.planning.h, np.tile(x0, (N + 1, 1)),
                      np.tile(normals, (N, 1, 1)), normals, 0)  # fmt: skip
        self.step(0, x0[scene.nq_u :], Tactile(normals, normals, kin.p_tip,
                                               np.ones(self.nc, bool), 0))

    # ---- inputs

    def set_plan(self, t0: int, h: float, x: np.ndarray, forces: np.ndarray,
                 normals: np.ndarray, t_recv: int) -> None:
        """A new plan: x (N+1, nx) = [x_u; x_a] knots, forces (N, nc, 3), normals (nc, 3)."""
        x = np.asarray(x, float)
        self.x_u = x[0, : x.shape[1] - self.nq]
        self.plan = PlanReference.received(
            t0, h, x[:, -self.nq :], forces, normals, self.plan, t_recv, self.cfg.beta2,
            self.cfg.force_soft_k, self.cfg.force_soft_cap, self.cfg.lead,
        )  # fmt: skip

    # ---- one tick

    def step(self, now: int, q: np.ndarray, tactile: Tactile | None) -> np.ndarray | None:
        """The joint command (nq,) for this tick, or None (nothing to command yet)."""
        q = np.asarray(q, float)
        if q.shape != (self.nq,) or not np.isfinite(q.sum()):  # NaN/Inf propagate to the sum
            return self._degrade("joint_state_nonfinite", self.last_command)
        if self.plan is None:
            return self._degrade("no_plan", self._hold_pose(q))
        if self.plan.age(now) > self.cfg.plan_max_age:
            return self._degrade("plan_stale", self._hold_pose(q))
        mode, f = self.cfg.mode, None
        if tactile is None or (now - tactile.stamp) * 1e-9 > self.cfg.tactile_max_age:
            mode, event = "joints", "tactile_stale"
        elif not np.isfinite(np.sum(tactile.force)):
            mode, event = "joints", "tactile_nonfinite"
        else:
            f, event = np.asarray(tactile.force, float), ""
        N, dt = self.mpc.N, self.cfg.mpc.dt
        command = self.control(
            q, f, self.plan.joints(now, N, dt), self.plan.force_magnitudes(now, N, dt),
            self.plan.normals, mode,
        )  # fmt: skip
        self._hold = None
        if event:
            self._record(event)
        else:
            self.last_event = ""
        return command

    def control(self, q: np.ndarray, f: np.ndarray | None, q_ref: np.ndarray,
                f_ref: np.ndarray, normals: np.ndarray, mode: str) -> np.ndarray:
        """One MPC solve (eq. 6) and the command ``q_d(t0) + u*(t0) dt``.

        q (nq,) measured joints; f (nc, 3) measured forces (None: no tactile, joints only);
        q_ref (N, nq) and f_ref (N, nc) [N] references on the grid; normals (nc, 3); mode
        hfmc|jsc|joints (``mpc.TRACKER_MODES``).
        """
        p = self.cfg.mpc
        if f is None:
            f, mode = np.zeros((self.nc, 3)), "joints"
        q_d0 = self.last_command if self.last_command is not None else q
        q_d0 = np.minimum(np.maximum(q_d0, self.q_lower), self.q_upper)
        active = f_ref[0] >= p.force_threshold
        key = (mode, active.tobytes(), np.asarray(normals, float).tobytes())
        if key != self._weights_key:  # the weights change only with the normals and modes
            self._weights = table3_weights(normals, f_ref[0], self.nq, p, mode)
            self._weights_key = key
        W = self._weights
        kin = self.kin.update(q, self.x_u)
        points = kin.p_tip - self.kin.tip_radius[:, None] * W.normals
        J_c = contact_jacobians(kin, points)
        G = force_motion.grasp_matrix(points, kin.center)
        A_d, B_d, c_d = linear_model(J_c, f, W, p, G, kin.motion_basis)
        if mode == "jsc":
            W = replace(W, W_q=jsc_joint_weight(W, J_c, p))
        H = state_weight(W, kin.J_tip)
        lam = np.einsum("ia,ia->i", W.normals, f)
        s0 = np.concatenate([q, q_d0, lam])
        r = np.zeros((self.mpc.N, self.mpc.ns))
        r[:, : self.nq] = q_ref
        r[:, 2 * self.nq :] = f_ref
        u = self.mpc.solve(s0, A_d, B_d, c_d, H, r)
        self.last_weights = W
        self.last_force_ref = f_ref[0]
        command = np.minimum(np.maximum(q_d0 + u[0] * p.dt, self.q_lower), self.q_upper)
        self.last_command = command
        return command

    # ---- degradations

    def _hold_pose(self, q: np.ndarray) -> np.ndarray:
        if self._hold is None:
            self._hold = (self.last_command if self.last_command is not None else q).copy()
            self.mpc.reset()
        self.last_command = self._hold
        return self._hold

    def _degrade(self, event: str, command: np.ndarray | None) -> np.ndarray | None:
        self._record(event)
        return None if command is None else command.copy()

    def _record(self, event: str) -> None:
        self.events[event] += 1
        self.last_event = event
