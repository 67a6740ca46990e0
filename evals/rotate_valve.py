"""``inhand eval rotate-valve``: the rotate-valve task (paper App. G.1) and the horizon study of
Fig. 10 (rotation speed and solve time per iteration against the MPC horizon N).

``--trials`` runs of ``--duration`` seconds each, from start angles drawn uniformly within
``--start-spread`` rad of the scene's (seeded by ``--seed``: the valve's contacts with the
initial grasp differ from trial to trial), ``--jobs`` at a time in worker processes, by
``--method ours`` (the closed loop of ``sim_rotate_valve.yaml`` in MuJoCo, scored on the true
valve angle) or ``planning`` (the CIMPC alone: what the paper's Fig. 10 measures); see
:mod:`inhand.evals.hinge`.

``--horizon N[,N...]``: the planner's N (a list sweeps, one row per N, the same start angles
in each; the paper: 2, 4, ..., 14). The figures per trial: rotation [rad], the average speed
over the run [rad/s] (the paper's), the speed over its last 10 s, and the planner's solve time
per DDP iteration [ms]. Output (``--out``): ``results.json``, ``table.md``,
``angle_vs_time.png`` (every trial's angle, per N) and, when sweeping, ``horizon_study.png``
(Fig. 10: speed mean and S.D. and solve time per iteration against N); with ``ours``,
``forces.png`` (planned and measured normal force per finger, each N's first trial).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from inhand.evals import hinge
from inhand.evals.trials import latency_label, parse_latency
from inhand.tasks import metrics

TASK = hinge.TASKS["rotate_valve"]
FINAL_WINDOW = 10.0   # s: the speed at the end of a run, over this window


def score(spec: hinge.TrialSpec, record: dict) -> dict:
    """Rotation [rad], average speed and speed over the last 10 s [rad/s] of a trial's raw
    record (:mod:`inhand.evals.hinge`)."""
    return {"horizon": spec.scene_params.get("horizon"),
            **metrics.rotation_speed(record["t"], record["angle"], FINAL_WINDOW)}


def group_row(results: list[dict]) -> dict:
    """One table row: the trials' speeds (mean, S.D.), final-window speed, solve times."""
    ok = [r for r in results if "error" not in r]
    row = {"trials": len(results), "failed": len(results) - len(ok)}
    if ok:
        speeds = np.array([r["speed"] for r in ok])
        row.update(
            speed_mean=float(speeds.mean()), speed_sd=float(speeds.std()),
            speed_final_mean=float(np.mean([r["speed_final"] for r in ok])),
            rotation_mean=float(np.mean([r["rotation"] for r in ok])),
            solve_ms_per_iteration=float(np.mean([r["solve_ms_per_iteration"] for r in ok])),
            solve_ms_p95=float(np.mean([r["solve_ms_p95"] for r in ok])))
    return row


def markdown_table(rows: dict[int, dict]) -> str:
    lines = ["| N | trials | speed mean +- S.D. | speed, last 10 s | rotation | "
             "solve / iteration | solve p95 |", "|---|---|---|---|---|---|---|"]
    for n, r in rows.items():
        if "speed_mean" not in r:
            lines.append(f"| {n} | 0/{r['trials']} | - | - | - | - | - |")
            continue
        lines.append(
            f"| {n} | {r['trials'] - r['failed']}/{r['trials']} | {r['speed_mean']:.3f} +- "
            f"{r['speed_sd']:.3f} rad/s | {r['speed_final_mean']:.3f} rad/s | "
            f"{r['rotation_mean']:.1f} rad | {r['solve_ms_per_iteration']:.1f} ms | "
            f"{r['solve_ms_p95']:.1f} ms |")
    return "\n".join(lines) + "\n"


def plot_horizon_study(rows: dict[int, dict], path: Path, title: str) -> None:
    """Fig. 10: rotation speed (mean, S.D. error bars) and solve time per iteration vs N."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ns = [n for n, r in rows.items() if "speed_mean" in r]
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    ax.errorbar(ns, [rows[n]["speed_mean"] for n in ns], [rows[n]["speed_sd"] for n in ns],
                marker="o", capsize=3, color="C0")
    ax.set(xlabel="MPC horizon N", ylabel="rotation speed [rad/s]", title=title)
    ax.grid(alpha=0.3)
    twin = ax.twinx()
    twin.plot(ns, [rows[n]["solve_ms_per_iteration"] for n in ns], "s--", color="C1")
    twin.set_ylabel("solve time per iteration [ms]", color="C1")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---------------------------------------------------------------------------------------------
# the command


def add_arguments(parser: argparse.ArgumentParser) -> None:
    hinge.add_trial_arguments(parser, "rotate-valve", duration=60.0, spread=0.5)
    parser.add_argument("--horizon", default=None, metavar="N[,N...]",
                        help="MPC horizon (default: the scene's, 10); a list sweeps (Fig. 10)")


def run(args: argparse.Namespace) -> int:
    from inhand.models import load_scene

    hinge.check_trial_arguments(args, max_spread=1.0)
    ns = [n or load_scene(TASK.scene).planning.horizon
          for n in hinge.sweep(args.horizon, "--horizon", int)]
    latency = parse_latency(args.latency)
    args.out = args.out or f"runs/eval-rotate-valve-{args.method}-{time.strftime('%Y%m%d-%H%M%S')}"
    out = Path(args.out)
    starts = hinge.start_angles(TASK.name, args.trials, args.seed, args.start_spread)
    specs = [hinge.TrialSpec(i, TASK.name, args.method, float(starts[i]), args.duration,
                             args.seed * 1000 + i, str((out / f"N{n}").absolute()), f"N{n}",
                             latency, args.clock, {"horizon": n}, overrides=list(args.set))
             for n in ns for i in range(args.trials)]
    results, wall = hinge.run_trials(specs, args, score, "rotate-valve")
    groups = {n: [r for r in results if r["group"] == f"N{n}"] for n in ns}
    rows = {n: group_row(g) for n, g in groups.items()}
    label = f"rotate valve, {args.method}, {latency_label(args)}"
    hinge.plot_angles({f"N = {n}": g for n, g in groups.items()}, out / "angle_vs_time.png",
                      label, relative=True)
    if len(ns) > 1:
        plot_horizon_study(rows, out / "horizon_study.png", f"{label} (Fig. 10)")
    if args.method == "ours":
        hinge.plot_forces({f"N = {n}": g for n, g in groups.items()}, out / "forces.png", label)
    document = {"horizons": ns, "final_window_s": FINAL_WINDOW,
                "groups": [{"horizon": n, "row": rows[n], "trials": groups[n]} for n in ns]}
    return hinge.report(args, results, wall, document, markdown_table(rows))
