"""The Node base class and its run loop (deadline pacing, timing figures, heartbeat).

A node declares its period and budget (class attributes; the launch file overrides them) and
implements ``step(now)``. The node host (:mod:`inhand.runtime.host`) builds it with a
:class:`NodeContext` and runs a :class:`NodeRunner`:

- ``wall`` clock: (after the supervisor's START, when hosted) absolute deadlines
  ``t_k = t_0 + k P`` (``t_0`` a multiple of P), never
  ``sleep(P)``; lateness = start of step - t_k; exec time = duration of step(). A tick
  overruns when exec > budget or when it ends after the next period has started. After a
  late tick the loop does not catch up in a burst: by default it runs the newest period whose
  start has passed (late, once) and counts the periods in between as skipped; with the
  ``skip`` policy it never runs a late period and resumes at the next future one. The first
  ``warmup`` ticks are timed but not counted as overruns.
  A node with a ``trigger`` (an input topic, declared in the launch file) steps on that
  input's arrival: at the due tick t_k it waits for a record of the trigger that arrives after
  the loop woke for t_k, and steps as soon as one does (``step(t_k)`` all the same), so a
  30 Hz node triggered by a 60 Hz sensor steps on every second sample, right when it arrives.
  The period stays the deadline: when none arrives within ``trigger_timeout`` (< P) the node
  steps at t_k + trigger_timeout and counts it (``untriggered``). A triggered step's lateness
  is measured from its release (the trigger's arrival as the loop saw it, the time-out for an
  untriggered step), not from t_k, and so is its deadline: it overruns when exec > budget or
  when it ends more than a period after its release (it would miss its next trigger). Late
  periods are skipped as above, except that the ``skip`` policy skips only the periods such
  an overrun lost (a period whose tick passed during the step still waits for its trigger).
- ``lockstep`` clock: the loop waits for the supervisor's ticks (see :mod:`inhand.runtime.clock`);
  no overruns are counted (time is simulated), exec times still are. A subscriber of a topic
  whose producer has a ``latency`` (:class:`DelayedSubscriber`) shows only the records the
  tick made visible. A ``trigger`` is ignored: a tick already sees every record published
  before it (by the nodes due at its time earlier in the launch file's ``order`` too), so the
  run stays bit-reproducible.

A node class declares the topics it reads and publishes (``inputs`` / ``outputs``, see
:class:`Node`); its :class:`NodeBus` refuses any other topic and applies the launch file's
``remap``. ``inhand graph`` checks a launch file's wiring from these declarations.

Every node publishes a heartbeat on ``status/<node>`` (``messages.status()``) about 4 times a
second of its clock, with its timing figures, counts from ``self.count()``, the NaN/Inf
counts of its publishers and the bus input its process dropped as malformed or foreign
(``bus_rejected``, :attr:`inhand.runtime.bus.Bus.rejected`), and stops cleanly on
SIGTERM/SIGINT (the host sets ``stop``).
A ``safe_stop`` request calls ``Node.safe_stop()`` once; the node then stops stepping (it
holds) and keeps heartbeating until it is stopped.
"""

from __future__ import annotations

import collections
import logging
import os
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from fnmatch import fnmatchcase
from typing import Any, ClassVar

import numpy as np

from inhand.core import messages
from inhand.core.errors import UserError
from inhand.runtime.clock import CONTROL, DONE, SAFE_STOP, START, TICK, Clock, get_seqs, put_seqs

# heartbeat states
STARTING, RUNNING, HOLDING, STOPPED = 0, 1, 2, 3
STATE_NAMES = {STARTING: "starting", RUNNING: "running", HOLDING: "holding", STOPPED: "stopped"}

IN_FLIGHT = 4096               # records of a delayed topic a subscriber holds back at most
HEARTBEAT_PERIOD = 0.25        # s of the node's clock
SEQ_TIMEOUT = 10.0             # s a lockstep tick waits for the records it requires


