"""Trials of the tasks whose object turns about a hinge (rotate valve, open door; paper App.
G.1): one trial spec, two ways to run it, and the angle plot. ``inhand eval rotate-valve`` and
``inhand eval open-door`` (:mod:`inhand.evals.rotate_valve`, :mod:`inhand.evals.open_door`)
build the trials, score them and make their tables.

- ``ours``: the task's shipped launch file (task node, MuJoCo, CIMPC, HFMC tracker, recorder)
  under the supervisor with the trial's overrides (:func:`trial_overrides`), lockstep by
  default, with the ``latency`` of the planner and the tracker (``budget``: plans seen 0.1 s
  after their tick, commands 1/30 s after theirs); the angle is read from the log's
  ``object_state_true``, the simulation's truth, and the door's from ``door_state_true`` when
  the simulation runs the door (the MuJoCo driver's ``door`` parameters: the open-door task;
  a trial whose log then lacks the door fails);
- ``planning``: the CIMPC alone in this process, the first planned state becoming the next
  (no MuJoCo, no pushes), as the paper's studies of Figs. 10 and 11 (App. G.2): the motion is
  judged in the planner's own (smoothed) model.

A trial's raw record: times ``t`` [s] (T,), the object's joint states ``q`` (T, nq_u) and
``angle`` [rad] (T,) (its ``angle_index`` coordinate: the hinge), per planner tick (P,) its
time ``plan_t`` [s, same origin], ``solve_time`` [s], ``iterations``, DDP ``cost`` and
``action_norm`` (the norm of the first planned control [rad]), with the planner alone
``step_length`` (per DDP iteration: the accepted step length, 0: rejected), the nodes' last
heartbeats, ``log`` (the
trial's MCAP path; None for ``planning``), ``t0`` (``ours``: the log time [ns] of t = 0) and
``door``: None, or the simulated door's ``t``
[s, same origin] (D,), ``angle`` [rad] (D,) and ``latched`` (D,) bool. A task's
``score(spec, record)`` turns it into the task's figures.
"""

from __future__ import annotations

import functools
import json
import math
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from inhand.core.errors import UserError
from inhand.core.goal import CONSTANT_VELOCITY, FIXED_TARGET, Goal, joint_position
from inhand.core.topics import DOOR_STATE_TRUE, OBJECT_STATE_TRUE, PLAN, TRACKER_REFERENCE
from inhand.evals.trials import flow_yaml, latency_label, node_status, run_pool, seed_role

CURVE_RATE = 10.0     # Hz of the angle curves kept in the JSON and plotted
SIM_K_E = 2000.0      # N/m: the tracker's contact stiffness for MuJoCo (sim launch files)
MIN_DURATION = 0.5    # s: the shortest trial (5 planning steps)


@dataclass(frozen=True)
class HingeTask:
    """A task of an object on joints: its scene, its launch file ("": the planner alone only),
    its goal: the scene's ``task.target`` (``fixed_target``), else its constant rate
    ``task.step`` / h, and ``angle_index``: the coordinate of the object's joint state that is
    the angle the curves show (a hinge's 0; a card's yaw, 2)."""

    name: str
    scene: str
    launch_file: str
    fixed_target: bool = False
    angle_index: int = 0

    def target(self, scene: str | None = None) -> float | None:
        """The target angle [rad] of a fixed-target task (its ``scene``'s, default the
        task's), else None."""
        from inhand.models import load_scene

        if not self.fixed_target:
            return None
        return float(np.atleast_1d(load_scene(scene or self.scene).task.target)[self.angle_index])

    def goal(self, scene: Any) -> Goal:
        if self.fixed_target:
            return Goal(FIXED_TARGET, position=joint_position(np.atleast_1d(scene.task.target)))
        return Goal(CONSTANT_VELOCITY,
                    velocity=np.r_[scene.task.step / scene.planning.h, 0.0, 0.0])


