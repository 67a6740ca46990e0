"""``inhand eval grasp``: the static grasping experiment of App. G.10 (Fig. 14) in MuJoCo.

Allegro hand (``models/mjcf/allegro_right.xml``), gravity off, one damped free-floating object
per grasp (spheres, boxes, cylinders, ellipsoids of random size, pose and mass, generated
here as MJCF in a temporary directory). Each grasp runs three stages:

1. pre-grasp: the fingers slightly open around the object, no contact;
2. normal estimation: every finger closes until its contact force reaches 0.2 N; the contact
   normals N and points are measured;
3. grasp control: desired normal forces along N with magnitudes f from eq. (23),
   ``min_f |G N_aug f|^2 + lambda |f - m 1|^2`` (clipped to [0.6, 2] N), tracked for a few
   seconds by this tracker (HFMC MPC with the contact stiffness SIM_K_E identified in this
   simulation and the control weight GRASP_Q_U), the FB baseline at one or more gains
   (default FB_GAINS, its best included) and the FF baseline
   (:mod:`inhand.controllers.baselines`), each from the same state after stage 2.

Ours acts on a force estimate, not on the raw tactile reading
(:class:`inhand.controllers.force_filter.ForceFilter`, time constant FORCE_FILTER_TAU): each
tick the change of the servo forces (the contact forces that balance ``K_P (q_d - q)``
through the fingertip Jacobians) is added to the estimate, and the reading corrects it with
the gain ``1 - exp(-dt / tau)``. The MPC's initial normal forces (eq. 5/6) are then no longer
the reading's noise. The same settings hold with and without force noise; ``--force-filter 0``
gives ours on the raw readings, ``--fb-filter`` adds FB on the same estimate.

``--noise`` adds white noise to each measured force component and ``--joint-noise`` to each
measured joint: the controllers see them, the figure does not. Objects that give no
four-finger contact, or for which eq. (23) would leave a finger nearly unloaded (f < 0.1 m:
not a grasp in which all fingers press), are skipped and counted. The figure is the relative
normal-force error ``|f_i - f_des,i| / f_des,i`` of the simulation's true forces, averaged over
the fingers and the whole stage 3 (and, "steady", over its second half), one value per grasp
and method; the summary gives medians over the grasps, and a box plot like Fig. 14.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from inhand.controllers import force_motion
from inhand.controllers.baselines import ForceFeedback, ForceFeedforward
from inhand.controllers.force_filter import ForceFilter, servo_forces
from inhand.controllers.mpc import MpcParams, force_basis
from inhand.controllers.tracker import Tracker, contact_jacobians
from inhand.core.errors import UserError

HAND_MJCF = Path(__file__).resolve().parents[1] / "models" / "mjcf" / "allegro_right.xml"
TIP_GEOMS = ("ff_tip", "mf_tip", "rf_tip", "th_tip")
FINGERS = ("index", "middle", "ring", "thumb")
# the rotate-sphere grasp (a 0.06 m sphere at CENTER) and the joints that close each finger
Q_GRASP = np.array([0.2, 0.95, 1.0, 1.0, 0.0, 0.6, 1.0, 1.0, -0.2, 0.95, 1.0, 1.0,
                    0.6, 1.95, 1.0, 1.0])  # fmt: skip
CLOSE = np.array([0, 1, 1, 1, 0, 1, 1, 1, 0, 1, 1, 1, 0, 0, 1, 1], float)
CENTER = np.array([-0.06, 0.0, 0.072])
TICK = 1 / 30  # s, the tracker's rate
OPEN = 0.5  # rad the closing joints open from Q_GRASP for the pre-grasp
CLOSE_RATE = 0.3  # rad/s of the closing joints in stage 2
CONTACT_FORCE = 0.2  # N, stage 2 stops a finger once its normal force reaches this
# MuJoCo's contacts (with the fingers' PD) are stiffer than the hardware's (K_e = 200 I,
# docs/paper.md);
# pushing each finger of a grasp here gives dLambda/dP_d that eq. (4) fits best with K_e of
# 1500-2000 I (relative misfit ~0.1; 1000 I: ~0.2; tests/evals/test_grasp_eval.py). A too
# soft model over-pushes: 1000 I leaves a small tick-to-tick force ripple, 500 I oscillates
SIM_K_E = 2000.0
# FB's integral gains [1/s] of the default run (Fig. 14's "param1, param2"): a conservative one
# and its best on the 20 default grasps (median error over gains 10-160: 20 -> 2.6 %, 40 -> 1.4 %,
# 50 -> 1.3 %, 60 -> 1.6 % with ringing transients, >= 70 oscillates and loses the grasp)
FB_GAINS = (20.0, 50.0)
# N, the desired forces of eq. (23) are clipped to this: every contact above the 0.5 N
# threshold of Table III, none above the soft cap L = 2 N of eq. (24)
F_DES_RANGE = (0.6, 2.0)
# ours' settings besides SIM_K_E, picked on grasps of seeds 0 and 1 (30 each, 3 s, with and
# without 0.05 N force noise; docs/evaluation.md): the time constant [s] of the force estimate
# it acts on (controllers/force_filter.py; 0.2 / 0.3 / 0.5 s: about equal without noise, 0.3-0.5
# best with it) and the MPC's control weight (0.1: a little better than MpcParams' 0.02 with and
# without noise; 1 and more slows the transient)
FORCE_FILTER_TAU = 0.3
GRASP_Q_U = 0.1


@dataclass(frozen=True)
class GraspObject:
    """One generated object: MJCF geom type and size, pose (hand frame), mass [kg]."""

    kind: str
    size: tuple[float, ...]
    position: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]
    mass: float

    def label(self) -> str:
        return f"{self.kind} " + "x".join(f"{2e3 * s:.0f}" for s in self.size) + " mm"


def make_objects(n: int, seed: int) -> list[GraspObject]:
    """n random objects (seeded) about the size of the rotate-sphere ball."""
    rng = np.random.default_rng(seed)
    kinds = ("sphere", "box", "cylinder", "ellipsoid")
    out = []
    for i in range(n):
        kind = kinds[i % len(kinds)]
        if kind == "sphere":
            size = (rng.uniform(0.05, 0.064),)
        elif kind == "box":
            size = tuple(rng.uniform(0.042, 0.055, 3))
        elif kind == "cylinder":
            size = (rng.uniform(0.048, 0.06), rng.uniform(0.05, 0.07))
        else:
            size = tuple(rng.uniform(0.047, 0.064, 3))
        axis = rng.normal(size=3)
        if kind == "box":  # mostly a yaw: a box tilted onto an edge rarely gets four contacts
            axis[:2] *= 0.15
        axis /= np.linalg.norm(axis)
        angle = rng.uniform(0, np.pi) if kind != "sphere" else 0.0
        quat = (np.cos(angle / 2), *(np.sin(angle / 2) * axis))
        pos = CENTER + rng.uniform(-0.004, 0.004, 3)
        out.append(GraspObject(kind, tuple(float(s) for s in size),
                               tuple(float(p) for p in pos), tuple(float(q) for q in quat),
                               float(rng.uniform(0.05, 0.2))))  # fmt: skip
    return out


def scene_mjcf(
    obj: GraspObject,
    damping: float,
    hand_mjcf: Path = HAND_MJCF,
    gravity: tuple[float, float, float] = (0.0, 0.0, 0.0),
    noslip_iterations: int = 0,
) -> str:
    """The MJCF of one grasp scene: the object (first, free joint, damped), then the hand
    (``hand_mjcf``, default the Allegro hand); gravity (3,) [m/s^2] in the hand frame;
    noslip_iterations of MuJoCo's no-slip solver (0: none; it removes the slow creep of
    MuJoCo's soft friction under a steady tangential load such as an object's weight)."""
    size = " ".join(f"{s:.6f}" for s in obj.size)
    pos = " ".join(f"{p:.6f}" for p in obj.position)
    quat = " ".join(f"{q:.6f}" for q in obj.quat_wxyz)
    g = " ".join(f"{v:g}" for v in gravity)
    return f"""<mujoco model="grasp_{obj.kind}">
  <option timestep="{TICK / 16:.8f}" gravity="{g}" integrator="implicitfast" cone="elliptic"
          impratio="10" noslip_iterations="{noslip_iterations}"/>
  <worldbody>
    <body name="object" pos="{pos}" quat="{quat}">
      <joint name="object_free" type="free" damping="{damping}"/>
      <geom name="object" type="{obj.kind}" size="{size}" mass="{obj.mass:.4f}" contype="2"
            conaffinity="1" condim="3" friction="1 0.005 0.0001"/>
    </body>
  </worldbody>
  <include file="{hand_mjcf}"/>
