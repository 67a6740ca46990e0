"""Run clocks (``wall``, ``lockstep``), the lockstep tick schedule and the control protocol.

A node never reads the time itself: the node host injects one of these clocks and calls
``step(now)`` with the start of the period, in int64 nanoseconds of the run clock.

- ``wall``: real time (``time.time_ns``, comparable across processes and, with NTP, hosts).
  Nodes run free at their rates and pace themselves on absolute deadlines.
- ``lockstep``: simulated time. Only the supervisor advances it: it ticks the nodes one at a
  time, in a fixed order (:class:`LockstepSchedule`), and waits for each to reply. A tick
  carries the sequence number of every topic published so far, and the ticked node waits
  until its subscribers have seen those records before ``step()``; its reply carries the
  sequence number of each topic it published. So every node sees exactly the same inputs in
  every run (reproducible bit for bit), as fast as the CPU allows.

Under ``wall`` the nodes start stepping together: each waits (heartbeating) for the
supervisor's START, which goes out once every node is ready (a restarted node gets it as
soon as it is ready), so no node measures the start-up of the others as overruns.

Control messages (supervisor -> node, topic ``control/<node>``) and replies (node ->
supervisor, topic ``done/<node>``) are fixed-layout bus records; topic names travel as
fixed-width strings, at most :data:`MAX_TOPICS` per message.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from inhand.core import messages
from inhand.core.errors import UserError

MAX_TOPICS = 64
TOPIC_CHARS = 64

# control kinds: a lockstep tick, the safe stop, the wall-clock start (all nodes are ready)
TICK, SAFE_STOP, START = 1, 2, 3

CONTROL = messages.define("control", [
    ("kind", "u1"), ("now", "<i8"), ("n", "<u4"),
    ("topics", f"S{TOPIC_CHARS}", (MAX_TOPICS,)), ("seqs", "<u8", (MAX_TOPICS,)),
])
DONE = messages.define("done", [
    ("kind", "u1"), ("request", "<u8"), ("now", "<i8"), ("n", "<u4"),
    ("topics", f"S{TOPIC_CHARS}", (MAX_TOPICS,)), ("seqs", "<u8", (MAX_TOPICS,)),
])


def put_seqs(record: np.ndarray, seqs: dict[str, int]) -> None:
    """Write ``{topic: seq}`` into a CONTROL or DONE record (at most MAX_TOPICS entries)."""
    if len(seqs) > MAX_TOPICS:
        raise UserError(f"the lockstep clock handles at most {MAX_TOPICS} topics per run, "
                        f"got {len(seqs)}")
    items = sorted(seqs.items())
    record["n"] = len(items)
    record["topics"][:] = b""
    record["seqs"][:] = 0
    for i, (topic, seq) in enumerate(items):
        if len(topic.encode()) > TOPIC_CHARS:
            raise UserError(f"the lockstep clock handles topic names of at most {TOPIC_CHARS} "
                            f"bytes, got {topic!r}")
        record["topics"][i] = topic.encode()
        record["seqs"][i] = seq


def get_seqs(record: np.ndarray) -> dict[str, int]:
    """The ``{topic: seq}`` mapping of a CONTROL or DONE record."""
    n = int(record["n"])
    return {t.decode(): int(s) for t, s in zip(record["topics"][:n], record["seqs"][:n],
                                                strict=True)}


class Clock:
    """The run clock handed to a node (via its NodeContext)."""

    kind = "abstract"

    def now(self) -> int:
        """Current time of the run clock [ns]."""
        raise NotImplementedError


class WallClock(Clock):
    """Real time. ``sleep_until`` sleeps on an absolute deadline and wakes early on ``wake``."""

    kind = "wall"

    def now(self) -> int:
        return time.time_ns()

    def sleep_until(self, deadline: int, wake: threading.Event | None = None) -> None:
        """Sleep until ``deadline`` [ns] (or until ``wake`` is set)."""
        remaining = (deadline - time.time_ns()) * 1e-9
        if remaining <= 0:
            return
        if wake is None:
            time.sleep(remaining)
        else:
            wake.wait(remaining)


class LockstepClock(Clock):
    """Simulated time: it moves only when the node host applies a tick (:meth:`advance`)."""

    kind = "lockstep"

    def __init__(self, start: int = 0) -> None:
        self._now = int(start)

    def now(self) -> int:
        return self._now

    def advance(self, now: int) -> None:
        if now < self._now:
            raise ValueError(f"lockstep time cannot go back ({now} < {self._now})")
        self._now = int(now)


def make_clock(kind: str) -> Clock:
    """The clock named in a launch file: ``wall`` or ``lockstep``."""
    return {"wall": WallClock, "lockstep": LockstepClock}[kind]()


class LockstepSchedule:
    """Which node to tick next under the lockstep clock (a plain object, no processes).

    Node ``i`` with period ``P_i`` [s] is due at ``round(k P_i 1e9)`` ns (k = 0, 1, ...: no
    drift, and harmonic rates meet exactly, e.g. tick 2 at 60 Hz and tick 1 at 30 Hz). The next
    tick is the earliest due time; among nodes due at the same time, the order given (the
    launch file's ``order``) decides.
    """

    def __init__(self, periods: list[tuple[str, float]]) -> None:
        self.order = [name for name, _ in periods]
        self.period = dict(periods)
        self.k = dict.fromkeys(self.order, 0)

    def due(self, name: str) -> int:
        return round(self.k[name] * self.period[name] * 1e9)

    def peek(self) -> tuple[int, str]:
        """(time [ns], node) of the next tick, without consuming it."""
        return min((self.due(n), i, n) for i, n in enumerate(self.order))[::2]

    def pop(self) -> tuple[int, str]:
        """(time [ns], node) of the next tick; advances that node to its next period."""
        t, name = self.peek()
        self.k[name] += 1
        return t, name
