"""``inhand eval in-grasp``: the in-grasp object movement experiment of App. G.10 (Fig. 15).

The LEAP Hand (``models/mjcf/leap_right.xml``) holds a cylinder with three fingertips (index,
ring, thumb; the middle finger stays straight, out of the way) in MuJoCo, palm up: gravity
pulls along the cylinder's axis (hand +z), so friction alone holds the object. A marker at the
cylinder's top centre (the end away from the palm) is moved to each of the eight vertices of
a cube of edge ``--cube`` centred on its initial position (vertices at +- edge/2 per axis; the
paper's snapshot shows the cube around the marker), returning to the initial position after
each vertex: 16 legs of ``--duration-per-leg`` seconds, each a minimum-jerk move over its first
MOVE_FRACTION and a hold.

Grasp (the same for both methods): the object's weight is held by a virtual holder (an applied
force) while the fingers close until each normal force reaches 0.2 N; eq. (23) gives the
desired forces; the fingers close on until they reach them; the holder lets go and the grasp
settles under gravity. The state then is the start of both runs.

Finger motions (rigid in-grasp kinematics, standing in for the motion generation of [35]):
the object's contact points move rigidly with it (eq. 3, ``dP_c = G^T dx_u``), the fingertips
stick to them (no slip: the fingertip points at the contacts move with them, ``J_c dq``; a
fingertip that turns rolls on the object) and keep their distance to the object along the
normal (:func:`rigid_points`); damped least squares solves that tick by tick for joint
references (:func:`joint_references`). The object's orientation target stays the initial
one; its position follows the marker. Before each leg (a vertex or the return to the initial
position: both are waypoints) the contact normals and points are measured and eq. (23)
re-estimates the desired normal forces. (Moving the fingertip centres rigidly instead, with
no rolling, drags the object: a turning fingertip then slides on it, and in trials during
development its friction tilted the cylinder by ~7 degrees in a 1.5 cm move, the marker
5-7 mm off its target, for both methods.)

Methods, on the same plant, object, waypoints and sensors:

- ours: the HFMC tracking MPC (:class:`inhand.controllers.tracker.Tracker`, mode "hfmc",
  contact stiffness SIM_K_E of the grasp eval) tracking the joint references of the touching
  fingertips and the desired normal forces with tactile feedback;
- baseline: motion-only tracking, the paper's baseline from [35] that "focuses solely on
  finger motion tracking": every tick the hand's joint position servos are commanded the joint
  references of the grasp's commanded fingertip points (the servo targets that squeeze the
  object, carried along by the same kinematics), no force feedback. The tracker's JSC mode is
  not used: it drives the measured joints to their reference, so with the touching
  configuration's references the squeeze decays (in a trial the forces fell from 1 N to about
  0.5 N within 2 s) and with the commanded ones it winds up (3-5 N).

Figures: the normal-force error ``|f_i - f_des,i|`` (absolute [N] and relative to f_des [%])
per finger over the run, the marker's distance to its reference over time and at each
waypoint's arrival (end of its leg), and whether the grasp held (the marker never farther
than HOLD_TOLERANCE from its reference; a run stops once it is).
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from inhand.controllers import force_motion
from inhand.controllers.mpc import MpcParams
from inhand.controllers.tracker import HandKinematics, Tracker, contact_jacobians
from inhand.core import so3
from inhand.core.errors import UserError
from inhand.evals import grasp

HAND_MJCF = Path(__file__).resolve().parents[1] / "models" / "mjcf" / "leap_right.xml"
FINGERS = ("index", "ring", "thumb")
TIP_GEOMS = ("if_tip", "rf_tip", "th_tip")
METHODS = ("ours", "baseline")
TICK = grasp.TICK  # s, the tracker's rate
GRAVITY = (0.0, 0.0, 9.81)  # m/s^2 in the hand frame: palm up, the object above it (-z)
# the cylinder (axis along hand z, no rotation) and its initial centre in the hand frame [m],
# and the contact directions around its axis [deg from hand +x] of index, ring, thumb (a
# tripod). Picked from a grid of centres, radii (2.5, 3 cm) and angles as one from which the
# kinematics below carries the grasp to every vertex of a 3 cm cube with a normal-distance
# residual below 0.1 mm (about 0.04 mm at the tracker's rate); at many others a finger runs out
# of reach (the thumb toward +x) and the residual grows to millimetres.
RADIUS, HALF_HEIGHT, MASS = 0.025, 0.04, 0.05
CENTER = np.array([-0.045, -0.02, -0.11])
CONTACT_ANGLES = (70.0, -70.0, 175.0)
MARKER = np.array([0.0, 0.0, -HALF_HEIGHT])  # object frame: the top centre (away from the palm)
# IK seed and the middle finger's pose (straight, its tip ~0.17 m from the cylinder) [rad]
Q_SEED = np.array([0.7, 0.5, 1.3, 0.5, 0.0, 0.0, 0.0, 0.0, 0.7, -0.5, 1.2, 0.5,
                   0.9, 1.4, 0.7, 1.2])  # fmt: skip
DAMPING = 0.01  # of the object's free joint [N s/m, N m s/rad]
# MuJoCo's no-slip solver: without it the held cylinder creeps down ~0.25 mm/s under its weight
# (soft friction), which no finger motion would ever correct
NOSLIP_ITERATIONS = 10
OPEN_GAP = 0.008  # m, the pre-grasp fingertips' gap to the cylinder
CLOSE_DEPTH = 0.008  # m, the closing path ends this far inside the cylinder
CLOSE_TIME = 3.0  # s, to close all the way along that path
CONTACT_FORCE = 0.2  # N, the first closing stops a finger at this force (as grasp.py)
MOVE_FRACTION = 0.8  # of a leg spent moving (minimum jerk); the rest holds the waypoint
HOLD_TOLERANCE = 0.02  # m, farther than this from its reference the object counts as lost
IK_DAMPING = 1e-3  # m, lambda of the damped least squares
IK_NULL_GAIN = 0.1  # per iteration, the pull toward the grasp configuration in J's null space
# m, a larger normal-distance residual of the joint references means a finger is out of reach
# (the default 3 cm cube: ~0.04 mm; a 4 cm cube: 0.5-2.4 mm)
REACH_TOLERANCE = 2e-4


def cylinder() -> grasp.GraspObject:
    """The experiment's object at its initial pose."""
    position = tuple(float(c) for c in CENTER)
    return grasp.GraspObject("cylinder", (RADIUS, HALF_HEIGHT), position, (1.0, 0, 0, 0), MASS)