</mujoco>
"""


def scene_yaml(
    mjcf: Path,
    obj: GraspObject,
    q_init: np.ndarray | None = None,
    fingers: tuple[str, ...] = FINGERS,
    tip_geoms: tuple[str, ...] = TIP_GEOMS,
) -> str:
    """The scene file of one grasp: the object's pose and q_init (nq,) (default: the
    Allegro pre-grasp) as x_init, the fingertips ``fingers`` with contact geoms ``tip_geoms``."""
    w, x, y, z = obj.quat_wxyz
    x_u = [*obj.position, x, y, z, w]
    q_init = Q_GRASP - OPEN * CLOSE if q_init is None else q_init
    q = [round(float(v), 6) for v in q_init]
    return (f"name: grasp\nmjcf: {mjcf}\nhand:\n  fingertips: [{', '.join(fingers)}]\n"
            f"  fingertip_geoms: [{', '.join(tip_geoms)}]\nobject:\n  joint: free\n"
            f"  geoms: [object]\nparams:\n  x_u_init: {x_u}\n  q_init: {q}\n")  # fmt: skip


class GraspSim:
    """The MuJoCo driver's simulation (``drivers.mujoco_sim.MujocoSim``) at the tracker's rate."""

    def __init__(self, scene) -> None:
        from inhand.drivers.mujoco_sim import MujocoSim

        self.sim = MujocoSim(scene)
        self.steps = round(TICK / self.sim.model.opt.timestep)
        self._x_u0 = scene.x_init()[: scene.nq_u]

    def reset(self, q: np.ndarray) -> None:
        """The object at its MJCF pose, the hand at q (nq,), servos at q."""
        self.sim.reset(np.concatenate([self._x_u0, q]))

    @property
    def q(self) -> np.ndarray:
        return self.sim.joint_state()["q"]

    def x_u(self) -> np.ndarray:
        """Object configuration (7,): position, quaternion (x, y, z, w)."""
        return self.sim.x()[:7]

    def tick(self, q_d: np.ndarray) -> None:
        reason = self.sim.command(q_d)
        if reason is not None:
            raise RuntimeError(f"grasp experiment: joint command rejected: {reason}")
        self.sim.step(self.steps)

    def contacts(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Tactile force on each fingertip (nc, 3), normal (nc, 3), point (nc, 3)."""
        t = self.sim.tactile()
        return t["force"], t["normal"], t["point"]


