"""The graph of a launch file as data: which node reads and publishes which topic, checked.

:func:`build` reads every node class of a validated launch file
(:func:`inhand.runtime.launchfile.load` imported them) for the topics it declares
(``Node.topics_for(params)``: its ``inputs`` / ``outputs``, topic -> message type spec),
renamed by the node's ``remap``. The runtime's own topics belong to the graph too: every node
publishes its heartbeat ``status/<node>`` and the supervisor publishes ``events``.
:meth:`Graph.problems` lists, one line each:

- an input no node produces (the inputs a class declares ``optional`` and fnmatch patterns such
  as ``status/*`` or ``*``, which read whatever there is, never count);
- two producers of one topic (pattern outputs, such as the player's ``*``, do not count);
- two types of one topic: declarations whose constructor names differ (the sizes are
  symbolic and not compared);
- a type spec that names no message constructor.

:func:`topics_markdown` renders ``docs/topics.md``: every topic of the built-in node classes
and the graphs of the shipped launch files (``inhand graph --topics-md``).
"""

from __future__ import annotations

import importlib
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from fnmatch import fnmatchcase
from typing import Any

from inhand.core import messages, topics
from inhand.runtime.launchfile import LaunchSpec
from inhand.runtime.node import is_pattern

ANY = "*"                   # the type spec of a pattern that matches topics of any type
SUPERVISOR = "supervisor"
# the runtime's topics a node may read: a node's heartbeat, the supervisor's events
RUNTIME_TYPES = {"status/*": "status()", "events": "event()"}
RUNTIME_MEANING = {
    "status/*": "status/<node>: every node's heartbeat (timing, counts, state), 4 Hz",
    "events": "the supervisor's events: spawn, ready, start, overrun, crash, restart, stop ...",
    "events/*": "events/<node>: a node's own events (kind, node, text)",
    "*": "every topic of the run: the recorder reads them all, the player replays a log's",
}
_SPEC = re.compile(r"([A-Za-z_][A-Za-z0-9_.]*)\((.*)\)")


@dataclass(frozen=True)
class Port:
    """One topic a node reads or publishes, as the bus sees it."""

    node: str                   # the node's name in the launch file
    topic: str                  # the bus topic (after remap), or an fnmatch pattern
    type: str                   # message type spec, e.g. "plan(nq, nq_a, n_fingertips, horizon)"
    declared: str = ""          # the topic as the class declares it, when remapped
    optional: bool = False      # an input the node runs without

    def matches(self, topic: str) -> bool:
        return fnmatchcase(topic, self.topic)

    def label(self, topic: str, *notes: str) -> str:
        """The node as a producer or consumer of ``topic``, with ``notes`` and how it got
        there (remapped, by a pattern, optional) in brackets."""
        notes = (*notes, *([f"as {self.declared}"] if self.declared else []),
                 *([self.topic] if self.topic != topic else []),
                 *(["optional"] if self.optional else []))
        return f"{self.node} ({', '.join(notes)})" if notes else self.node


@dataclass(frozen=True)
class GraphNode:
    name: str
    cls: str                    # module:Class
    period: float               # s
    inputs: tuple[Port, ...]
    outputs: tuple[Port, ...]


def type_name(spec: str) -> str:
    """The constructor a type spec names: ``"plan(nq, ...)"`` -> ``"plan"``."""
    return spec.split("(", 1)[0].strip().removeprefix("inhand.core.messages.")


def names_a_type(spec: str) -> bool:
    """Whether ``spec`` calls a message constructor (of inhand.core.messages, or a dotted
    path), or is ``*``."""
    if spec == ANY:
        return True
    if _SPEC.fullmatch(spec.strip()) is None:
        return False
    module, _, attr = type_name(spec).rpartition(".")
    try:
        owner = importlib.import_module(module) if module else messages
    except ImportError:
        return False
    return not attr.startswith("_") and callable(getattr(owner, attr, None))