def marker_position(x_u: np.ndarray) -> np.ndarray:
    """The marker (3,) in the hand frame at object configuration x_u (7,) (position, xyzw)."""
    return x_u[:3] + so3.to_matrix(x_u[3:7]) @ MARKER


# ---- rigid in-grasp kinematics


def rigid_points(points: np.ndarray, x_u0: np.ndarray, x_u: np.ndarray) -> np.ndarray:
    """Points that move rigidly with the object.

    points (nc, 3) in the hand frame at object pose x_u0 (7,) (position, quaternion xyzw);
    x_u (..., 7) target poses. Returns (..., nc, 3): ``p + R R0^T (points - p0)``.
    """
    R0 = so3.to_matrix(np.asarray(x_u0[3:7], float))
    local = (np.asarray(points, float) - x_u0[:3]) @ R0  # rows R0^T (point - p0)
    R = so3.to_matrix(np.asarray(x_u, float)[..., 3:7])
    return np.einsum("...ab,ib->...ia", R, local) + np.asarray(x_u)[..., None, :3]


def object_twist(x_a: np.ndarray, x_b: np.ndarray) -> np.ndarray:
    """The object's displacement (6,) from pose x_a (7,) to x_b (7,): translation of its
    position, then rotation vector, both in the hand frame (the dx_u of eq. 3)."""
    return np.concatenate([x_b[:3] - x_a[:3], so3.log(so3.mul(x_b[3:7], so3.conj(x_a[3:7])))])


