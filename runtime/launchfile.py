"""Launch files: load, override (``--set``) and validate a YAML run description.

One file is the whole graph::

    name: demo                 # str, default: the file's stem
    extends: sim_open_door.yaml  # optional: that file (next to this one, else an installed
                               # one) with this file's fields merged over it, mappings key by
                               # key (a node's rate replaces the base's period, a class its
                               # driver, and vice versa)
    description: free text     # optional, ignored
    clock: wall                # wall | lockstep                        (default wall)
    duration: 10               # s > 0, or null = until Ctrl-C           (default null)
    order: [sensor, controller]  # lockstep tick order among nodes due at the same time
                               # (default: file order; unlisted nodes follow in file order)
    startup_timeout: 60        # s > 0: every node must report ready within it (default 60)
    bus:                       # optional: let nodes on other hosts join (docs/security.md)
      listen: [tls/0.0.0.0:7447]   # tls/HOST:PORT or quic/HOST:PORT only (encrypted)
      tls:                     # PEM files, paths relative to the file that names them
        certificate: hub.pem   # the hub's certificate (chain)
        private_key: hub.key   # its key: yours, mode 600
        root_ca: ca.pem        # optional: clients must present a certificate of this CA
      secret_file: bus.secret  # yours, mode 600: one line, >= 32 printable characters, no ':'
                               # (remote nodes present it as user "remote"; default: none, the
                               # run is reachable only from this host, by its own processes)
    hosts:                     # optional: other machines, each running `inhand agent`
      workstation:             # host name: a letter, then letters, digits, _
        endpoint: tcp/10.0.0.2:7448   # where its agent listens: tcp/, tls/ or quic/HOST:PORT
        secret_file: hosts.secret     # yours, mode 600, >= 32 characters: the agent's secret
                               # (one secret for every host of a run)
        root_ca: ca.pem        # tls/quic: the CA of the agent's certificate
    nodes:
      sensor:                  # node name: a letter, then letters, digits, _
        class: inhand.runtime.demo:Sensor   # module:Class of a Node subclass, or
        driver: mujoco                      # a driver plugin name (exactly one of the two)
        rate: 60               # Hz > 0, or period: s > 0 (at most one; default: the class's)
        budget: 0.01           # s > 0 (default: the class's budget, else the period)
        params: {n_joints: 16} # mapping handed to the node (checked against Class.defaults)
        on_overrun: warn       # count | warn | skip | restart | stop    (default warn)
        on_crash: stop         # stop | restart | {action: restart|stop (restart),
                               #   max_restarts: int >= 0 (3), backoff: s >= 0 (0.5), doubled
                               #   per restart}                         (default stop)
        role: actuator         # node | actuator (holds on safe stop) | recorder (stopped last)
        warmup: 10             # first ticks not counted as overruns, int >= 0 (default 10)
        realtime: false        # true (= 10) or 1..98: run the node's loop thread SCHED_FIFO at
                               # that priority when the OS permits (else a warning); or spin:
                               # its bus waits (wait(), wait_for_seq() of a latest-value input
                               # whose publishers are on this host; not a queued input's worker
                               # thread) busy-poll instead of sleeping, for a node that owns a
                               # core (normal scheduling: a spinning FIFO thread would starve
                               # its core); default false
        remap: {plan: plan_b}  # declared topic of the node class -> the bus topic it uses
                               # instead (default: none; ``inhand graph FILE`` shows the wiring)
        latency: budget        # s >= 0, or budget (= the node's budget): under the lockstep
                               # clock, what the node publishes at tick t is seen by the other
                               # nodes from their first tick at or after t + latency (the
                               # recorder logs it at once); the wall clock ignores it: there
                               # the computation's real duration is the latency (default 0)
        host: workstation      # a name of hosts: where the node runs (default: the
                               # supervisor's host)
        trigger: joint_state   # an input topic of the node (declared, not a pattern; before
                               # remap): under the wall clock, at each due tick the node waits
                               # for a record of it arriving after its loop woke and steps at
                               # once when one does (lateness counts from then); none by
                               # the tick + trigger_timeout: it steps then, counted in the
                               # heartbeat's untriggered. Lockstep ignores it (a tick sees
                               # every record published before it). Default: none
        trigger_timeout: 0.025 # s, 0 < s < the period (default 0.75 x the period)

Errors are one line that names the file, the line and the field, e.g.
``launch/x.yaml:7: nodes.planner.rate: must be a positive number, got -10`` (``inhand launch``
and ``inhand graph`` print it and exit with code 2). A file is read as bytes and must be UTF-8;
a document may hold at most ``MAX_VALUES`` values (YAML aliases counted each time they are
used) nested at most ``MAX_DEPTH`` deep.
"""

from __future__ import annotations

import dataclasses
import json
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import yaml

