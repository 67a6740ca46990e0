"""``inhand eval rotate-sphere``: the paper's Table II (rotate sphere, Sec. III, App. G.6-G.7).

``--trials`` random target orientations (seeded, within ``--max-angle`` of the start: a
uniformly random rotation conditioned on its angle, ``--angle-dist haar``, or a uniform axis
and a uniform angle, ``uniform``), one trial per target of ``--duration`` seconds of simulated
time, ``--jobs`` trials at a time in separate processes. Methods:

- ``ours``: the shipped launch file ``sim_rotate_sphere.yaml`` (task node, mujoco driver,
  CIMPC planner (10 Hz), HFMC tracker (30 Hz), MCAP recorder) with the trial's ``--set``
  overrides (:func:`trial_overrides`: target, seed, duration, clock, log path, robustness
  settings, then the user's ``--set``), run by the supervisor under the lockstep clock; the
  metrics are read from the trial's MCAP log;
- ``openloop``: the same from ``sim_rotate_sphere_openloop.yaml``, without the tracker:
  :class:`inhand.controllers.openloop_node.OpenLoopNode` sends each plan's commanded joint
  positions straight to the hand (``--set openloop.command=state``: its planned joint
  positions);
- ``planning``: the CIMPC alone, in this process, the first planned state becoming the next
  state (no MuJoCo);
- ``cem``: CEM predictive sampling on MuJoCo rollouts (:mod:`inhand.planners.cem`) against a
  MuJoCo simulation, in this process: the policy's servo targets every 0.01 s, re-planning at
  ``--cem-rate`` Hz (the paper's MJPC ran at 100 Hz; each plan costs ~0.2-0.5 s of CPU here).

Latency (``--latency``, default ``budget``): under the lockstep clock what the planner and the
tracker publish at t is seen from t + their budget on (0.1 s and 1/30 s), as in a real-time
run; ``zero`` gives the old instantaneous computation, or a number of seconds. CEM's plans are
executed one re-planning period (``budget``) or the given seconds after the state they were
made from. Every method runs on the plant of the shipped launch file (servo gains, time step).

Scoring: on the simulation's true object pose (``object_pose_true``), never on what a noisy
sensor said; contact breaks from the simulation's contact flags.

Robustness: ``--noise-sigma`` rad of orientation noise on the observed object pose (random
axis, N(0, sigma^2) angle; Fig. 12), ``--sim-radius`` m of the simulated sphere against the
0.06 m planning model, ``--sim-mass-scale`` (x the MJCF's mass) and ``--sim-friction`` (mu) of
the simulated object (Fig. 13) (each a number or a comma-separated list: a sweep, one Table II
row per combination, the same targets in each), ``--disturbance t,duration,tx,ty,tz`` torque
pulses [s, s, N m] on the sphere (repeatable), with the recovery time (from the pulse end
until the error is below the success threshold again) in the JSON.

Output (``--out``): ``results.json`` (settings and, per group of the sweep, its Table II row
and every trial's figures), ``table.md`` (Table II), ``error_vs_time.png`` (orientation error
of every trial; per group in its sub-folder when sweeping), and per trial its launch file, log
and output (``trial_NNN/``) for the launch-file methods. Table II is printed at the end.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from inhand.core import so3
from inhand.core.errors import UserError
from inhand.core.topics import JOINT_COMMAND, JOINT_STATE, OBJECT_POSE_TRUE, PLAN, TACTILE
from inhand.evals.trials import (
    flow_yaml,
    latency_label,
    node_status,
    parse_disturbance,
    parse_latency,
    pulse_recoveries,
    run_pool,
    seed_role,
)
from inhand.tasks import metrics
from inhand.tasks.targets import random_targets

if TYPE_CHECKING:
    from inhand.runtime.launchfile import LaunchSpec

METHODS = ("ours", "planning", "openloop", "cem")
CURVE_RATE = 10.0      # Hz of the error curves kept in the JSON / plot
LAUNCH_FILES = {"ours": "sim_rotate_sphere.yaml", "openloop": "sim_rotate_sphere_openloop.yaml"}
# --pose-source camera: the sphere's pose from the rendered camera (ours only)
CAMERA_LAUNCH_FILE = "sim_rotate_sphere_camera.yaml"
POSE_SOURCES = ("sim", "camera")
TASK_NODE = "task"    # the launch files' task node (goal, summary): not a node of the method


@dataclass
class TrialSpec:
    """Everything one trial needs (picklable: it goes to a worker process)."""

    index: int
    method: str
    target: list[float]          # quaternion (x, y, z, w)
    duration: float
    seed: int
    out: str
    noise_sigma: float = 0.0
    joint_noise: float = 0.0     # rad, std of the joint encoders' noise
    sensor_latency: float = 0.0  # s, of every sensor stream (joints, tactile, object pose)
    sim_variant: dict = field(default_factory=dict)   # the simulated object (model error)
    latency: float | str = "budget"   # of the planner and the tracker (cem: of its plans)
    disturbances: list[dict] = field(default_factory=list)
    cem_rate: float = 10.0
    cem_rollouts: int = 120
    threshold_deg: float = metrics.SUCCESS_DEG
    clock: str = "lockstep"      # ours / openloop: the run clock
    acc_rate: float = metrics.ACC_RATE   # Hz, joint positions resampled for the acceleration
    overrides: list[str] = field(default_factory=list)   # ours / openloop: --set
    pose_source: str = "sim"     # ours: the simulation's pose sensor, or the rendered camera


@dataclass
class Trajectory:
    """What a trial recorded: times [s from the start] and values (numpy arrays)."""

    t_obj: np.ndarray            # (T,)
    quats: np.ndarray            # (T, 4) true object orientation (x, y, z, w)
    t_joint: np.ndarray          # (K,)
    q: np.ndarray                # (K, nq_a)
    high_stamps: np.ndarray      # (P,) times of published plans (high level)
    low_stamps: np.ndarray | None = None   # (C,) times of tracker commands (low level)
    t_contact: np.ndarray | None = None    # (S,) times of the contact flags
    in_contact: np.ndarray | None = None   # (S, nc) fingertip contact flags (ground truth)
    plan_t0: np.ndarray | None = None      # (P,) each plan's start [s] (its first knot)
    plan_quats: np.ndarray | None = None   # (P, N+1, 4) the sphere's planned orientation
    plan_h: float | None = None            # s, the plans' knot spacing
    extra: dict = field(default_factory=dict)


# ---------------------------------------------------------------------------------------------
# targets


def noisy(quat: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """quat (x,y,z,w) rotated by a random axis and an N(0, sigma^2) angle (Fig. 12): the
    simulated pose sensor's noise (``so3.perturb``); sigma <= 0: quat itself, nothing drawn."""
    return quat if sigma <= 0 else so3.perturb(quat, sigma, rng)


