"""``inhand launch [FILE] [--duration S] [--clock wall|lockstep] [--set node.param=value ...]``.

FILE is a path, the name of a launch file shipped in ``inhand.launch`` (``demo`` or
``demo.yaml``), or a task name (``rotate_valve``: its simulation, ``sim_rotate_valve.yaml``).
Without FILE: ``sim_rotate_sphere.yaml`` when it is installed, else
``demo.yaml``. The launch-file schema is documented in :mod:`inhand.runtime.launchfile`.
Exit code: 0 the run completed (or was stopped with Ctrl-C), 1 it failed, 2 bad input.
"""

from __future__ import annotations

import argparse

from inhand.core.errors import UserError
from inhand.runtime import launchfile


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", nargs="?", help="launch file (path, installed name or task "
                        "name; default: sim_rotate_sphere.yaml if installed, else demo.yaml)")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="stop after S seconds (of the run clock)")
    parser.add_argument("--clock", choices=launchfile.CLOCKS, help="override the file's clock")
    parser.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                        help="override a node parameter (YAML value); repeatable")
    parser.add_argument("--no-shm", action="store_true",
                        help="send every record over zenoh's network transport")


def run(args: argparse.Namespace) -> int:
    from inhand.runtime.session import run_session

    overrides = list(args.set)
    if args.duration is not None:
        if not args.duration > 0:
            raise UserError(f"--duration must be a positive number of seconds, got {args.duration}")
        overrides.append(f"duration={args.duration!r}")
    if args.clock:
        overrides.append(f"clock={args.clock}")
    spec = launchfile.load(launchfile.resolve(args.file), overrides)
    return run_session(spec, shm=not args.no_shm, stop_on_signals=True)