TASKS = {
    "rotate_valve": HingeTask("rotate_valve", "allegro_valve", "sim_rotate_valve.yaml"),
    "open_door": HingeTask("open_door", "leap_open_door", "sim_open_door.yaml", True),
    # the same with the hand on a wrist (three slides and a roll, planned with the fingers)
    "open_door_wrist": HingeTask("open_door_wrist", "leap_open_door_wrist",
                                 "sim_open_door_wrist.yaml", True),
    # Fig. 11's door: the handle replaced by a 0.06 m sphere, turned continuously
    "open_door_sphere": HingeTask("open_door_sphere", "leap_door_sphere",
                                  "sim_open_door_sphere.yaml"),
    "open_box": HingeTask("open_box", "leap_open_box", "sim_open_box.yaml", True),
    # objects free on a table (x, y, yaw, z): their yaw is the angle (inhand.evals.planar)
    "rotate_card": HingeTask("rotate_card", "leap_rotate_card", "sim_rotate_card.yaml", True, 2),
    "slide_board": HingeTask("slide_board", "leap_slide_board", "sim_slide_board.yaml", True, 2),
}


@dataclass
class TrialSpec:
    """One trial (picklable: it goes to a worker process). ``scene_params``: entries of the
    scene's params for the planner and the tracker (``horizon``, ``kappa``: the studies);
    ``wrenches``: the MuJoCo driver's pulses on the object (pushes); ``start_hand``: the
    hand's start joints (nq_a,) [rad], None: the scene's; ``start_object``: the object's
    start joint state (nq_u,), None: the scene's with ``start_angle`` in its first coordinate."""

    index: int
    task: str
    method: str
    start_angle: float           # rad
    duration: float              # s
    seed: int
    out: str                     # the group's output folder
    group: str = ""
    latency: float | str = "budget"
    clock: str = "lockstep"
    scene_params: dict = field(default_factory=dict)
    wrenches: list[dict] = field(default_factory=list)
    overrides: list[str] = field(default_factory=list)
    start_hand: list[float] | None = None
    scene: str | None = None     # the trial's scene YAML (:func:`variant_scene`); None: the task's
    start_object: list[float] | None = None


def trial_scene(spec: TrialSpec) -> str:
    """The scene a trial runs: its own (a placement or finger-set variant), else its task's."""
    return spec.scene or TASKS[spec.task].scene


def start_state(spec: TrialSpec) -> np.ndarray:
    """The trial's start x (nq,): the scene's, at the spec's start angle and hand joints."""
    from inhand.models import load_scene

    x = load_scene(trial_scene(spec)).x_init()
    if spec.start_object is not None:
        x[:len(spec.start_object)] = spec.start_object
    else:
        x[0] = spec.start_angle
    if spec.start_hand is not None:
        x[len(x) - len(spec.start_hand):] = spec.start_hand
    return x


def trial_overrides(spec: TrialSpec, log_path: Path) -> list[str]:
    """The ``--set`` overrides that make the task's launch file one trial, then the user's."""

    x = start_state(spec)
    tag = f"_{spec.group}" if spec.group else ""
    sets = {"name": f"{spec.task}{tag}_{spec.index:03d}", "clock": spec.clock,
            "duration": spec.duration, "task.report": "", "sim.seed": spec.seed,
            "sim.x_init": x.tolist(), "recorder.path": str(log_path),
            "nodes.planner.latency": spec.latency, "nodes.tracker.latency": spec.latency,
            "tracker.scene_params": {**spec.scene_params, "tracker": {"K_e": SIM_K_E}}}
    if spec.scene_params:
        sets["planner.scene_params"] = dict(spec.scene_params)
    if spec.wrenches:
        sets["sim.wrenches"] = spec.wrenches
    if spec.scene:
        sets.update({f"{node}.scene": spec.scene for node in ("task", "sim", "planner", "tracker")})
    return [f"{key}={flow_yaml(value)}" for key, value in sets.items()] + spec.overrides


def trial_launch(spec: TrialSpec, log_path: Path):
    """The LaunchSpec of one ``ours`` trial."""
    from inhand.runtime import launchfile

    path = launchfile.installed()[TASKS[spec.task].launch_file]
    return launchfile.load(path, trial_overrides(spec, log_path))


