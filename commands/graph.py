"""``inhand graph FILE [--json] [--set node.param=value ...]``: the topic graph of a launch file,
checked; ``inhand graph --topics-md``: the text of ``docs/topics.md``.

FILE is a path or the name of a launch file shipped in ``inhand.launch`` (as for ``inhand
launch``). The graph comes from the node classes' declarations (``inputs`` / ``outputs``) after
each node's ``remap`` (:mod:`inhand.runtime.graph`): the nodes with their rates, every topic
with its type, producers and consumers (``--json``: one JSON object). Each problem (an input no
node produces, two producers of a topic, two types of a topic) is one line on stderr.
Exit code: 0 clean, 2 a problem or bad input.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import pkgutil
import sys

from inhand.core.errors import UserError
from inhand.runtime import launchfile
from inhand.runtime.graph import Graph, build, topics_markdown
from inhand.runtime.node import Node

NODE_ROOMS = ("runtime", "planners", "controllers", "drivers", "tasks")  # the run's nodes
REFRESH = "inhand graph --topics-md > docs/topics.md"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", nargs="?", help="launch file (path or installed name)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                        help="override a node parameter (YAML value); repeatable")
    parser.add_argument("--topics-md", action="store_true",
                        help="print docs/topics.md: the topics of the built-in nodes and of the "
                             f"shipped launch files ({REFRESH})")


def builtin_node_classes() -> list[type]:
    """Every Node subclass defined in the node rooms of inhand, base classes (the ones without
    a ``step``, or marked ``abstract = True`` in their own body) left out."""
    found = []
    for room in NODE_ROOMS:
        package = importlib.import_module(f"inhand.{room}")
        for info in pkgutil.iter_modules(package.__path__):
            module = importlib.import_module(f"inhand.{room}.{info.name}")
            found += [obj for obj in vars(module).values() if isinstance(obj, type)
                      and issubclass(obj, Node) and obj.__module__ == module.__name__
                      and obj.step is not Node.step and not vars(obj).get("abstract")]
    return found


def shipped_graphs() -> list[Graph]:
    """The graphs of the launch files in ``inhand.launch``, named ``launch/<file>``."""
    return [dataclasses.replace(build(launchfile.load(path)), source=f"launch/{name}")
            for name, path in launchfile.installed().items()]


def topics_md() -> str:
    """The text of ``docs/topics.md``."""
    return topics_markdown(builtin_node_classes(), shipped_graphs())


def run(args: argparse.Namespace) -> int:
    if args.topics_md:
        if args.file or args.set:
            raise UserError("--topics-md takes no launch file and no --set")
        print(topics_md(), end="")
        return 0
    if args.file is None:
        raise UserError("inhand graph needs a launch file (a path or an installed name)")
    graph = build(launchfile.load(launchfile.resolve(args.file), list(args.set)))
    problems = graph.problems()
    if args.json:
        print(json.dumps(graph.to_dict()))
    else:
        print(graph.render())
        print(f"\n{len(problems) or 'no'} problem{'' if len(problems) == 1 else 's'}")
    for line in problems:
        print(f"{graph.source}: {line}", file=sys.stderr)
    return 2 if problems else 0
