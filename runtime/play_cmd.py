"""``inhand play LOG``: republish a log on the bus with its original timing, or re-simulate it.

Playback: every bus topic of the log (``--topics`` to choose, fnmatch patterns; the lockstep
control topics ``control/*`` and ``done/*`` never) is published on the run ``--run-id`` with
the original spacing of the log times divided by ``--rate`` (0 = as fast as possible), from
``--start`` to ``--end`` seconds after the log's first record, ``--loop`` until Ctrl-C.
Records are published unchanged (original stamps) unless ``--restamp`` shifts the stamps to
the wall clock of the playback. Join a running run with ``--connect ENDPOINT``, or let
viewers/nodes connect to ``--listen ENDPOINT``.

Re-simulation (``--resim``): the log's attached launch file (or ``--launch FILE``) is run
again under the lockstep clock with only the nodes to test (``--nodes``; default: the nodes
whose class lives in ``inhand.planners`` or ``inhand.controllers``), a :class:`PlayerNode`
that publishes the recorded input topics (``--inputs``) at their recorded times, and a
recorder writing ``--out``. Then every topic both logs hold (outputs of the re-run nodes;
inputs, heartbeats and events excluded) is compared record by record (:func:`compare`):
identical for a log recorded under lockstep; for a wall-clock log, records are paired by
nearest time and the report gives the max error per topic and field. Fields that measure
wall time (``--ignore``, default ``plan.solve_time``) are not compared.
"""

from __future__ import annotations

import argparse
import dataclasses
import fnmatch
import json
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import ClassVar

import numpy as np

from inhand.runtime.errors import UserError
from inhand.runtime.logread import LogReader, iter_merged, open_log
from inhand.runtime.messages import MessageType
from inhand.runtime.node import Node, NodeContext

INTERNAL = ("control/*", "done/*")  # lockstep handshakes of the supervisor: never replayed
DEFAULT_INPUTS = ("joint_state", "tactile", "object_pose", "goal")
NOT_COMPARED = ("status/*", "events", *INTERNAL)
RESIM_PACKAGES = ("inhand.planners", "inhand.controllers")
IGNORED_FIELDS = ("solve_time",)  # wall-clock measurements, not results (plan.solve_time)

Stream = tuple[np.ndarray, np.ndarray]  # log times (n,) int64, records (n,)
Sequence_ = list[str] | tuple[str, ...]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", help="an MCAP file written by the recorder")
    parser.add_argument("--rate", type=float, default=1.0,
                        help="playback speed factor (2 = twice as fast, 0 = no waiting)")
    parser.add_argument("--topics", default="",
                        help="comma-separated topics (fnmatch patterns) to play; default all")
    parser.add_argument("--start", type=float, default=0.0, metavar="S",
                        help="start S seconds after the first record")
    parser.add_argument("--end", type=float, default=None, metavar="S",
                        help="stop S seconds after the first record")
    parser.add_argument("--loop", action="store_true", help="play again from --start until Ctrl-C")
    parser.add_argument("--restamp", action="store_true",
                        help="stamp records with the playback's wall clock (same spacing)")
    parser.add_argument("--run-id", default="play", help="run id to publish under (default play)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--connect", metavar="ENDPOINT", help="join a run, e.g. tcp/127.0.0.1:7447")
    where.add_argument("--listen", metavar="ENDPOINT",
                       help="be the hub others connect to (default tcp/127.0.0.1:7447)")
    parser.add_argument("--resim", action="store_true",
                        help="re-run nodes under lockstep on the recorded inputs and compare")
    parser.add_argument("--launch", metavar="FILE", help="--resim: launch file (default: the "
                        "one attached to the log)")
    parser.add_argument("--nodes", default="", help="--resim: comma-separated nodes to re-run "
                        "(default: those whose class is in inhand.planners or inhand.controllers)")
    parser.add_argument("--inputs", default=",".join(DEFAULT_INPUTS),
                        help="--resim: comma-separated recorded topics fed to them")
    parser.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                        help="--resim: override a parameter of the re-run nodes")
    parser.add_argument("--out", metavar="FILE", help="--resim: where the re-run is recorded")
    parser.add_argument("--ignore", default=",".join(IGNORED_FIELDS),
                        help="--resim: comma-separated fields not compared (wall-clock "
                             f"measurements; default {','.join(IGNORED_FIELDS)})")
    parser.add_argument("--json", action="store_true", help="--resim: print the comparison "
                        "as one JSON object")