from inhand.core.errors import UserError
from inhand.core.merge import merged
from inhand.runtime.access import (
    ENDPOINT_RE,
    RemoteAccess,
    TlsFiles,
    private_file,
    read_secret,
)
from inhand.runtime.plugins import load_class, load_driver

CLOCKS = ("wall", "lockstep")
OVERRUN_POLICIES = ("count", "warn", "skip", "restart", "stop")
CRASH_ACTIONS = ("restart", "stop")
ROLES = ("node", "actuator", "recorder")
RUN_KEYS = ("name", "description", "clock", "duration", "order", "startup_timeout", "bus",
            "hosts", "nodes")
HOST_KEYS = ("endpoint", "secret_file", "root_ca")
HOST_ENDPOINT_RE = re.compile(r"^(tcp|tls|quic)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):\d{1,5}$")
BUS_KEYS = ("listen", "tls", "secret_file")
TLS_KEYS = ("certificate", "private_key", "root_ca")
# ``extends: FILE`` (a path relative to the file, or an installed name): FILE with this file's
# fields merged over it, mappings key by key (so a node's params one by one)
NODE_KEYS = ("class", "driver", "rate", "period", "budget", "params", "on_overrun", "on_crash",
             "role", "warmup", "realtime", "remap", "latency", "host", "trigger",
             "trigger_timeout")
TRIGGER_TIMEOUT = 0.75          # default trigger_timeout, in periods
LATENCY_WORDS = ("budget",)
CRASH_KEYS = ("action", "max_restarts", "backoff")
DEFAULT_RT_PRIORITY = 10
SPIN = "spin"           # realtime: spin (a node that owns a core busy-polls its bus waits)
DEFAULTS = ("sim_rotate_sphere.yaml", "demo.yaml")   # what `inhand launch` runs without FILE
NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
MAX_VALUES = 100_000           # values of one document, aliases expanded (a shipped file: ~100)
MAX_DEPTH = 64                 # nesting of mappings and lists

Path_ = tuple[str, ...]


@dataclass(frozen=True)
class CrashPolicy:
    action: str = "stop"        # restart | stop
    max_restarts: int = 3
    backoff: float = 0.5        # s before the first restart, doubled for each further one


@dataclass(frozen=True)
class NodeSpec:
    """One validated node of a launch file (JSON-serialisable: handed to the node process)."""

    name: str
    target: str                 # "module:Class" when kind == "class", else the driver name
    kind: str                   # "class" | "driver"
    period: float               # s
    budget: float               # s
    params: dict = field(default_factory=dict)
    on_overrun: str = "warn"
    on_crash: CrashPolicy = field(default_factory=CrashPolicy)
    role: str = "node"
    warmup: int = 10
    # SCHED_FIFO priority of the loop thread, 0 = normal scheduling, or SPIN (normal scheduling,
    # the node's bus waits busy-poll)
    realtime: int | str = 0
    remap: dict = field(default_factory=dict)   # declared topic -> bus topic
    latency: float = 0.0        # s: lockstep delay of what this node publishes
    delayed: tuple[str, ...] = ()   # lockstep: the run's bus topics whose producer has latency
    host: str = ""              # the ``hosts:`` entry it runs on ("": the supervisor's)
    trigger: str = ""           # the declared input whose arrival releases a step ("": none)
    trigger_timeout: float | None = None    # s after the due tick: a step goes without it

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @staticmethod
    def from_json(text: str) -> NodeSpec:
        d = json.loads(text)
        d["on_crash"] = CrashPolicy(**d["on_crash"])
        d["delayed"] = tuple(d["delayed"])
        return NodeSpec(**d)

    def node_class(self) -> type:
        return load_node_class(self.kind, self.target)

    def trigger_topic(self) -> str:
        """The bus topic of the trigger (after remap; "" without one)."""
        return self.remap.get(self.trigger, self.trigger)


@dataclass(frozen=True)
class HostSpec:
    """A ``hosts:`` entry: a machine whose ``inhand agent`` listens at ``endpoint`` and admits
    the run with ``secret_file``'s secret (``root_ca``: the CA of its certificate, for
    ``tls/`` and ``quic/`` endpoints)."""

    name: str
    endpoint: str
    secret_file: Path
    root_ca: Path | None = None


@dataclass(frozen=True)
class LaunchSpec:
    """A validated launch file; ``nodes`` are in lockstep tick order."""

    name: str
    clock: str
    duration: float | None
    startup_timeout: float
    nodes: tuple[NodeSpec, ...]
    source: str                  # the file (or "<string>") it came from
    text: str = ""               # the launch file as run (with its --set overrides), for the log
    bus: RemoteAccess | None = None   # endpoints for other hosts (the ``bus:`` section)
    hosts: tuple[HostSpec, ...] = ()  # machines whose agents run some of the nodes

    def node(self, name: str) -> NodeSpec:
        return next(n for n in self.nodes if n.name == name)


