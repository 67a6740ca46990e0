"""``inhand play LOG``: republish a log on the bus with its original timing, or re-simulate it.

Playback: every bus topic of the log (``--topics`` to choose, fnmatch patterns; the lockstep
control topics ``control/*`` and ``done/*`` never) is published on the run ``--run-id`` with the
original spacing of the log times divided by ``--rate`` (0 = as fast as possible), from
``--start`` to ``--end`` seconds after the log's first record, ``--loop`` until Ctrl-C. Records
are published unchanged (original stamps) unless ``--restamp`` shifts the stamps to the wall
clock of the playback. Join the bus of another ``inhand play --listen`` or of your own program
with ``--connect ENDPOINT`` (not a supervised run: it admits only its own processes,
docs/security.md), or let viewers/nodes connect to ``--listen ENDPOINT``.

Live view (``--foxglove``): every channel of the log as written (the bus topics, their pose
views and the scene views: the hand, object, goal ghost and forces in Foxglove's 3D panel) is
served to Foxglove over a WebSocket (foxglove-sdk, ``inhand[foxglove]``) on
``--foxglove-host``:``--foxglove-port`` (default 127.0.0.1:8765), with the log's spacing
divided by ``--rate`` and ``--topics``, ``--start``, ``--end``, ``--loop`` as above; no bus.

Re-simulation (``--resim``): the log's attached launch file (or ``--launch FILE``) is run again
under the lockstep clock with only the nodes to test (``--nodes``; default: the nodes whose
class lives in ``inhand.planners`` or ``inhand.controllers``), a
:class:`inhand.runtime.player.PlayerNode` that publishes the recorded input topics
(``--inputs``) at their recorded times, and a recorder writing ``--out``. Then every topic both
logs hold (outputs of the re-run nodes; inputs, heartbeats and events excluded) is compared
record by record (:func:`inhand.runtime.player.compare`): identical for a log recorded under
lockstep; for a wall-clock log, records are paired by nearest time and the report gives the max
error per topic and field. Fields that measure wall time (``--ignore``, default
``plan.solve_time``) are not compared.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from inhand.core.errors import UserError
from inhand.runtime.logread import LogReader, open_log
from inhand.runtime.player import bus_topics, compare_logs, matches, play, select

DEFAULT_INPUTS = ("joint_state", "tactile", "object_pose", "goal")
RESIM_PACKAGES = ("inhand.planners", "inhand.controllers")
IGNORED_FIELDS = ("solve_time",)  # wall-clock measurements, not results (plan.solve_time)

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
    where.add_argument("--connect", metavar="ENDPOINT",
                       help="join the bus of another play --listen or your program, e.g. "
                       "tcp/127.0.0.1:7447 (a supervised run admits only its own processes)")
    where.add_argument("--listen", metavar="ENDPOINT",
                       help="be the hub others connect to (default tcp/127.0.0.1:7447)")
    parser.add_argument("--foxglove", action="store_true",
                        help="serve the log to Foxglove over a WebSocket instead of the bus")
    parser.add_argument("--foxglove-host", default="127.0.0.1", metavar="HOST",
                        help="--foxglove: address to bind (default 127.0.0.1, this host only)")
    parser.add_argument("--foxglove-port", type=int, default=8765, metavar="PORT",
                        help="--foxglove: port (default 8765)")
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


def _launch_text(reader: LogReader, launch: str | None) -> tuple[str, str]:
    if launch:
        from inhand.runtime.launchfile import read_text

        return read_text(launch), launch
    for name, _, data in reader.attachments:
        if name.startswith("launch"):
            try:
                return data.decode("utf-8"), f"{reader.path}:{name}"
            except UnicodeDecodeError:
                raise UserError(f"{reader.path}:{name}: the launch file attached is not "
                                "UTF-8") from None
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
    times = {t: reader.decode(t)[0] for t in bus_topics(reader) if matches(t, inputs)}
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
    player = NodeSpec(name="player", target="inhand.runtime.player:PlayerNode", kind="class",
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
                               source=f"resim of {reader.path}", bus=None), feed, offset, clock


def resim(args: argparse.Namespace) -> int:
    from inhand.runtime.mcap_writer import same_file
    from inhand.runtime.recorder import launch_text
    from inhand.runtime.session import run_session

    reader = open_log(args.log)
    out = Path(args.out) if args.out else \
        Path(tempfile.mkdtemp(prefix="inhand-resim-")) / f"{reader.path.stem}.resim.mcap"
    if same_file(out, reader.path):
        raise UserError(f"--out {out} is the log being re-simulated; give another path")
    text, source = _launch_text(reader, args.launch)
    if out.exists():  # the recorder never overwrites: make room for the new re-run
        out.unlink()
    spec, feed, offset, clock = resim_spec(reader, text, source, _patterns(args.nodes),
                                           _patterns(args.inputs), out, args.set)
    code = run_session(spec, launch_text=launch_text(spec))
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


def serve_foxglove(args: argparse.Namespace) -> int:
    """``--foxglove``: serve the log's channels with their original spacing (module docstring)."""
    from inhand.runtime.foxglove_live import LogServer

    if args.rate < 0:
        raise UserError(f"--rate must be >= 0, got {args.rate}")
    reader = open_log(args.log)
    patterns = _patterns(args.topics)
    chans = [c for c in reader.channels.values() if c.count and c.schema is not None
             and (not patterns or matches(c.view_of or c.topic, patterns))]
    if not chans:
        raise UserError(f"{reader.path}: no channel to serve")
    times = np.concatenate([c.log_times for c in chans])
    ids = np.concatenate([np.full(c.count, c.id) for c in chans])
    payloads = [p for c in chans for p in c.payloads()]
    order = np.argsort(times, kind="stable")
    t0 = int(times.min())
    rel = (times[order] - t0) * 1e-9
    keep = (rel >= args.start) & (rel <= (np.inf if args.end is None else args.end))
    order, rel = order[keep], rel[keep] - args.start
    server = LogServer(chans, host=args.foxglove_host, port=args.foxglove_port)
    print(f"serving {len(order)} messages of {len(chans)} channels of {reader.path} on "
          f"ws://{args.foxglove_host}:{server.server.port} (Foxglove: Open connection, "
          f"Foxglove WebSocket), rate {args.rate}{', looping' if args.loop else ''}")
    try:
        while True:
            started = time.monotonic()
            for k, i in enumerate(order.tolist()):
                if args.rate > 0:
                    wait = started + rel[k] / args.rate - time.monotonic()
                    if wait > 0:
                        time.sleep(wait)
                server.log(int(ids[i]), payloads[i])
            if not args.loop:
                break
    except KeyboardInterrupt:
        pass
    finally:
        server.stop()
    print(f"served {len(order)} messages")
    return 0


def run(args: argparse.Namespace) -> int:
    if args.resim:
        return resim(args)
    if args.foxglove:
        return serve_foxglove(args)
    from inhand.runtime.access import ROUTER_SOCKET
    from inhand.runtime.bus import Bus

    reader = open_log(args.log)
    print(reader.recovery.summary() if reader.recovery.truncated else
          f"{reader.path}: {reader.message_count} messages")
    streams, types, t_start = select(reader, _patterns(args.topics), args.start, args.end)
    listen = None if args.connect else (args.listen or "tcp/127.0.0.1:7447")
    try:
        bus = Bus(args.run_id, connect=args.connect, listen=listen)
    except UserError as exc:   # a run's router.sock, or refused: say why (docs/security.md)
        if not args.connect or not (args.connect.endswith(f"/{ROUTER_SOCKET}")
                                    or "Unable to connect" in str(exc)):
            raise
        raise UserError(f"{exc}; a supervised run admits only its own processes") from None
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