def is_pattern(topic: str) -> bool:
    """Whether a declared topic is an fnmatch pattern (``status/*``, ``*``)."""
    return any(c in topic for c in "*?[")


def declares(declared: Mapping[str, str], topic: str) -> bool:
    """Whether ``topic`` is one of the ``declared`` topics or matches one of their patterns."""
    return any(fnmatchcase(topic, key) for key in declared)


@dataclass(frozen=True)
class Declared:
    """The topics a node reads (``inputs``) and publishes (``outputs``): topic or fnmatch
    pattern -> message type spec; ``optional``: the inputs it runs without (degraded)."""

    inputs: dict[str, str] = field(default_factory=dict)
    outputs: dict[str, str] = field(default_factory=dict)
    optional: frozenset[str] = frozenset()


@dataclass
class NodeContext:
    """What the node host hands every node."""

    name: str
    run_id: str
    params: dict
    bus: Any                    # a NodeBus (the run's Bus, publishers stamped by the run clock)
    clock: Clock
    log: logging.Logger
    period: float = 0.1         # s, from the launch file (or the class default)
    budget: float | None = None


class Node:
    """Base class of every node: declare publishers/subscribers in ``__init__``, work in ``step``.

    Class attributes a subclass may set:
      ``period`` [s] and ``budget`` [s] (defaults; the launch file's rate/period/budget win),
      ``role`` ("node"; "actuator": gets ``safe_stop()`` when the run stops; "recorder":
      stopped last, after the stop event),
      ``defaults`` (a dict of parameter defaults: when set, the launch file may only give these
      parameters, with the same types, and ``ctx.params`` holds all of them),
      ``inputs`` / ``outputs``: the topics it subscribes / publishes (constants of
      :mod:`inhand.core.topics`, or fnmatch patterns such as ``"status/*"`` for topics named
      at run time) -> message type spec: the name of a constructor of
      :mod:`inhand.core.messages` with its size parameters (``"plan(nq, nq_a, n_fingertips,
      horizon)"``), or the dotted path of one defined elsewhere; ``ctx.bus`` refuses any other
      topic. ``optional``: the inputs the node runs without (degraded); ``inhand graph``
      does not require a producer for them.

    A class whose topics depend on its parameters declares all of them and narrows them to
    those it uses in :meth:`topics_for`.
    """

    period: float = 0.1
    budget: float | None = None
    role: ClassVar[str] = "node"
    defaults: ClassVar[dict | None] = None
    inputs: ClassVar[dict[str, str]] = {}
    outputs: ClassVar[dict[str, str]] = {}
    optional: ClassVar[frozenset[str]] = frozenset()

    @classmethod
    def topics_for(cls, params: Mapping[str, Any]) -> Declared:
        """The declared topics a node built with ``params`` uses (default: all of them)."""
        return Declared(dict(cls.inputs), dict(cls.outputs), frozenset(cls.optional))

    def __init__(self, ctx: NodeContext) -> None:
        self.ctx = ctx
        self.period = ctx.period
        self.budget = ctx.period if ctx.budget is None else ctx.budget
        self.counters: Counter[str] = Counter()

    @property
    def log(self) -> logging.Logger:
        return self.ctx.log

    def step(self, now: int) -> None:
        """One tick; ``now`` = run-clock time [ns] at the START of this period."""
        raise NotImplementedError

    def safe_stop(self) -> None:
        """The supervisor's safe stop: actuators hold their position. Default: nothing."""

    def close(self) -> None:
        """Release resources (the bus is closed by the host)."""

    def save_state(self) -> dict:
        return {}

    def restore_state(self, state: dict) -> None:
        """Restore what :meth:`save_state` returned (replay)."""

    def count(self, kind: str = "rejected", n: int = 1) -> None:
        """Count a rejected/degraded event (heartbeat: ``nonfinite`` or else ``rejected``)."""
        self.counters[kind] += n


