"""The evaluations of an object free on a table (paper App. G.1): ``inhand eval rotate-card``
(Fig. 17: a card turned 180 deg about the vertical, its centre kept in place) and ``inhand eval
slide-board`` (Fig. 18: a light board slid 27 cm along y, its yaw kept). One
:class:`PlanarExperiment` each (:mod:`inhand.evals.rotate_card`,
:mod:`inhand.evals.slide_board`); the trials run as the hinged tasks' do
(:mod:`inhand.evals.hinge`).

``--trials`` runs of ``--duration`` seconds per group, ``--jobs`` at a time, by ``--method ours``
(the closed loop of the task's sim launch file in MuJoCo, scored on the object's true state) or
``planning`` (the CIMPC alone). ``--tracker hfmc,jsc``: one group per tracker version (Table
III; the card's trials 1-4 and 5-6). The trials differ where the object and the hand start
(seeded by ``--seed``): the object offset by N(0, ``--place-spread``^2) in x and y and its yaw
uniform within ``--start-spread``, the three fingers' joints by N(0, ``--hand-spread``^2)
(:func:`inhand.evals.hinge.hand_starts`).

Pushes (``--push t,duration,fx,fy,tz`` [s, s, N, N, N m], MuJoCo driver wrenches on the object;
default: the experiment's, one rotational and one translational; ``none``): each push's yaw
deviation and displacement (within ``PUSH_WINDOW`` after it) and its recovery (the time from its
end until the yaw error is back to what it was before the push, with the position within the
bound).

Figures per trial (``tasks.metrics.planar_reach``): success (the yaw within the experiment's
threshold of the target while the position is within ``--max-drift`` of it), ended within
both, time to success, minimum and final yaw error, final, smallest and largest position error
(the card's drift from where it started). Output (``--out``): ``results.json``, ``table.md``,
``rotation_vs_time.png`` (every trial's yaw, the target dashed, pushes shaded),
``translation_vs_time.png`` (its position error) and ``forces.png`` (the first trial of each
group: planned and measured normal force per finger, Figs. 17d, 18d).
"""

from __future__ import annotations

import argparse
import functools
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from inhand.core.errors import UserError
from inhand.evals import hinge
from inhand.evals.open_door import table_cell
from inhand.evals.trials import latency_label, parse_latency
from inhand.tasks import metrics
from inhand.tasks.table_node import MAX_DRIFT

PUSH_WINDOW = 1.0     # s after a push's end within which its deviation is measured
TRACKERS = ("hfmc", "jsc")


@dataclass(frozen=True)
class PlanarExperiment:
    """One table task's evaluation: its command name, task (``hinge.TASKS``), default duration
    [s] and pushes (``t,duration,fx,fy,tz``), yaw threshold [deg] and position bound [m] of
    success, and what its position error is called in the table."""

    name: str
    task: str
    duration: float
    pushes: tuple[str, ...]
    threshold_deg: float
    max_drift: float = MAX_DRIFT
    position: str = "centre"

    @property
    def title(self) -> str:
        return self.name.replace("-", " ")


def pushes(values: list[str], method: str, duration: float,
           default: tuple[str, ...] = ()) -> list[dict]:
    """The force and torque pulses on the object of ``--push`` (else ``default``; MuJoCo
    driver wrenches, :func:`inhand.evals.hinge.parse_pushes`)."""
    return hinge.parse_pushes(
        values, method, duration, default, "t,duration,fx,fy,tz (s >= 0, s > 0, N, N, N m)",
        lambda t, length, fx, fy, tz: {"t": t, "duration": length, "force": [fx, fy, 0.0],
                                       "torque": [0.0, 0.0, tz]})


def trackers(text: str) -> list[str]:
    """``--tracker``: comma-separated tracker versions of ``TRACKERS``."""
    return hinge.choices(text, "--tracker", TRACKERS)


def object_starts(trials: int, seed: int, place_spread: float, yaw_spread: float
                  ) -> np.ndarray:
    """Seeded start states (trials, 4) = (x, y, yaw, z) of an object on a table: the centre
    offset by N(0, place_spread^2) [m] per axis, the yaw uniform within +-yaw_spread [rad], at
    rest."""
    rng = np.random.default_rng([seed, 17])
    out = np.zeros((trials, 4))
    out[:, :2] = rng.normal(0.0, place_spread, (trials, 2))
    out[:, 2] = rng.uniform(-yaw_spread, yaw_spread, trials)
    return out