def run_ours(spec: TrialSpec) -> dict:
    """The launch file under the supervisor; the raw record from the trial's MCAP log."""
    from inhand.runtime.logread import open_log
    from inhand.runtime.session import run_session

    trial_dir = Path(spec.out) / f"trial_{spec.index:03d}"
    trial_dir.mkdir(parents=True, exist_ok=True)
    log_path = trial_dir / "run.mcap"
    log_path.unlink(missing_ok=True)
    launch = trial_launch(spec, log_path)
    (trial_dir / "launch.yaml").write_text(launch.text)
    code = run_session(launch, output=trial_dir / "run.txt")
    if code != 0:
        raise RuntimeError(f"the run failed (exit code {code}); see {trial_dir / 'run.txt'}")
    reader = open_log(log_path)
    sim = next(n for n in launch.nodes if n.name == "sim")
    has_door = bool(sim.params.get("door"))     # the simulation was told to run the door
    expected = (OBJECT_STATE_TRUE, PLAN, *((DOOR_STATE_TRUE,) if has_door else ()))
    topics = reader.topics()
    missing = [t for t in expected if t not in topics or not sum(c.count for c in topics[t])]
    if missing:
        raise RuntimeError(f"{log_path}: no {', '.join(missing)} in the log")
    stamps, states, _ = reader.decode(OBJECT_STATE_TRUE)
    plan_stamps, plans, _ = reader.decode(PLAN)
    door = None
    if has_door:
        door_stamps, doors, _ = reader.decode(DOOR_STATE_TRUE)
        door = {"t": (door_stamps - stamps[0]) * 1e-9, "angle": np.array(doors["angle"]),
                "latched": np.array(doors["latched"]).astype(bool)}
    q = np.array(states["q"])
    return {"t": (stamps - stamps[0]) * 1e-9, "angle": q[:, TASKS[spec.task].angle_index],
            "q": q, "solve_time": np.array(plans["solve_time"]),
            "iterations": np.array(plans["iterations"]), "plan_t": (plan_stamps - stamps[0]) * 1e-9,
            "cost": np.array(plans["cost"]),
            "action_norm": np.linalg.norm(np.array(plans["u"])[:, 0], axis=-1),
            "nodes": node_status(reader, ignore=("task",)), "door": door, "log": str(log_path),
            "t0": int(stamps[0])}


def run_planning(spec: TrialSpec) -> dict:
    """The CIMPC alone: the first planned state is the next state (App. G.2)."""
    from inhand.models import load_scene
    from inhand.planners.cimpc import Cimpc, PlannerState
    from inhand.planners.ddp import IterationInfo

    task = TASKS[spec.task]
    scene = load_scene(trial_scene(spec))
    cimpc = Cimpc(scene, **spec.scene_params)
    goal = task.goal(scene)
    x = start_state(spec)
    steps = round(spec.duration / cimpc.h)
    states, plans, steps_taken, plan = [x[:scene.nq_u]], [], [], None

    def step_length(info: IterationInfo) -> None:
        steps_taken.append(info.alpha)

    for k in range(steps):
        plan = cimpc.plan(PlannerState(round(k * cimpc.h * 1e9), x), goal, plan,
                          callbacks=[step_length])
        plans.append(plan)
        x = np.asarray(plan.x[1], float)
        states.append(x[:scene.nq_u])
    q = np.array(states)
    return {"t": np.arange(steps + 1) * cimpc.h, "angle": q[:, task.angle_index], "q": q,
            "plan_t": np.arange(steps) * cimpc.h,
            "solve_time": np.array([p.solve_time for p in plans]),
            "iterations": np.array([p.iterations for p in plans]),
            "cost": np.array([p.cost for p in plans]),
            "action_norm": np.array([np.linalg.norm(p.u[0]) for p in plans]),
            "step_length": np.array(steps_taken), "nodes": {}, "door": None, "log": None}


RUNNERS = {"ours": run_ours, "planning": run_planning}


def normal_forces(log: str, origin: int, fingers: tuple[str, ...],
                  rate: float = CURVE_RATE) -> dict:
    """The tracker's planned (reference) and measured normal force per finger [N] at ``rate``
    from a trial's log, the paper's planned and real contact intervals and forces (Figs. 3c-e,
    17d, 18d): ``curve_force_t`` [s from ``origin``, the log time (ns) of the trial's t = 0, as
    the other curves], ``curve_force_ref`` and ``curve_force_measured`` (T, nc), and
    ``force_fingers`` (nc names); empty without tracker references (a trial that never
    tracked)."""
    from inhand.runtime.logread import open_log

    log = open_log(log)
    if TRACKER_REFERENCE not in log.topics():
        return {}
    stamps, recs, _ = log.decode(TRACKER_REFERENCE)
    t = (stamps - origin) * 1e-9
    grid = np.arange(0.0, float(t[-1]) + 1e-9, 1.0 / rate)
    ref, meas = np.array(recs["force_ref"]), np.array(recs["force_measured"])

    def resample(values: np.ndarray) -> list:
        return np.column_stack([np.interp(grid, t, v) for v in values.T]).round(3).tolist()

    return {"curve_force_t": grid.round(3).tolist(), "curve_force_ref": resample(ref),
            "curve_force_measured": resample(meas), "force_fingers": list(fingers)}


