"""``inhand eval rotate-card``: the rotate-card task (paper App. G.1, Fig. 17): the LEAP Hand
turns a card lying free on a table by 180 deg about the vertical with the index, middle and
ring fingers, its centre kept within 1 cm of where it started, under a push against the turn
(at 10 s) and one sideways (at 30 s). Success: the yaw within 8 deg of the target while the
centre is within 1 cm. Options, figures and plots: :mod:`inhand.evals.planar`.
"""

from __future__ import annotations

import argparse

from inhand.evals import planar

EXPERIMENT = planar.PlanarExperiment(
    "rotate-card", "rotate_card", duration=90.0,
    pushes=("10,0.3,0,0,-0.02", "30,0.3,0,0.5,0"), threshold_deg=8.0)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    planar.add_arguments(parser, EXPERIMENT)


def run(args: argparse.Namespace) -> int:
    return planar.run(args, EXPERIMENT)