def desired_forces(G: np.ndarray, normals: np.ndarray, m: float, lam: float) -> np.ndarray:
    """Eq. (23) in least squares: ``argmin |G N_aug f|^2 + lam |f - m 1|^2``.

    G (6, 3nc) grasp matrix; normals (nc, 3) object-outward (the finger pushes along -n).
    Returns f (nc,) [N].
    """
    nc = normals.shape[0]
    GN = G @ (-force_basis(normals))
    return np.linalg.solve(GN.T @ GN + lam * np.eye(nc), lam * m * np.ones(nc))


@dataclass
class Grasp:
    """A grasp after normal estimation: the MuJoCo state to start every method from."""

    obj: GraspObject
    sim: GraspSim
    tracker: Tracker
    state: dict  # the simulation's state at the end of stage 2 (MujocoSim.get_state)
    q_c: np.ndarray  # measured joints at contact (nq,)
    q_d: np.ndarray  # the command at contact (nq,)
    normals: np.ndarray  # estimated contact normals (nc, 3)
    f_des: np.ndarray  # desired normal forces (nc,) [N]


def prepare(
    obj: GraspObject, workdir: Path, damping: float, m: float, lam: float, params: MpcParams
) -> Grasp | str:
    """Stages 1 and 2 for one object, or why it gives no grasp to test: "no_contact" (the
    hand does not get all four contacts) or "unbalanced" (eq. 23 would load a finger with
    less than 0.1 m: not a grasp in which all four fingers press)."""
    mjcf = workdir / f"grasp_{abs(hash(obj)) % 10**10}.xml"
    mjcf.write_text(scene_mjcf(obj, damping))
    yaml_path = mjcf.with_suffix(".yaml")
    yaml_path.write_text(scene_yaml(mjcf, obj))
    from inhand.models import load_scene

    scene = load_scene(str(yaml_path))
    sim = GraspSim(scene)
    q_open = Q_GRASP - OPEN * CLOSE
    sim.reset(q_open)
    finger = np.repeat(np.arange(4), 4)
    s = np.zeros(4)
    q_d = q_open
    for _ in range(round(2 * OPEN / CLOSE_RATE / TICK)):
        f, n, _ = sim.contacts()
        touching = np.einsum("ia,ia->i", f, n) >= CONTACT_FORCE
        if touching.all():
            break
        s = np.where(touching, s, np.minimum(s + CLOSE_RATE * TICK, 2 * OPEN))
        q_d = np.clip(q_open + s[finger] * CLOSE, scene.q_lower, scene.q_upper)
        sim.tick(q_d)
    for _ in range(round(0.3 / TICK)):  # settle
        sim.tick(q_d)
    f, normals, points = sim.contacts()
    if not np.all(np.einsum("ia,ia->i", f, normals) > 0.5 * CONTACT_FORCE):
        return "no_contact"
    G = force_motion.grasp_matrix(points, sim.x_u()[:3])
    f_des = desired_forces(G, normals, m, lam)
    if f_des.min() < 0.1 * m:
        return "unbalanced"
    f_des = np.clip(f_des, *F_DES_RANGE)
    tracker = Tracker.from_scene(scene, mpc=params)
    return Grasp(obj, sim, tracker, sim.sim.get_state(), sim.q, q_d.copy(), normals, f_des)