def plot_forces(groups: dict[str, list[dict]], path: Path, title: str) -> None:
    """Planned (reference) and measured normal force per finger of each group's first trial
    against time (Figs. 3c-e, 17d, 18d): one row per finger, one column per group."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    firsts = {label: next((r for r in results if "curve_force_t" in r), None)
              for label, results in groups.items()}
    rows = max([len(r["force_fingers"]) for r in firsts.values() if r is not None] or [1])
    fig, axes = plt.subplots(rows, len(groups), figsize=(5.5 * len(groups), 1.8 * rows + 0.8),
                             squeeze=False, sharex=True)
    for col, (label, r) in enumerate(firsts.items()):
        for row, finger in enumerate(r["force_fingers"] if r is not None else []):
            ax = axes[row][col]
            ax.plot(r["curve_force_t"], np.array(r["curve_force_ref"])[:, row], lw=0.9,
                    label="planned")
            ax.plot(r["curve_force_t"], np.array(r["curve_force_measured"])[:, row], lw=0.9,
                    label="measured")
            ax.set_ylabel(f"{finger} [N]")
        for row in range(rows):
            axes[row][col].grid(alpha=0.3)
        axes[0][col].set_title(f"{label}: trial 0" if r is not None else f"{label}: no forces")
        axes[-1][col].set_xlabel("time [s]")
    axes[0][0].legend(loc="upper right", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def optimisation_figures(record: dict, grid: np.ndarray) -> dict:
    """What the planner's optimisation gave over a trial (Fig. 11's cost and action panels),
    from a raw record: the mean DDP cost of its ticks (``cost_mean``: each tick's plan cost,
    eq. 1-2, after its iterations) and the mean norm of the first planned control
    (``action_norm_mean`` [rad]: the joint-target change the plan asks for in its first
    step), with both as curves on ``grid`` [s] (G,) (``curve_cost``, ``curve_action_norm``);
    with the planner alone also ``step_length_mean``, the mean accepted DDP step length (0 for
    a rejected iteration), and ``rejected``, the share of iterations that took no step."""
    t, cost, action = record["plan_t"], record["cost"], record["action_norm"]
    out = {"cost_mean": float(np.mean(cost)), "action_norm_mean": float(np.mean(action)),
           "curve_cost": np.interp(grid, t, cost).round(5).tolist(),
           "curve_action_norm": np.interp(grid, t, action).round(6).tolist()}
    steps = record.get("step_length")
    if steps is not None and len(steps):
        out.update(step_length_mean=float(np.mean(steps)), rejected=float(np.mean(steps == 0)))
    return out


def run_trial(spec: TrialSpec, score) -> dict:
    """One trial: ``score(spec, record)`` (a dict of the task's figures from the raw record),
    the planner's solve times, the angle curve (and the door's, ``curve_door``, when the
    record has the door), for the first trial of a group with a log its normal forces
    (:func:`normal_forces`); never raises (a failed trial carries its ``error``)."""
    start = time.perf_counter()
    head = {"index": spec.index, "group": spec.group, "start_angle": spec.start_angle}
    try:
        r = RUNNERS[spec.method](spec)
        if len(r["t"]) < 2 or not len(r["solve_time"]):
            raise RuntimeError("the run recorded no plan or fewer than two angles")
        figures = score(spec, r)
        per_iteration = r["solve_time"] / np.maximum(r["iterations"], 1)
        grid = np.arange(0.0, float(r["t"][-1]) + 1e-9, 1.0 / CURVE_RATE)
        out = {**head, **figures,
               "solve_ms_per_iteration": float(np.mean(per_iteration) * 1e3),
               "solve_ms_p95": float(np.percentile(r["solve_time"], 95) * 1e3),
               **optimisation_figures(r, grid),
               "curve_t": grid.round(3).tolist(),
               "curve_angle": np.interp(grid, r["t"], r["angle"]).round(5).tolist(),
               "nodes": r["nodes"], "wall_s": time.perf_counter() - start}
        if r["door"] is not None:
            door = r["door"]
            out["curve_door"] = np.interp(grid, door["t"], door["angle"]).round(5).tolist()
        if spec.index == 0 and r["log"] is not None:   # a group's first trial: its forces
            from inhand.models import load_scene

            out.update(normal_forces(r["log"], r["t0"], load_scene(trial_scene(spec)).fingertips))
    except Exception as exc:   # a failed trial is reported, the others go on
        return {**head, "error": f"{type(exc).__name__}: {exc}",
                "wall_s": time.perf_counter() - start}
    return {k: (None if isinstance(v, float) and not np.isfinite(v) else v)
            for k, v in out.items()}


def lost_trial(spec: TrialSpec, reason: str) -> dict:
    """The result of a trial whose worker process died."""
    return {"index": spec.index, "group": spec.group, "start_angle": spec.start_angle,
            "error": reason, "wall_s": 0.0}


def start_angles(task: str, trials: int, seed: int, spread: float) -> np.ndarray:
    """Seeded start angles (trials,) uniform within ``spread`` rad of the task scene's."""
    from inhand.models import load_scene

    centre = float(load_scene(TASKS[task].scene).x_init()[0])
    return centre + np.random.default_rng(seed).uniform(-spread, spread, trials)


