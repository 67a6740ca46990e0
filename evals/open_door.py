"""``inhand eval open-door``: the open-door task (paper Sec. C, Fig. 3): the LEAP Hand turns the
door handle 180 deg to its latch, with pushes on the handle, and the door is pulled open (the
simulation's latch and scripted wrist, ``sim.door`` of ``sim_open_door.yaml``); and the
smoothing study of Fig. 11 (``--kappa``).

``--trials`` runs of ``--duration`` seconds each, from start angles drawn uniformly within
``--start-spread`` rad of the scene's (seeded by ``--seed``), ``--jobs`` at a time in worker
processes, by ``--method ours`` (the closed loop of ``sim_open_door.yaml`` in MuJoCo, scored on
the true handle angle) or ``planning`` (the CIMPC alone, as the paper's Fig. 11; no pushes:
the motion judged in the planner's own model); see :mod:`inhand.evals.hinge`. ``--wrist``:
the task with wrist movement (App. G.1): the hand on three slides and a roll about the
handle's x axis, planned with the fingers (``sim_open_door_wrist.yaml``); with ``--tilt`` the
wrist's axes turn with the door.

Pushes (``ours``): torque pulses about the hinge, ``--push t,duration,torque`` [s, s, N m]
(repeatable); without one, :data:`DEFAULT_PUSHES`, one against the turn while it turns and one
after the handle has arrived; ``--push none``: no pushes. ``--kappa K[,K...]``: the CQDC
smoothing of eq. (8) (a list sweeps; the paper: 10, 50, 100, 500, 1000), with ``--handle
sphere`` the paper's Fig. 11 (the handle replaced by a 0.06 m sphere,
``models/scenes/leap_door_sphere.yaml``, turned continuously at the scene's rate, no pushes):
with ``--method planning`` the planner alone, with ``ours`` the closed loop of
``sim_open_door_sphere.yaml`` (MuJoCo, the tracker, scored on the simulated angle); per kappa
the rotation and speed, the mean DDP cost and action norm of the ticks and, planner alone, the
solver's mean accepted step length. ``--line-search crocoddyl``: the planner's DDP with
Crocoddyl's line-search rules (:data:`inhand.planners.ddp.LINE_SEARCHES`), the paper's
solver's.

Figures per trial: success (the handle's error to the target went below 8 deg and, when the
simulation has the door, the door opened past 30 deg), whether the handle ended within 8 deg,
its minimum and final error, the time to success; the door's largest and final angle, whether
and when it passed 30 deg and when the latch released (from the log's ``door_state_true``);
and per push how far it moved the handle its way (its deviation: within 1 s of its end, from
the angle at its start), its peak error to the target and the time from its end until the
error is below 8 deg again. Output (``--out``): ``results.json``, ``table.md``,
``angle_vs_time.png`` (every trial's handle angle, the target dashed, pushes shaded, and below
it the door angle, 30 deg dashed; per kappa) and, when sweeping kappa, ``kappa_study.png``
(Fig. 11's panels: the mean DDP cost, rotation and action norm against time per kappa);
with ``ours``, ``forces.png`` (planned and measured normal force per finger of each group's
first trial: the contact intervals of Fig. 3c-e).
"""

from __future__ import annotations

import argparse
import functools
import math
import time
from pathlib import Path

import numpy as np

from inhand.core.errors import UserError
from inhand.core.scene_params import LINE_SEARCHES
from inhand.evals import hinge
from inhand.evals.trials import latency_label, parse_latency, pulse_recoveries
from inhand.tasks import metrics
from inhand.tasks.door_node import OPEN_DEG

TASK = hinge.TASKS["open_door"]
THRESHOLD = np.deg2rad(metrics.SUCCESS_DEG)
# one push against the turn while the handle turns, one after it has arrived (Fig. 3b)
# (0.08 N m for 0.3 s turns the handle back ~40 deg mid-turn; tuning seed 0)
DEFAULT_PUSHES = ("3,0.3,-0.08", "15,0.3,0.08")
PUSH_WINDOW = 1.0     # s after a push's end within which its deviation is measured