def load_node_class(kind: str, target: str) -> type:
    """The Node subclass a launch file names (UserError when it is not one)."""
    from inhand.runtime.node import Node  # node imports the bus; keep this module light

    cls = load_class(target) if kind == "class" else load_driver(target)
    if not issubclass(cls, Node):
        raise UserError(f"{target!r} is not a subclass of inhand.runtime.node.Node")
    return cls


class _Doc:
    """A YAML document as plain Python data plus where every value came from."""

    def __init__(self, source: str) -> None:
        self.source = source
        self.where: dict[Path_, str] = {}
        self.values_left = MAX_VALUES

    def fail(self, path: Path_, message: str) -> UserError:
        loc = self.where.get(path)
        probe = path
        while loc is None and probe:
            probe = probe[:-1]
            loc = self.where.get(probe)
        dotted = ".".join(path)
        return UserError(f"{loc or self.source}: {dotted + ': ' if dotted else ''}{message}")

    def convert(self, node: yaml.Node, path: Path_, constructor: yaml.SafeLoader) -> Any:
        self.where.setdefault(path, f"{self.source}:{node.start_mark.line + 1}")
        self.values_left -= 1
        if len(path) > MAX_DEPTH:
            raise self.fail(path[:2], f"nested more than {MAX_DEPTH} deep")
        if self.values_left < 0:
            raise self.fail(path[:2], f"too large: more than {MAX_VALUES} values (YAML aliases "
                                      "count each time they are used)")
        if isinstance(node, yaml.MappingNode):
            out: dict = {}
            for key_node, value_node in node.value:
                if not isinstance(key_node, yaml.ScalarNode):
                    raise self.fail(path, "mapping keys must be plain names")
                key = str(constructor.construct_object(key_node))
                if key in out:
                    line = key_node.start_mark.line + 1
                    raise UserError(f"{self.source}:{line}: {'.'.join((*path, key))}: "
                                    "duplicate key")
                self.where[(*path, key)] = f"{self.source}:{key_node.start_mark.line + 1}"
                out[key] = self.convert(value_node, (*path, key), constructor)
            return out
        if isinstance(node, yaml.SequenceNode):
            return [self.convert(v, (*path, str(i)), constructor) for i, v in enumerate(node.value)]
        return constructor.construct_object(node, deep=True)


def parse_yaml(text: str, source: str) -> tuple[Any, _Doc]:
    doc = _Doc(source)
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f":{mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise UserError(f"{source}{line}: malformed YAML: {problem}") from None
    except RecursionError:
        raise UserError(f"{source}: malformed YAML: nested too deeply") from None
    if root is None:
        raise UserError(f"{source}: empty launch file")
    try:
        data = doc.convert(root, (), yaml.SafeLoader(""))
    except yaml.YAMLError as exc:
        raise UserError(f"{source}: malformed YAML: {exc}") from None
    return data, doc


def apply_overrides(data: dict, doc: _Doc, overrides: list[str]) -> None:
    """Apply ``--set`` overrides in place.

    ``node.param=value`` (also ``node.a.b=value`` for nested params) sets a node parameter;
    a path starting with a run-level key (``duration=5``, ``nodes.planner.rate=5``) sets that
    field (a node's rate replaces its period and vice versa). Values are YAML (``5`` is an
    int, ``[1, 2]`` a list, ``'5'`` a string).
    """
    for expr in overrides:
        lhs, sep, rhs = expr.partition("=")
        parts = tuple(lhs.strip().split("."))
        if not sep or not all(parts):
            raise UserError(f"--set {expr}: expected node.param=value")
        try:
            value = yaml.safe_load(rhs)
        except yaml.YAMLError:
            raise UserError(f"--set {expr}: the value is not valid YAML") from None
        if parts[0] not in RUN_KEYS:
            nodes = data.get("nodes") if isinstance(data, dict) else None
            if not isinstance(nodes, dict) or parts[0] not in nodes:
                known = ", ".join(nodes) if isinstance(nodes, dict) else "none"
                raise UserError(f"--set {expr}: no node named {parts[0]!r} (nodes: {known})")
            if len(parts) < 2:
                raise UserError(f"--set {expr}: expected node.param=value")
            parts = ("nodes", parts[0], "params", *parts[1:])
        target = data
        for i, key in enumerate(parts[:-1]):
            if not isinstance(target, dict):
                raise UserError(f"--set {expr}: {'.'.join(parts[:i])} is not a mapping")
            if target.get(key) is None:
                target[key] = {}
            target = target[key]
        if not isinstance(target, dict):
            raise UserError(f"--set {expr}: {'.'.join(parts[:-1])} is not a mapping")
        target[parts[-1]] = value
        if len(parts) == 3 and parts[0] == "nodes" and parts[2] in ("rate", "period"):
            target.pop("period" if parts[2] == "rate" else "rate", None)   # the override wins
        for i in range(1, len(parts) + 1):
            doc.where.setdefault(parts[:i], f"--set {expr}")
        doc.where[parts] = f"--set {expr}"


