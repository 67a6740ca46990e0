"""CIMPC cost terms (paper eqs. 2, 11-14) with analytic derivatives, and the object references.

Every term is vectorised over the N+1 knots of one horizon (running knots 0..N-1, terminal knot
N) and over any leading batch axes (the line search evaluates all step lengths at once). Its
derivatives are in the tangent space of the configuration x = [x_u; x_a]: a perturbation dx
(nv,) acts as x (+) dx, the object part as Pinocchio's joint ``integrate`` does (ball: q exp(w),
rotation in the body frame; free: the same for the rotation, p + R v for the position).
Hessians are Gauss-Newton (J' W J).

Scaling: every quadratic term is 1/2 r' W r (Crocoddyl's weighted-quadratic activation, which the
authors' weights assume); the paper's ||r||^2_W (eq. 11) is the same up to a factor 2 in W.

Quaternions are (x, y, z, w) (docs/conventions.md).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from inhand.core import so3
from inhand.core.errors import UserError
from inhand.core.goal import joint_target
from inhand.models import StateSpace
from inhand.planners.ddp import CostDerivatives

# ---------------------------------------------------------------------------------------------
# Configuration layout


@dataclass(frozen=True)
class StateLayout(StateSpace):
    """The state space of a scene (``inhand.models.StateSpace``: x = [x_u (nq_u); x_a (nq_a)],
    dx = [dx_u (nv_u); dx_a (nq_a)]) with the object's manifold operations of the costs."""

    @classmethod
    def from_scene(cls, scene: StateSpace) -> StateLayout:
        return cls(scene.object_joint, scene.nq_u, scene.nv_u, scene.nq_a)

    @property
    def batch_difference(self) -> bool:
        """Whether :meth:`difference` is available (ball, fixed and Euclidean objects)."""
        return self.object_joint != "free"

    def difference(self, x0: np.ndarray, X1: np.ndarray) -> np.ndarray:
        """X1 (-) x0 for x0 (nq,) and a batch X1 (B, nq) -> (B, nv), vectorised; the same as
        Pinocchio's ``difference`` (ball: log3(R0' R1); hinge, slide, hand joints: x1 - x0)."""
        if not self.batch_difference:
            raise ValueError("batched difference: free joints go through the model")
        out = np.empty((len(X1), self.nv))
        if self.object_joint == "ball":
            out[:, :3] = so3.relative_log(x0[:4], X1[:, :4])
        else:
            out[:, : self.nv_u] = X1[:, : self.nq_u] - x0[: self.nq_u]
        out[:, self.nv_u:] = X1[:, self.nq_u:] - x0[self.nq_u:]
        return out

    def object_residual(self, xu: np.ndarray, ref: np.ndarray,
                        jacobian: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """r = x_u (-) x_ref_u (..., nv_u) and dr/d(dx_u) (..., nv_u, nv_u) (None if not asked).

        ball: log3(R_ref' R); free: [p - p_ref; log3(R_ref' R)], position Jacobian R.
        """
        if self.object_joint in ("ball", "free"):
            qo = xu[..., -4:]
            r_rot = so3.relative_log(ref[..., -4:], qo)
            if self.object_joint == "ball":
                return r_rot, so3.jlog(r_rot) if jacobian else None
            r = np.concatenate([xu[..., :3] - ref[..., :3], r_rot], axis=-1)
            if not jacobian:
                return r, None
            J = np.zeros((*xu.shape[:-1], 6, 6))
            J[..., :3, :3] = so3.to_matrix(qo)
            J[..., 3:, 3:] = so3.jlog(r_rot)
            return r, J
        r = xu - ref
        return r, np.broadcast_to(np.eye(self.nv_u), (*r.shape, self.nv_u)) if jacobian else None


# ---------------------------------------------------------------------------------------------
# Terms


def _knots(w: np.ndarray | float, n: int, width: int | None = None) -> np.ndarray:
    """Broadcast a weight to (n,) or (n, width) per knot."""
    shape = (n,) if width is None else (n, width)
    w = np.asarray(w, float)
    if width is not None and w.ndim == 1 and w.shape[0] == n and n != width:
        w = w[:, None]
    return np.array(np.broadcast_to(w, shape))


class CostTerm:
    """One named cost term. ``value`` -> (..., N+1) per knot; ``add_derivatives`` accumulates.

    ``state_knots`` / ``control_knots``: attributes holding per-knot rows (N+1 / N of them), for
    :meth:`window`.
    """

    name: str
    state_knots: tuple[str, ...] = ()
    control_knots: tuple[str, ...] = ()

    def window(self, t: int, horizon: int) -> CostTerm:
        """This term on the one-step horizon of knots (t, t+1) (for per-knot action models)."""
        out = copy.copy(self)
        for attrs, n, stop in ((self.state_knots, horizon + 1, t + 2),
                               (self.control_knots, horizon, t + 1)):
            for a in attrs:
                v = getattr(self, a)
                if v.ndim >= 1 and v.shape[0] == n:
                    setattr(out, a, v[t:stop])
        return out

    def value(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def add_derivatives(self, X: np.ndarray, U: np.ndarray, d: CostDerivatives) -> None:
        raise NotImplementedError


class ObjectRegulation(CostTerm):
    """1/2 ||x_u (-) x_ref_u||^2_W per knot (eq. 11). ref (N+1, nq_u), weight (N+1, nv_u)."""

    state_knots = ("ref", "weight")

    def __init__(self, layout: StateLayout, ref: np.ndarray, weight: np.ndarray,
                 name: str = "object") -> None:
        self.layout, self.name = layout, name
        self.ref = np.asarray(ref, float)
        self.weight = _knots(weight, len(self.ref), layout.nv_u)

    def value(self, X, U):
        r, _ = self.layout.object_residual(X[..., : self.layout.nq_u], self.ref, jacobian=False)
        return 0.5 * np.sum(self.weight * r * r, axis=-1)

    def add_derivatives(self, X, U, d):
        nv_u = self.layout.nv_u
        r, J = self.layout.object_residual(X[..., : self.layout.nq_u], self.ref)
        d.lx[:, :nv_u] += np.einsum("kij,ki->kj", J, self.weight * r)
        d.lxx[:, :nv_u, :nv_u] += np.einsum("kij,ki,kil->kjl", J, self.weight, J)


class FingerRegulation(CostTerm):
    """1/2 ||x_a - x_ref_a||^2_W per knot (eq. 11).

    ref (nq_a,) or (N+1, nq_a), weight (N+1, nq_a).
    """

    state_knots = ("ref", "weight")

    def __init__(self, layout: StateLayout, ref: np.ndarray, weight: np.ndarray, horizon: int,
                 name: str = "fingers") -> None:
        self.layout, self.name = layout, name
        self.ref = np.asarray(ref, float)
        self.weight = _knots(weight, horizon + 1, layout.nq_a)

    def value(self, X, U):
        r = X[..., self.layout.nq_u:] - self.ref
        return 0.5 * np.sum(self.weight * r * r, axis=-1)

    def add_derivatives(self, X, U, d):
        nv_u = self.layout.nv_u
        r = X[:, self.layout.nq_u:] - self.ref
        d.lx[:, nv_u:] += self.weight * r
        idx = np.arange(nv_u, self.layout.nv)
        d.lxx[:, idx, idx] += self.weight


class ControlRegulation(CostTerm):
    """1/2 ||u||^2_W on the running knots (eq. 11). weight (N, nu)."""

    control_knots = ("weight",)

    def __init__(self, weight: np.ndarray, horizon: int, nu: int, name: str = "control") -> None:
        self.name = name
        self.weight = _knots(weight, horizon, nu)

    def value(self, X, U):
        out = np.zeros(X.shape[:-1])
        out[..., :-1] = 0.5 * np.sum(self.weight * U * U, axis=-1)
        return out

    def add_derivatives(self, X, U, d):
        d.lu += self.weight * U
        idx = np.arange(U.shape[-1])
        d.luu[:, idx, idx] += self.weight


class JointLimits(CostTerm):
    """w/2 (||min(x_a - lower, 0)||^2 + ||max(x_a - upper, 0)||^2) (eq. 12). weight (N+1,)."""

    state_knots = ("weight",)

    def __init__(self, layout: StateLayout, lower: np.ndarray, upper: np.ndarray,
                 weight: np.ndarray, horizon: int, name: str = "joint_limits") -> None:
        self.layout, self.name = layout, name
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self.weight = _knots(weight, horizon + 1)

    def _violation(self, X):
        xa = X[..., self.layout.nq_u:]
        return np.minimum(xa - self.lower, 0.0) + np.maximum(xa - self.upper, 0.0)

    def value(self, X, U):
        v = self._violation(X)
        return 0.5 * self.weight * np.sum(v * v, axis=-1)

    def add_derivatives(self, X, U, d):
        nv_u = self.layout.nv_u
        v = self._violation(X)
        d.lx[:, nv_u:] += self.weight[:, None] * v
        idx = np.arange(nv_u, self.layout.nv)
        d.lxx[:, idx, idx] += self.weight[:, None] * (v != 0)


class SelfCollision(CostTerm):
    """w_sc sum_pairs sigma(d_ij), sigma(a) = 1/2 (a - gamma)^2 for a < gamma (eqs. 13-14).

    d_ij = ||p_i - p_j||: translational distance between two monitored points (the centres of
    the collision geometries of two links) by forward kinematics. Each unordered pair counts
    once (eq. 13 sums ordered pairs: a factor 2 in w_sc). Monitored pairs: see
    :func:`colliding_pairs` (monitor only what collides in a solve without this term).

    kinematics: the monitored points; pairs: [(name_i, name_j)]; weight (N+1,).
    """

    state_knots = ("weight",)

    def __init__(self, layout: StateLayout, kinematics: LinkKinematics,
                 pairs: list[tuple[str, str]], gamma: float, weight: np.ndarray, horizon: int,
                 name: str = "self_collision") -> None:
        self.layout, self.name, self.kin = layout, name, kinematics
        self.pairs = [(kinematics.index(a), kinematics.index(b)) for a, b in pairs]
        self.gamma = float(gamma)
        self.weight = _knots(weight, horizon + 1)

    def _sigma(self, dist: np.ndarray) -> np.ndarray:
        gap = np.minimum(dist - self.gamma, 0.0)
        return 0.5 * np.sum(gap * gap, axis=-1)

    def value(self, X, U):
        if not self.pairs:
            return np.zeros(X.shape[:-1])
        P = self.kin.positions(X.reshape(-1, X.shape[-1]))      # (M, n_points, 3)
        i, j = np.array(self.pairs).T
        dist = np.linalg.norm(P[:, i] - P[:, j], axis=-1)       # (M, n_pairs)
        return self.weight * self._sigma(dist).reshape(X.shape[:-1])

    def add_derivatives(self, X, U, d):
        for t, x in enumerate(X):
            if self.weight[t] == 0:
                continue
            P, Jp = self.kin.positions_jacobians(x)
            for i, j in self.pairs:
                delta = P[i] - P[j]
                dist = np.linalg.norm(delta)
                if dist >= self.gamma:
                    continue
                jd = (delta / max(dist, 1e-12)) @ (Jp[i] - Jp[j])   # d dist / d dx (nv,)
                d.lx[t] += self.weight[t] * (dist - self.gamma) * jd
                d.lxx[t] += self.weight[t] * np.outer(jd, jd)


class LinkKinematics:
    """World positions and translational Jacobians of named points on the hand's links.

    model: pinocchio.Model of the configuration x (object joint first, docs/conventions.md);
    points: {name: (parent_joint_id, placement pinocchio.SE3)}.
    """

    def __init__(self, model: Any, points: dict[str, tuple[int, Any]]) -> None:
        import pinocchio as pin

        self.pin = pin
        self.model = pin.Model(model)
        self.names = list(points)
        self.frames = []
        for name, (joint, placement) in points.items():
            jname = self.model.names[joint]
            parent = self.model.getFrameId(jname) if self.model.existFrame(jname) else 0
            self.frames.append(self.model.addFrame(
                pin.Frame(f"sc_{name}", joint, parent, placement, pin.FrameType.OP_FRAME)))
        self.data = self.model.createData()

    @classmethod
    def from_geometries(cls, model: Any, geom_model: Any, names: list[str]) -> LinkKinematics:
        """Points at the centres of the named collision geometries."""
        points = {}
        for n in names:
            g = geom_model.geometryObjects[geom_model.getGeometryId(n)]
            points[n] = (g.parentJoint, g.placement)
        return cls(model, points)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def positions(self, X: np.ndarray) -> np.ndarray:
        """X (M, nq) -> point positions (M, n_points, 3)."""
        pin, m, d = self.pin, self.model, self.data
        out = np.empty((len(X), len(self.frames), 3))
        for k, x in enumerate(X):
            pin.forwardKinematics(m, d, x)
            for p, f in enumerate(self.frames):
                out[k, p] = pin.updateFramePlacement(m, d, f).translation
        return out

    def positions_jacobians(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """x (nq,) -> positions (n_points, 3), translational Jacobians (n_points, 3, nv)."""
        pin, m, d = self.pin, self.model, self.data
        pin.computeJointJacobians(m, d, x)
        pin.updateFramePlacements(m, d)
        P = np.stack([d.oMf[f].translation for f in self.frames])
        J = np.stack([pin.getFrameJacobian(m, d, f, pin.LOCAL_WORLD_ALIGNED)[:3]
                      for f in self.frames])
        return P, J


def colliding_pairs(kinematics: LinkKinematics, X: np.ndarray,
                    gamma: float) -> list[tuple[str, str]]:
    """Pairs of points closer than gamma anywhere along trajectories X (..., nq).

    How the monitored links are chosen (paper App. C.3): solve without the self-collision term,
    collect the pairs this function finds along the plans, and monitor only those from then on
    (``Cimpc`` does it online: ``self_collision: auto``).
    """
    P = kinematics.positions(np.asarray(X).reshape(-1, X.shape[-1]))
    n = len(kinematics.names)
    found = []
    for i in range(n):
        for j in range(i + 1, n):
            if np.min(np.linalg.norm(P[:, i] - P[:, j], axis=-1)) < gamma:
                found.append((kinematics.names[i], kinematics.names[j]))
    return found


# ---------------------------------------------------------------------------------------------
# Sum of named terms


@dataclass
class CostSum:
    """The CIMPC cost (eq. 2): a sum of named terms over N running knots and the terminal one."""

    nv: int
    nu: int
    horizon: int
    terms: list[CostTerm] = field(default_factory=list)

    def calc(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """X (..., N+1, nq), U (..., N, nu) -> per-knot cost (..., N+1)."""
        out = np.zeros(X.shape[:-1])
        for term in self.terms:
            out += term.value(X, U)
        return out

    def calc_terms(self, X: np.ndarray, U: np.ndarray) -> dict[str, float]:
        """Total of each named term along one trajectory (for logging)."""
        return {t.name: float(np.sum(t.value(X, U))) for t in self.terms}

    def calc_diff(self, X: np.ndarray, U: np.ndarray) -> CostDerivatives:
        N, nv, nu = self.horizon, self.nv, self.nu
        d = CostDerivatives(np.zeros((N + 1, nv)), np.zeros((N + 1, nv, nv)), np.zeros((N, nu)),
                            np.zeros((N, nu, nu)), np.zeros((N, nu, nv)))
        for term in self.terms:
            term.add_derivatives(X, U, d)
        return d

    def window(self, t: int) -> CostSum:
        """The costs of knots (t, t+1) as a one-step horizon: knot t's running cost is
        ``calc(...)[..., 0]`` of it; ``window(N - 1)`` gives the terminal cost at index 1."""
        return CostSum(self.nv, self.nu, 1, [term.window(t, self.horizon) for term in self.terms])


# ---------------------------------------------------------------------------------------------
# Weights and references from the task parameters


@dataclass(frozen=True)
class CostWeights:
    """Weights of the CIMPC cost; defaults = the authors' rotate-sphere settings (docs/paper.md).

    Read from ``Scene.params["weights"]`` (same keys). ``finger_reg_last_quarter`` applies on the
    last quarter of the running knots; ``*_terminal`` on knot N. Euclidean object joints (hinge,
    slide, planar) use the ``object_pos*`` weights: one number, or one per object coordinate
    (a planar object's x, y [per m^2], yaw [per rad^2] and height); a free object's position
    takes one or three.
    """

    finger_reg: float = 0.03
    finger_reg_last_quarter: float = 3.0
    finger_terminal: float = 3e3
    object_rot: float = 50.0
    object_rot_terminal: float = 1e3
    object_pos: float | tuple[float, ...] = 50.0
    object_pos_terminal: float | tuple[float, ...] = 1e3
    control: float = 0.04
    joint_limits: float = 0.0
    self_collision: float = 0.0
    self_collision_gamma: float = 0.03   # m: distance threshold gamma (eq. 14)
    # per hand joint (or one number): the motion that costs what one radian of a finger joint
    # costs in the finger and control regulation (eq. 11): 1 for a hinge, a lever [m] for a
    # slide (a wrist's), whose metres would otherwise cost next to nothing
    joint_scale: float | tuple[float, ...] = 1.0

    @classmethod
    def from_params(cls, params: dict) -> CostWeights:
        w = dict(params.get("weights") or {})
        known = set(cls.__dataclass_fields__)
        unknown = set(w) - known
        if unknown:
            raise ValueError(f"unknown cost weights {sorted(unknown)}; valid: {sorted(known)}")
        per_coordinate = ("object_pos", "object_pos_terminal", "joint_scale")
        out = {}
        for k, v in w.items():
            many = k in per_coordinate and isinstance(v, list | tuple)
            values = list(v) if many else [v]
            numbers = [_weight(x) for x in values]   # (PyYAML reads 1e3, no dot, as text)
            if not numbers or any(x is None for x in numbers) or (
                    k == "joint_scale" and min(numbers) <= 0):
                what = ("a number > 0" if k == "joint_scale" else "a number >= 0") + (
                    " or a list of them" if k in per_coordinate else "")
                raise UserError(f"weights.{k}: {what}, got {v!r}")
            out[k] = tuple(numbers) if many else numbers[0]
        return cls(**out)

    def finger_profile(self, horizon: int, nq_a: int) -> np.ndarray:
        """Finger regulation weight per knot and hand joint (N+1, nq_a): rises on the last
        quarter, terminal at N; per joint over ``joint_scale``^2."""
        w = np.full(horizon + 1, self.finger_reg)
        w[horizon - max(1, horizon // 4): horizon] = self.finger_reg_last_quarter
        w[horizon] = self.finger_terminal
        return w[:, None] / self.joint_scales(nq_a) ** 2

    def control_weight(self, nq_a: int) -> np.ndarray:
        """Control regulation weight per hand joint (nq_a,): ``control`` / joint_scale^2."""
        return self.control / self.joint_scales(nq_a) ** 2

    def joint_scales(self, nq_a: int) -> np.ndarray:
        """``joint_scale`` per hand joint (nq_a,); a list of another length: a one-line error."""
        scale = np.asarray(self.joint_scale, float)
        if scale.ndim and scale.shape != (nq_a,):
            raise UserError(f"weights.joint_scale: one number or {nq_a} (one per hand joint), "
                            f"got {scale.size}")
        return np.broadcast_to(scale, (nq_a,)).astype(float)

    def object_profile(self, layout: StateLayout, horizon: int) -> np.ndarray:
        """Object regulation weight per knot and tangent direction (N+1, nv_u)."""
        if layout.object_joint == "free":   # per-coordinate position weights: x, y, z
            run = np.r_[_per_coordinate(self.object_pos, 3, "object_pos"),
                        [self.object_rot] * 3]
            term = np.r_[_per_coordinate(self.object_pos_terminal, 3, "object_pos_terminal"),
                         [self.object_rot_terminal] * 3]
        elif layout.object_joint == "ball":
            run, term = [self.object_rot] * 3, [self.object_rot_terminal] * 3
        else:
            run, term = (_per_coordinate(w, layout.nv_u, name) for w, name in (
                (self.object_pos, "object_pos"), (self.object_pos_terminal, "object_pos_terminal")))
        w = np.tile(np.asarray(run, float), (horizon + 1, 1))
        w[horizon] = term
        return w


def _weight(value: Any) -> float | None:
    """A weight >= 0 from a number or a numeric text, else None."""
    if isinstance(value, bool):
        return None
    try:
        w = float(value)
    except (TypeError, ValueError):
        return None
    return w if np.isfinite(w) and w >= 0 else None


def _per_coordinate(weight: float | tuple[float, ...], n: int, name: str) -> np.ndarray:
    """A weight per object coordinate (n,) from one number or a list of n."""
    w = np.asarray(weight, float)
    if w.ndim == 0:
        return np.full(n, float(w))
    if w.shape != (n,):
        raise UserError(f"weights.{name}: one number or {n} (one per object coordinate), "
                        f"got {len(w)}")
    return w


def object_reference(layout: StateLayout, xu_init: np.ndarray, horizon: int, h: float, *,
                     target: np.ndarray | None = None,
                     angular_velocity: np.ndarray | None = None,
                     velocity: np.ndarray | None = None,
                     max_step: float | None = None) -> np.ndarray:
    """x_ref_u at the N+1 knots (N+1, nq_u) (App. C.1).

    Fixed target pose: interpolated from x_init_u (knot 0) to the target (knot N): slerp for the
    orientation, linear for positions; ``max_step`` (rad or m per knot, of the largest of the
    rotation angle and the position distance) caps how fast the reference moves toward a far
    target (the door task's ``task.step``). Continuous motion (``angular_velocity`` (3,) rad/s
    in the hand frame, ``velocity`` (3,) for positions: its first nq_u entries, 0 past the
    third, :func:`inhand.core.goal.joint_target`): x_init_u advanced at constant velocity.
    """
    xu_init = np.asarray(xu_init, float)
    s = np.arange(horizon + 1) / horizon
    if target is not None and max_step is not None and layout.nq_u:
        r, _ = layout.object_residual(np.asarray(target, float), xu_init, jacobian=False)
        if layout.object_joint in ("ball", "free"):   # rotation angle, position distance
            dist = max(np.linalg.norm(r[-3:]), np.linalg.norm(r[:-3]))
        else:
            dist = float(np.max(np.abs(r)))
        if dist > 0:
            s = np.minimum(s, np.arange(horizon + 1) * max_step / dist)
    t = np.arange(horizon + 1) * h
    if layout.object_joint == "fixed":
        return np.zeros((horizon + 1, 0))
    rot = layout.object_joint in ("ball", "free")
    ref = np.empty((horizon + 1, layout.nq_u))
    npos = layout.nq_u - 4 if rot else layout.nq_u
    if target is not None:
        target = np.asarray(target, float)
        ref[:, :npos] = xu_init[:npos] + s[:, None] * (target[:npos] - xu_init[:npos])
        if rot:
            ref[:, npos:] = so3.slerp(xu_init[npos:], target[npos:], s)
        return ref
    vel = np.zeros(npos) if velocity is None else joint_target(velocity, npos)
    ref[:, :npos] = xu_init[:npos] + t[:, None] * vel
    if rot:
        w = np.zeros(3) if angular_velocity is None else np.asarray(angular_velocity, float)
        ref[:, npos:] = so3.mul(so3.exp(t[:, None] * w), xu_init[npos:])  # world-frame rate
    return ref
