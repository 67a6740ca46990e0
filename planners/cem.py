"""Predictive sampling with the cross-entropy method on MuJoCo rollouts (the MJPC (CEM) baseline
of the paper's Table II, App. G.6).

:class:`CemPlanner` (a plain object) keeps a Gaussian over spline knots of the hand's servo
targets; every :meth:`CemPlanner.plan` call shifts the mean to the current time, samples
``rollouts`` knot sets around it (the mean itself is one of them), rolls each out from the
current state with ``mujoco.rollout`` on the planning model (the scene's nominal MJCF with the
time step ``dt``), refits mean and standard deviation to the ``elites`` cheapest, and returns
the mean's servo targets at the current time. Settings of the authors' MJPC baseline: horizon
0.6 s, time step 0.01 s, 120 rollouts, 2 cubic-spline knots, joint deltas clamped to +-0.1 rad
between adjacent time steps (in the rollouts and in the returned command).

Cost of a rollout (per time step, summed, plus a terminal term on the last state):
``w_rot * angle(q_goal^-1 q_object) + w_joint * |q - q_ref|^2 + w_delta * |u_k - u_{k-1}|^2``
with q_ref the scene's finger regulation reference ``x_ref_a``.

:class:`CemNode` wraps it as a node (reads ``joint_state``, ``object_pose``, ``goal``;
publishes ``joint_command``) so it runs at its own rate beside the ``mujoco`` driver.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import mujoco
import numpy as np
from mujoco import rollout

from inhand.core import so3
from inhand.core.errors import UserError
from inhand.models import Scene, quat_wxyz_to_xyzw, x_to_mj_qpos

STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


@dataclass(frozen=True)
class CemConfig:
    """Sampler settings (defaults: the authors' MJPC CEM baseline where they give one)."""

    horizon: float = 0.6        # s
    dt: float = 0.01            # s, rollout time step (planning model)
    rollouts: int = 120
    knots: int = 2              # cubic-spline knots over the horizon
    elites: int = 12
    sigma_init: float = 0.1     # rad, initial knot standard deviation
    sigma_min: float = 0.02     # rad
    max_delta: float = 0.1      # rad, |u_k - u_{k-1}| between adjacent time steps
    w_rot: float = 1.0          # per rad of orientation error, running (per step)
    w_rot_terminal: float = 10.0
    w_joint: float = 0.05       # per rad^2 of |q - x_ref_a|^2, running
    w_delta: float = 0.1        # per rad^2 of |u_k - u_{k-1}|^2
    iterations: int = 1         # CEM updates per plan() call

    @classmethod
    def from_params(cls, params: dict) -> CemConfig:
        known = {f.name: f.type for f in fields(cls)}
        unknown = set(params) - set(known)
        if unknown:
            raise UserError(f"cem: unknown settings {sorted(unknown)}; valid: {sorted(known)}")
        cfg = cls(**{k: (int(v) if known[k] == "int" else float(v)) for k, v in params.items()})
        if cfg.rollouts < 2 or not 1 <= cfg.elites <= cfg.rollouts or cfg.knots < 2 or \
                cfg.horizon < cfg.dt or cfg.dt <= 0 or cfg.iterations < 1:
            raise UserError("cem: need rollouts >= 2, 1 <= elites <= rollouts, knots >= 2, "
                            "horizon >= dt > 0, iterations >= 1")
        return cfg


def spline_basis(knots: int, steps: int) -> np.ndarray:
    """(steps, knots) matrix B: controls (steps, nu) = B @ knot values (knots, nu).

    Cubic Hermite interpolation through knots evenly spaced over [0, 1], slopes by finite
    differences (one-sided at the ends, central inside; with 2 knots: a straight line); step k
    is at time k / steps.
    """
    s = np.arange(steps) / steps * (knots - 1)
    i = np.minimum(s.astype(int), knots - 2)
    tau = s - i
    eye = np.eye(knots)
    slopes = np.gradient(eye, axis=0) if knots > 2 else np.diff(eye, axis=0).repeat(2, 0)
    h00, h10 = 2 * tau**3 - 3 * tau**2 + 1, tau**3 - 2 * tau**2 + tau
    h01, h11 = -2 * tau**3 + 3 * tau**2, tau**3 - tau**2
    return (h00[:, None] * eye[i] + h10[:, None] * slopes[i] + h01[:, None] * eye[i + 1] +
            h11[:, None] * slopes[i + 1])


def clamp_deltas(u: np.ndarray, u_prev: np.ndarray, max_delta: float) -> np.ndarray:
    """u (B, T, nu) with |u_k - u_{k-1}| <= max_delta per joint, u_{-1} = u_prev (nu,)."""
    out = np.empty_like(u)
    last = np.broadcast_to(u_prev, u[:, 0].shape)
    for k in range(u.shape[1]):
        last = np.clip(u[:, k], last - max_delta, last + max_delta)
        out[:, k] = last
    return out


class CemPlanner:
    """CEM predictive sampling over the hand's servo targets (see the module docstring).

    ``scene``: the planning scene (nominal model); ``config``: CemConfig; ``seed``: sampler.
    """

    def __init__(self, scene: Scene, config: CemConfig | None = None, seed: int = 0) -> None:
        if scene.object_joint != "ball":
            raise UserError(f"cem: scene {scene.name} needs a ball object joint "
                            f"(got {scene.object_joint!r})")
        self.scene, self.cfg = scene, config or CemConfig()
        self.model = m = scene.mj_model()
        m.opt.timestep = self.cfg.dt
        self.data = mujoco.MjData(m)
        self.roller = rollout.Rollout(nthread=0)
        self.rng = np.random.default_rng(seed)
        self.steps = max(1, round(self.cfg.horizon / self.cfg.dt))
        self.basis = spline_basis(self.cfg.knots, self.steps)
        self.nstate = mujoco.mj_stateSize(m, STATE_SPEC)
        self.quat_col = 1 + self._ball_qposadr()     # state = [time, qpos, qvel, ...]
        self.hand_cols = 1 + np.array([m.joint(n).qposadr[0] for n in scene.hand_joint_names])
        self.actuators = self._actuators()
        self.lower = np.asarray(scene.q_lower, float)
        self.upper = np.asarray(scene.q_upper, float)
        self.q_ref = np.asarray(scene.planning.x_ref_a, float)
        self.mean: np.ndarray | None = None     # (knots, nu) knot values
        self.sigma = np.zeros((self.cfg.knots, scene.nq_a))
        self.t_mean = 0.0                       # s, time of the mean's first knot
        self.last_u: np.ndarray | None = None   # (nu,) the last returned action
        self.policy: np.ndarray | None = None   # (steps, nu) executed targets from t_policy
        self.t_policy = 0.0                     # s, time of the executed policy's first step
        self.last_cost = float("nan")

    def _ball_qposadr(self) -> int:
        m = self.model
        for j in range(m.njnt):
            if int(m.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_BALL):
                return int(m.jnt_qposadr[j])
        raise UserError(f"cem: scene {self.scene.name} has no ball joint")

    def _actuators(self) -> np.ndarray:
        m = self.model
        by_joint = {int(m.actuator_trnid[a, 0]): a for a in range(m.nu)}
        ids = [by_joint.get(m.joint(n).id) for n in self.scene.hand_joint_names]
        if None in ids or m.nu != len(ids):
            raise UserError(f"cem: scene {self.scene.name} needs exactly one position servo "
                            "per hand joint")
        return np.array(ids)

    def reset(self) -> None:
        """Forget the sampling distribution (a new trial)."""
        self.mean, self.last_u, self.policy = None, None, None

    def _shift(self, t: float, q_cmd: np.ndarray) -> None:
        """Move the mean's knots to start at time t (values of the old spline, the last knot
        held beyond its end); fresh distribution around q_cmd on the first call."""
        cfg = self.cfg
        if self.mean is None:
            self.mean = np.tile(q_cmd, (cfg.knots, 1))
            self.sigma[:] = cfg.sigma_init
        else:
            at = (t - self.t_mean + np.linspace(0, cfg.horizon, cfg.knots)) / cfg.horizon
            s = np.clip(at, 0.0, 1.0) * self.steps
            dense = np.vstack([self.basis @ self.mean, self.mean[-1]])
            k = np.minimum(s.astype(int), self.steps - 1)
            frac = (s - k)[:, None]
            self.mean = (1 - frac) * dense[k] + frac * dense[k + 1]
        self.t_mean = t

    def controls(self, knots: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """Servo targets (B, steps, nu) of knot sets (B, knots, nu): spline, joint limits,
        clamped deltas."""
        u = np.einsum("sk,bkn->bsn", self.basis, knots)
        u = np.clip(u, self.lower, self.upper)
        return clamp_deltas(u, u_prev, self.cfg.max_delta)

    def costs(self, states: np.ndarray, u: np.ndarray, u_prev: np.ndarray,
              goal: np.ndarray) -> np.ndarray:
        """Cost (B,) of rollouts: states (B, steps, nstate), controls (B, steps, nu)."""
        cfg = self.cfg
        quats = quat_wxyz_to_xyzw(states[..., self.quat_col:self.quat_col + 4])  # MuJoCo order
        angle = so3.angle(goal, quats)
        q = states[..., self.hand_cols]
        du = np.diff(np.concatenate([np.broadcast_to(u_prev, u[:, :1].shape), u], axis=1),
                     axis=1)
        running = cfg.w_rot * angle + cfg.w_joint * np.sum((q - self.q_ref) ** 2, axis=-1) + \
            cfg.w_delta * np.sum(du**2, axis=-1)
        return running.sum(axis=1) * cfg.dt + cfg.w_rot_terminal * angle[:, -1]

    def initial_state(self, x: np.ndarray, v: np.ndarray | None, u: np.ndarray) -> np.ndarray:
        """MuJoCo full-physics state (nstate,) from x = [x_u; x_a] (nq,) (Pinocchio order,
        quaternion x,y,z,w), v (nv,) MuJoCo qvel (None: zero) and the servo targets u (nu,)."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[:] = x_to_mj_qpos(m, np.asarray(x, float))
        if v is not None:
            d.qvel[:] = v
        d.ctrl[self.actuators] = u
        state = np.zeros(self.nstate)
        mujoco.mj_getState(m, d, state, STATE_SPEC)
        return state

    def plan(self, t: float, x: np.ndarray, goal: np.ndarray, v: np.ndarray | None = None
             ) -> np.ndarray:
        """Servo targets (nq_a,) [rad] for time t [s] from configuration x (nq,) (and
        velocity v (nv,), MuJoCo qvel order) toward the goal orientation (4,) (x,y,z,w).

        Between two plans, :meth:`action` gives the mean's targets at later times (the
        executed policy, one value per ``dt``)."""
        cfg = self.cfg
        x = np.asarray(x, float)
        u_prev = x[self.scene.nq_u:].copy() if self.last_u is None else self.last_u
        self._shift(t, u_prev)
        state0 = self.initial_state(x, v, u_prev)
        for _ in range(cfg.iterations):
            noise = self.rng.standard_normal((cfg.rollouts - 1, cfg.knots, self.scene.nq_a))
            knots = np.concatenate([self.mean[None], self.mean + self.sigma * noise])
            u = self.controls(knots, u_prev)
            ctrl = np.zeros((cfg.rollouts, self.steps, self.model.nu))
            ctrl[..., self.actuators] = u
            states, _ = self.roller.rollout(self.model, self.data, state0, ctrl)
            cost = self.costs(states, u, u_prev, goal)
            elite = np.argsort(cost)[: cfg.elites]
            self.mean = knots[elite].mean(axis=0)
            self.sigma = np.maximum(knots[elite].std(axis=0), cfg.sigma_min)
            self.last_cost = float(cost[elite[0]])
        self.policy, self.t_policy = self.controls(self.mean[None], u_prev)[0], t
        return self.action(t)

    def action(self, t: float) -> np.ndarray:
        """The current plan's servo targets (nq_a,) at time t [s] (held past the horizon),
        within ``max_delta`` of the last returned action."""
        if self.policy is None:
            raise RuntimeError("cem: action() before the first plan()")
        k = int(np.clip(np.floor((t - self.t_policy) / self.cfg.dt + 1e-6), 0, self.steps - 1))
        u = self.policy[k]
        if self.last_u is not None:
            u = np.clip(u, self.last_u - self.cfg.max_delta, self.last_u + self.cfg.max_delta)
        self.last_u = u.copy()
        return u

    def close(self) -> None:
        self.roller.close()