def _positive(doc: _Doc, path: Path_, value: Any, allow_zero: bool = False) -> float:
    ok = isinstance(value, int | float) and not isinstance(value, bool) and (
        value >= 0 if allow_zero else value > 0) and value == value and value != float("inf")
    if not ok:
        what = "a number >= 0" if allow_zero else "a positive number"
        raise doc.fail(path, f"must be {what}, got {value!r}")
    return float(value)


def _choice(doc: _Doc, path: Path_, value: Any, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise doc.fail(path, f"must be one of {', '.join(choices)}, got {value!r}")
    return value


def _check_keys(doc: _Doc, path: Path_, mapping: dict, allowed: tuple[str, ...]) -> None:
    for key in mapping:
        if key not in allowed:
            raise doc.fail((*path, key), f"unknown field; valid: {', '.join(allowed)}")


def _type_name(value: Any) -> str:
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string",
            list: "a list", dict: "a mapping"}.get(type(value), type(value).__name__)


def _check_params(doc: _Doc, path: Path_, params: dict, defaults: dict | None) -> dict:
    if defaults is None:
        return dict(params)
    merged = dict(defaults)
    for key, value in params.items():
        if key not in defaults:
            valid = ", ".join(defaults) or "none"
            hint = f" (the node's own {key} is {'.'.join(path[:-1])}.{key})" \
                if key in NODE_KEYS else ""
            raise doc.fail((*path, key), f"unknown parameter; valid: {valid}{hint}")
        default = defaults[key]
        if default is not None and value is not None:
            if isinstance(default, bool) or isinstance(value, bool):
                ok = type(value) is type(default)
            elif isinstance(default, float):
                ok = isinstance(value, int | float)
                value = float(value) if ok else value
            else:
                ok = isinstance(value, type(default))
            if not ok:
                raise doc.fail((*path, key), f"must be {_type_name(default)}, got {value!r}")
        merged[key] = value
    return merged


def _crash_policy(doc: _Doc, path: Path_, value: Any) -> CrashPolicy:
    if value is None:
        return CrashPolicy()
    if isinstance(value, str):
        return CrashPolicy(action=_choice(doc, path, value, CRASH_ACTIONS))
    if not isinstance(value, dict):
        raise doc.fail(path, f"must be restart, stop or a mapping, got {value!r}")
    _check_keys(doc, path, value, CRASH_KEYS)
    action = _choice(doc, (*path, "action"), value.get("action", "restart"), CRASH_ACTIONS)
    restarts = value.get("max_restarts", 3)
    if not isinstance(restarts, int) or isinstance(restarts, bool) or restarts < 0:
        raise doc.fail((*path, "max_restarts"), f"must be an integer >= 0, got {restarts!r}")
    backoff = _positive(doc, (*path, "backoff"), value.get("backoff", 0.5), allow_zero=True)
    return CrashPolicy(action=action, max_restarts=restarts, backoff=backoff)


def _latency(doc: _Doc, path: Path_, value: Any, budget: float) -> float:
    """A node's ``latency``: seconds >= 0, or ``budget`` (the node's budget)."""
    if isinstance(value, str):
        if value not in LATENCY_WORDS:
            raise doc.fail(path, f"must be a number of seconds >= 0 or one of "
                                 f"{', '.join(LATENCY_WORDS)}, got {value!r}")
        return budget
    return _positive(doc, path, value, allow_zero=True)


def _launch_file(doc: _Doc, path: Path_, value: Any) -> Path:
    """A file the launch file names, as an absolute path: relative to the file that gives it
    (a file it extends gives its own values; else the working directory: --set, a string).
    Symlinks are left as they are (the private files among them must not be one)."""
    if not isinstance(value, str) or not value:
        raise doc.fail(path, f"must be a file path, got {value!r}")
    declared = Path(re.sub(r":\d+$", "", doc.where.get(path, doc.source)))   # "<file>:<line>"
    try:
        file = Path(value).expanduser()
    except RuntimeError:
        raise doc.fail(path, f"cannot expand {value!r}: no such user or home directory") \
            from None
    file = ((declared.parent if declared.is_file() else Path.cwd()) / file).absolute()
    if not file.is_file():
        raise doc.fail(path, f"no file {str(file)!r}")
    return file