class StampedPublisher:
    """A bus Publisher whose default stamp is the run clock (so lockstep stamps are sim time)."""

    def __init__(self, pub: Any, clock: Clock) -> None:
        self._pub = pub
        self._clock = clock

    def publish(self, record: np.ndarray | None = None, stamp: int | None = None) -> int:
        return self._pub.publish(record, self._clock.now() if stamp is None else stamp)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._pub, name)


class NodeBus:
    """The Bus as node ``name`` sees it: only its ``declared`` topics, renamed by ``remap``
    (declared topic -> bus topic), publishers stamped by the run clock. Records the topics the
    node publishes and reads, by bus topic (the lockstep seq bookkeeping uses those)."""

    def __init__(self, bus: Any, clock: Clock, name: str, declared: Declared,
                 remap: Mapping[str, str] | None = None, delayed: Iterable[str] = ()) -> None:
        self.raw = bus
        self._clock = clock
        self.name, self.declared, self.remap = name, declared, dict(remap or {})
        # lockstep: bus topics whose producer has a latency (see DelayedSubscriber)
        self.delayed = frozenset(delayed) if clock.kind == "lockstep" else frozenset()
        self.publishers: dict[str, StampedPublisher] = {}
        self.subscribers: dict[str, list[Any]] = {}

    def bus_topic(self, topic: str, kind: str) -> str:
        """The bus topic of the node's ``kind`` ("input" | "output") ``topic``; UserError when
        the node does not declare it."""
        if not declares(self._declared(kind), topic):
            raise self._undeclared(kind, topic)
        return self.remap.get(topic, topic)

    def _declared(self, kind: str) -> dict[str, str]:
        return self.declared.inputs if kind == "input" else self.declared.outputs

    def _undeclared(self, kind: str, topic: str) -> UserError:
        return UserError(f"node {self.name!r} does not declare {kind} {topic!r} "
                         f"(declared: {', '.join(self._declared(kind)) or 'none'})")

    def publisher(self, topic: str, mtype: messages.MessageType) -> StampedPublisher:
        topic = self.bus_topic(topic, "output")
        pub = StampedPublisher(self.raw.publisher(topic, mtype), self._clock)
        self.publishers[topic] = pub
        return pub

    def subscriber(self, topic: str, mtype: messages.MessageType, queue: int = 0) -> Any:
        topic = self.bus_topic(topic, "input")
        if topic in self.delayed:
            sub = DelayedSubscriber(self.raw.subscriber(topic, mtype, queue=IN_FLIGHT), queue)
        else:
            sub = self.raw.subscriber(topic, mtype, queue=queue)
        self.subscribers.setdefault(topic, []).append(sub)
        return sub

    def subscribe_all(self, callback: Callable[[str, messages.MessageType, np.ndarray], None]
                      ) -> Any:
        """The raw bus's ``subscribe_all`` for a node that declares the input ``"*"``."""
        if "*" not in self.declared.inputs:
            raise self._undeclared("input", "*")
        return self.raw.subscribe_all(callback)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.raw, name)


class DelayedSubscriber:
    """Lockstep: a subscriber of a topic whose producer has a latency. It shows the node only
    the records the supervisor's tick made visible (:meth:`show_until` their seq); the newer
    ones, already delivered by the bus, wait in ``in_flight`` until a later tick. Same
    ``latest`` / ``take`` / ``wait_for_seq`` API as a bus subscriber (copies, not views)."""

    def __init__(self, sub: Any, queue: int = 0) -> None:
        self.sub, self.queue = sub, queue
        self.in_flight: collections.deque[np.ndarray] = collections.deque()
        self._latest: np.ndarray | None = None
        self._shown: collections.deque[np.ndarray] = collections.deque(maxlen=max(queue, 1))
        self._taken: np.ndarray | None = None

    def show_until(self, seq: int) -> None:
        """Make the records up to ``seq`` visible (the tick's seq of this topic)."""
        self.in_flight.extend(self.sub.take())
        while self.in_flight and int(self.in_flight[0]["header"]["seq"]) <= seq:
            self._latest = self.in_flight.popleft()
            self._shown.append(self._latest)

    def latest(self) -> np.ndarray | None:
        return self._latest

    def take(self) -> list[np.ndarray]:
        """Queued: the visible records since the last take(), oldest first; else [the newest
        visible record] if it is new."""
        if self.queue:
            out = list(self._shown)
            self._shown.clear()
            return out
        if self._latest is None or self._latest is self._taken:
            return []
        self._taken = self._latest
        return [self._latest]

    def __getattr__(self, name: str) -> Any:    # wait_for_seq, wait, close, topic, mtype ...
        return getattr(self.sub, name)