def open_angle(spec: hinge.TrialSpec) -> float:
    """[deg] The door angle the trials are judged by: the task node's ``open_deg`` in the
    launch file after the ``--set`` overrides (``OPEN_DEG`` for the planner alone, which has
    no door). A value that is not a number > 0, or a scripted pull that stops short of it
    (``sim.door.pull_to_deg``), is a one-line error before any trial."""
    from inhand.drivers.mujoco_door import DoorConfig

    if spec.method != "ours":
        return OPEN_DEG
    launch = hinge.trial_launch(spec, Path(spec.out) / "check.mcap")
    params = {n.name: n.params for n in launch.nodes}
    open_deg = params.get("task", {}).get("open_deg", OPEN_DEG)
    if isinstance(open_deg, bool) or not isinstance(open_deg, int | float) or not (
            math.isfinite(open_deg) and open_deg > 0):
        raise UserError(f"task.open_deg must be a number > 0 (deg), got {open_deg!r}")
    door = params.get("sim", {}).get("door")
    pull_to = door.get("pull_to_deg", DoorConfig.pull_to_deg) if isinstance(door, dict) \
        else None     # a door mapping without it pulls to the driver's default
    if isinstance(pull_to, int | float) and pull_to < open_deg:
        raise UserError(f"sim.door.pull_to_deg ({pull_to:g} deg) is below task.open_deg "
                        f"({open_deg:g} deg): the scripted pull could never open the door that far")
    return float(open_deg)


def score(spec: hinge.TrialSpec, record: dict, door_open: float = np.deg2rad(OPEN_DEG)) -> dict:
    """From a trial's raw record (:mod:`inhand.evals.hinge`): reach figures toward the scene's
    target angle, final within 8 deg, the door's opening past ``door_open`` [rad] (success
    needs it when the record has the door), the pushes' recoveries; for the continuously
    turned sphere of Fig. 11, its rotation and speed."""
    t, angle = record["t"], record["angle"]
    out = {"kappa": spec.scene_params.get("kappa")}
    target = hinge.TASKS[spec.task].target(hinge.trial_scene(spec))
    if target is None:
        return {**out, **metrics.rotation_speed(t, angle, t[-1] - t[0])}
    err = np.abs(angle - target)
    out.update(metrics.reach(t, err, THRESHOLD))
    out["final_within"] = bool(out["final_error"] < THRESHOLD)
    door = record["door"]
    if door is not None:
        out.update(handle_success=out["success"],
                   **metrics.door_opening(door["t"], door["angle"], door["latched"], door_open))
        out["success"] = bool(out["handle_success"] and out["door_opened"])
    if spec.wrenches:
        pulses = sorted(spec.wrenches, key=lambda w: w["t"])
        out["pushes"] = pulse_recoveries(t, err, pulses, THRESHOLD)
        axis = hinge.hinge_axis(hinge.trial_scene(spec))
        for push, w in zip(out["pushes"], pulses, strict=True):
            push["deviation"] = push_deviation(t, angle, w, axis)
    return out


def push_deviation(t: np.ndarray, angle: np.ndarray, push: dict, axis: np.ndarray) -> float:
    """How far a push moved the handle its way [rad]: the largest motion in the direction of
    its torque about the hinge ``axis`` (3,), from the angle at its start, within
    ``PUSH_WINDOW`` of its end (0 if the handle only moved the other way: the grasp held
    it)."""
    end = push["t"] + push["duration"] + PUSH_WINDOW
    window = (t >= push["t"]) & (t <= end)
    if not window.any():
        return 0.0
    at = angle[np.flatnonzero(window)[0]]
    way = np.sign(np.dot(push["torque"], axis))
    return float(max(0.0, np.max(way * (angle[window] - at))))


def group_row(results: list[dict]) -> dict:
    """One table row: successes, ended within, errors and times (means over the trials)."""
    ok = [r for r in results if "error" not in r]
    row = {"trials": len(results), "failed": len(results) - len(ok),
           "successes": sum(r["success"] for r in ok),
           "final_within": sum(r["final_within"] for r in ok)}
    doors = [r for r in ok if "door_opened" in r]
    if doors:
        opened = [r["door_open_time"] for r in doors if r["door_opened"]]
        row.update(doors=len(doors), door_opened=len(opened),
                   door_max_mean=float(np.mean([r["door_max"] for r in doors])),
                   door_final_mean=float(np.mean([r["door_final"] for r in doors])),
                   door_final_min=float(np.min([r["door_final"] for r in doors])),
                   door_open_time_mean=float(np.mean(opened)) if opened else None)
    if ok:
        times = [r["time_to_success"] for r in ok if r["time_to_success"] is not None]
        pushes = [p for r in ok for p in r.get("pushes", [])]
        back = [p["recovery_time"] for p in pushes if p["recovery_time"] is not None]
        row.update(
            min_error_mean=float(np.mean([r["min_error"] for r in ok])),
            final_error_mean=float(np.mean([r["final_error"] for r in ok])),
            final_error_max=float(np.max([r["final_error"] for r in ok])),
            mean_error_after_mean=metrics.mean_defined([r.get("mean_error_after") for r in ok]),
            time_to_success_mean=float(np.mean(times)) if times else None,
            pushes=len(pushes), pushes_back=len(back),
            push_deviation_mean=float(np.mean([p["deviation"] for p in pushes]))
            if pushes else None,
            recovery_time_mean=float(np.mean(back)) if back else None,
            solve_ms_per_iteration=float(np.mean([r["solve_ms_per_iteration"] for r in ok])))
    return row


