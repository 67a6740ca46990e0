"""The `inhand` command line: one verb per module, imported lazily so start-up stays fast.

Each verb module exposes ``add_arguments(parser)`` and ``run(args) -> int``. Each benchmark
module (``inhand bench <part>``) exposes ``add_arguments(parser)`` and ``run(args) -> dict``,
a flat mapping of named figures whose keys carry their unit (``p50_us``, ``rate_hz``).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys

from inhand.core.errors import UserError

# verb -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "launch": ("inhand.commands.launch", "run a launch file under the supervisor"),
    "agent": ("inhand.commands.agent", "run the nodes a launch file places on this host"),
    "info": ("inhand.commands.info", "summarise (or repair) an MCAP log"),
    "play": ("inhand.commands.play", "republish an MCAP log on the bus, or re-simulate it"),
    "report": ("inhand.commands.report", "plots and metrics of an MCAP log"),
    "drivers": ("inhand.commands.drivers", "list the installed driver plugins"),
    "graph": ("inhand.commands.graph", "the topic graph of a launch file, checked"),
    "leap": ("inhand.commands.leap", "check a LEAP Hand without the stack: connect, hold, print"),
    "tag": ("inhand.commands.tag", "write AprilTags to print at their size (PDF, PNG)"),
    "urdf": ("inhand.commands.urdf", "the URDF of a scene's hand, generated from its MJCF"),
}

# part -> module
BENCHES: dict[str, str] = {
    "bus": "inhand.bench.bus",
    "recorder": "inhand.bench.recorder",
    "sim": "inhand.bench.sim",
    "leap": "inhand.bench.leap",
    "cqdc": "inhand.bench.cqdc",
    "node": "inhand.bench.node",
    "planner": "inhand.bench.planner",
    "tracker": "inhand.bench.tracker",
    "camera": "inhand.bench.camera",
    "foxglove": "inhand.bench.foxglove",
}


# experiment -> module (``add_arguments(parser)`` and ``run(args) -> int``, like a verb)
EVALS: dict[str, str] = {
    "grasp": "inhand.evals.grasp",
    "in-grasp": "inhand.evals.in_grasp",
    "open-box": "inhand.evals.open_box",
    "open-door": "inhand.evals.open_door",
    "rotate-card": "inhand.evals.rotate_card",
    "rotate-sphere": "inhand.evals.rotate_sphere",
    "rotate-valve": "inhand.evals.rotate_valve",
    "slide-board": "inhand.evals.slide_board",
}


def _import(module: str):
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name and module.startswith(exc.name):
            raise UserError(f"{module} is not part of this installation yet") from None
        raise


def _bench_main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="inhand bench", description="run a benchmark")
    parser.add_argument("part", help="one of: " + ", ".join(BENCHES))
    parser.add_argument("--json", action="store_true", help="print one flat JSON object")
    known, rest = parser.parse_known_args(argv)
    if known.part not in BENCHES:
        raise UserError(f"unknown benchmark {known.part!r}; valid: {', '.join(BENCHES)}")
    module = _import(BENCHES[known.part])
    sub = argparse.ArgumentParser(prog=f"inhand bench {known.part}")
    module.add_arguments(sub)
    args = sub.parse_args(rest)
    args.json = known.json
    figures = module.run(args)
    if known.json:
        print(json.dumps(figures))
    else:
        width = max((len(k) for k in figures), default=0)
        for key, value in figures.items():
            shown = f"{value:.4g}" if isinstance(value, float) else str(value)
            print(f"{key:<{width}}  {shown}")
    return 0


def _eval_main(argv: list[str]) -> int:
    if not argv or argv[0].startswith("-"):
        raise UserError(f"inhand eval needs an experiment; valid: {', '.join(EVALS)}")
    if argv[0] not in EVALS:
        raise UserError(f"unknown experiment {argv[0]!r}; valid: {', '.join(EVALS)}")
    module = _import(EVALS[argv[0]])
    parser = argparse.ArgumentParser(prog=f"inhand eval {argv[0]}")
    module.add_arguments(parser)
    return int(module.run(parser.parse_args(argv[1:])) or 0)


def main(argv: list[str] | None = None) -> int:
    # every Python process started from here on (nodes, benchmark and evaluation workers,
    # multiprocessing's spawned children, which start with -c) keeps the current directory
    # off sys.path, so a file there named like a module is never imported in its place
    os.environ["PYTHONSAFEPATH"] = "1"
    argv = list(sys.argv[1:] if argv is None else argv)
    verbs = ["bench", "eval", *COMMANDS]
    try:
        if not argv or argv[0] in ("-h", "--help"):
            print("usage: inhand <command> [options]\n\ncommands:")
            print(f"  {'bench':<8} run a benchmark: {', '.join(BENCHES)}")
            print(f"  {'eval':<8} run an experiment: {', '.join(EVALS)}")
            for name, (_, text) in COMMANDS.items():
                print(f"  {name:<8} {text}")
            return 0 if argv else 2
        verb, rest = argv[0], argv[1:]
        if verb == "bench":
            return _bench_main(rest)
        if verb == "eval":
            return _eval_main(rest)
        if verb not in COMMANDS:
            raise UserError(f"unknown command {verb!r}; valid: {', '.join(verbs)}")
        module = _import(COMMANDS[verb][0])
        parser = argparse.ArgumentParser(prog=f"inhand {verb}", description=COMMANDS[verb][1])
        module.add_arguments(parser)
        return int(module.run(parser.parse_args(rest)) or 0)
    except UserError as exc:
        print(f"inhand: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("inhand: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `inhand info LOG | head`: the reader left, nothing to report
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