def _bus(doc: _Doc, value: Any) -> RemoteAccess | None:
    """The ``bus:`` section: TLS/QUIC endpoints for nodes on other hosts, their files."""
    if value is None:
        return None
    if not isinstance(value, dict):
        raise doc.fail(("bus",), "must be a mapping with listen, tls and secret_file")
    _check_keys(doc, ("bus",), value, BUS_KEYS)
    listen = value.get("listen")
    if not isinstance(listen, list) or not listen:
        raise doc.fail(("bus", "listen"), "must be a non-empty list of tls/HOST:PORT or "
                       f"quic/HOST:PORT endpoints, got {listen!r}")
    for i, endpoint in enumerate(listen):
        ok = isinstance(endpoint, str) and ENDPOINT_RE.match(endpoint) and \
            int(endpoint.rsplit(":", 1)[1]) <= 65535
        if not ok:
            raise doc.fail(("bus", "listen", str(i)), "must be tls/HOST:PORT or quic/HOST:PORT "
                           f"(other hosts reach the run only encrypted), got {endpoint!r}")
    tls = value.get("tls")
    if not isinstance(tls, dict):
        raise doc.fail(("bus", "tls"), "must be a mapping with certificate and private_key "
                       f"(and root_ca to ask clients for certificates), got {tls!r}")
    _check_keys(doc, ("bus", "tls"), tls, TLS_KEYS)
    files: dict[str, Path | None] = {}
    for key in TLS_KEYS:
        if tls.get(key) is None and key == "root_ca":
            files[key] = None
            continue
        if key not in tls:
            raise doc.fail(("bus", "tls"), f"needs {key}")
        files[key] = _launch_file(doc, ("bus", "tls", key), tls[key])
    secret = _launch_file(doc, ("bus", "secret_file"), value.get("secret_file"))
    for path, check in ((("bus", "tls", "private_key"),
                         lambda: private_file(files["private_key"], "TLS private key")),
                        (("bus", "secret_file"), lambda: read_secret(secret))):
        try:
            check()
        except UserError as exc:
            raise doc.fail(path, str(exc)) from None
    return RemoteAccess(listen=tuple(listen), secret_file=secret,
                        tls=TlsFiles(files["certificate"], files["private_key"], files["root_ca"]))


def _hosts(doc: _Doc, value: Any) -> tuple[HostSpec, ...]:
    """The ``hosts:`` section: name -> the endpoint of its agent, the secret, the CA."""
    if value is None:
        return ()
    if not isinstance(value, dict) or not value:
        raise doc.fail(("hosts",), "must be a mapping host name -> {endpoint, secret_file}")
    out: list[HostSpec] = []
    for name, raw in value.items():
        path = ("hosts", str(name))
        if not isinstance(name, str) or not NAME_RE.match(name):
            raise doc.fail(path, "a host name is a letter followed by letters, digits or _")
        if not isinstance(raw, dict):
            raise doc.fail(path, f"must be a mapping with endpoint and secret_file, got {raw!r}")
        _check_keys(doc, path, raw, HOST_KEYS)
        endpoint = raw.get("endpoint")
        if not (isinstance(endpoint, str) and HOST_ENDPOINT_RE.match(endpoint)
                and int(endpoint.rsplit(":", 1)[1]) <= 65535):
            raise doc.fail((*path, "endpoint"), "must be tcp/HOST:PORT, tls/HOST:PORT or "
                           f"quic/HOST:PORT (where its `inhand agent` listens), got {endpoint!r}")
        secret = _launch_file(doc, (*path, "secret_file"), raw.get("secret_file"))
        try:
            text = read_secret(secret)
        except UserError as exc:
            raise doc.fail((*path, "secret_file"), str(exc)) from None
        root_ca = None
        if raw.get("root_ca") is not None:
            root_ca = _launch_file(doc, (*path, "root_ca"), raw["root_ca"])
        elif not endpoint.startswith("tcp/"):
            raise doc.fail((*path, "root_ca"), f"{endpoint.split('/')[0]} needs root_ca: the CA "
                           "of the agent's certificate")
        for other in out:
            if read_secret(other.secret_file) != text:
                raise doc.fail((*path, "secret_file"), f"every host of a run presents one "
                               f"secret; host {other.name!r} has another")
            if root_ca and other.root_ca and root_ca.resolve() != other.root_ca.resolve():
                raise doc.fail((*path, "root_ca"), f"every host of a run has one CA; host "
                               f"{other.name!r} has another")
        out.append(HostSpec(name, endpoint, secret, root_ca))
    return tuple(out)


def delayed_topics(nodes: tuple[NodeSpec, ...] | list[NodeSpec]) -> tuple[str, ...]:
    """The bus topics (sorted) published by a node with a latency: their subscribers see
    records only once the supervisor makes them visible (lockstep)."""
    from inhand.runtime.node import is_pattern

    out: set[str] = set()
    for spec in nodes:
        if spec.latency > 0:
            outputs = spec.node_class().topics_for(spec.params).outputs
            out.update(spec.remap.get(t, t) for t in outputs if not is_pattern(t))
    return tuple(sorted(out))