def methods(fb_gains: list[float], fb_filter: bool = False) -> list[str]:
    """Method names: "ours", one "FB(gain)" per FB gain [1/s] (and, with fb_filter, one
    "FB(gain)+filter" each: FB on the force estimate of ours' filter), "FF"."""
    fb = [f"FB({g:g})" for g in fb_gains]
    return ["ours", *fb, *(f"{m}+filter" for m in fb if fb_filter), "FF"]


def track(
    g: Grasp,
    method: str,
    duration: float,
    noise: float = 0.0,
    seed: int = 0,
    force_filter: float | None = FORCE_FILTER_TAU,
    joint_noise: float = 0.0,
    filter_joint_tau: float = 0.0,
) -> np.ndarray:
    """Stage 3 with one method ("ours", "FB(gain)", "FB(gain)+filter", "FF") from the state at
    contact.

    noise: std [N] of white noise on each measured force component; joint_noise: std [rad] of
    white noise on each measured joint (the controllers see both, the figure does not; FF
    reads neither). force_filter: the time constant [s] of the force estimate that "ours" and
    "FB(gain)+filter" act on (:class:`inhand.controllers.force_filter.ForceFilter`, tactile
    readings fused with the servo forces; None or 0: ours on the raw readings);
    filter_joint_tau: its low-pass time constant [s] on the joints of the servo forces (0:
    none). Returns the true normal forces (ticks, nc) [N].
    """
    sim, tr = g.sim, g.tracker
    sim.sim.set_state(g.state)
    rng = np.random.default_rng(seed)
    rng_q = np.random.default_rng([seed, 1])  # its own stream: the force noise stays the same
    K_P = tr.cfg.mpc.K_P
    q_d = g.q_d.copy()
    tr.last_command = q_d.copy()
    tr.mpc.reset()
    N = tr.mpc.N
    q_ref = np.tile(g.q_c, (N, 1))
    f_ref = np.tile(g.f_des, (N, 1))
    fb = None
    filtered = method == "ours" or method.endswith("+filter")
    if method.startswith("FB("):
        fb = ForceFeedback(K_P, float(method[3 : method.index(")")]), tr.q_lower, tr.q_upper)
        if filtered and not force_filter:
            raise ValueError(f"{method} needs a force filter")
    elif method == "FF":
        q_d = ForceFeedforward(K_P, tr.q_lower, tr.q_upper).command(
            g.q_c, _contact_jacobians(tr, g.q_c, sim, g.normals), g.normals, g.f_des
        )
    elif method != "ours":
        raise ValueError(f"unknown method {method!r}")
    est = ForceFilter(force_filter, TICK, filter_joint_tau) if filtered and force_filter else None
    out = []
    for _ in range(round(duration / TICK)):
        f, n, _ = sim.contacts()
        out.append(np.einsum("ia,ia->i", f, n))
        f_seen = f + noise * rng.standard_normal(f.shape) if noise > 0 else f
        q = sim.q + joint_noise * rng_q.standard_normal(tr.nq) if joint_noise > 0 else sim.q
        J_c = _contact_jacobians(tr, q, sim, g.normals) if method != "FF" else None
        if est is not None and J_c is not None:  # the servo forces of the command in effect
            servo = servo_forces(J_c, K_P, q_d, est.joints(q), tr.kin.J_mask)
            f_seen = est.update(f_seen, servo)
        if method == "ours":
            tr.x_u = sim.x_u()
            q_d = tr.control(q, f_seen, q_ref, f_ref, g.normals, "hfmc")
        elif fb is not None and J_c is not None:
            f_n = np.einsum("ia,ia->i", f_seen, n)
            q_d = fb.command(q_d, J_c, g.normals, f_n, g.f_des, TICK)
        sim.tick(q_d)
    return np.array(out)