@dataclass(frozen=True)
class Graph:
    """The nodes of a launch file with the topics they read and publish."""

    name: str
    source: str
    clock: str
    nodes: tuple[GraphNode, ...]

    @property
    def runtime(self) -> tuple[Port, ...]:
        """The runtime's producers: each node's heartbeat, the supervisor's events."""
        return (*(Port(n.name, f"status/{n.name}", RUNTIME_TYPES["status/*"]) for n in self.nodes),
                Port(SUPERVISOR, "events", RUNTIME_TYPES["events"]))

    def producers(self) -> list[Port]:
        return [p for n in self.nodes for p in n.outputs] + list(self.runtime)

    def consumers(self) -> list[Port]:
        return [p for n in self.nodes for p in n.inputs]

    def topics(self, notes: Callable[[Port], tuple[str, ...]] = lambda p: (),
               everything: bool = True) -> dict[str, dict[str, list[str]]]:
        """Every concrete topic a node declares (and each runtime topic a node reads) ->
        ``types`` (the distinct specs), ``producers``, ``consumers`` (labels, with
        ``notes(port)`` first in their brackets). ``everything``: with the nodes that publish
        or read every topic (``*``)."""
        producers, consumers = self.producers(), self.consumers()
        if not everything:
            producers = [p for p in producers if p.topic != "*"]
            consumers = [p for p in consumers if p.topic != "*"]
        named = {p.topic for n in self.nodes for p in (*n.inputs, *n.outputs)}
        named |= {p.topic for p in self.runtime if any(c.matches(p.topic) for c in consumers)}
        out = {}
        for topic in sorted(t for t in named if not is_pattern(t)):
            ports = [p for p in (*producers, *consumers) if p.topic == topic]
            out[topic] = {
                "types": sorted({p.type for p in ports}),
                "producers": [p.label(topic, *notes(p)) for p in producers if p.matches(topic)],
                "consumers": [p.label(topic, *notes(p)) for p in consumers if p.matches(topic)],
            }
        return out

    def problems(self) -> list[str]:
        """One line per wiring problem (see the module docstring); [] when clean."""
        out = []
        producers = self.producers()
        for port in self.consumers():
            if is_pattern(port.topic) or port.optional or any(p.matches(port.topic)
                                                              for p in producers):
                continue
            remapped = f" (remapped from {port.declared!r})" if port.declared else ""
            out.append(f"node {port.node!r} reads {port.topic!r}{remapped} ({port.type}), "
                       "which no node produces")
        ports = [p for p in (*producers, *self.consumers()) if not is_pattern(p.topic)]
        for topic in sorted({p.topic for p in ports}):
            made = [p.label(topic) for p in producers if p.topic == topic]
            if len(made) > 1:
                out.append(f"topic {topic!r} has {len(made)} producers: {', '.join(made)}")
            kinds: dict[str, list[str]] = {}
            for p in ports:
                if p.topic == topic:
                    kinds.setdefault(type_name(p.type), []).append(p.node)
            if len(kinds) > 1:
                shown = "; ".join(f"{k} ({', '.join(v)})" for k, v in sorted(kinds.items()))
                out.append(f"topic {topic!r} has {len(kinds)} types: {shown}")
        for n in self.nodes:
            for p in (*n.inputs, *n.outputs):
                if not names_a_type(p.type):
                    out.append(f"node {n.name!r} ({n.cls}) declares {p.topic!r} with the type "
                               f"{p.type!r}, which names no message constructor")
        return out

    def to_dict(self) -> dict[str, Any]:
        """The graph as JSON-ready data (``inhand graph --json``)."""
        return {
            "name": self.name, "source": self.source, "clock": self.clock,
            "nodes": {n.name: {"class": n.cls, "rate_hz": 1.0 / n.period,
                               "inputs": {p.topic: p.type for p in n.inputs},
                               "outputs": {p.topic: p.type for p in n.outputs},
                               "remap": {p.declared: p.topic for p in (*n.inputs, *n.outputs)
                                         if p.declared}}
                      for n in self.nodes},
            "topics": self.topics(),
            "problems": self.problems(),
        }

    def render(self) -> str:
        """The graph as text: the nodes with their rates, every topic with its type,
        producers and consumers."""
        lines = [f"{self.name} ({self.source}, {self.clock} clock)", "", "nodes:"]
        width = max(len(n.name) for n in self.nodes)
        for n in self.nodes:
            patterns = [f"{kind} {p.topic}" for kind, ports in (("reads", n.inputs),
                                                                ("publishes", n.outputs))
                        for p in ports if is_pattern(p.topic)]
            extra = f"  ({', '.join(patterns)})" if patterns else ""
            lines.append(f"  {n.name:<{width}}  {rate(n.period):>8}  {n.cls}{extra}")
        lines += ["", "topics:"]
        for topic, t in self.topics().items():
            lines.append(f"  {topic}  {' | '.join(t['types'])}")
            lines.append(f"    from: {', '.join(t['producers']) or '-'}")
            lines.append(f"    to:   {', '.join(t['consumers']) or '-'}")
        return "\n".join(lines)


def rate(period: float) -> str:
    """``"30 Hz"`` of a period [s]."""
    return f"{1.0 / period:.4g} Hz"


def _ports(node: str, declared: dict[str, str], remap: dict[str, str],
           optional: frozenset[str] = frozenset()) -> tuple[Port, ...]:
    return tuple(Port(node, remap.get(t, t), m, t if t in remap else "", t in optional)
                 for t, m in declared.items())