START_PENETRATION = 5e-4   # m: a drawn hand start may touch the object, not sink into it
START_DRAWS = 100           # draws per trial before a spread is refused


def hand_starts(trials: int, seed: int, spread: float, scene_name: str, fingers: int = 3
                ) -> np.ndarray:
    """Seeded start joints (trials, nq_a) [rad]: the scene's, the first ``fingers`` fingers'
    joints (4 each: index, middle, ring; a wrist's never) offset by N(0, spread^2), within the
    joint limits,
    redrawn while a fingertip would start more than ``START_PENETRATION`` inside the object or
    anything else the simulation has (its contacts at the start, on the simulated model)."""
    import mujoco

    from inhand.models import load_scene

    scene = load_scene(scene_name)
    m = scene.sim_mj_model()
    d = mujoco.MjData(m)
    tips = {m.geom(g).id for g in scene.fingertip_geoms}
    rng = np.random.default_rng(seed)
    x0 = scene.x_init()
    moved = scene.finger_indices[:4 * fingers]
    out = np.empty((trials, scene.nq_a))
    for i in range(trials):
        for _ in range(START_DRAWS):
            q = x0[scene.nq_u:].copy()
            q[moved] += rng.normal(0.0, spread, len(moved))
            q = np.clip(q, scene.q_lower, scene.q_upper)
            d.qpos[:] = scene.x_to_sim(m, np.r_[x0[:scene.nq_u], q], d.qpos)
            mujoco.mj_forward(m, d)
            depth = [-c.dist for c in d.contact[:d.ncon] if {c.geom1, c.geom2} & tips]
            if max(depth, default=0.0) <= START_PENETRATION:
                break
        else:
            raise UserError(f"--hand-spread {spread:g}: no start of {START_DRAWS} draws keeps "
                            f"the fingertips out of the object ({scene.name})")
        out[i] = q
    return out


TILT_AXIS = (1.0, 0.0, 0.0)   # the hand's x, along its stretched fingers: the paper's vertical


def finger_sets(text: str | None, task: str) -> list[tuple[str, ...] | None]:
    """``--fingers``: comma-separated sets of the task scene's fingers joined by ``+``
    (``index+middle+thumb``), each put in the scene's finger order (``thumb+index`` is
    ``index+thumb``); [None] (every finger) when not given."""
    from inhand.models import load_scene

    if text is None:
        return [None]
    valid = load_scene(TASKS[task].scene).fingertips
    out = []
    for item in text.split(","):
        names = tuple(item.split("+"))
        unknown = [n for n in names if n not in valid]
        if not item or unknown or len(set(names)) != len(names):
            raise UserError(f"--fingers wants sets like {'+'.join(valid[:2])} separated by "
                            f"commas, each finger once, of {', '.join(valid)}; got {item!r}")
        out.append(tuple(sorted(names, key=valid.index)))     # in the hand's finger order
    return list(dict.fromkeys(out))