def push_effects(t: np.ndarray, q: np.ndarray, target: np.ndarray, pulses: list[dict],
                 max_drift: float) -> list[dict]:
    """Per push: ``deviation`` [rad] (the largest yaw change within ``PUSH_WINDOW`` after it,
    either way, from the yaw when it began), ``displacement`` [m] (the centre's largest move
    from where it was), ``recovery_time`` [s] from its end until the yaw error is back to its
    value when the push began with the centre within ``max_drift`` of the target (None if
    never)."""
    d = q[:, 2] - target[2]
    error = np.abs(np.arctan2(np.sin(d), np.cos(d)))
    drift = np.linalg.norm(q[:, :2] - target[:2], axis=1)
    out = []
    for p in pulses:
        begin, end = p["t"], p["t"] + p["duration"]
        k0 = max(int(np.searchsorted(t, begin)) - 1, 0)     # the last sample before it
        window = (t >= begin) & (t <= end + PUSH_WINDOW)
        yaw = np.unwrap(q[:, 2])
        deviation = float(np.max(np.abs(yaw[window] - yaw[k0]))) if window.any() else 0.0
        shift = np.linalg.norm(q[window, :2] - q[k0, :2], axis=1)
        back = np.flatnonzero((t >= end) & (error <= error[k0] + 1e-9) & (drift <= max_drift))
        out.append({"t": begin, "deviation": deviation,
                    "displacement": float(shift.max()) if shift.size else 0.0,
                    "recovery_time": float(t[back[0]] - end) if back.size else None})
    return out


def score(spec: hinge.TrialSpec, record: dict, threshold: float, max_drift: float) -> dict:
    """A trial's figures from its raw record (:mod:`inhand.evals.hinge`): the planar reach
    toward the scene's target (yaw ``threshold`` [rad], position bound ``max_drift`` [m]), the
    pushes' effects and the position-error curve."""
    from inhand.models import load_scene

    t, q = record["t"], record["q"]
    target = np.array(load_scene(hinge.trial_scene(spec)).task.target, float)
    out = metrics.planar_reach(t, q, target, threshold, max_drift)
    if spec.wrenches:
        out["pushes"] = push_effects(t, q, target, spec.wrenches, max_drift)
    grid = np.arange(0.0, float(t[-1]) + 1e-9, 1.0 / hinge.CURVE_RATE)
    drift = np.linalg.norm(q[:, :2] - target[:2], axis=1)
    out["curve_drift"] = np.interp(grid, t, drift).round(5).tolist()
    return out


def group_row(results: list[dict]) -> dict:
    """One table row: successes, ended within, errors, drifts, times and pushes (means)."""
    ok = [r for r in results if "error" not in r]
    row = {"trials": len(results), "failed": len(results) - len(ok),
           "successes": sum(r["success"] for r in ok),
           "final_within": sum(r["final_within"] for r in ok)}
    if not ok:
        return row
    times = [r["time_to_success"] for r in ok if r["time_to_success"] is not None]
    pushes_ = [p for r in ok for p in r.get("pushes", [])]
    back = [p["recovery_time"] for p in pushes_ if p["recovery_time"] is not None]
    after = [r["mean_error_after"] for r in ok if r["mean_error_after"] is not None]

    def mean(key: str) -> float:
        return float(np.mean([r[key] for r in ok]))

    row.update(min_error_mean=mean("min_error"), final_error_mean=mean("final_error"),
               final_error_max=float(np.max([r["final_error"] for r in ok])),
               final_drift_mean=mean("final_drift"), max_drift_mean=mean("max_drift"),
               max_drift_max=float(np.max([r["max_drift"] for r in ok])),
               min_drift_mean=mean("min_drift"),
               mean_error_after_mean=float(np.mean(after)) if after else None,
               time_to_success_mean=float(np.mean(times)) if times else None,
               pushes=len(pushes_), pushes_recovered=len(back),
               recovery_time_mean=float(np.mean(back)) if back else None,
               push_deviation_mean=float(np.mean([p["deviation"] for p in pushes_]))
               if pushes_ else None,
               push_displacement_mean=float(np.mean([p["displacement"] for p in pushes_]))
               if pushes_ else None,
               solve_ms_per_iteration=mean("solve_ms_per_iteration"),
               solve_ms_p95=mean("solve_ms_p95"))
    return row


def markdown_table(rows: dict[str, dict], exp: PlanarExperiment) -> str:
    deg = 180 / math.pi

    def cells(r: dict) -> str:
        n, tts = r["trials"], r["time_to_success_mean"]
        push = "-" if not r["pushes"] else (
            f"{r['push_deviation_mean'] * deg:.1f} deg, "
            f"{r['push_displacement_mean'] * 100:.2f} cm, {r['pushes_recovered']}/"
            f"{r['pushes']} ({table_cell(r['recovery_time_mean'], '.2f')} s)")
        return (f"{r['successes']}/{n} | {r['final_within']}/{n} | "
                f"{'-' if tts is None else f'{tts:.1f} s'} | {r['min_error_mean'] * deg:.2f} / "
                f"{r['final_error_mean'] * deg:.2f} ({r['final_error_max'] * deg:.1f}) deg | "
                f"{table_cell(r['mean_error_after_mean'], '.2f', deg)} deg | "
                f"{r['final_drift_mean'] * 100:.2f} / {r['min_drift_mean'] * 100:.2f} / "
                f"{r['max_drift_mean'] * 100:.2f} ({r['max_drift_max'] * 100:.2f}) cm | {push} | "
                f"{r['solve_ms_per_iteration']:.1f}, {r['solve_ms_p95']:.1f} ms |")

    return hinge.group_table(
        f"success (yaw within {exp.threshold_deg:g} deg, {exp.position} within "
        f"{exp.max_drift * 100:g} cm) | ended within both | time to success | min / final yaw "
        "error (max) | mean yaw error after success | position error final / smallest / "
        "largest (max) | pushes: deviation, displacement, back (recovery) | solve / iteration, "
        "p95", 8, rows, cells)