def _contact_jacobians(
    tr: Tracker, q: np.ndarray, sim: GraspSim, normals: np.ndarray
) -> np.ndarray:
    kin = tr.kin.update(q, sim.x_u())
    return contact_jacobians(kin, kin.p_tip - tr.kin.tip_radius[:, None] * normals)


def relative_error(f_n: np.ndarray, f_des: np.ndarray, steady: bool = False) -> float:
    """Mean of |f - f_des| / f_des over the fingers and the whole grasp-control stage
    (steady: its second half only). f_n (ticks, nc), f_des (nc,)."""
    tail = f_n[len(f_n) // 2 :] if steady else f_n
    return float(np.mean(np.abs(tail - f_des) / f_des))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--grasps", type=int, default=20, help="number of grasps (objects)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--duration", type=float, default=3.0, help="s of grasp control")
    parser.add_argument("--force", type=float, default=1.0, help="m of eq. (23) [N]")
    parser.add_argument("--lam", type=float, default=0.1, help="lambda of eq. (23)")
    parser.add_argument(
        "--damping", type=float, default=0.2, help="damping of the object's free joint"
    )
    parser.add_argument(
        "--fb-gains",
        default=",".join(f"{g:g}" for g in FB_GAINS),
        help="FB integral gains [1/s], comma separated (here >= 70 oscillates)",
    )
    parser.add_argument(
        "--noise", type=float, default=0.0, help="std of white noise on the measured forces [N]"
    )
    parser.add_argument(
        "--joint-noise",
        type=float,
        default=0.0,
        help="std of white noise on the measured joints [rad] (FF reads none)",
    )
    parser.add_argument(
        "--k-e",
        type=float,
        default=SIM_K_E,
        help="tracker contact stiffness along the normal [N/m]",
    )
    parser.add_argument(
        "--k-t", type=float, default=SIM_K_E, help="tracker tangential contact stiffness [N/m]"
    )
    parser.add_argument(
        "--q-u",
        type=float,
        default=GRASP_Q_U,
        help="tracker control weight (larger: smoother, less noise-sensitive, slower)",
    )
    parser.add_argument(
        "--force-filter",
        type=float,
        default=FORCE_FILTER_TAU,
        help="time constant [s] of ours' force estimate (0: the raw readings)",
    )
    parser.add_argument(
        "--filter-joint-tau",
        type=float,
        default=0.0,
        help="low-pass time constant [s] on the joints of the filter's servo forces (0: none; "
        "against encoder noise, at some cost in the transient)",
    )
    parser.add_argument(
        "--fb-filter",
        action="store_true",
        help="also run FB on ours' force estimate (one 'FB(gain)+filter' row per gain)",
    )
    parser.add_argument("--plot", default="grasp_eval.png", help="PNG file ('' for none)")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")


def evaluate(
    n_grasps: int,
    seed: int,
    duration: float,
    force: float,
    lam: float,
    damping: float,
    names: list[str],
    params: MpcParams,
    noise: float = 0.0,
    force_filter: float | None = FORCE_FILTER_TAU,
    joint_noise: float = 0.0,
    filter_joint_tau: float = 0.0,
) -> dict:
    """Run the experiment for the methods ``names`` (see :func:`methods`); noise,
    force_filter, joint_noise, filter_joint_tau: see :func:`track`.

    Returns {"objects": [labels], "errors": {method: [per grasp]}, "steady_errors": {...},
    "skipped": {reason: number of objects}} (reasons: see :func:`prepare`)."""
    errors: dict[str, list[float]] = {m: [] for m in names}
    steady: dict[str, list[float]] = {m: [] for m in names}
    labels: list[str] = []
    skipped = {"no_contact": 0, "unbalanced": 0}
    candidates = iter(make_objects(10 * n_grasps, seed))
    with tempfile.TemporaryDirectory(prefix="inhand_grasp_") as tmp:
        while len(labels) < n_grasps:
            obj = next(candidates, None)
            if obj is None:
                break
            g = prepare(obj, Path(tmp), damping, force, lam, params)
            if isinstance(g, str):
                skipped[g] += 1
                continue
            labels.append(obj.label())
            for method in names:
                f_n = track(g, method, duration, noise, seed + len(labels), force_filter,
                            joint_noise, filter_joint_tau)  # fmt: skip
                errors[method].append(relative_error(f_n, g.f_des))
                steady[method].append(relative_error(f_n, g.f_des, steady=True))
    return {"objects": labels, "errors": errors, "steady_errors": steady, "skipped": skipped}


def plot(result: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(result["errors"])
    fig, ax = plt.subplots(figsize=(max(5.0, 1.1 * len(names)), 3.5))
    ax.boxplot([100 * np.asarray(result["errors"][m]) for m in names])
    ax.set_xticks(range(1, len(names) + 1), names, fontsize=8)
    ax.set_yscale("log")  # FF's errors are ~20 times the others'
    ax.set_ylabel("relative normal-force error [%]")
    ax.set_title(f"grasp experiment ({len(result['objects'])} grasps)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    numbers = (args.duration, args.force, args.lam, args.damping, args.noise, args.k_e,
               args.k_t, args.q_u, args.force_filter, args.joint_noise,
               args.filter_joint_tau)  # fmt: skip
    if not all(np.isfinite(numbers)):
        raise UserError("every numeric option must be a finite number")
    if args.grasps < 1 or args.duration <= 0 or args.force <= 0 or args.lam <= 0:
        raise UserError("--grasps, --duration, --force and --lam must be positive")
    if args.k_e <= 0 or args.q_u <= 0 or min(args.k_t, args.damping, args.noise) < 0:
        raise UserError("--k-e and --q-u must be positive, --k-t, --damping, --noise not negative")
    if min(args.force_filter, args.joint_noise, args.filter_joint_tau) < 0:
        raise UserError("--force-filter (0: no filter), --filter-joint-tau and --joint-noise "
                        "must not be negative")  # fmt: skip
    if args.fb_filter and args.force_filter == 0:
        raise UserError("--fb-filter needs ours' force filter (--force-filter > 0)")
    try:
        gains = [float(v) for v in str(args.fb_gains).split(",") if v.strip()]
    except ValueError:
        raise UserError(f"--fb-gains: comma separated numbers, got {args.fb_gains!r}") from None
    if not all(np.isfinite(g) and g > 0 for g in gains):
        raise UserError(f"--fb-gains must be positive finite numbers, got {args.fb_gains!r}")
    if args.plot and not Path(args.plot).resolve().parent.is_dir():
        raise UserError(f"--plot: the directory of {args.plot!r} does not exist")
    if not HAND_MJCF.is_file():
        raise UserError(f"the Allegro hand model {HAND_MJCF} is missing")
    params = replace(MpcParams(), k_e=args.k_e, k_t=args.k_t, Q_u=args.q_u)
    names = methods(gains, args.fb_filter)
    result = evaluate(args.grasps, args.seed, args.duration, args.force, args.lam,
                      args.damping, names, params, args.noise, args.force_filter,
                      args.joint_noise, args.filter_joint_tau)  # fmt: skip
    summary: dict = {"ours_k_e_N_per_m": params.k_e, "ours_k_t_N_per_m": params.k_t,
                     "ours_Q_u": params.Q_u,
                     "force_filter_tau_s": args.force_filter,
                     "filter_joint_tau_s": args.filter_joint_tau, "noise_N": args.noise,
                     "joint_noise_rad": args.joint_noise}  # fmt: skip
    for m in names:
        if result["errors"][m]:
            summary[f"{m}_median_rel_error"] = float(np.median(result["errors"][m]))
            summary[f"{m}_median_steady_rel_error"] = float(np.median(result["steady_errors"][m]))
    summary.update(
        grasps=len(result["objects"]), **{f"skipped_{k}": v for k, v in result["skipped"].items()}
    )
    if args.plot:
        plot(result, args.plot)
        summary["plot"] = args.plot
    if args.json:
        print(json.dumps({**summary, **result}))
    else:
        width = max(map(len, summary))
        for key, value in summary.items():
            print(f"{key:<{width}} {value:.4g}" if isinstance(value, float) else
                  f"{key:<{width}} {value}")  # fmt: skip
    return 0