def _dls_step(
    J: np.ndarray,
    e: np.ndarray,
    z: np.ndarray,
    q: np.ndarray,
    q_lower: np.ndarray,
    q_upper: np.ndarray,
) -> np.ndarray:
    """The next joints q + dq (nq,) within [q_lower, q_upper] for ``J dq = e`` (J (m, nq),
    e (m,)) by damped least squares, plus the joint step z (nq,) in J's null space:
    ``dq = J^T (J J^T + lambda^2 I)^-1 (e - J z) + z``. A joint the step would take past a
    limit stops there and the others solve again without it (a finger has one joint more than
    its fingertip point needs, so the point still follows)."""
    free = np.ones(len(q), bool)
    dq_fixed = np.zeros(len(q))
    for _ in range(4):
        Jf = J[:, free]
        rhs = e - J[:, ~free] @ dq_fixed[~free] - Jf @ z[free]
        dq = dq_fixed.copy()
        dq[free] = Jf.T @ np.linalg.solve(Jf @ Jf.T + IK_DAMPING**2 * np.eye(len(e)), rhs)
        dq[free] += z[free]
        past = free & ((q + dq < q_lower) | (q + dq > q_upper))
        if not past.any():
            break
        dq_fixed[past] = np.clip(q + dq, q_lower, q_upper)[past] - q[past]
        free &= ~past
    return np.clip(q + dq, q_lower, q_upper)


def ik(
    kin: HandKinematics,
    q0: np.ndarray,
    targets: np.ndarray,
    q_lower: np.ndarray,
    q_upper: np.ndarray,
    iterations: int = 300,
    tol: float = 1e-6,
) -> tuple[np.ndarray, float]:
    """Joints q (nq,) that put the fingertip sphere centres at targets (nc, 3), by damped least
    squares from q0 (nq,) within [q_lower, q_upper], pulled toward q0 in the null space.
    Returns q and the residual [m] (largest coordinate)."""
    q = np.array(q0, float)
    for _ in range(iterations):
        k = kin.update(q)
        e = (targets - k.p_tip).ravel()
        if np.abs(e).max() < tol:
            break
        J = k.J_tip[:, :3].reshape(e.size, -1)
        q = _dls_step(J, e, IK_NULL_GAIN * (q0 - q), q, q_lower, q_upper)
    return q, float(np.abs(targets - kin.update(q).p_tip).max())


def joint_references(
    kin: HandKinematics,
    q0: np.ndarray,
    normals: np.ndarray,
    x_u0: np.ndarray,
    poses: np.ndarray,
    q_lower: np.ndarray,
    q_upper: np.ndarray,
) -> tuple[np.ndarray, float]:
    """Joint references (T, nq) that carry the object along poses (T, 7) (poses[0] = x_u0)
    from the grasp q0 (nq,) with contact normals (nc, 3) (object-outward, at x_u0).

    Rigid in-grasp kinematics with sticking contacts, resolved step by step: the object's
    contact points move with it, ``dP_c = G^T dx_u`` (eq. 3), and the fingertip points at the
    contacts follow them tangentially (``J_c dq``, no slip; a fingertip that turns rolls on
    the object), while each fingertip centre keeps its distance to the object along the
    normal (the centres of q0 moved rigidly, :func:`rigid_points`). Each step solves that by
    damped least squares, pulled toward q0 in the null space. Returns the references and the
    largest normal-distance residual [m] before a step (the drift the steps correct).
    """
    q = np.array(q0, float)
    out = np.empty((len(poses), len(q)))
    out[0] = q
    k = kin.update(q)
    centres = rigid_points(k.p_tip, x_u0, poses)  # (T, nc, 3)
    R0 = so3.to_matrix(np.asarray(x_u0[3:7], float))
    n_t = np.einsum("tab,ib->tia", so3.to_matrix(poses[:, 3:7]), normals @ R0)  # (T, nc, 3)
    r = kin.tip_radius[:, None]
    worst = 0.0
    for j in range(1, len(poses)):
        k = kin.update(q)
        n = n_t[j - 1]
        points = k.p_tip - r * n
        J_c = contact_jacobians(k, points).reshape(-1, len(q))
        G = force_motion.grasp_matrix(points, poses[j - 1, :3])
        dp = (G.T @ object_twist(poses[j - 1], poses[j])).reshape(-1, 3)
        gap = np.einsum("ia,ia->i", n_t[j], centres[j] - k.p_tip)  # along the normal
        worst = max(worst, float(np.abs(np.einsum("ia,ia->i", n, centres[j - 1] - k.p_tip)).max()))
        e = dp - n * np.einsum("ia,ia->i", n, dp)[:, None] + n_t[j] * gap[:, None]
        q = _dls_step(J_c, e.ravel(), IK_NULL_GAIN * (q0 - q), q, q_lower, q_upper)
        out[j] = q
    return out, worst