def _remap(doc: _Doc, path: Path_, value: Any, cls: type) -> dict[str, str]:
    """A node's ``remap``: declared topics (not patterns) of ``cls`` -> valid bus topics."""
    from inhand.runtime.bus import TOPIC_CHUNK
    from inhand.runtime.node import is_pattern

    if value is None:
        return {}
    if not isinstance(value, dict):
        raise doc.fail(path, f"must be a mapping declared topic -> bus topic, got {value!r}")
    declared = [t for t in {**cls.inputs, **cls.outputs} if not is_pattern(t)]
    for key, topic in value.items():
        if key not in declared:
            raise doc.fail((*path, key), f"not a declared topic of {cls.__name__}; declared: "
                                         f"{', '.join(declared) or 'none'}")
        if not isinstance(topic, str) or not re.fullmatch(rf"{TOPIC_CHUNK}(/{TOPIC_CHUNK})*",
                                                          topic):
            raise doc.fail((*path, key), f"must be a topic (snake_case words separated by '/'), "
                                         f"got {topic!r}")
    return dict(value)


def _node_spec(doc: _Doc, name: str, raw: Any, hosts: tuple[HostSpec, ...] = ()) -> NodeSpec:
    path = ("nodes", name)
    if not NAME_RE.match(name):
        raise doc.fail(path, "a node name is a letter followed by letters, digits or _")
    if not isinstance(raw, dict):
        raise doc.fail(path, f"must be a mapping with class or driver, got {raw!r}")
    _check_keys(doc, path, raw, NODE_KEYS)
    has = [k for k in ("class", "driver") if k in raw]
    if len(has) != 1:
        raise doc.fail(path, "needs exactly one of class (module:Class) or driver (plugin name)")
    kind = has[0]
    target = raw[kind]
    if not isinstance(target, str) or not target:
        raise doc.fail((*path, kind), f"must be a string, got {target!r}")
    try:
        cls = load_node_class(kind, target)
    except UserError as exc:
        raise doc.fail((*path, kind), str(exc)) from None
    if "rate" in raw and "period" in raw:
        raise doc.fail((*path, "period"), "give rate (Hz) or period (s), not both")
    if "rate" in raw:
        period = 1.0 / _positive(doc, (*path, "rate"), raw["rate"])
    elif "period" in raw:
        period = _positive(doc, (*path, "period"), raw["period"])
    else:
        period = _positive(doc, (*path, "period"), cls.period)
    budget = cls.budget if raw.get("budget") is None else raw["budget"]
    budget = period if budget is None else _positive(doc, (*path, "budget"), budget)
    params = raw.get("params") or {}
    if not isinstance(params, dict):
        raise doc.fail((*path, "params"), f"must be a mapping, got {params!r}")
    params = _check_params(doc, (*path, "params"), params, getattr(cls, "defaults", None))
    warmup = raw.get("warmup", 10)
    if not isinstance(warmup, int) or isinstance(warmup, bool) or warmup < 0:
        raise doc.fail((*path, "warmup"), f"must be an integer >= 0, got {warmup!r}")
    realtime = raw.get("realtime", False)
    if realtime is True:
        realtime = DEFAULT_RT_PRIORITY
    if realtime is False or realtime is None:
        realtime = 0
    if realtime != SPIN and (isinstance(realtime, bool) or not isinstance(realtime, int)
                             or not 0 <= realtime <= 98):
        raise doc.fail((*path, "realtime"), f"must be true, false, 1..98 or spin, got "
                                            f"{realtime!r}")
    return NodeSpec(
        name=name, target=target, kind=kind, period=period, budget=budget, params=params,
        on_overrun=_choice(doc, (*path, "on_overrun"), raw.get("on_overrun", "warn"),
                           OVERRUN_POLICIES),
        on_crash=_crash_policy(doc, (*path, "on_crash"), raw.get("on_crash")),
        role=_choice(doc, (*path, "role"), raw.get("role", getattr(cls, "role", "node")), ROLES),
        warmup=warmup, realtime=realtime,
        remap=_remap(doc, (*path, "remap"), raw.get("remap"), cls),
        latency=_latency(doc, (*path, "latency"), raw.get("latency", 0.0), budget),
        host=_host(doc, (*path, "host"), raw.get("host", ""), hosts),
        **_trigger(doc, path, raw, cls, params, period),
    )