def spread(values: list[float], fmt: str, scale: float = 1.0) -> str:
    """``mean +- S.D.`` of ``values`` times ``scale`` in ``fmt`` (the S.D. over trials)."""
    v = np.asarray(values, float) * scale
    return f"{format(v.mean(), fmt)} +- {format(v.std(), fmt)}"


def study_table(groups: dict[str, list[dict]]) -> str:
    """Fig. 11's table per kappa (means +- S.D. over the trials): the rotation, its speed, the
    mean DDP cost and action norm of the trials' ticks (:func:`inhand.evals.hinge.
    optimisation_figures`), the planner alone's mean accepted step length and share of
    rejected iterations, the solve time per iteration."""
    lines = ["| group | trials | rotation | speed | DDP cost | action norm | DDP step length "
             "(rejected iterations) | solve / iteration |", "|---|---|---|---|---|---|---|---|"]
    for label, results in groups.items():
        ok = [r for r in results if "error" not in r]
        if not ok:
            lines.append(f"| {label} | 0/{len(results)} |" + " - |" * 6)
            continue
        steps = "-" if "step_length_mean" not in ok[0] else (
            f"{spread([r['step_length_mean'] for r in ok], '.3f')} "
            f"({np.mean([r['rejected'] for r in ok]):.0%})")
        lines.append(
            f"| {label} | {len(ok)}/{len(results)} | "
            f"{spread([r['rotation'] for r in ok], '.1f', 180 / math.pi)} deg | "
            f"{spread([r['speed'] for r in ok], '.3f')} rad/s | "
            f"{spread([r['cost_mean'] for r in ok], '.1f')} | "
            f"{spread([r['action_norm_mean'] for r in ok], '.4f')} rad | {steps} | "
            f"{np.mean([r['solve_ms_per_iteration'] for r in ok]):.1f} ms |")
    return "\n".join(lines) + "\n"


def table_cell(value: float | None, fmt: str, scale: float = 1.0) -> str:
    """A table cell: ``value * scale`` in ``fmt``, or a dash for None."""
    return "-" if value is None else format(value * scale, fmt)


def _door_cells(r: dict, deg: float) -> str:
    """The door's columns: opened past 30 deg, max / final angle (final: mean and smallest),
    time to open; dashes without the door."""
    if "doors" not in r:
        return "- | - | - |"
    return (f"{r['door_opened']}/{r['doors']} | {table_cell(r['door_max_mean'], '.1f', deg)} / "
            f"{table_cell(r['door_final_mean'], '.1f', deg)} (min "
            f"{table_cell(r['door_final_min'], '.1f', deg)}) deg | "
            f"{table_cell(r['door_open_time_mean'], '.2f')} s |")


def markdown_table(rows: dict[str, dict], open_deg: float = OPEN_DEG) -> str:
    deg = 180 / math.pi

    def cells(r: dict) -> str:
        n = r["trials"]
        return (f"{r['successes']}/{n} | {r['final_within']}/{n} | "
                f"{table_cell(r['min_error_mean'], '.2f', deg)} deg | "
                f"{table_cell(r['final_error_mean'], '.2f', deg)} / "
                f"{table_cell(r['final_error_max'], '.2f', deg)} deg | "
                f"{table_cell(r['mean_error_after_mean'], '.2f', deg)} deg | "
                f"{table_cell(r['time_to_success_mean'], '.2f')} s | {_door_cells(r, deg)} "
                f"{r['pushes_back']}/{r['pushes']} | "
                f"{table_cell(r['push_deviation_mean'], '.1f', deg)} deg | "
                f"{table_cell(r['recovery_time_mean'], '.2f')} s | "
                f"{r['solve_ms_per_iteration']:.1f} ms |")

    return hinge.group_table(
        f"success (handle below 8 deg, door past {open_deg:g} deg) | ended within 8 deg | min "
        f"error | final error mean / max | mean error after success | time to success | door "
        f"past {open_deg:g} deg | door max / final | time to open | pushes back within 8 deg | "
        "push deviation | recovery time | solve / iteration", 13, rows, cells)


