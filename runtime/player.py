"""Log playback: select recorded streams, publish them with their timing, compare two logs.

:func:`play` republishes streams with the original spacing (any publish callback);
:class:`PlayerNode` publishes recorded topics at their recorded times under the run clock (the
input side of a re-simulation); :func:`compare_logs` pairs the records of two logs topic by
topic and reports the largest difference per field.
"""

from __future__ import annotations

import fnmatch
import threading
import time
from collections.abc import Callable
from typing import ClassVar

import numpy as np

from inhand.core.errors import UserError
from inhand.core.messages import MessageType
from inhand.runtime.logread import LogReader, iter_merged, open_log
from inhand.runtime.node import Node, NodeContext

INTERNAL = ("control/*", "done/*")  # lockstep handshakes of the supervisor: never replayed
NOT_COMPARED = ("status/*", "events", *INTERNAL)

Stream = tuple[np.ndarray, np.ndarray]  # log times (n,) int64, records (n,)
Sequence_ = list[str] | tuple[str, ...]


def matches(topic: str, patterns: Sequence_) -> bool:
    return any(fnmatch.fnmatchcase(topic, p) for p in patterns)


def bus_topics(reader: LogReader) -> dict[str, MessageType]:
    """Decodable bus topics of a log (no Foxglove views, no lockstep handshakes)."""
    out: dict[str, MessageType] = {}
    for topic, chans in reader.topics().items():
        mtype = chans[0].mtype
        if chans[0].view_of is None and mtype is not None and not matches(topic, INTERNAL):
            out[topic] = mtype
    return out


def select(reader: LogReader, patterns: Sequence_, start: float = 0.0,
           end: float | None = None) -> tuple[dict[str, Stream], dict[str, MessageType], int]:
    """Decoded streams of the chosen topics within [start, end] s of the log's first record;
    also their types and that first time [ns]."""
    if start < 0 or (end is not None and end <= start):
        raise UserError(f"--start/--end: need 0 <= start < end, got {start} and {end}")
    types = bus_topics(reader)
    if patterns:
        unknown = [p for p in patterns if not any(fnmatch.fnmatchcase(t, p) for t in types)]
        if unknown:
            raise UserError(f"no topic {', '.join(map(repr, unknown))} in {reader.path} "
                            f"(playable: {', '.join(sorted(types)) or 'none'})")
        types = {t: m for t, m in types.items() if matches(t, patterns)}
    if not types:
        raise UserError(f"{reader.path}: no playable topic (none with an inhand schema)")
    first = reader.time_range()
    t_first = first[0] if first else 0
    lo = t_first + round(start * 1e9)
    hi = None if end is None else t_first + round(end * 1e9)
    streams: dict[str, Stream] = {}
    for topic in types:
        times, recs, _ = reader.decode(topic)
        keep = (times >= lo) & (times <= hi if hi is not None else True)
        streams[topic] = (times[keep], recs[keep])
    return streams, types, lo


def play(streams: dict[str, Stream], publish: Callable[[str, np.ndarray, int], None],
         t_start: int, rate: float = 1.0, loop: bool = False,
         stop: threading.Event | None = None, restamp: bool = False,
         clock: Callable[[], float] = time.monotonic,
         sleep: Callable[[float], None] = time.sleep) -> int:
    """Publish every record at ``(log_time - t_start) / rate`` s after the start (wall time);
    ``publish(topic, record, stamp)``. Returns the number of records published."""
    if rate < 0:
        raise UserError(f"--rate must be >= 0, got {rate}")
    stop = stop or threading.Event()
    count = 0
    while not stop.is_set():
        began, wall0 = clock(), time.time_ns()
        for topic, log_time, rec in iter_merged(streams):
            if stop.is_set():
                break
            due = (log_time - t_start) * 1e-9 / rate if rate > 0 else 0.0
            wait = due - (clock() - began)
            if wait > 0:
                sleep(wait)
            stamp = wall0 + round((log_time - t_start) / (rate or 1.0)) if restamp \
                else int(rec["header"]["stamp"])
            publish(topic, rec, stamp)
            count += 1
        if not loop:
            break
    return count


# --- comparison ----------------------------------------------------------------------------