class TickStats:
    """Rolling timing figures of the last ``window`` ticks (plain object)."""

    def __init__(self, window: int = 256) -> None:
        self.window = window
        self.exec = np.zeros(window)
        self.late = np.zeros(window)
        self.start = np.zeros(window, dtype=np.int64)
        self.n = 0

    def add(self, start: int, late: float, exec_s: float) -> None:
        """start [ns of the run clock], late [s], exec_s [s]."""
        i = self.n % self.window
        self.start[i], self.late[i], self.exec[i] = start, late, exec_s
        self.n += 1

    def summary(self) -> dict[str, float]:
        """exec_p50/p99, late_p50/p99 [s] and rate [Hz] over the window (zeros before a tick)."""
        m = min(self.n, self.window)
        if m == 0:
            return dict.fromkeys(("exec_p50", "exec_p99", "late_p50", "late_p99", "rate"), 0.0)
        ex, la = np.percentile(self.exec[:m], [50, 99]), np.percentile(self.late[:m], [50, 99])
        starts = self.start[:m]
        span = (int(starts.max()) - int(starts.min())) * 1e-9
        rate = (m - 1) / span if m > 1 and span > 0 else 0.0
        return {"exec_p50": ex[0], "exec_p99": ex[1], "late_p50": la[0], "late_p99": la[1],
                "rate": rate}


@dataclass
class LoopConfig:
    period: float
    budget: float
    skip: bool = False          # on_overrun == "skip": never run a period whose start passed
    warmup: int = 10
    heartbeat: float = HEARTBEAT_PERIOD
    seq_timeout: float = SEQ_TIMEOUT
    wait_start: bool = False    # wall clock: step only after the supervisor's START
    trigger: str = ""           # wall clock: the bus topic whose arrival releases a step
    trigger_timeout: float = 0.0    # s after the due tick at which a step goes without it


@dataclass
class _Counts:
    ticks: int = 0
    overruns: int = 0
    skipped: int = 0
    untriggered: int = 0        # steps released by the trigger's time-out


