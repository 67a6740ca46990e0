"""``inhand eval open-box``: the open-box task (paper App. G.1, Fig. 19): the LEAP Hand lifts a
box's hinged lid to its target angle with the index, middle and ring fingers. ``--box A,B,C,D``
(one group each): A, the lid opened to 30 deg; B, heavier (0.08 kg) with a rib under its free
edge that the planning model does not have, to 35 deg; C, lacquered (friction 0.5 in the
simulation, 1 in the planner), to 25 deg; D, deep and heavy (0.18 m, 0.15 kg), to 25 deg
(``BOXES``: their scenes).

``--trials`` runs of ``--duration`` seconds each (see :mod:`inhand.evals.hinge`), ``--jobs``
at a time, by ``--method ours`` (the closed loop of ``sim_open_box.yaml`` in MuJoCo, scored
on the true lid angle) or ``planning`` (the CIMPC alone). The lid starts closed; the trials
differ in where the hand starts: each of the three fingers' joints is offset from the scene's
start by a normal draw of S.D. ``--hand-spread`` rad (seeded by ``--seed``; the thumb stays
folded), as a hand placed a few millimetres differently against the box. ``--lid-mass
KG[,KG...]`` sweeps the simulated lid's mass (the planning model keeps the scene's 0.05 kg):
the paper's heavier boxes as model error.

Figures per trial, as for the door's handle: success (the lid's error to the target went
below 8 deg), whether it ended within 8 deg (a lid that falls back is not open), the minimum
and final error and the time to success. Output (``--out``): ``results.json``, ``table.md``
``angle_vs_time.png`` (every trial's lid angle, the target dashed; per group) and, with
``ours``, ``forces.png`` (planned and measured normal force per finger, each group's first
trial).
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

from inhand.core.errors import UserError
from inhand.evals import hinge
from inhand.evals.open_door import group_row, score, table_cell
from inhand.evals.trials import flow_yaml, latency_label, parse_latency
from inhand.tasks import metrics

TASK = hinge.TASKS["open_box"]
# the paper's four boxes (Fig. 19), one scene each (models/scenes/leap_open_box*.yaml)
BOXES = {"A": "leap_open_box", "B": "leap_open_box_b", "C": "leap_open_box_c",
         "D": "leap_open_box_d"}


def boxes(text: str) -> list[str]:
    """``--box``: comma-separated letters of ``BOXES``."""
    return hinge.choices(text, "--box", tuple(BOXES))


def markdown_table(rows: dict[str, dict]) -> str:
    deg = 180 / math.pi

    def cells(r: dict) -> str:
        n, tts = r["trials"], r["time_to_success_mean"]
        return (f"{r['successes']}/{n} | {r['final_within']}/{n} | "
                f"{r['min_error_mean'] * deg:.2f} deg | {r['final_error_mean'] * deg:.2f} / "
                f"{r['final_error_max'] * deg:.2f} deg | "
                f"{table_cell(r['mean_error_after_mean'], '.2f', deg)} deg | "
                f"{'-' if tts is None else f'{tts:.2f} s'} | "
                f"{r['solve_ms_per_iteration']:.1f} ms |")

    return hinge.group_table(
        "success (lid within 8 deg of the target) | ended within 8 deg | min error | final "
        "error mean / max | mean error after success | time to success | solve / iteration",
        7, rows, cells)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    hinge.add_trial_arguments(parser, "open-box", duration=30.0, spread=0.0)
    parser.add_argument("--hand-spread", type=float, default=0.02, metavar="RAD",
                        help="S.D. of the fingers' start joint offsets (default 0.02)")
    parser.add_argument("--lid-mass", default=None, metavar="KG[,KG...]",
                        help="simulated lid mass (default the box's); a list sweeps")
    parser.add_argument("--box", default="A", metavar="X[,X...]",
                        help="the box (A-D, Fig. 19; default A); a list: one group each")


def run(args: argparse.Namespace) -> int:
    hinge.check_trial_arguments(args, max_spread=0.0)
    if not (math.isfinite(args.hand_spread) and 0 <= args.hand_spread <= 0.1):
        raise UserError(f"--hand-spread must be within 0..0.1 rad, got {args.hand_spread}")
    masses = hinge.sweep(args.lid_mass, "--lid-mass", float)
    if args.method == "planning" and masses != [None]:
        raise UserError("--lid-mass applies to --method ours only (the planner keeps its model)")
    from inhand.models import load_scene

    configs = [(b, m) for b in boxes(args.box) for m in masses]
    for b, m in configs:  # a lid the simulation cannot take fails here, before any trial
        if m is not None:
            load_scene(BOXES[b], variant={"object_mass": m})
    latency = parse_latency(args.latency)
    args.out = args.out or f"runs/eval-open-box-{args.method}-{time.strftime('%Y%m%d-%H%M%S')}"
    out = Path(args.out)
    specs, targets = [], {}
    for b, m in configs:
        label = f"box {b}" + ("" if m is None else f", lid {m:g} kg")
        targets[label] = TASK.target(BOXES[b])
        hands = hinge.hand_starts(args.trials, args.seed, args.hand_spread, BOXES[b])
        specs += [hinge.TrialSpec(i, TASK.name, args.method, 0.0, args.duration,
                                  args.seed * 1000 + i,
                                  str((out / label.replace(" ", "_").replace(",", "")).absolute()),
                                  label, latency, args.clock,
                                  overrides=([] if m is None else
                                             [f"sim.variant={flow_yaml({'object_mass': m})}"])
                                  + list(args.set),
                                  start_hand=hands[i].tolist(),
                                  scene=BOXES[b])
                  for i in range(args.trials)]
    results, wall = hinge.run_trials(specs, args, score, "open-box")
    groups = {label: [r for r in results if r["group"] == label] for label in targets}
    rows = {label: group_row(g) for label, g in groups.items()}
    title = f"open box, {args.method}, {latency_label(args)}"
    hinge.plot_angles(groups, out / "angle_vs_time.png", title, relative=False,
                      target=targets)
    if args.method == "ours":
        hinge.plot_forces(groups, out / "forces.png", title)
    document = {"threshold_deg": metrics.SUCCESS_DEG, "hand_spread": args.hand_spread,
                "groups": [{"label": label, "row": rows[label], "trials": g}
                           for label, g in groups.items()]}
    return hinge.report(args, results, wall, document, markdown_table(rows))