def _trigger(doc: _Doc, path: Path_, raw: dict, cls: type, params: dict, period: float
             ) -> dict[str, Any]:
    """A node's ``trigger`` (a declared input, not a pattern; "" or null: none) and
    ``trigger_timeout`` (0 < s < the period), as NodeSpec fields."""
    from inhand.runtime.node import is_pattern

    topic = raw.get("trigger")
    if topic is None or topic == "":
        if raw.get("trigger_timeout") is not None:
            raise doc.fail((*path, "trigger_timeout"), "needs a trigger")
        return {}
    inputs = [t for t in cls.topics_for(params).inputs if not is_pattern(t)]
    if not isinstance(topic, str) or topic not in inputs:
        raise doc.fail((*path, "trigger"), f"{topic!r} is not an input of {cls.__name__}; "
                                           f"inputs: {', '.join(inputs) or 'none'}")
    timeout = raw.get("trigger_timeout")
    timeout = TRIGGER_TIMEOUT * period if timeout is None else \
        _positive(doc, (*path, "trigger_timeout"), timeout)
    if timeout >= period:
        raise doc.fail((*path, "trigger_timeout"), f"must be less than the period "
                                                   f"({period:g} s), got {timeout!r}")
    return {"trigger": topic, "trigger_timeout": timeout}


def _host(doc: _Doc, path: Path_, value: Any, hosts: tuple[HostSpec, ...]) -> str:
    """A node's ``host``: a name of the ``hosts:`` section ("" = the supervisor's)."""
    names = [h.name for h in hosts]
    if value == "" or value is None:
        return ""
    if not isinstance(value, str) or value not in names:
        raise doc.fail(path, f"unknown host {value!r} for node {path[1]!r} (hosts: "
                       f"{', '.join(names) or 'none: add a hosts: section'})")
    return value


def validate(data: Any, doc: _Doc, default_name: str, text: str = "") -> LaunchSpec:
    """Check the whole document and build a LaunchSpec (imports every node class)."""
    if not isinstance(data, dict):
        raise doc.fail((), "a launch file is a mapping with a nodes: section")
    _check_keys(doc, (), data, RUN_KEYS)
    name = data.get("name", default_name)
    if not isinstance(name, str) or not name:
        raise doc.fail(("name",), f"must be a non-empty string, got {name!r}")
    clock = _choice(doc, ("clock",), data.get("clock", "wall"), CLOCKS)
    duration = data.get("duration")
    duration = None if duration is None else _positive(doc, ("duration",), duration)
    startup = _positive(doc, ("startup_timeout",), data.get("startup_timeout", 60))
    nodes = data.get("nodes")
    if not isinstance(nodes, dict) or not nodes:
        raise doc.fail(("nodes",), "needs at least one node (a mapping name -> node)")
    hosts = _hosts(doc, data.get("hosts"))
    specs = {name_: _node_spec(doc, str(name_), raw, hosts) for name_, raw in nodes.items()}
    remote = [s for s in specs.values() if s.host]
    if clock == "lockstep" and remote:
        # each lockstep tick waits for the records it names, and a record published before the
        # other host's subscription was matched never crosses (the network path has no ring)
        raise doc.fail(("nodes", remote[0].name, "host"),
                       f"node {remote[0].name!r} on host {remote[0].host!r}: the lockstep "
                       "clock runs every node on the supervisor's host; use clock: wall")
    order = data.get("order") or []
    if not isinstance(order, list):
        raise doc.fail(("order",), f"must be a list of node names, got {order!r}")
    for i, item in enumerate(order):
        known = isinstance(item, str) and item in specs
        if not known or item in order[:i]:
            problem = "listed twice" if known else "is not a node of this file"
            raise doc.fail(("order", str(i)), f"{item!r} {problem}")
    ordered = [specs[n] for n in order] + [s for n, s in specs.items() if n not in order]
    delayed = delayed_topics(ordered)
    ordered = [dataclasses.replace(s, delayed=delayed) for s in ordered]
    bus = _bus(doc, data.get("bus"))
    _one_ca(doc, bus, hosts)
    return LaunchSpec(name=name, clock=clock, duration=duration, startup_timeout=startup,
                      nodes=tuple(ordered), source=doc.source, text=text, bus=bus, hosts=hosts)


def _one_ca(doc: _Doc, bus: RemoteAccess | None, hosts: tuple[HostSpec, ...]) -> None:
    """The hub has one TLS CA: the one ``bus.tls.root_ca`` asks clients' certificates of is
    the one it checks agents' certificates against (else it would take the other's clients)."""
    host = next((h for h in hosts if h.root_ca is not None), None)
    if bus is not None and bus.tls.root_ca is not None and host is not None and \
            bus.tls.root_ca.resolve() != host.root_ca.resolve():
        raise doc.fail(("hosts", host.name, "root_ca"), "the run's hub has one CA: "
                       "bus.tls.root_ca is another")


def _is_file(path: Path) -> bool:
    """``path.is_file()``, False for a name the OS refuses (too long, ...)."""
    try:
        return path.is_file()
    except OSError:
        return False