def plot_kappa_study(groups: dict[str, list[dict]], path: Path, title: str) -> None:
    """Fig. 11: per kappa the mean over its trials of the DDP cost, the rotation and the action
    norm against time, three panels; the groups' colours run from cold to warm in their order
    (the ``--kappa`` list: warmer, larger kappa, less smoothing, as the paper's)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = (("curve_cost", "DDP cost", 1.0), ("curve_angle", "rotation [deg]", 180 / math.pi),
              ("curve_action_norm", "action norm [rad]", 1.0))
    fig, axes = plt.subplots(1, 3, figsize=(13.0, 3.8))
    colours = plt.cm.turbo(np.linspace(0.1, 0.95, max(len(groups), 2)))
    for colour, (label, results) in zip(colours, groups.items(), strict=False):
        ok = [r for r in results if "error" not in r]
        if not ok:
            continue
        n = min(len(r["curve_t"]) for r in ok)
        for ax, (key, _, scale) in zip(axes, panels, strict=True):
            curves = [np.array(r[key][:n]) - (r["start_angle"] if key == "curve_angle" else 0.0)
                      for r in ok]
            ax.plot(ok[0]["curve_t"][:n], scale * np.mean(curves, 0), color=colour,
                    label=label, lw=1.0)
    for ax, (_, ylabel, _) in zip(axes, panels, strict=True):
        ax.set(xlabel="time [s]", ylabel=ylabel)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---------------------------------------------------------------------------------------------
# the command


def add_arguments(parser: argparse.ArgumentParser) -> None:
    hinge.add_trial_arguments(parser, "open-door", duration=30.0, spread=0.3)
    parser.add_argument("--push", action="append", default=[], metavar="T,DUR,TORQUE",
                        help="ours: a torque pulse about the hinge [s, s, N m]; repeatable; "
                        f"default {' and '.join(DEFAULT_PUSHES)}; 'none': no pushes")
    parser.add_argument("--handle", choices=("cylinder", "sphere"), default="cylinder",
                        help="the door handle; sphere: Fig. 11's 0.06 m sphere, turned "
                        "continuously (sim_open_door_sphere.yaml; no pushes)")
    parser.add_argument("--kappa", default=None, metavar="K[,K...]",
                        help="CQDC smoothing (default: the scene's, 100); a list sweeps (Fig. 11)")
    parser.add_argument("--line-search", default=None, metavar="RULES",
                        help="the planner's DDP line search: inhand (the scene's default) or "
                        "crocoddyl (Crocoddyl's step lengths and acceptance, as the paper's "
                        "solver)")
    parser.add_argument("--wrist", action="store_true",
                        help="the hand on a wrist that translates and rolls about the handle's "
                        "x axis, planned with the fingers (App. G.1; sim_open_door_wrist.yaml)")
    parser.add_argument("--tilt", default=None, metavar="DEG[,DEG...]",
                        help="the door turned about the hand's x axis through the handle "
                        "(Fig. 16: -30,30); a list: one group each")
    parser.add_argument("--fingers", default=None, metavar="SET[,SET...]",
                        help="the grasping fingers, e.g. index+middle+thumb (Fig. 16: three "
                        "fingers); the others straightened; a list: one group each")


def pushes(values: list[str], method: str, duration: float) -> list[dict]:
    """The torque pulses about the hinge (z; :func:`about_hinge` turns them onto a tilted one)
    of ``--push`` (MuJoCo driver wrenches; :func:`inhand.evals.hinge.parse_pushes`)."""
    return hinge.parse_pushes(
        values, method, duration, DEFAULT_PUSHES, "t,duration,torque (s >= 0, s > 0, N m)",
        lambda t, length, torque: {"t": t, "duration": length, "torque": [0.0, 0.0, torque]})


def about_hinge(wrenches: list[dict], axis: np.ndarray) -> list[dict]:
    """The pushes with their torque [0, 0, tau] turned onto the hinge's axis (3,): tau axis."""
    return [{**w, "torque": (w["torque"][2] * np.asarray(axis)).round(9).tolist()}
            for w in wrenches]