def plot_translation(groups: dict[str, list[dict]], path: Path, title: str,
                     pulses: list[dict], max_drift: float) -> None:
    """Every trial's position error [cm] against time, one panel per group, the bound
    dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(groups), figsize=(4.5 * len(groups), 3.4), squeeze=False,
                             sharey=True)
    for ax, (label, results) in zip(axes[0], groups.items(), strict=True):
        for r in results:
            if "error" not in r:
                ax.plot(r["curve_t"], np.array(r["curve_drift"]) * 100, lw=0.8)
        ax.axhline(max_drift * 100, ls="--", color="k", lw=0.8)
        for p in pulses:
            ax.axvspan(p["t"], p["t"] + p["duration"], color="r", alpha=0.15)
        ax.set(title=label, xlabel="time [s]")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("position error [cm]")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def add_arguments(parser: argparse.ArgumentParser, exp: PlanarExperiment) -> None:
    hinge.add_trial_arguments(parser, exp.name, duration=exp.duration, spread=0.05)
    parser.add_argument("--place-spread", type=float, default=0.003, metavar="M",
                        help="S.D. of the object's start offset in x and y (default 0.003)")
    parser.add_argument("--hand-spread", type=float, default=0.02, metavar="RAD",
                        help="S.D. of the fingers' start joint offsets (default 0.02)")
    parser.add_argument("--tracker", default="hfmc", metavar="V[,V...]",
                        help="tracker version: hfmc or jsc (Table III); a list: one group each")
    parser.add_argument("--push", action="append", default=[], metavar="T,DUR,FX,FY,TZ",
                        help="ours: a force/torque pulse on the object [s, s, N, N, N m]; "
                        f"repeatable; default {' and '.join(exp.pushes)}; 'none': no pushes")
    parser.add_argument("--max-drift", type=float, default=exp.max_drift, metavar="M",
                        help=f"bound on the position error for success (default "
                        f"{exp.max_drift:g})")


def run(args: argparse.Namespace, exp: PlanarExperiment) -> int:
    hinge.check_trial_arguments(args, max_spread=0.2)
    for name, value, top in (("--place-spread", args.place_spread, 0.01),
                             ("--hand-spread", args.hand_spread, 0.1),
                             ("--max-drift", args.max_drift, 0.1)):
        if not (math.isfinite(value) and 0 <= value <= top) or \
                (name == "--max-drift" and value == 0):
            low = "(0" if name == "--max-drift" else "[0"
            raise UserError(f"{name} must be within {low}, {top:g}], got {value}")
    versions = trackers(args.tracker)
    if args.method == "planning" and versions != ["hfmc"]:
        raise UserError("--tracker applies to --method ours only (the planner alone has no "
                        "tracker)")
    wrenches = pushes(args.push, args.method, args.duration, exp.pushes)
    latency = parse_latency(args.latency)
    task = hinge.TASKS[exp.task]
    args.out = args.out or f"runs/eval-{exp.name}-{args.method}-{time.strftime('%Y%m%d-%H%M%S')}"
    out = Path(args.out)
    starts = object_starts(args.trials, args.seed, args.place_spread, args.start_spread)
    hands = hinge.hand_starts(args.trials, args.seed, args.hand_spread, task.scene)
    specs = []
    for version in versions:
        label = version if args.method == "ours" else "planner alone"
        extra = [f"tracker.mode={version}"] if args.method == "ours" else []
        specs += [hinge.TrialSpec(i, task.name, args.method, float(starts[i, 2]),
                                  args.duration, args.seed * 1000 + i,
                                  str((out / label.replace(" ", "_")).absolute()), label,
                                  latency, args.clock, wrenches=wrenches,
                                  overrides=extra + list(args.set),
                                  start_hand=hands[i].tolist(),
                                  start_object=starts[i].tolist())
                  for i in range(args.trials)]
    threshold = math.radians(exp.threshold_deg)
    results, wall = hinge.run_trials(specs, args, functools.partial(
        score, threshold=threshold, max_drift=args.max_drift), exp.name)
    groups = {s.group: [r for r in results if r["group"] == s.group] for s in specs}
    rows = {label: group_row(g) for label, g in groups.items()}
    title = f"{exp.title}, {args.method}, {latency_label(args)}"
    hinge.plot_angles(groups, out / "rotation_vs_time.png", title, relative=False,
                      target=task.target(), pulses=wrenches)
    plot_translation(groups, out / "translation_vs_time.png", title, wrenches, args.max_drift)
    if args.method == "ours":
        hinge.plot_forces(groups, out / "forces.png", title)
    document = {"pushes": wrenches, "threshold_deg": exp.threshold_deg,
                "max_drift": args.max_drift, "place_spread": args.place_spread,
                "hand_spread": args.hand_spread,
                "groups": [{"label": label, "row": rows[label], "trials": g}
                           for label, g in groups.items()]}
    return hinge.report(args, results, wall, document, markdown_table(rows, exp))