def tilts(text: str | None, limit: float = 45.0) -> list[float | None]:
    """``--tilt``: comma-separated angles [deg] within +-limit; [None] when not given."""
    if text is None:
        return [None]
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = [math.nan]
    if not all(math.isfinite(v) and abs(v) <= limit for v in values):
        raise UserError(f"--tilt wants angles in deg within +-{limit:g} separated by commas, "
                        f"got {text!r}")
    return list(dict.fromkeys(values))


def variant_scene(task: str, folder: Path, tilt_deg: float | None,
                  fingers: tuple[str, ...] | None, text: str | None = None) -> str | None:
    """A trial group's scene (:func:`variant_text`, or the ``text`` it gave), written to
    ``folder/scene.yaml``; None when neither ``tilt_deg`` nor ``fingers`` is given."""
    text = text or variant_text(task, folder.name, tilt_deg, fingers)
    if text is None:
        return None
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "scene.yaml"
    path.write_text(text)
    return str(path.absolute())


def variant_text(task: str, label: str, tilt_deg: float | None,
                 fingers: tuple[str, ...] | None) -> str | None:
    """The YAML of a trial group's scene, checked to load (writes nothing; None when neither
    is given): the task's scene, with its fixture (object and environment) turned by
    ``tilt_deg`` about ``TILT_AXIS`` through the object's centre (the paper's door turned
    +-30 deg about the vertical, Fig. 16), and only ``fingers`` grasping: the others
    straightened (joints 0, in q_init and x_ref_a) and out of the contact model."""
    import yaml

    from inhand.models import load_scene
    from inhand.models.loader import scene_path

    if tilt_deg is None and fingers is None:
        return None
    base = load_scene(TASKS[task].scene)
    doc: dict[str, Any] = {"extends": str(scene_path(TASKS[task].scene)),
                           "name": f"{base.name}-{label}"}
    if tilt_deg is not None:
        m, d = _initial_kinematics(base)
        centre = d.geom_xpos[m.geom(base.object_geoms[0]).id]
        doc["fixture_rotation"] = {"axis": list(TILT_AXIS), "angle_deg": tilt_deg,
                                   "point": [round(float(c), 6) for c in centre]}
    if fingers is not None:
        q_init = np.array(base.params["q_init"], float)
        x_ref_a = np.array(base.params["x_ref_a"], float)
        for finger in set(base.fingertips) - set(fingers):
            q_init[base.finger_joints(finger)] = 0.0
            x_ref_a[base.finger_joints(finger)] = 0.0
        geoms = dict(zip(base.fingertips, base.fingertip_geoms, strict=True))
        doc["hand"] = {"fingertips": list(fingers),
                       "fingertip_geoms": [geoms[f] for f in fingers]}
        doc["params"] = {"q_init": q_init.tolist(), "x_ref_a": x_ref_a.tolist()}
    text = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)
    with tempfile.TemporaryDirectory() as tmp:   # a variant that does not load fails here,
        (Path(tmp) / "scene.yaml").write_text(text)          # before anything is written
        load_scene(str(Path(tmp) / "scene.yaml"))
    return text


def hinge_axis(scene_name: str) -> np.ndarray:
    """The object hinge's unit axis (3,) in the hand frame at the scene's initial state."""
    from inhand.models import load_scene

    scene = load_scene(scene_name)
    m, d = _initial_kinematics(scene)
    return np.array(d.xaxis[m.joint(scene.object_joint_names[0]).id])


def _initial_kinematics(scene: Any) -> tuple[Any, Any]:
    """The planning model's MjModel and an MjData with the kinematics at ``x_init``."""
    import mujoco

    from inhand.models.loader import x_to_mj_qpos

    m = scene.mj_model()
    d = mujoco.MjData(m)
    d.qpos[:] = x_to_mj_qpos(m, scene.x_init())
    mujoco.mj_kinematics(m, d)
    return m, d