def _extended(data: Any, doc: _Doc, seen: tuple[str, ...]) -> tuple[Any, _Doc, bool]:
    """A file that ``extends`` another (a path relative to it, or an installed name): that
    file's data (itself perhaps extended) with this one's merged over it (mappings key by key:
    a node's params one by one; anything else replaced), and where each value came from; and
    whether it extended anything."""
    if not isinstance(data, dict) or "extends" not in data:
        return data, doc, False
    base_name = data.pop("extends")
    if not isinstance(base_name, str) or not base_name:
        raise doc.fail(("extends",), f"must be a launch file name or path, got {base_name!r}")
    own = Path(doc.source).resolve() if _is_file(Path(doc.source)) else None
    local = (own.parent if own else Path.cwd()) / base_name
    shipped = installed()
    if _is_file(local) and local.resolve() != own:
        path = local
    elif "/" not in base_name and any(n in shipped for n in (base_name, f"{base_name}.yaml")):
        path = shipped.get(base_name) or shipped[f"{base_name}.yaml"]   # a shipped file
    else:
        raise doc.fail(("extends",), f"no launch file {base_name!r} next to it or installed "
                       f"(installed: {', '.join(shipped) or 'none'})")
    key = str(path.resolve())
    if key in seen:
        raise doc.fail(("extends",), f"extends itself ({' -> '.join((*seen, key))})")
    try:
        text = read_text(path)
    except UserError as exc:
        raise doc.fail(("extends",), str(exc)) from None
    base, base_doc, _ = _extended(*parse_yaml(text, str(path)), (*seen, key))
    if not isinstance(base, dict):
        raise base_doc.fail((), "a launch file is a mapping with a nodes: section")
    if "name" not in data:          # a file's name is its own (default: its stem)
        base.pop("name", None)
    overs, belows = data.get("nodes"), base.get("nodes")
    for node, over in (overs.items() if isinstance(overs, dict) else ()):   # the override's
        below = belows.get(node) if isinstance(belows, dict) else None  # way of giving a rate
        if isinstance(over, dict) and isinstance(below, dict):           # or a class wins
            for a, b in (("rate", "period"), ("period", "rate"), ("class", "driver"),
                         ("driver", "class")):
                if a in over:
                    below.pop(b, None)
    base_doc.where.update({p: w for p, w in doc.where.items() if p[:1] != ("extends",)})
    base_doc.source = doc.source
    return merged(base, data), base_doc, True


def load_text(text: str, source: str = "<string>", overrides: list[str] | None = None,
              default_name: str = "run") -> LaunchSpec:
    """Parse, override and validate launch-file text (UserError on any problem). A file that
    ``extends`` another is that file with its own fields merged over it; its ``text`` is the
    merged result."""
    data, doc = parse_yaml(text, source)
    data, doc, extended = _extended(data, doc, (str(Path(source).resolve()),))
    if extended:
        if isinstance(data, dict):
            data.setdefault("name", default_name)   # the merged text keeps the file's name
        text = f"# {source}, merged over the launch file it extends\n" + yaml.safe_dump(
            data, sort_keys=False)
    if overrides:
        apply_overrides(data, doc, overrides)
        text = "".join(f"# --set {o}\n" for o in overrides) + yaml.safe_dump(data, sort_keys=False)
    return validate(data, doc, default_name, text)


def installed() -> dict[str, Path]:
    """The launch files shipped in ``inhand.launch``: file name -> path, sorted by name."""
    from importlib import resources

    folder = resources.files("inhand.launch")
    return {p.name: Path(str(p)) for p in sorted(folder.iterdir(), key=lambda p: p.name)
            if p.name.endswith(".yaml")}


def resolve(file: str | None) -> Path:
    """The launch file to run: a path, an installed name (``sim_rotate_valve``), a task name
    (``rotate_valve``: its simulation, ``sim_<task>.yaml``), or the default."""
    shipped = installed()
    if file is None:
        for name in DEFAULTS:
            if name in shipped:
                return shipped[name]
        raise UserError("no default launch file is installed (looked for "
                        f"{', '.join(DEFAULTS)})")
    path = Path(file)
    if _is_file(path):
        return path
    for name in (file, f"{file}.yaml", f"sim_{file}.yaml"):
        if "/" not in file and name in shipped:
            return shipped[name]
    raise UserError(f"no launch file {file!r} (installed: {', '.join(shipped) or 'none'})")


def read_text(path: str | Path) -> str:
    """The text of a launch file (UTF-8); UserError (one line) if it cannot be read or is not
    UTF-8 text."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise UserError(f"cannot read launch file {str(path)!r}: {exc.strerror}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise UserError(f"{path}: not UTF-8 text (byte 0x{data[exc.start]:02x} at offset "
                        f"{exc.start})") from None


def load(path: str | Path, overrides: list[str] | None = None) -> LaunchSpec:
    """Load the launch file at ``path``; ``overrides`` are ``--set`` expressions."""
    return load_text(read_text(path), str(path), overrides, default_name=Path(path).stem)