class NodeRunner:
    """Runs one node under its clock until ``stop`` is set (or ``alive()`` turns False)."""

    def __init__(self, node: Node, ctx: NodeContext, config: LoopConfig,
                 stop: threading.Event, alive: Callable[[], bool] = lambda: True) -> None:
        self.node, self.ctx, self.config = node, ctx, config
        self.stop, self.alive = stop, alive
        self.node_bus: NodeBus | None = ctx.bus if isinstance(ctx.bus, NodeBus) else None
        raw = self.raw_bus = ctx.bus.raw if self.node_bus is not None else ctx.bus
        self.status_pub = raw.publisher(f"status/{ctx.name}", messages.status())
        self.control = raw.subscriber(f"control/{ctx.name}", CONTROL)
        self.done_pub = raw.publisher(f"done/{ctx.name}", DONE)
        self.stats = TickStats()
        self.counts = _Counts()
        self.state = STARTING
        self._last_request = 0
        self._next_hb = 0               # wall clock: when the next heartbeat is due [ns]

    # --- helpers -----------------------------------------------------------------------------
    def stopping(self) -> bool:
        return self.stop.is_set() or not self.alive()

    def heartbeat(self) -> None:
        rec = self.status_pub.loan()
        rec["node"] = self.ctx.name.encode()[:32]
        rec["pid"] = os.getpid()
        rec["ticks"] = self.counts.ticks
        rec["period"] = self.config.period
        rec["budget"] = self.config.budget
        for key, value in self.stats.summary().items():
            rec[key] = value
        rec["overruns"] = self.counts.overruns
        rec["skipped"] = self.counts.skipped
        rec["untriggered"] = self.counts.untriggered
        pubs = self.node_bus.publishers.values() if self.node_bus is not None else ()
        counters = self.node.counters
        rec["nonfinite"] = sum(int(p.nonfinite) for p in pubs) + counters.get("nonfinite", 0)
        rec["rejected"] = sum(v for k, v in counters.items() if k != "nonfinite")
        # hostile bus input: bad descriptors, records, headers, and forged segments
        rec["bus_rejected"] = self.raw_bus.rejected
        rec["state"] = self.state
        self.status_pub.publish(stamp=self.ctx.clock.now())

    def published_seqs(self) -> dict[str, int]:
        pubs = self.node_bus.publishers if self.node_bus is not None else {}
        return {topic: int(p.seq) for topic, p in pubs.items()}

    def reply(self, kind: int, request: int, now: int) -> None:
        rec = DONE.zeros()
        rec["kind"], rec["request"], rec["now"] = kind, request, now
        put_seqs(rec, self.published_seqs())
        self.done_pub.publish(rec, stamp=now)

    def next_request(self) -> np.ndarray | None:
        """The newest control record if it is one we have not handled yet."""
        rec = self.control.latest()
        if rec is None or int(rec["header"]["seq"]) == self._last_request:
            return None
        self._last_request = int(rec["header"]["seq"])
        return rec

    def do_safe_stop(self, rec: np.ndarray) -> None:
        if self.state != HOLDING:
            self.ctx.log.debug("safe stop")
            self.node.safe_stop()
            self.state = HOLDING
        self.reply(SAFE_STOP, int(rec["header"]["seq"]), self.ctx.clock.now())
        self.heartbeat()

    def timed_step(self, period_start: int, release: int | None = None) -> tuple[int, int]:
        """Run step(period_start); returns (end [ns of the run clock], exec time [ns]).
        Lateness counts from ``release`` (default: the period's start)."""
        clock = self.ctx.clock
        start = clock.now()
        t = time.perf_counter_ns()
        self.node.step(period_start)
        exec_ns = time.perf_counter_ns() - t
        late = start - (period_start if release is None else release)
        self.stats.add(start, late * 1e-9, exec_ns * 1e-9)
        self.counts.ticks += 1
        return clock.now(), exec_ns

    # --- loops -------------------------------------------------------------------------------
    def run(self) -> None:
        try:
            if self.ctx.clock.kind == "lockstep":
                self._run_lockstep()
            else:
                self._run_wall()
        finally:
            self.state = STOPPED
            self.heartbeat()

    def _run_wall(self) -> None:
        clock, cfg = self.ctx.clock, self.config
        P = max(1, round(cfg.period * 1e9))
        budget_ns = cfg.budget * 1e9
        hb_ns = round(cfg.heartbeat * 1e9)
        trigger = self._trigger()
        timeout_ns = round(cfg.trigger_timeout * 1e9)
        now = clock.now()
        self.state = RUNNING
        self.heartbeat()                  # "ready"
        self._next_hb = now + hb_ns
        started = not cfg.wait_start
        deadline = -(-now // P) * P      # the next multiple of the period
        while True:
            while True:                   # wait for the deadline, heartbeating meanwhile
                rec = self.next_request()
                if rec is not None and int(rec["kind"]) == SAFE_STOP:
                    self.do_safe_stop(rec)
                elif rec is not None and int(rec["kind"]) == START and not started:
                    started = True
                    deadline = -(-clock.now() // P) * P
                now = self._beat()
                if self.stopping() or now >= deadline:
                    break
                clock.sleep_until(min(deadline, self._next_hb), self.stop)
            if self.stopping():
                return
            if self.state == HOLDING or not started:
                deadline += P
                continue
            release = None if trigger is None else self._await(trigger, deadline + timeout_ns)
            if self.stopping():
                return
            if self.state == HOLDING:
                deadline += P
                continue
            end, exec_ns = self.timed_step(deadline, release)
            passed = (end - deadline) // P          # later period starts already past
            # a triggered step's deadline is a period after its release (its next trigger)
            late = passed if release is None else (end - release) // P
            if self.counts.ticks > cfg.warmup and (exec_ns > budget_ns or late >= 1):
                self.counts.overruns += 1
            # skip: resume after the periods the overrun lost (a triggered period whose tick
            # passed during the step is not lost: its trigger is still to come)
            advance = late + 1 if cfg.skip else max(1, passed)
            self.counts.skipped += advance - 1
            deadline += advance * P

    def _beat(self) -> int:
        """Heartbeat if one is due (by the run clock, simulated under lockstep); returns the
        clock's time [ns]."""
        now = self.ctx.clock.now()
        if now >= self._next_hb:
            self.heartbeat()
            self._next_hb = now + round(self.config.heartbeat * 1e9)
        return now

    def _trigger(self) -> Any:
        """The node's subscriber of its trigger (wall clock), None without one; UserError when
        the node has no subscriber of that topic."""
        topic = self.config.trigger
        if not topic:
            return None
        subs = self.node_bus.subscribers.get(topic) if self.node_bus is not None else None
        if not subs:
            known = ", ".join(self.node_bus.subscribers) if self.node_bus is not None else ""
            raise UserError(f"node {self.ctx.name!r}: its trigger {topic!r} is not a topic it "
                            f"subscribes to (it subscribes to: {known or 'none'})")
        return subs[0]

    def _await(self, trigger: Any, until: int) -> int:
        """At a due tick: wait for a record of ``trigger`` that arrives from now on, or until
        ``until`` [ns] (counted as untriggered), serving safe stops and heartbeats meanwhile.
        Returns the step's release [ns]: when the loop saw the arrival, else ``until``."""
        clock = self.ctx.clock
        mark = trigger.arrivals()
        while True:
            rec = self.next_request()
            if rec is not None and int(rec["kind"]) == SAFE_STOP:
                self.do_safe_stop(rec)
            now = self._beat()
            if self.stopping() or self.state == HOLDING:
                return now
            if now >= until:
                self.counts.untriggered += 1
                return until
            if trigger.wait_arrival(mark, (min(until, self._next_hb) - now) * 1e-9):
                return clock.now()

    def _run_lockstep(self) -> None:
        clock = self.ctx.clock
        subs = self.node_bus.subscribers if self.node_bus is not None else {}
        self.state = RUNNING
        self.heartbeat()                  # "ready": the supervisor waits for it before ticking
        self._next_hb = clock.now() + round(self.config.heartbeat * 1e9)
        while not self.stopping():
            rec = self.next_request()
            if rec is None:
                self.control.wait(0.1)
                continue
            request = int(rec["header"]["seq"])
            if int(rec["kind"]) == SAFE_STOP:
                self.do_safe_stop(rec)
                continue
            for topic, seq in get_seqs(rec).items():
                for sub in subs.get(topic, ()):
                    if not sub.wait_for_seq(seq, self.config.seq_timeout):
                        raise RuntimeError(f"lockstep: record {seq} of {topic!r} did not arrive "
                                           f"within {self.config.seq_timeout} s")
                    if isinstance(sub, DelayedSubscriber):
                        sub.show_until(seq)
            now = int(rec["now"])
            clock.advance(now)
            if self.state != HOLDING:
                self.timed_step(now)
            self._beat()
            self.reply(TICK, request, now)
