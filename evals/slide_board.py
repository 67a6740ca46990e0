"""``inhand eval slide-board``: the slide-board task (paper App. G.1, Fig. 18): the LEAP Hand
slides a light board lying free on a table 27 cm along y with the index, middle and ring
fingers, its servos limited to their current limit in the simulation, under a push against the
slide (1 N for 0.3 s at 6 s, while it slides) and a turning one (0.05 N m at 10 s). Success:
the board within 1 cm of its target with its yaw within 5 deg. Options, figures and plots:
:mod:`inhand.evals.planar`.
"""

from __future__ import annotations

import argparse

from inhand.evals import planar

EXPERIMENT = planar.PlanarExperiment(
    "slide-board", "slide_board", duration=120.0,
    pushes=("6,0.3,0,-1.0,0", "10,0.3,0,0,0.05"), threshold_deg=5.0, position="board")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    planar.add_arguments(parser, EXPERIMENT)


def run(args: argparse.Namespace) -> int:
    return planar.run(args, EXPERIMENT)