def _patterns(text: str) -> list[str]:
    return [p.strip() for p in text.split(",") if p.strip()]


def _matches(topic: str, patterns: Sequence_) -> bool:
    return any(fnmatch.fnmatchcase(topic, p) for p in patterns)


def bus_topics(reader: LogReader) -> dict[str, MessageType]:
    """Decodable bus topics of a log (no Foxglove views, no lockstep handshakes)."""
    out: dict[str, MessageType] = {}
    for topic, chans in reader.topics().items():
        mtype = chans[0].mtype
        if chans[0].view_of is None and mtype is not None and not _matches(topic, INTERNAL):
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
        types = {t: m for t, m in types.items() if _matches(t, patterns)}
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
                 ignore: Sequence_ = IGNORED_FIELDS) -> dict[str, dict]:
    """Per topic present in both logs (minus ``exclude`` and heartbeats/events): compare()."""
    a_types, b_types = bus_topics(original), bus_topics(rerun)
    out: dict[str, dict] = {}
    for topic in sorted(set(a_types) & set(b_types)):
        if _matches(topic, (*NOT_COMPARED, *exclude)) or a_types[topic] != b_types[topic]:
            continue
        a, b = original.decode(topic)[:2], rerun.decode(topic)[:2]
        tolerance = 0
        if not exact and len(b[0]) > 1:
            tolerance = int(np.median(np.diff(b[0])) // 2)
        out[topic] = compare(a, b, tolerance, offset_ns, ignore)
    return out


# --- re-simulation -------------------------------------------------------------------------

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


def _launch_text(reader: LogReader, launch: str | None) -> tuple[str, str]:
    if launch:
        try:
            return Path(launch).read_text(), launch
        except OSError as exc:
            raise UserError(f"cannot read launch file {launch!r}: {exc.strerror}") from None
    for name, _, data in reader.attachments:
        if name.startswith("launch"):
            return data.decode("utf-8", "replace"), f"{reader.path}:{name}"
    raise UserError(f"{reader.path} has no launch file attached; give one with --launch FILE")


def resim_spec(reader: LogReader, launch_text: str, source: str, nodes: Sequence_,
               inputs: Sequence_, out: Path, overrides: Sequence_ = ()):
    """The lockstep LaunchSpec of a re-simulation: player + the chosen nodes + a recorder."""
    from inhand.runtime import launchfile
    from inhand.runtime.launchfile import CrashPolicy, NodeSpec

    original = launchfile.load_text(launch_text, source, list(overrides))
    chosen = list(nodes) or [n.name for n in original.nodes if n.kind == "class"
                             and n.target.startswith(RESIM_PACKAGES)]
    missing = [n for n in chosen if n not in {s.name for s in original.nodes}]
    if missing or not chosen:
        names = ", ".join(s.name for s in original.nodes)
        raise UserError(f"--nodes: {', '.join(missing) or 'none given'} "
                        f"(nodes of {source}: {names})")
    times = {t: reader.decode(t)[0] for t in bus_topics(reader) if _matches(t, inputs)}
    feed = [t for t, ts in times.items() if len(ts)]
    if not feed:
        raise UserError(f"none of the inputs {', '.join(inputs)} is in {reader.path}")
    input_times = [times[t] for t in feed]
    span = (min(int(t.min()) for t in input_times), max(int(t.max()) for t in input_times))
    clock = reader.metadata.get("run", {}).get("clock", "lockstep")
    # lockstep: the recorded stamps are the run clock already; wall: the inputs start at 0
    offset = 0 if clock == "lockstep" else span[0]
    # tick at the recorded rate; prefer the exact period of a node of the original launch
    # (the one that published it), so that the lockstep tick times coincide
    measured = [np.median(np.diff(t)) * 1e-9 for t in input_times if len(t) > 1]
    period = min([p for p in measured if p > 0] or [original.node(chosen[0]).period])
    period = next((n.period for n in original.nodes if abs(n.period - period) < 1e-6), period)
    stop = CrashPolicy(action="stop")
    player = NodeSpec(name="player", target="inhand.runtime.play_cmd:PlayerNode", kind="class",
                      period=float(period), budget=float(period),
                      params={"log": str(reader.path), "topics": feed, "offset": int(offset)},
                      on_overrun="count", on_crash=stop)
    recorder = NodeSpec(name="resim_recorder", target="inhand.runtime.recorder:RecorderNode",
                        kind="class", period=0.5, budget=0.5,
                        params={"path": str(out), "launch_name": f"{original.name}-resim",
                                "views": False}, on_overrun="count", on_crash=stop)
    kept = [dataclasses.replace(original.node(n), on_crash=stop) for n in chosen]
    end = span[1] - offset  # [ns of the re-run clock]: the last recorded input
    duration = original.duration if clock == "lockstep" and original.duration else \
        end * 1e-9 + period / 2
    return dataclasses.replace(original, name=f"{original.name}-resim", clock="lockstep",
                               duration=max(duration, period), nodes=(player, *kept, recorder),
                               source=f"resim of {reader.path}"), feed, offset, clock


def resim(args: argparse.Namespace) -> int:
    from inhand.runtime import shm
    from inhand.runtime.bus import Bus
    from inhand.runtime.launch_cmd import free_port, make_run_id
    from inhand.runtime.recorder import launch_text
    from inhand.runtime.supervisor import ProcessSpawner, Supervisor

    reader = open_log(args.log)
    text, source = _launch_text(reader, args.launch)
    out = Path(args.out) if args.out else \
        Path(tempfile.mkdtemp(prefix="inhand-resim-")) / f"{reader.path.stem}.resim.mcap"
    if out.exists():  # the recorder never overwrites: make room for the new re-run
        out.unlink()
    spec, feed, offset, clock = resim_spec(reader, text, source, _patterns(args.nodes),
                                           _patterns(args.inputs), out, args.set)
    run_id = make_run_id(spec.name)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bus = Bus(run_id, listen=endpoint)
    spawner = ProcessSpawner(run_id, endpoint, "lockstep", launch_text=launch_text(spec))
    try:
        code = Supervisor(spec, bus, run_id, spawner).run()
    finally:
        bus.close()
        shm.remove_segments(run_id)
    if code != 0 or not out.exists():
        raise UserError(f"the re-simulation run failed (exit code {code}); see the log above")
    report = compare_logs(reader, LogReader(out), exclude=feed, offset_ns=offset,
                          exact=clock == "lockstep", ignore=_patterns(args.ignore))
    identical = bool(report) and all(r["identical"] and r["paired"] == r["count_b"]
                                     for r in report.values())
    if args.json:
        print(json.dumps({"rerun_log": str(out), "nodes": [n.name for n in spec.nodes[1:-1]],
                          "inputs": feed, "identical": identical, "topics": report}))
    else:
        print(f"re-simulated {', '.join(n.name for n in spec.nodes[1:-1])} on "
              f"{', '.join(feed)} from {reader.path} (recorded under the {clock} clock); "
              f"re-run log: {out}")
        if not report:
            print("no output topic in common to compare")
        for topic, r in report.items():
            worst = sorted(r["fields"].items(), key=lambda kv: -kv[1])[:3]
            detail = ", ".join(f"{k} {v:.3g}" for k, v in worst if v > 0) or "all fields equal"
            verdict = "identical" if r["identical"] else f"max error {r['max_error']:.3g}"
            print(f"  {topic}: {r['paired']} of {r['count_b']} re-run records paired "
                  f"({r['count_a']} recorded): {verdict} ({detail})")
        print("IDENTICAL" if identical else "DIFFERENT")
    return 0 if identical or clock != "lockstep" else 1


def run(args: argparse.Namespace) -> int:
    if args.resim:
        return resim(args)
    from inhand.runtime.bus import Bus

    reader = open_log(args.log)
    print(reader.recovery.summary() if reader.recovery.truncated else
          f"{reader.path}: {reader.message_count} messages")
    streams, types, t_start = select(reader, _patterns(args.topics), args.start, args.end)
    listen = None if args.connect else (args.listen or "tcp/127.0.0.1:7447")
    bus = Bus(args.run_id, connect=args.connect, listen=listen)
    stop = threading.Event()
    try:
        pubs = {t: bus.publisher(t, m) for t, m in types.items()}
        where = f"connected to {args.connect}" if args.connect else f"listening on {listen}"
        total = sum(len(s[0]) for s in streams.values())
        print(f"playing {total} records on {len(pubs)} topics as run {args.run_id!r} "
              f"({where}), rate {args.rate}{', looping' if args.loop else ''}")
        started = time.monotonic()
        n = play(streams, lambda topic, rec, stamp: pubs[topic].publish(rec, stamp=stamp),
                 t_start, rate=args.rate, loop=args.loop, stop=stop, restamp=args.restamp)
        print(f"published {n} records in {time.monotonic() - started:.2f} s")
    finally:
        bus.close()
    return 0