def _field_errors(a: np.ndarray, b: np.ndarray, ignore: Sequence_ = ()) -> dict[str, float]:
    """Max |a - b| per leaf field (header and ``ignore`` excluded); NaN vs NaN counts as
    equal, NaN vs a number as inf; non-float fields: 0 if equal else inf."""
    out: dict[str, float] = {}
    for name in a.dtype.names:
        if name == "header" or name in ignore:
            continue
        x, y = a[name], b[name]
        if x.dtype.names is not None:
            for sub, err in _field_errors(x, y).items():
                out[f"{name}.{sub}"] = err
            continue
        if x.dtype.kind == "f" or (x.dtype.subdtype and x.dtype.base.kind == "f"):
            xf, yf = np.asarray(x, float), np.asarray(y, float)
            both_nan = np.isnan(xf) & np.isnan(yf)
            same = (xf == yf) | both_nan
            with np.errstate(invalid="ignore"):
                diff = np.where(same, 0.0, np.abs(xf - yf))
            diff = np.where(np.isnan(diff), np.inf, diff)
            out[name] = float(diff.max()) if diff.size else 0.0
        else:
            out[name] = 0.0 if np.array_equal(x, y) else float("inf")
    return out


def compare(a: Stream, b: Stream, tolerance_ns: int = 0, offset_ns: int = 0,
            ignore: Sequence_ = ()) -> dict:
    """Pair each record of ``b`` with the record of ``a`` nearest in time (``a`` times minus
    ``offset_ns``), within ``tolerance_ns``; report counts, max error per field and whether
    all paired records are bit-identical (header and the ``ignore`` fields excluded)."""
    ta, ra = a[0] - offset_ns, a[1]
    tb, rb = b
    result = {"count_a": len(ta), "count_b": len(tb), "paired": 0, "identical": False,
              "max_error": 0.0, "fields": {}}
    if not len(ta) or not len(tb):
        return result
    j = np.clip(np.searchsorted(ta, tb), 1, len(ta) - 1) if len(ta) > 1 else np.zeros(len(tb), int)
    if len(ta) > 1:
        j = np.where(np.abs(ta[j - 1] - tb) <= np.abs(ta[j] - tb), j - 1, j)
    ok = np.abs(ta[j] - tb) <= tolerance_ns
    pa, pb = ra[j[ok]], rb[ok]
    result["paired"] = int(ok.sum())
    if not result["paired"]:
        return result
    fields = _field_errors(pa, pb, ignore)
    result["fields"] = fields
    result["max_error"] = max(fields.values(), default=0.0)
    body = [n for n in pa.dtype.names if n != "header" and n not in ignore]
    result["identical"] = all(pa[n].tobytes() == pb[n].tobytes() for n in body)
    return result


def compare_logs(original: LogReader, rerun: LogReader, exclude: Sequence_ = (),
                 offset_ns: int = 0, exact: bool = True,
                 ignore: Sequence_ = ()) -> dict[str, dict]:
    """Per topic present in both logs (minus ``exclude`` and heartbeats/events): compare()."""
    a_types, b_types = bus_topics(original), bus_topics(rerun)
    out: dict[str, dict] = {}
    for topic in sorted(set(a_types) & set(b_types)):
        if matches(topic, (*NOT_COMPARED, *exclude)) or a_types[topic] != b_types[topic]:
            continue
        a, b = original.decode(topic)[:2], rerun.decode(topic)[:2]
        tolerance = 0
        if not exact and len(b[0]) > 1:
            tolerance = int(np.median(np.diff(b[0])) // 2)
        out[topic] = compare(a, b, tolerance, offset_ns, ignore)
    return out


class PlayerNode(Node):
    """Publishes recorded topics of a log at their recorded times under the run clock.

    Params: ``log`` (path), ``topics`` (list), ``offset`` (ns subtracted from log times so
    that they fall on the run clock). Each step publishes every record whose shifted time is
    before ``now + period / 2``, stamped with that shifted time: the player ticks at the
    recorded rate, and the half-period window absorbs the nanosecond rounding between its
    tick times and the recorded ones (so a record never arrives one tick late).
    """

    period = 1 / 60
    defaults: ClassVar[dict] = {"log": "", "topics": [], "offset": 0}
    outputs: ClassVar[dict[str, str]] = {"*": "*"}  # the log's topics, with their types

    def __init__(self, ctx: NodeContext) -> None:
        super().__init__(ctx)
        reader = open_log(ctx.params["log"])
        streams, types, _ = select(reader, list(ctx.params["topics"]))
        offset = int(ctx.params["offset"])
        self.items = list(iter_merged({t: (s[0] - offset, s[1]) for t, s in streams.items()}))
        self.pubs = {t: ctx.bus.publisher(t, types[t]) for t in streams}
        self.next = 0

    def step(self, now: int) -> None:
        horizon = now + round(self.period * 1e9) // 2
        while self.next < len(self.items) and self.items[self.next][1] < horizon:
            topic, t, rec = self.items[self.next]
            self.pubs[topic].publish(rec, stamp=t)
            self.next += 1