def group_label(kappa: float | None, tilt: float | None, fingers: tuple | None) -> str:
    """``default``, or the group's settings: ``kappa=100``, ``tilt=30``, ``index+ring+thumb``."""
    parts = [f"kappa={kappa:g}" if kappa is not None else "",
             f"tilt={tilt:g}" if tilt is not None else "", "+".join(fingers or ())]
    return " ".join(p for p in parts if p) or "default"


def run(args: argparse.Namespace) -> int:
    hinge.check_trial_arguments(args, max_spread=0.5)
    if args.handle == "sphere" and args.push not in ([], ["none"]):
        raise UserError("--push applies to the cylinder handle (the sphere of Fig. 11 is "
                        "turned continuously, without pushes)")
    wrenches = [] if args.handle == "sphere" else pushes(args.push, args.method, args.duration)
    ks = hinge.sweep(args.kappa, "--kappa", float)
    if args.line_search not in (None, *LINE_SEARCHES):
        raise UserError(f"--line-search wants one of {', '.join(LINE_SEARCHES)}, got "
                        f"{args.line_search!r}")
    rules = {} if args.line_search is None else {"line_search": args.line_search}
    latency = parse_latency(args.latency)
    args.out = args.out or f"runs/eval-open-door-{args.method}-{time.strftime('%Y%m%d-%H%M%S')}"
    out = Path(args.out)
    task = "open_door_sphere" if args.handle == "sphere" else \
        "open_door_wrist" if args.wrist else TASK.name
    if args.handle == "sphere" and (args.tilt or args.fingers or args.wrist):
        raise UserError("--tilt, --fingers and --wrist apply to the cylinder handle")
    configs = [(k, t, f) for k in ks for t in hinge.tilts(args.tilt)
               for f in hinge.finger_sets(args.fingers, task)]
    starts = hinge.start_angles(task, args.trials, args.seed, args.start_spread)
    check = hinge.TrialSpec(0, task, args.method, float(starts[0]), args.duration, 0,
                            str(out.absolute()), overrides=list(args.set))
    open_deg = open_angle(check)     # a bad --set or open_deg: an error before any file
    folders = {c: (out / group_label(*c).replace(" ", "_")).absolute() for c in configs}
    # every group's scene checked before any is written: a bad one creates nothing
    texts = {c: hinge.variant_text(task, folders[c].name, *c[1:]) for c in configs}
    specs = []
    for k, t, f in configs:
        label, folder = group_label(k, t, f), folders[k, t, f]
        scene = hinge.variant_scene(task, folder, t, f, texts[k, t, f]) if texts[k, t, f] \
            else None
        group_pushes = about_hinge(wrenches, hinge.hinge_axis(scene or hinge.TASKS[task].scene))
        specs += [hinge.TrialSpec(i, task, args.method, float(starts[i]), args.duration,
                                  args.seed * 1000 + i, str(folder), label, latency, args.clock,
                                  {**rules, **({} if k is None else {"kappa": k})},
                                  group_pushes,
                                  list(args.set), scene=scene)
                  for i in range(args.trials)]
    results, wall = hinge.run_trials(specs, args, functools.partial(
        score, door_open=np.deg2rad(open_deg)), "open-door")
    labels = list(dict.fromkeys(s.group for s in specs))
    groups = {label: [r for r in results if r["group"] == label] for label in labels}
    target = hinge.TASKS[task].target()
    study = target is None
    rows = {} if study else {label: group_row(g) for label, g in groups.items()}
    title = f"open door ({args.handle} handle{', wrist' if args.wrist else ''}), " \
            f"{args.method}, {latency_label(args)}"
    hinge.plot_angles(groups, out / "angle_vs_time.png", title, relative=study,
                      target=target, pulses=wrenches, door_open=np.deg2rad(open_deg))
    if len(ks) > 1:
        plot_kappa_study(groups, out / "kappa_study.png", f"{title} (Fig. 11)")
    if args.method == "ours":
        hinge.plot_forces(groups, out / "forces.png", title)
    pushed = {s.group: s.wrenches for s in specs}     # about each group's own hinge axis
    document = {"pushes": wrenches, "threshold_deg": metrics.SUCCESS_DEG, "open_deg": open_deg,
                "groups": [{"label": label, "row": rows.get(label), "pushes": pushed[label],
                            "trials": g} for label, g in groups.items()]}
    table = study_table(groups) if study else markdown_table(rows, open_deg)
    return hinge.report(args, results, wall, document, table)