def plot_angles(groups: dict[str, list[dict]], path: Path, title: str, *, relative: bool,
                target: float | dict[str, float] | None = None, pulses: list[dict] = (),
                door_open: float | None = None) -> None:
    """Every trial's angle against time, one panel per group: relative to its start
    (``relative``) or absolute with the ``target`` (one, or one per group label) dashed;
    pulses shaded. When trials carry
    the door (``curve_door``), a second row of panels has its angle, ``door_open`` [rad]
    dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    door = any("curve_door" in r for results in groups.values() for r in results)
    rows = 2 if door else 1
    fig, axes = plt.subplots(rows, len(groups), figsize=(4.5 * len(groups), 3.6 * rows),
                             squeeze=False, sharey="row", sharex=True)
    if door:
        for ax, results in zip(axes[1], groups.values(), strict=True):
            for r in results:
                if "curve_door" in r:
                    ax.plot(r["curve_t"], np.rad2deg(r["curve_door"]), lw=0.8)
            if door_open is not None:
                ax.axhline(np.rad2deg(door_open), ls="--", color="k", lw=0.8)
            ax.set(xlabel="time [s]")
            ax.grid(alpha=0.3)
        axes[1][0].set_ylabel("door angle [deg]")
    for ax, (label, results) in zip(axes[0], groups.items(), strict=True):
        for r in results:
            if "error" not in r:
                a = np.array(r["curve_angle"]) - (r["start_angle"] if relative else 0.0)
                ax.plot(r["curve_t"], np.rad2deg(a), lw=0.8)
        goal = target.get(label) if isinstance(target, dict) else target
        if goal is not None:
            ax.axhline(np.rad2deg(goal), ls="--", color="k", lw=0.8)
        for p in pulses:
            ax.axvspan(p["t"], p["t"] + p["duration"], color="r", alpha=0.15)
        ax.set(title=label, xlabel="" if door else "time [s]")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("rotation [deg]" if relative else "angle [deg]")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---------------------------------------------------------------------------------------------
# what the commands share


def add_trial_arguments(parser: Any, name: str, duration: float, spread: float) -> None:
    """The options of every hinged-object evaluation (``name``: the experiment, for --out)."""
    parser.add_argument("--method", choices=tuple(RUNNERS), default="ours")
    parser.add_argument("--trials", type=int, default=20, help="runs per group (default 20)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the start angles")
    parser.add_argument("--jobs", type=int, default=1, help="trials at a time (processes)")
    parser.add_argument("--duration", type=float, default=duration,
                        help=f"seconds per trial (default {duration:g})")
    parser.add_argument("--start-spread", type=float, default=spread, metavar="RAD",
                        help=f"start angles uniform within this of the scene's (default "
                        f"{spread:g})")
    parser.add_argument("--latency", default="budget", metavar="zero|budget|S",
                        help="ours: computation latency of the planner and the tracker")
    parser.add_argument("--clock", choices=("lockstep", "wall"), default="lockstep",
                        help="ours: run clock")
    parser.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                        help="ours: override a node parameter of the launch file; repeatable")
    parser.add_argument("--out", help=f"output directory (default runs/eval-{name}-<method>-"
                        "<time>)")


def check_trial_arguments(args: Any, max_spread: float) -> None:
    """One-line errors for the shared options (``max_spread``: where the grasp still holds)."""
    if args.trials < 1 or args.jobs < 1:
        raise UserError("--trials and --jobs must be >= 1")
    if not (math.isfinite(args.duration) and args.duration >= MIN_DURATION):
        raise UserError(f"--duration must be at least {MIN_DURATION:g} s (a few planning "
                        f"steps), got {args.duration}")
    if not (math.isfinite(args.start_spread) and 0 <= args.start_spread <= max_spread):
        raise UserError(f"--start-spread must be within 0..{max_spread:g} rad (the initial "
                        f"grasp holds within it), got {args.start_spread}")
    if args.method == "planning" and (args.set or args.clock != "lockstep"):
        raise UserError("--set and --clock apply to --method ours only")


def sweep(text: str | None, option: str, kind: type) -> list:
    """A comma-separated list of numbers > 0 of ``kind`` (int or float), duplicates dropped;
    [None] (the scene's value) when the option is not given."""
    if text is None:
        return [None]
    values = []
    for item in text.split(","):
        try:
            v = kind(item)
        except ValueError:
            v = math.nan
        if not (math.isfinite(v) and v > 0):
            what = "integers >= 1" if kind is int else "numbers > 0"
            raise UserError(f"{option} must be {what} separated by commas, got {text!r}")
        values.append(v)
    return list(dict.fromkeys(values))


def run_trials(specs: list[TrialSpec], args: Any, score, name: str) -> tuple[list[dict], float]:
    """Every trial, ``args.jobs`` at a time, with progress; (results in spec order, wall s).
    A bad ``--set`` fails once, before any trial, and creates nothing."""
    from inhand.runtime.progress import Progress

    out = Path(args.out)
    if specs[0].method == "ours" and specs[0].overrides:
        trial_launch(specs[0], out / "check.mcap")
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    progress = Progress(len(specs), f"{name} {specs[0].method}", delay=0.0)
    progress.update(0)
    results = run_pool(functools.partial(run_trial, score=score), specs, args.jobs, lost_trial,
                       progress.update)
    progress.close()
    return results, time.perf_counter() - start


def parse_pushes(values: list[str], method: str, duration: float, default: tuple[str, ...],
                 form: str, build) -> list[dict]:
    """The MuJoCo driver wrenches of ``--push`` texts ``values`` (else ``default``): each the
    comma-separated numbers of ``form`` ("t,duration,..." with its units), made a wrench by
    ``build(t, duration, *rest)``; 'none' or ``--method planning``: none. A default that starts
    after ``duration`` is left out, a given one is an error."""
    if values == ["none"] or method == "planning":
        if method == "planning" and values not in ([], ["none"]):
            raise UserError("--push applies to --method ours only (the planner alone has no "
                            "simulation to push)")
        return []
    count = form.split(" ")[0].count(",") + 1
    out = []
    for text in values or default:
        try:
            numbers = [float(v) for v in text.split(",")]
        except ValueError:
            numbers = []
        if not (len(numbers) == count and all(math.isfinite(v) for v in numbers)
                and numbers[0] >= 0 and numbers[1] > 0):
            raise UserError(f"--push wants {form}, or none; got {text!r}")
        if numbers[0] >= duration:
            if values:
                raise UserError(f"--push at {numbers[0]:g} s starts after the trial "
                                f"({duration:g} s)")
            continue
        out.append(build(*numbers))
    return out


def choices(text: str, option: str, valid) -> list[str]:
    """A comma-separated list of names out of ``valid`` (duplicates dropped), else a one-line
    error naming ``option`` and the valid names."""
    out = list(dict.fromkeys(text.split(",")))
    if not all(v in valid for v in out):
        raise UserError(f"{option} wants {', '.join(valid)} separated by commas, got {text!r}")
    return out


def group_table(header: str, columns: int, rows: dict[str, dict], cells) -> str:
    """A markdown table of groups: ``header`` (the ``columns`` column titles after "group",
    joined by " | "), one line per group label of ``rows`` with ``cells(row)`` (its cells
    after the label, each ending in "|"), and for a group without a scored trial its 0/n and
    dashes."""
    lines = [f"| group | {header} |", "|---" * (columns + 1) + "|"]
    for label, r in rows.items():
        if "min_error_mean" not in r:
            lines.append(f"| {label} | 0/{r['trials']} |" + " - |" * (columns - 1))
        else:
            lines.append(f"| {label} | {cells(r)}")
    return "\n".join(lines) + "\n"


def report(args: Any, results: list[dict], wall: float, document: dict, table: str) -> int:
    """Write ``results.json`` (settings, wall time and ``document``) and ``table.md``, print
    the table, its provenance and the first failures; the exit code (1 if every trial
    failed)."""
    out = Path(args.out)
    settings = {**vars(args), "seed_role": seed_role(args.seed)}
    (out / "results.json").write_text(json.dumps({"settings": settings, "wall_s": wall,
                                                  **document}, indent=1))
    (out / "table.md").write_text(table)
    print(table, end="")
    print(f"{len(results)} trials in {wall:.1f} s wall ({args.jobs} jobs), "
          f"{seed_role(args.seed)} seed {args.seed}, {latency_label(args)}; results in {out}")
    failed = [r for r in results if "error" in r]
    for r in failed[:3]:
        print(f"{r['group']} trial {r['index']} failed: {r['error']}", file=sys.stderr)
    return 1 if len(failed) == len(results) else 0