# ---- waypoints and the marker's reference


def cube_vertices(marker0: np.ndarray, edge: float) -> np.ndarray:
    """The eight waypoints (8, 3): the vertices of a cube of edge ``edge`` [m] centred on
    marker0 (3,)."""
    return marker0 + 0.5 * edge * np.array(list(itertools.product((-1.0, 1.0), repeat=3)))


def legs(marker0: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """(2 V, 2, 3) start and end of every leg: to each vertex (V, 3) and back to marker0."""
    out = []
    for v in vertices:
        out += [(marker0, v), (v, marker0)]
    return np.array(out)


def marker_reference(leg_ends: np.ndarray, ticks_per_leg: int) -> np.ndarray:
    """The marker's reference (L n + 1, 3) at every tick (n = ticks_per_leg): each leg a
    minimum-jerk move over its first MOVE_FRACTION, then a hold."""
    u = np.clip(np.arange(1, ticks_per_leg + 1) / (MOVE_FRACTION * ticks_per_leg), 0.0, 1.0)
    s = u**3 * (10 - 15 * u + 6 * u**2)  # minimum jerk, 0 -> 1
    path = [leg_ends[0, 0][None]]
    for a, b in leg_ends:
        path.append(a + s[:, None] * (b - a))
    return np.concatenate(path)


def horizon(ref: np.ndarray, t: float, N: int, dt: float) -> np.ndarray:
    """A per-tick reference ref (T, n) sampled at t + k dt, k = 1..N (linear, held at its
    end): (N, n)."""
    s = np.clip((t + dt * np.arange(1, N + 1)) / TICK, 0.0, len(ref) - 1.0)
    i = np.minimum(np.floor(s).astype(int), len(ref) - 2)
    w = (s - i)[:, None]
    return (1 - w) * ref[i] + w * ref[i + 1]


# ---- the grasp


@dataclass
class InGrasp:
    """The grasp both methods start from (after it settled under gravity)."""

    sim: grasp.GraspSim
    kin: HandKinematics
    scene: object  # inhand.models.Scene
    state: dict  # MujocoSim.get_state() at the start
    q_c: np.ndarray  # measured joints (nq,)
    q_d: np.ndarray  # servo command (nq,)
    x_u: np.ndarray  # object pose (7,)
    normals: np.ndarray  # contact normals (nc, 3)


def tripod_configuration(
    kin: HandKinematics,
    offset: float,
    q_lower: np.ndarray,
    q_upper: np.ndarray,
    q0: np.ndarray = Q_SEED,
) -> np.ndarray:
    """Joints (nq,) with each fingertip centre ``offset`` [m] outside the cylinder's surface
    (negative: inside) at its CONTACT_ANGLES direction, level with the cylinder's centre."""
    a = np.radians(CONTACT_ANGLES)
    r = RADIUS + kin.tip_radius + offset
    targets = CENTER + np.stack([r * np.cos(a), r * np.sin(a), np.zeros_like(a)], axis=1)
    q, err = ik(kin, q0, targets, q_lower, q_upper)
    if err > 1e-4:
        raise RuntimeError(f"in-grasp experiment: the tripod grasp is out of reach ({err:.2g} m)")
    return q


def normal_forces(sim: grasp.GraspSim) -> np.ndarray:
    """Measured normal forces (nc,) [N]."""
    f, n, _ = sim.contacts()
    return np.einsum("ia,ia->i", f, n)


def _close(
    sim: grasp.GraspSim,
    q_from: np.ndarray,
    q_to: np.ndarray,
    s: np.ndarray,
    fingers: np.ndarray,
    force: np.ndarray,
    q_lower: np.ndarray,
    q_upper: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Close each finger along q_from -> q_to (its path parameter s (nc,) in [0, 1]) until its
    normal force reaches force (nc,) [N]. Returns s and the last command (nq,)."""
    q_d = sim.sim.q_d.copy()
    for _ in range(round(CLOSE_TIME / TICK)):
        pressing = normal_forces(sim) >= force
        if pressing.all():
            break
        s = np.where(pressing, s, np.minimum(s + TICK / CLOSE_TIME, 1.0))
        q_d = np.where(fingers >= 0, q_from + s[fingers] * (q_to - q_from), q_from)
        q_d = np.clip(q_d, q_lower, q_upper)
        sim.tick(q_d)
    return s, q_d


def prepare(workdir: Path, m: float, lam: float) -> InGrasp:
    """Form the grasp (see the module's docstring) in a scene written to workdir."""
    from inhand.models import load_scene

    obj = cylinder()
    mjcf = workdir / "in_grasp.xml"
    mjcf.write_text(grasp.scene_mjcf(obj, DAMPING, HAND_MJCF, GRAVITY, NOSLIP_ITERATIONS))
    yaml_path = workdir / "in_grasp.yaml"
    yaml_path.write_text(grasp.scene_yaml(mjcf, obj, Q_SEED, FINGERS, TIP_GEOMS))
    scene = load_scene(str(yaml_path))
    kin = HandKinematics(scene)
    lo, hi = scene.q_lower, scene.q_upper
    q_open = tripod_configuration(kin, OPEN_GAP, lo, hi)
    q_in = tripod_configuration(kin, -CLOSE_DEPTH, lo, hi, q_open)
    sim = grasp.GraspSim(scene)
    sim.reset(q_open)
    holder = sim.sim.data.xfrc_applied[sim.sim.object_body]
    holder[:3] = -MASS * np.asarray(GRAVITY)  # the holder carries the weight
    # which finger (0..nc-1) each joint closes, -1: none (the middle finger)
    fingers = np.full(scene.nq_a, -1)
    for i in range(kin.nc):
        fingers[kin.J_mask[i]] = i
    s = np.zeros(kin.nc)
    s, q_d = _close(sim, q_open, q_in, s, fingers, np.full(kin.nc, CONTACT_FORCE), lo, hi)
    for _ in range(round(0.3 / TICK)):
        sim.tick(q_d)
    f_des = estimate_forces(sim, m, lam)
    _, q_d = _close(sim, q_open, q_in, s, fingers, f_des, lo, hi)
    holder[:] = 0.0  # let go: the fingers alone hold the object
    for _ in range(round(0.5 / TICK)):
        sim.tick(q_d)
    if not np.all(normal_forces(sim) > 0.5 * CONTACT_FORCE):
        raise RuntimeError("in-grasp experiment: the grasp did not form (a finger has no contact)")
    _, normals, _ = sim.contacts()
    return InGrasp(sim, kin, scene, sim.sim.get_state(), sim.q, q_d.copy(), sim.x_u(), normals)


def estimate_forces(sim: grasp.GraspSim, m: float, lam: float) -> np.ndarray:
    """Desired normal forces (nc,) [N] of eq. (23) at the measured contacts, clipped to
    grasp.F_DES_RANGE."""
    _, normals, points = sim.contacts()
    G = force_motion.grasp_matrix(points, sim.x_u()[:3])
    return np.clip(grasp.desired_forces(G, normals, m, lam), *grasp.F_DES_RANGE)


# ---- one run


@dataclass
class Run:
    """One method's run: per tick (after it) t (T,) [s], normal forces f_n (T, nc) [N], their
    desired values f_des (T, nc) [N], marker error (T,) [m]; per leg its target (L, 3) and
    arrival error (L,) [m]; whether the grasp held; the largest normal-distance residual of
    its joint references [m] (:func:`joint_references`)."""

    t: np.ndarray
    f_n: np.ndarray
    f_des: np.ndarray
    marker_error: np.ndarray
    targets: np.ndarray
    arrival_error: np.ndarray
    held: bool
    ik_residual: float


def run_method(
    g: InGrasp,
    method: str,
    leg_ends: np.ndarray,
    ticks_per_leg: int,
    m: float,
    lam: float,
    params: MpcParams,
    noise: float = 0.0,
    seed: int = 0,
    progress=None,
) -> Run:
    """One method ("ours", "baseline") over the legs (L, 2, 3) from the grasp's state.

    noise: std [N] of white noise on each measured force component (ours sees it, the
    figures do not). progress(leg, arrival error [m]) is called after each leg."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}")
    sim = g.sim
    marker_ref = marker_reference(leg_ends, ticks_per_leg)
    poses = np.tile(g.x_u, (len(marker_ref), 1))
    poses[:, :3] += marker_ref - marker_ref[0]
    lo, hi = g.scene.q_lower, g.scene.q_upper
    # ours tracks the joints of the touching fingertips, the baseline commands the servo
    # targets of the squeezing (commanded) fingertip points: both moved rigidly with the object
    q_start = g.q_c if method == "ours" else g.q_d
    q_ref, residual = joint_references(g.kin, q_start, g.normals, g.x_u, poses, lo, hi)
    sim.sim.set_state(g.state)
    rng = np.random.default_rng(seed)
    tr = Tracker.from_scene(g.scene, mpc=params) if method == "ours" else None
    if tr is not None:
        tr.last_command = g.q_d.copy()
        tr.mpc.reset()
    f_rec, fd_rec, err_rec, arrival = [], [], [], []
    held = True
    for leg in range(len(leg_ends)):
        _, normals, _ = sim.contacts()
        f_des = estimate_forces(sim, m, lam)  # eq. (23), before each waypoint
        for k in range(ticks_per_leg):
            i = leg * ticks_per_leg + k
            if tr is not None:
                f, _, _ = sim.contacts()
                f_seen = f + noise * rng.standard_normal(f.shape) if noise > 0 else f
                N = tr.mpc.N
                tr.x_u = sim.x_u()
                q_d = tr.control(sim.q, f_seen, horizon(q_ref, i * TICK, N, tr.cfg.mpc.dt),
                                 np.tile(f_des, (N, 1)), normals, "hfmc")  # fmt: skip
            else:
                q_d = q_ref[i + 1]
            sim.tick(q_d)
            f_rec.append(normal_forces(sim))
            fd_rec.append(f_des)
            err_rec.append(float(np.linalg.norm(marker_position(sim.x_u()) - marker_ref[i + 1])))
            if err_rec[-1] > HOLD_TOLERANCE:
                held = False
                break
        if not held:
            break
        arrival.append(float(np.linalg.norm(marker_position(sim.x_u()) - leg_ends[leg, 1])))
        if progress is not None:
            progress(leg, arrival[-1])
    n = len(err_rec)
    return Run(TICK * np.arange(1, n + 1), np.array(f_rec), np.array(fd_rec), np.array(err_rec),
               leg_ends[: len(arrival), 1], np.array(arrival), held, residual)  # fmt: skip


# ---- figures


def figures(run: Run) -> dict:
    """Named figures of one run (units in the keys)."""
    abs_err = np.abs(run.f_n - run.f_des)
    rel = 100 * abs_err / run.f_des
    out: dict = {
        "held": run.held,
        "legs_done": len(run.arrival_error),
        "force_error_mean_pct": float(rel.mean()),
        "force_error_median_pct": float(np.median(rel)),
        "force_error_max_pct": float(rel.max()),
        "force_abs_error_mean_N": float(abs_err.mean()),
        "force_abs_error_max_N": float(abs_err.max()),
        "marker_error_mean_mm": float(1e3 * run.marker_error.mean()),
        "marker_error_max_mm": float(1e3 * run.marker_error.max()),
        "reference_residual_mm": 1e3 * run.ik_residual,
    }
    if len(run.arrival_error):
        out["arrival_error_mean_mm"] = float(1e3 * run.arrival_error.mean())
        out["arrival_error_max_mm"] = float(1e3 * run.arrival_error.max())
    for i, name in enumerate(FINGERS):
        out[f"{name}_force_error_mean_pct"] = float(rel[:, i].mean())
        out[f"{name}_force_error_max_pct"] = float(rel[:, i].max())
        out[f"{name}_force_abs_error_mean_N"] = float(abs_err[:, i].mean())
        out[f"{name}_force_abs_error_max_N"] = float(abs_err[:, i].max())
    return out


def run_record(run: Run) -> dict:
    """results.json's record of one run: figures, per-waypoint arrival errors, series."""
    return {
        "figures": figures(run),
        "waypoints": [{"target_m": t.tolist(), "arrival_error_m": float(e)}
                      for t, e in zip(run.targets, run.arrival_error, strict=True)],
        "series": {"t_s": run.t.tolist(), "normal_force_N": run.f_n.tolist(),
                   "desired_force_N": run.f_des.tolist(),
                   "marker_error_m": run.marker_error.tolist()},
    }  # fmt: skip


def plot(runs: dict[str, Run], path: Path) -> None:
    """Fig. 15: normal force per finger (desired dashed; ours dark, baseline light) above,
    the marker's position error below."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    colors = {"index": ("tab:blue", "#a6c8e6"), "ring": ("tab:green", "#a8dca8"),
              "thumb": ("tab:red", "#f0a8a8")}  # fmt: skip
    for method, run in runs.items():
        shade = 0 if method == "ours" else 1
        for i, name in enumerate(FINGERS):
            c = colors[name][shade]
            top.plot(run.t, run.f_n[:, i], color=c, lw=1.0, label=f"{name} ({method})")
            top.plot(run.t, run.f_des[:, i], color=c, lw=1.0, ls="--")
        bottom.plot(run.t, 1e3 * run.marker_error, color=("k", "0.65")[shade], lw=1.0,
                    label=method)  # fmt: skip
    top.set_ylabel("normal force [N]")
    top.legend(ncol=2, fontsize=7)
    top.set_title("in-grasp object movement (dashed: desired)")
    bottom.set_ylabel("marker error [mm]")
    bottom.set_xlabel("time [s]")
    bottom.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---- command line


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--duration-per-leg",
        type=float,
        default=2.0,
        metavar="S",
        help="s per leg (to a waypoint or back), moving for its first 80 %%",
    )
    parser.add_argument(
        "--cube",
        type=float,
        default=0.03,
        metavar="M",
        help="edge of the cube whose vertices are the waypoints [m]",
    )
    parser.add_argument(
        "--waypoints", type=int, default=8, help="how many of the cube's vertices to visit (1-8)"
    )
    parser.add_argument("--force", type=float, default=1.0, metavar="N", help="m of eq. (23)")
    parser.add_argument("--lam", type=float, default=0.1, help="lambda of eq. (23)")
    parser.add_argument(
        "--noise",
        type=float,
        default=0.0,
        metavar="N",
        help="std of white noise on the measured forces [N]",
    )
    parser.add_argument("--seed", type=int, default=1000, help="seed of the force noise")
    parser.add_argument(
        "--out", default=None, help="output directory (default runs/eval-in-grasp-<time>)"
    )
    parser.add_argument(
        "--plot",
        default=None,
        metavar="PNG",
        help="plot file (default OUT/in_grasp.png, '' for none)",
    )
    parser.add_argument("--json", action="store_true",
                        help="print one flat JSON object of the figures")  # fmt: skip


def _check(args: argparse.Namespace) -> None:
    numbers = (args.duration_per_leg, args.cube, args.force, args.lam, args.noise)
    if not all(np.isfinite(numbers)):
        raise UserError("every numeric option must be a finite number")
    if args.duration_per_leg <= 0 or args.cube <= 0:
        raise UserError("--duration-per-leg and --cube must be positive")
    if args.force <= 0 or args.lam <= 0:
        raise UserError("--force and --lam must be positive")
    if args.noise < 0:
        raise UserError(f"--noise must be >= 0 N, got {args.noise:g}")
    if not 1 <= args.waypoints <= 8:
        raise UserError(f"--waypoints must be 1-8, got {args.waypoints}")
    if round(args.duration_per_leg / TICK) < 2:
        raise UserError(f"--duration-per-leg must be at least {2 * TICK:.3f} s (two ticks)")
    if not HAND_MJCF.is_file():
        raise UserError(f"the LEAP hand model {HAND_MJCF} is missing")


def evaluate(args: argparse.Namespace, log=None) -> tuple[dict[str, Run], np.ndarray]:
    """Both runs of the experiment; log(text) reports progress. Returns the runs and the
    waypoints (V, 3) [m, hand frame]."""
    params = replace(MpcParams(), k_e=grasp.SIM_K_E, k_t=grasp.SIM_K_E)
    ticks = round(args.duration_per_leg / TICK)
    runs = {}
    with tempfile.TemporaryDirectory(prefix="inhand_in_grasp_") as tmp:
        g = prepare(Path(tmp), args.force, args.lam)
        marker0 = marker_position(g.x_u)
        vertices = cube_vertices(marker0, args.cube)[: args.waypoints]
        leg_ends = legs(marker0, vertices)
        for method in METHODS:

            def report(leg: int, error: float, method: str = method) -> None:
                if log is not None:
                    kind = f"vertex {leg // 2 + 1}" if leg % 2 == 0 else "back"
                    log(f"{method}: leg {leg + 1}/{len(leg_ends)} ({kind}) arrival error "
                        f"{1e3 * error:.2f} mm")  # fmt: skip

            runs[method] = run_method(g, method, leg_ends, ticks, args.force, args.lam, params,
                                      args.noise, args.seed, report)  # fmt: skip
            if log is not None and runs[method].ik_residual > REACH_TOLERANCE:
                log(
                    f"{method}: warning: the fingers cannot follow the waypoints' kinematics "
                    f"(residual {1e3 * runs[method].ik_residual:.2g} mm: out of reach)"
                )
            if log is not None and not runs[method].held:
                log(f"{method}: the object was lost (marker > {1e3 * HOLD_TOLERANCE:g} mm off)")
    return runs, vertices


def run(args: argparse.Namespace) -> int:
    _check(args)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    out = Path(args.out or f"runs/eval-in-grasp-{stamp}")
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out} exists and is not a directory")
    png = out / "in_grasp.png" if args.plot is None else (Path(args.plot) if args.plot else None)
    if png is not None and args.plot and not png.resolve().parent.is_dir():
        raise UserError(f"--plot: the directory of {args.plot!r} does not exist")

    def log(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    start = time.perf_counter()
    runs, vertices = evaluate(args, log)
    out.mkdir(parents=True, exist_ok=True)
    summary = {f"{m}_{k}": v for m, r in runs.items() for k, v in figures(r).items()}
    settings = {k: v for k, v in vars(args).items() if k != "json"}
    (out / "results.json").write_text(json.dumps({
        "settings": settings, "wall_s": time.perf_counter() - start,
        "waypoints_m": vertices.tolist(), "summary": summary,
        "methods": {m: run_record(r) for m, r in runs.items()},
    }, indent=1))  # fmt: skip
    if png is not None:
        plot(runs, png)
    if args.json:
        print(json.dumps(summary))
        return 0
    keys = ("held", "arrival_error_mean_mm", "arrival_error_max_mm", "marker_error_mean_mm",
            "force_error_mean_pct", "force_error_median_pct", "force_error_max_pct",
            "force_abs_error_mean_N", "force_abs_error_max_N")  # fmt: skip
    rows = [("", *METHODS)] + [
        (k, *(_cell(figures(runs[m]).get(k)) for m in METHODS)) for k in keys
    ]
    widths = [max(len(r[c]) for r in rows) for c in range(len(rows[0]))]
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip())
    print(f"results in {out}")
    return 0


def _cell(value) -> str:
    if value is None:
        return "-"
    return f"{value:.3g}" if isinstance(value, float) else str(value)