def build(spec: LaunchSpec) -> Graph:
    """The graph of a validated launch file (its node classes are imported)."""
    nodes = []
    for s in spec.nodes:
        cls = s.node_class()
        declared = cls.topics_for(s.params)
        nodes.append(GraphNode(s.name, f"{cls.__module__}:{cls.__qualname__}", s.period,
                               _ports(s.name, declared.inputs, s.remap, declared.optional),
                               _ports(s.name, declared.outputs, s.remap)))
    return Graph(spec.name, spec.source, spec.clock, tuple(nodes))


def _order(keys: Iterable[str]) -> list[str]:
    """Domain topics in the order of inhand.core.topics, then the others sorted."""
    keys = set(keys)
    domain = [t for t in topics.MEANING if t in keys]
    return domain + sorted(keys - set(domain))


def _cell(items: Iterable[str]) -> str:
    return ", ".join(items) or "-"


def topics_markdown(classes: Iterable[type], graphs: Iterable[Graph]) -> str:
    """``docs/topics.md``: the topics of the node ``classes`` (type, meaning, which classes
    publish and read them) and, per launch-file graph, who publishes and reads what at which
    rate."""
    classes = sorted(classes, key=lambda c: c.__qualname__)
    graphs = list(graphs)
    keys = _order({t for c in classes for t in (*c.inputs, *c.outputs)} | set(RUNTIME_TYPES))
    lines = [
        "# Topics",
        "",
        "<!-- generated by `inhand graph --topics-md > docs/topics.md` from the node classes' "
        "declarations and the launch files in launch/; tests/runtime/test_graph.py fails when "
        "it is stale -->",
        "",
        "The nodes of a run exchange typed records on named topics. Every node class declares "
        "the topics it reads (`inputs`) and publishes (`outputs`) with their message types: a "
        "constructor of `inhand.core.messages` (or a dotted path) with symbolic sizes. The "
        "domain topic names are the constants of `inhand.core.topics`; patterns (`status/*`, "
        "`*`) stand for topics named at run time. A launch file may `remap` a node's topic to "
        "another bus topic, and `inhand graph FILE` prints and checks a launch file's wiring.",
        "",
        "## Topics of the built-in nodes",
        "",
        "| topic | meaning | type | published by | read by |",
        "|---|---|---|---|---|",
    ]
    for key in keys:
        meaning = topics.MEANING.get(key) or RUNTIME_MEANING.get(key, "")
        types = sorted({d[key] for c in classes for d in (c.inputs, c.outputs) if key in d} |
                       ({RUNTIME_TYPES[key]} if key in RUNTIME_TYPES else set()))
        made = [c.__qualname__ for c in classes if key in c.outputs]
        made += {"status/*": ["every node"], "events": [SUPERVISOR]}.get(key, [])
        read = [c.__qualname__ + (" (optional)" if key in c.optional else "")
                for c in classes if key in c.inputs]
        lines.append(f"| `{key}` | {meaning} | {_cell(f'`{t}`' for t in types)} | "
                     f"{_cell(made)} | {_cell(read)} |")
    lines += ["", "## Node classes", "", "| class | module | default rate | runs in |",
              "|---|---|---|---|"]
    for c in classes:
        path = f"{c.__module__}:{c.__qualname__}"
        runs = [f"{g.name}.{n.name} ({rate(n.period)})" for g in graphs for n in g.nodes
                if n.cls == path]
        lines.append(f"| {c.__qualname__} | `{c.__module__}` | {rate(c.period)} | "
                     f"{_cell(runs)} |")
    lines += ["", "## Launch files", "",
              "Who publishes and reads each topic in the shipped launch files, with the node "
              "rates (a driver may publish a sensor at a lower rate than it ticks). Every node "
              "also publishes its heartbeat `status/<node>`."]
    for g in graphs:
        by_name = {n.name: n for n in g.nodes}

        def notes(port: Port, by_name: dict[str, GraphNode] = by_name) -> tuple[str, ...]:
            node = by_name.get(port.node)
            return () if node is None else (node.cls.rsplit(":", 1)[1], rate(node.period))

        lines += ["", f"### {g.name}", "", f"`{g.source}`, {g.clock} clock."]
        for n in g.nodes:          # the patterns: what the table does not show
            for kind, ports in (("publishes", n.outputs), ("reads", n.inputs)):
                for p in ports:
                    if is_pattern(p.topic):
                        what = "every topic" if p.topic == "*" else f"`{p.topic}`"
                        lines[-1] += f" {n.name} ({', '.join(notes(p))}) {kind} {what}."
        lines += ["", "| topic | type | published by | read by |", "|---|---|---|---|"]
        for topic, t in g.topics(notes, everything=False).items():
            lines.append(f"| `{topic}` | {_cell(f'`{x}`' for x in t['types'])} | "
                         f"{_cell(t['producers'])} | {_cell(t['consumers'])} |")
    return "\n".join(lines) + "\n"
