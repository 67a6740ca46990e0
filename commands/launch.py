"""``inhand launch [FILE] [--duration S] [--clock wall|lockstep] [--set node.param=value ...]``.

FILE is a path, or the name of a launch file shipped in ``inhand.launch`` (``demo`` or
``demo.yaml``). Without FILE: ``sim_rotate_sphere.yaml`` when it is installed, else
``demo.yaml``. The launch-file schema is documented in :mod:`inhand.runtime.launchfile`.
Exit code: 0 the run completed (or was stopped with Ctrl-C), 1 it failed, 2 bad input.
"""

from __future__ import annotations

import argparse
import signal
import time
from importlib import resources
from pathlib import Path

from inhand.core.errors import UserError
from inhand.runtime import launchfile
from inhand.runtime.session import free_port, make_run_id

DEFAULTS = ("sim_rotate_sphere.yaml", "demo.yaml")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", nargs="?", help="launch file (path or installed name; default: "
                        "sim_rotate_sphere.yaml if installed, else demo.yaml)")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="stop after S seconds (of the run clock)")
    parser.add_argument("--clock", choices=launchfile.CLOCKS, help="override the file's clock")
    parser.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                        help="override a node parameter (YAML value); repeatable")
    parser.add_argument("--no-shm", action="store_true",
                        help="send every record over zenoh's network transport")


def resolve(file: str | None) -> Path:
    """The launch file to run: a path, an installed name, or the default."""
    installed = resources.files("inhand.launch")
    if file is None:
        for name in DEFAULTS:
            if installed.joinpath(name).is_file():
                return Path(str(installed.joinpath(name)))
        raise UserError("no default launch file is installed (looked for "
                        f"{', '.join(DEFAULTS)})")
    path = Path(file)
    if path.is_file():
        return path
    for name in (file, f"{file}.yaml"):
        if "/" not in file and installed.joinpath(name).is_file():
            return Path(str(installed.joinpath(name)))
    names = sorted(p.name for p in installed.iterdir() if p.name.endswith(".yaml"))
    raise UserError(f"no launch file {file!r} (installed: {', '.join(names) or 'none'})")


def run(args: argparse.Namespace) -> int:
    from inhand.runtime import shm
    from inhand.runtime.bus import Bus
    from inhand.runtime.supervisor import ProcessSpawner, Supervisor

    overrides = list(args.set)
    if args.duration is not None:
        if not args.duration > 0:
            raise UserError(f"--duration must be a positive number of seconds, got {args.duration}")
        overrides.append(f"duration={args.duration!r}")
    if args.clock:
        overrides.append(f"clock={args.clock}")
    spec = launchfile.load(resolve(args.file), overrides)
    run_id = make_run_id(spec.name)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bus = Bus(run_id, listen=endpoint, shm=not args.no_shm)
    try:
        supervisor = Supervisor(spec, bus, run_id,
                                ProcessSpawner(run_id, endpoint, spec.clock, shm=not args.no_shm,
                                               launch_text=spec.text))
        first: list[float] = []

        def on_signal(signum: int, _frame: object) -> None:
            # a second Ctrl-C kills the nodes at once; one within a second of the first is the
            # same Ctrl-C delivered twice (the terminal's and a wrapper's, e.g. timeout, uv run)
            if first and time.monotonic() - first[0] > 1.0:
                supervisor.kill_all()
            first.append(time.monotonic())
            supervisor.request_stop()

        previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            return supervisor.run()
        finally:
            for s, handler in previous.items():
                signal.signal(s, handler)
    finally:
        bus.close()
        shm.remove_segments(run_id)