# ---------------------------------------------------------------------------------------------
# method runners (each runs in a worker process)


def _sim_scene(spec: TrialSpec):
    from inhand.models import load_scene

    return load_scene("rotate_sphere", variant=spec.sim_variant or None)


def shipped_sim_params() -> dict:
    """The ``sim`` node's parameters in the shipped launch file: the plant every method runs
    on (servo gains, time step), so that the in-process baselines share it."""
    from inhand.runtime import launchfile

    return launchfile.load(_launch_path("ours")).node("sim").params


def run_cem(spec: TrialSpec) -> Trajectory:
    """CEM against MuJoCo in this process (see the module docstring): the plant of the shipped
    launch file (:func:`shipped_sim_params`); a plan made from the state at t is executed from
    t + latency (``budget``: the re-planning period), the previous one until then."""
    from inhand.drivers.mujoco_driver import MujocoDriver
    from inhand.drivers.mujoco_sim import MujocoSim, WrenchPulse
    from inhand.models import load_scene
    from inhand.planners.cem import CemConfig, CemPlanner

    scene = load_scene("rotate_sphere")
    plant = shipped_sim_params()
    sim = MujocoSim(_sim_scene(spec), kp=plant["kp"], kd=plant["kd"],
                    timestep=plant["timestep"], wrenches=tuple(
                        WrenchPulse.from_params(i, d) for i, d in enumerate(spec.disturbances)))
    planner = CemPlanner(scene, CemConfig(rollouts=spec.cem_rollouts,
                                          elites=max(1, spec.cem_rollouts // 10)), spec.seed)
    rng = np.random.default_rng(spec.seed + 1)
    dt = planner.cfg.dt
    steps, every = round(spec.duration / dt), max(1, round(1.0 / (spec.cem_rate * dt)))
    delay = every * dt if spec.latency == "budget" else float(spec.latency)
    contact_every = max(1, round(1.0 / (MujocoDriver.DEFAULT_RATES[TACTILE] * dt)))
    goal = np.asarray(spec.target, float)
    t, quats, qs, plans, t_contact, contact = [], [], [], [], [], []
    pending: list[tuple[float, np.ndarray, float]] = []   # (executed from, policy, its t)
    measured: list[tuple[float, np.ndarray, np.ndarray]] = []   # (t, x, qvel) the sensors saw
    try:
        for k in range(steps + 1):
            x = sim.x()
            measured.append((sim.time, x, sim.v()))
            t.append(sim.time)
            quats.append(x[:4])
            qs.append(x[4:])
            if k % contact_every == 0:
                t_contact.append(sim.time)
                contact.append(sim.tactile()["in_contact"].astype(bool))
            if k == steps:
                break
            if k % every == 0:
                while len(measured) > 1 and measured[1][0] <= sim.time - spec.sensor_latency \
                        + 1e-9:          # the newest reading older than the sensor latency
                    measured.pop(0)
                _, x_seen, v_seen = measured[0]
                seen = np.r_[noisy(x_seen[:4], spec.noise_sigma, rng), x_seen[4:]]
                if spec.joint_noise > 0:
                    seen[4:] += rng.normal(0.0, spec.joint_noise, len(seen) - 4)
                executed = (planner.policy, planner.t_policy)
                planner.plan(sim.time, seen, goal, v_seen)
                plans.append(sim.time)
                if delay > 0 and executed[0] is not None:   # in flight until t + delay
                    pending.append((sim.time + delay, planner.policy, planner.t_policy))
                    planner.policy, planner.t_policy = executed
            while pending and pending[0][0] <= sim.time + 1e-9:
                planner.policy, planner.t_policy = pending.pop(0)[1:]
            sim.command(planner.action(sim.time))
            sim.advance_to((k + 1) * dt)
    finally:
        planner.close()
    ta = np.array(t)
    return Trajectory(ta, np.array(quats), ta, np.array(qs), np.array(plans),
                      t_contact=np.array(t_contact), in_contact=np.array(contact))


def run_planning(spec: TrialSpec) -> Trajectory:
    """The CIMPC alone: the first planned state is the next state (App. G.2)."""
    from inhand.core.goal import FIXED_TARGET, Goal
    from inhand.models import load_scene
    from inhand.planners.cimpc import Cimpc, PlannerState

    scene = load_scene("rotate_sphere")
    cimpc = Cimpc(scene)
    goal = Goal(FIXED_TARGET, position=np.zeros(3), quaternion=np.asarray(spec.target, float))
    x = scene.x_init()
    h = float(cimpc.h)
    rng = np.random.default_rng(spec.seed + 1)
    nq_u = scene.nq_u
    t, xs, plan, solve = [], [], None, []
    for k in range(round(spec.duration / h) + 1):
        t.append(k * h)
        xs.append(x.copy())
        if k * h >= spec.duration - 1e-9:
            break
        seen = x.copy()
        seen[:nq_u] = noisy(x[:nq_u], spec.noise_sigma, rng)
        if spec.joint_noise > 0:
            seen[nq_u:] += rng.normal(0.0, spec.joint_noise, len(seen) - nq_u)
        plan = cimpc.plan(PlannerState(round(k * h * 1e9), seen), goal, plan)
        solve.append(plan.solve_time)
        x = np.asarray(plan.x[1], float)
        x[:nq_u] /= np.linalg.norm(x[:nq_u])
    ta, xa = np.array(t), np.array(xs)
    return Trajectory(ta, xa[:, :nq_u], ta, xa[:, nq_u:], ta[:-1],
                      extra={"solve_time_mean_s": float(np.mean(solve)) if solve else None})


def trial_overrides(spec: TrialSpec, log_path: Path) -> list[str]:
    """The ``--set`` overrides that make the method's launch file (:data:`LAUNCH_FILES`) one
    ``ours`` / ``openloop`` trial, then the user's (``spec.overrides``)."""
    sets = {"name": f"rotate_sphere_{spec.method}_{spec.index:03d}", "clock": spec.clock,
            "duration": spec.duration, "task.target": [float(v) for v in spec.target],
            "task.report": "", "sim.seed": spec.seed, "recorder.path": str(log_path)}
    low = "tracker" if spec.method == "ours" else "openloop"
    sets["nodes.planner.latency"] = sets[f"nodes.{low}.latency"] = spec.latency
    if spec.sim_variant:
        sets["sim.variant"] = spec.sim_variant
    sensors = {"object_pose": {"orientation_noise": spec.noise_sigma},
               "joint_state": {"noise": spec.joint_noise}, "tactile": {}}
    for name, settings in sensors.items():
        settings = {k: v for k, v in {**settings, "latency": spec.sensor_latency}.items() if v}
        if settings:
            sets[f"sim.{name}"] = settings
    if spec.disturbances:
        sets["sim.wrenches"] = spec.disturbances
    return [f"{key}={flow_yaml(value)}" for key, value in sets.items()] + spec.overrides


def trial_launch(spec: TrialSpec, log_path: Path) -> LaunchSpec:
    """The LaunchSpec of one ``ours`` / ``openloop`` trial: the method's launch file of
    ``inhand.launch`` with :func:`trial_overrides`."""
    from inhand.runtime import launchfile

    return launchfile.load(_launch_path(spec.method, spec.pose_source),
                           trial_overrides(spec, log_path))


def _launch_path(method: str, pose_source: str = "sim") -> str:
    """The shipped launch file of a launch-file method (:data:`LAUNCH_FILES`; with the camera
    as the pose source, :data:`CAMERA_LAUNCH_FILE`)."""
    from inhand.runtime import launchfile

    name = CAMERA_LAUNCH_FILE if pose_source == "camera" else LAUNCH_FILES[method]
    return str(launchfile.installed()[name])


def run_launch(spec: TrialSpec) -> Trajectory:
    """``ours`` / ``openloop``: the trial's launch file under the supervisor (lockstep); the
    node processes' output goes to the trial's ``run.txt``."""
    from inhand.runtime.session import run_session

    trial_dir = Path(spec.out) / f"trial_{spec.index:03d}"
    trial_dir.mkdir(parents=True, exist_ok=True)
    log_path = trial_dir / "run.mcap"
    if log_path.exists():
        log_path.unlink()
    launch = trial_launch(spec, log_path)
    (trial_dir / "launch.yaml").write_text(launch.text)
    code = run_session(launch, output=trial_dir / "run.txt")
    if code != 0:
        raise RuntimeError(f"the run failed (exit code {code}); see {trial_dir / 'run.txt'}")
    traj = read_log(log_path, ignore=(TASK_NODE,))
    if spec.method != "ours":      # joint commands without a low-level controller
        traj.low_stamps = None
    return traj


def read_log(path: Path, ignore: tuple[str, ...] = ()) -> Trajectory:
    """The trajectory of a trial from its MCAP log, times from the first sensor record (the
    stamps are sim time under lockstep, Unix time under the wall clock); the heartbeats of the
    nodes in ``ignore`` are left out of ``extra["nodes"]``."""
    from inhand.runtime.logread import open_log

    reader = open_log(path)
    topics = reader.topics()
    missing = [t for t in (OBJECT_POSE_TRUE, JOINT_STATE, PLAN) if t not in topics]
    if missing:
        raise RuntimeError(f"{path}: no {', '.join(missing)} in the log")
    t_obj, poses, _ = reader.decode(OBJECT_POSE_TRUE)      # scored on the truth
    t_tac, tactile, _ = reader.decode(TACTILE) if TACTILE in topics else (None, None, None)
    t_js, js, _ = reader.decode(JOINT_STATE)
    t_plan, plans, _ = reader.decode(PLAN)
    low = reader.decode(JOINT_COMMAND)[0] if JOINT_COMMAND in topics else None
    status = node_status(reader, ignore)
    t0 = min(int(t_obj[0]), int(t_js[0])) if len(t_obj) and len(t_js) else 0
    s = 1e-9
    return Trajectory((t_obj - t0) * s, np.array(poses["quaternion"]), (t_js - t0) * s,
                      np.array(js["q"]), (t_plan - t0) * s,
                      None if low is None else (low - t0) * s,
                      t_contact=None if t_tac is None else (t_tac - t0) * s,
                      in_contact=None if tactile is None else np.array(tactile["in_contact"], bool),
                      plan_t0=(plans["t0"] - t0) * s if len(plans) else None,
                      plan_quats=np.array(plans["x"][:, :, :4]) if len(plans) else None,
                      plan_h=float(plans["h"][0]) if len(plans) else None,
                      extra={"nodes": status})


RUNNERS = {"cem": run_cem, "planning": run_planning, "ours": run_launch, "openloop": run_launch}


PUSH_BIG_DEG = 20.0    # a pulse that turns the object at least this far away is a real push
PUSH_BACK_S = 5.0      # ... and should be back below the success threshold within this


def lost_trial(spec: TrialSpec, reason: str) -> dict:
    """The result of a trial whose worker process died."""
    return {"index": spec.index, "target": spec.target, "error": reason, "wall_s": 0.0}


def run_trial(spec: TrialSpec) -> dict:
    """One trial: its metrics, error curve and timing (a JSON-able dict); never raises."""
    start = time.perf_counter()
    try:
        traj = RUNNERS[spec.method](spec)
    except Exception as exc:   # a failed trial is reported, the others go on
        return {"index": spec.index, "target": spec.target, "error": f"{type(exc).__name__}: "
                f"{exc}", "wall_s": time.perf_counter() - start}
    target = np.asarray(spec.target)
    m = metrics.trial_metrics(
        traj.t_obj, traj.quats, target, traj.t_joint, traj.q, duration=spec.duration,
        threshold_deg=spec.threshold_deg, acc_rate=spec.acc_rate,
        high_rate=metrics.event_rate(traj.high_stamps),
        low_rate=None if traj.low_stamps is None else metrics.event_rate(traj.low_stamps),
        t_contact=traj.t_contact, in_contact=traj.in_contact)
    err = metrics.orientation_error(traj.quats, target)
    grid = np.arange(0, spec.duration + 1e-9, 1.0 / CURVE_RATE)
    curve = np.interp(grid, traj.t_obj, err)
    out = {"index": spec.index, "target": spec.target, **m.to_dict(),
           "curve_t": grid.round(4).tolist(), "curve_error": curve.round(6).tolist(),
           "wall_s": time.perf_counter() - start, **traj.extra}
    if traj.plan_quats is not None:
        out["plan_following"] = metrics.plan_following(traj.t_obj, traj.quats, target,
                                                       traj.plan_t0, traj.plan_quats,
                                                       traj.plan_h)
    if spec.disturbances:
        out["pulses"] = pulse_recoveries(traj.t_obj, err, spec.disturbances,
                                         np.deg2rad(spec.threshold_deg))
    return {k: (None if isinstance(v, float) and not np.isfinite(v) else v)
            for k, v in out.items()}


# ---------------------------------------------------------------------------------------------
# the command


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--method", choices=METHODS, default="ours")
    parser.add_argument("--trials", type=int, default=100, help="random targets (default 100)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the targets and trials")
    parser.add_argument("--jobs", type=int, default=2, help="trials at a time (processes)")
    parser.add_argument("--duration", type=float, default=60.0,
                        help="seconds of simulated time per trial (default 60)")
    parser.add_argument("--out", default=None,
                        help="output directory (default runs/eval-rotate-sphere-<method>-<time>)")
    parser.add_argument("--max-angle", type=float, default=90.0, metavar="DEG",
                        help="targets within this angle of the start (default 90)")
    parser.add_argument("--angle-dist", choices=("haar", "uniform"), default="haar",
                        help="target sampling (see the module docs; default haar)")
    parser.add_argument("--noise-sigma", default="0", metavar="RAD[,RAD...]",
                        help="orientation noise on the observed object pose (Fig. 12); a list "
                        "sweeps (one Table II row each)")
    parser.add_argument("--joint-noise", type=float, default=0.0, metavar="RAD",
                        help="std of the joint encoders' noise (every method)")
    parser.add_argument("--sensor-latency", type=float, default=0.0, metavar="S",
                        help="latency of every sensor stream (joints, tactile, object pose)")
    parser.add_argument("--sim-radius", default=None, metavar="M[,M...]",
                        help="simulated sphere radius vs the 0.06 m planning model (Fig. 13); "
                        "a list sweeps")
    parser.add_argument("--sim-mass-scale", default=None, metavar="X[,X...]",
                        help="simulated object mass as a multiple of the MJCF's (the planning "
                        "model keeps its own); a list sweeps")
    parser.add_argument("--sim-friction", default=None, metavar="MU[,MU...]",
                        help="sliding friction of the simulated object's contacts (the "
                        "planning model's mu stays 1); a list sweeps")
    parser.add_argument("--latency", default="budget", metavar="zero|budget|S",
                        help="computation latency of the planner and the tracker (cem: of its "
                        "plans) under lockstep: budget (default; each node's deadline), zero, "
                        "or seconds")
    parser.add_argument("--disturbance", action="append", default=[], metavar="T,DUR,TX,TY,TZ",
                        help="torque pulse on the sphere [s, s, N m]; repeatable")
    parser.add_argument("--acc-rate", type=float, default=metrics.ACC_RATE, metavar="HZ",
                        help="uniform rate the joint positions are resampled at for the joint "
                        f"acceleration (default {metrics.ACC_RATE:g})")
    parser.add_argument("--clock", choices=("lockstep", "wall"), default="lockstep",
                        help="ours/openloop: run clock (wall: real time, real deadlines)")
    parser.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                        help="ours/openloop: override a node parameter of the trials' launch "
                        "file (as in inhand launch); repeatable")
    parser.add_argument("--cem-rate", type=float, default=10.0, metavar="HZ",
                        help="cem: re-planning rate (default 10; the paper's MJPC: 100)")
    parser.add_argument("--cem-rollouts", type=int, default=120, help="cem: rollouts per plan")
    parser.add_argument("--pose-source", choices=POSE_SOURCES, default="sim",
                        help="ours: the sphere's pose from the simulation's pose sensor (sim) or "
                             "from a rendered camera and its AprilTags (camera, "
                             "launch/" + CAMERA_LAUNCH_FILE + ")")


def nominal_mass(scene) -> float:
    """The simulated object's mass [kg] in the scene's MJCF (the bodies of its geoms)."""
    m = scene.sim_mj_model()
    return float(sum(m.body_mass[b] for b in {m.geom_bodyid[m.geom(g).id]
                                             for g in scene.object_geoms}))


def _check(args: argparse.Namespace) -> None:
    if args.trials < 1 or args.jobs < 1:
        raise UserError("--trials and --jobs must be at least 1")
    if not args.duration > 0:
        raise UserError(f"--duration must be a positive number of seconds, got {args.duration}")
    if not 0 < args.max_angle <= 180:
        raise UserError(f"--max-angle must be in (0, 180] degrees, got {args.max_angle}")
    if not args.acc_rate > 0:
        raise UserError(f"--acc-rate must be > 0 Hz, got {args.acc_rate}")
    if not (np.isfinite(args.joint_noise) and args.joint_noise >= 0):
        raise UserError(f"--joint-noise must be >= 0 rad, got {args.joint_noise}")
    if not (np.isfinite(args.sensor_latency) and args.sensor_latency >= 0):
        raise UserError(f"--sensor-latency must be >= 0 s, got {args.sensor_latency}")
    if not args.cem_rate > 0 or args.cem_rollouts < 2:
        raise UserError("--cem-rate must be > 0 and --cem-rollouts >= 2")
    if args.pose_source == "camera" and (args.method != "ours" or args.noise_sigma != "0"
                                         or args.sensor_latency):
        raise UserError("--pose-source camera: --method ours only, and the camera's pose has "
                        "no --noise-sigma or --sensor-latency (its own errors and delay)")


def plot_curves(results: list[dict], threshold_deg: float, title: str, path: Path,
                disturbances: list[dict] = ()) -> None:
    """Orientation error vs time of every trial (PNG): linear (the approach) and logarithmic
    (how well the object is held once there), the torque pulses shaded and each trial's
    recovery after them marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(7, 6.5), sharex=True)
    back = [p["t_end"] + p["recovery_time"] for r in results for p in r.get("pulses", [])
            if p["recovery_time"] is not None]
    threshold = np.deg2rad(threshold_deg)
    for ax, scale in zip(axes, ("linear", "log"), strict=True):
        for r in results:
            if "curve_t" in r:
                ax.plot(r["curve_t"], np.maximum(r["curve_error"], 1e-4), lw=0.8, alpha=0.6,
                        color="tab:green" if r["success"] else "tab:red")
        for i, d in enumerate(disturbances):
            ax.axvspan(d["t"], d["t"] + d["duration"], color="tab:orange", alpha=0.25,
                       label="torque pulse" if i == 0 else None)
        if back:
            ax.plot(back, np.full(len(back), threshold), "k|", ms=10,
                    label="back below the threshold")
        ax.axhline(threshold, color="k", ls="--", lw=0.8, label=f"{threshold_deg:g} deg")
        ax.set(yscale=scale, ylabel="orientation error [rad]")
    axes[0].set_title(title)
    axes[0].legend()
    axes[1].set_xlabel("time [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_boxes(summaries: list[dict], path: Path) -> None:
    """Fig. 13 style: a box of the trials' task errors (and one of their final errors) per
    group of a sweep (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [s["label"] for s in summaries]
    fig, ax = plt.subplots(figsize=(max(6, 1.2 * len(labels)), 4))
    for k, (key, color) in enumerate((("min_error", "tab:blue"), ("final_error", "tab:gray"))):
        data = [[r[key] for r in s["trials"] if r.get(key) is not None] for s in summaries]
        pos = np.arange(len(labels)) * 3 + k
        box = ax.boxplot(data, positions=pos, widths=0.8, patch_artist=True, showfliers=True)
        for patch in box["boxes"]:
            patch.set_facecolor(color)
        ax.plot([], [], color=color, lw=6, label={"min_error": "task error (minimum)",
                                                   "final_error": "final error"}[key])
    ax.set_xticks(np.arange(len(labels)) * 3 + 0.5, labels, rotation=20, ha="right")
    ax.set(ylabel="orientation error [rad]", title="rotate sphere: error per group")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


@dataclass
class Group:
    """One setting of a sweep: a Table II row."""

    label: str
    out: Path
    noise_sigma: float
    sim_variant: dict            # the simulated object: object_radius / _mass / _friction
    results: list[dict] = field(default_factory=list)


# sweep option -> (variant key, unit, lowest, highest); the mass is a scale of the nominal mass
SWEEPS = {"sim_radius": ("object_radius", "m", 0.03, 0.07),
          "sim_mass_scale": ("object_mass", "x", 0.05, 20.0),
          "sim_friction": ("object_friction", "mu", 0.05, 5.0)}


def _sweep(args: argparse.Namespace, option: str) -> list[float | None]:
    """The values of one sweep option ([None] when it is not given), checked."""
    text = getattr(args, option)
    if text is None:
        return [None]
    flag = "--" + option.replace("_", "-")
    _, unit, low, high = SWEEPS[option]
    values = _floats(text, flag)
    for v in values:
        if not low <= v <= high:
            raise UserError(f"{flag} must be within [{low:g}, {high:g}] {unit}, got {v:g}")
    return values


def _groups(args: argparse.Namespace, out: Path, nominal_mass: float) -> list[Group]:
    """Every combination of the sweep options (noise sigma, sim radius, mass scale, friction),
    one output folder each (the folder itself when there is one group)."""
    sigmas = _floats(args.noise_sigma, "--noise-sigma")
    if any(s < 0 for s in sigmas):
        raise UserError(f"--noise-sigma must be >= 0 rad, got {args.noise_sigma}")
    sweeps = {option: _sweep(args, option) for option in SWEEPS}
    groups = []
    for sigma in sigmas:
        for combo in itertools.product(*sweeps.values()):
            variant, label = {}, args.method + (f" sigma={sigma:g}" if len(sigmas) > 1 or sigma
                                                else "")
            for option, value in zip(sweeps, combo, strict=True):
                if value is not None:
                    key = SWEEPS[option][0]
                    variant[key] = value * nominal_mass if key == "object_mass" else value
                    label += f" {option.removeprefix('sim_')}={value:g}"
            groups.append(Group(label, out, sigma, variant))
    if len(groups) > 1:
        for g in groups:
            g.out = out / g.label.replace(" ", "_").replace("=", "")
    return groups


def _floats(text: str, option: str) -> list[float]:
    try:
        values = [float(v) for v in str(text).split(",")]
    except ValueError:
        raise UserError(f"{option} wants a number or a comma-separated list, got {text!r}") \
            from None
    if not values or not np.all(np.isfinite(values)):
        raise UserError(f"{option} wants finite numbers, got {text!r}")
    return values


def _group_summary(group: Group, disturbances: list[dict]) -> dict:
    results = sorted(group.results, key=lambda r: r["index"])
    good = [metrics.TrialMetrics(**{k: r[k] for k in metrics.TrialMetrics.__dataclass_fields__})
            for r in results if "error" not in r]
    row = metrics.summarize(good)
    row["trials"] = len(results)            # a failed trial counts as an unsuccessful one
    out = {"label": group.label, "noise_sigma": group.noise_sigma,
           "sim_variant": group.sim_variant, "row": row,
           "failed_trials": len(results) - len(good), "trials": results}
    following = [r["plan_following"] for r in results if "plan_following" in r]
    if following:
        out["plan_following"] = metrics.pool_plan_following(following)
    if disturbances:
        pulses = [p for r in results for p in r.get("pulses", [])]
        big = [p for p in pulses if p["peak_error"] is not None
               and p["peak_error"] >= np.deg2rad(PUSH_BIG_DEG)]
        out["pulses"] = len(pulses)
        out["recovered"] = sum(p["recovery_time"] is not None for p in pulses)
        out["recovery_time_mean_s"] = metrics.mean_defined([p["recovery_time"] for p in pulses])
        out[f"pushes_over_{PUSH_BIG_DEG:g}deg"] = len(big)
        out[f"pushes_over_{PUSH_BIG_DEG:g}deg_back_within_{PUSH_BACK_S:g}s"] = sum(
            p["recovery_time"] is not None and p["recovery_time"] <= PUSH_BACK_S for p in big)
    return out


def run(args: argparse.Namespace) -> int:
    from inhand.models import load_scene
    from inhand.runtime.progress import Progress

    _check(args)
    latency = parse_latency(args.latency)
    disturbances = [parse_disturbance(d) for d in args.disturbance]
    if args.method in ("ours", "openloop"):
        _require_nodes(args.method)
    elif args.set or args.clock != "lockstep":
        raise UserError("--set and --clock apply to the launch-file methods (ours, openloop) "
                        "only")
    sweeping = any(getattr(args, option) is not None for option in SWEEPS)
    if args.method == "planning" and (sweeping or disturbances or args.sensor_latency):
        raise UserError("--method planning has no simulation: --sim-radius, --sim-mass-scale, "
                        "--sim-friction, --sensor-latency and --disturbance do not apply")
    scene = load_scene("rotate_sphere")
    threshold = scene.task.success_error_deg
    stamp = time.strftime("%Y%m%d-%H%M%S")
    out = Path(args.out or f"runs/eval-rotate-sphere-{args.method}-{stamp}")
    groups = _groups(args, out, nominal_mass(scene))
    targets = random_targets(args.trials, args.seed, scene.x_init()[:4], args.max_angle,
                             args.angle_dist)
    jobs: list[tuple[Group, TrialSpec]] = []
    for g in groups:           # the same targets and seeds in every group (paired comparison)
        jobs += [(g, TrialSpec(
            i, args.method, targets[i].tolist(), args.duration, args.seed * 1000 + i,
            str(g.out.absolute()), noise_sigma=g.noise_sigma, sim_variant=g.sim_variant,
            latency=latency, joint_noise=args.joint_noise, sensor_latency=args.sensor_latency,
            disturbances=disturbances, cem_rate=args.cem_rate, cem_rollouts=args.cem_rollouts,
            threshold_deg=threshold, clock=args.clock, acc_rate=args.acc_rate,
            overrides=args.set, pose_source=args.pose_source)) for i in range(args.trials)]
    if args.set:                # a bad --set fails here, once, not in every trial
        trial_launch(jobs[0][1], out / "check.mcap")
    for g in groups:
        g.out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    progress = Progress(len(jobs), f"rotate-sphere {args.method}", delay=0.0)
    progress.update(0)
    results = run_pool(run_trial, [spec for _, spec in jobs], args.jobs, lost_trial,
                       progress.update)
    for (g, _), result in zip(jobs, results, strict=True):
        g.results.append(result)
    progress.close()
    wall = time.perf_counter() - start
    settings = {k: v for k, v in vars(args).items() if k != "disturbance"}
    settings.update(disturbances=disturbances, threshold_deg=threshold,
                    seed_role=seed_role(args.seed))
    summaries = [_group_summary(g, disturbances) for g in groups]
    rows = {s["label"]: s["row"] for s in summaries}
    (out / "results.json").write_text(json.dumps(
        {"settings": settings, "wall_s": wall, "groups": summaries}, indent=1))
    (out / "table.md").write_text(metrics.markdown_table(rows))
    for g, s in zip(groups, summaries, strict=True):
        if s["failed_trials"] < len(s["trials"]):
            plot_curves(s["trials"], threshold, f"rotate sphere, {g.label}: "
                        f"{s['row']['successes']}/{s['row']['trials']} within {threshold:g} deg",
                        g.out / "error_vs_time.png", disturbances)
    if len(summaries) > 1:
        plot_boxes(summaries, out / "errors_by_group.png")
    print(metrics.text_table(rows), end="")
    print(f"{len(jobs)} trials in {wall:.1f} s wall ({args.jobs} jobs), {seed_role(args.seed)} "
          f"seed {args.seed}, {latency_label(args)}; results in {out}")
    failed = [(s["label"], r) for s in summaries for r in s["trials"] if "error" in r]
    for label, r in failed[:3]:
        print(f"{label} trial {r['index']} failed: {r['error']}", file=sys.stderr)
    return 1 if len(failed) == len(jobs) else 0


def _require_nodes(method: str) -> None:
    """UserError "not available yet" when a node class the method runs cannot be imported."""
    import importlib

    needed = ["inhand.planners.planner_node", "inhand.runtime.recorder"]
    needed.append("inhand.controllers.tracker_node" if method == "ours" else
                  "inhand.controllers.openloop_node")
    for module in needed:
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise UserError(f"--method {method} not available yet: {module} ({exc})") from None
