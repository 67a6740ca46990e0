"""``inhand info LOG [--repair [OUT]] [--json]``: what a log holds, and whether it is whole.

Prints the duration, every topic with its count and rate, per-node timing from the status
heartbeats (ticks, overruns, skipped ticks, steps of a triggered node that went on its time-out
(``untrig``), lateness p50/p99, rejected/NaN counts, bad bus input
its process dropped), the tracker's sensor-to-command latency p50/p99 (``joint_command``'s
``state_age``: a joint_state's stamp to the command it produced; over several hosts, their
clock offset taken out), the supervisor's events
(restarts, safe stops, ...), the recorder's drops and sequence gaps, and whether the file was
truncated (with what could be recovered, what was skipped and how many bad message indexes
were ignored). ``--repair`` rewrites a truncated or
damaged file into a complete, indexed one (default ``<LOG stem>.repaired.mcap``).

Exit code: 0 the log was read (damage is reported, not an error), 2 bad input (not a file, not
MCAP, nothing recoverable): one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from inhand.core.errors import UserError
from inhand.runtime.loginfo import repair, summarize, summarized
from inhand.runtime.logread import open_log
from inhand.runtime.progress import Progress


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", nargs="?", help="an MCAP file written by the recorder")
    parser.add_argument("--repair", nargs="?", const="", default=None, metavar="OUT",
                        help="rewrite the readable part into a complete indexed file "
                             "(default OUT: <LOG stem>.repaired.mcap)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _print(info: dict) -> None:
    mb = info["size_bytes"] / 1e6
    print(f"file:      {info['file']}  ({mb:.2f} MB)")
    print(f"status:    {info['recovery']}")
    for bad in info["bad_chunks"]:
        print(f"           skipped: {bad}")
    run = info["run"]
    if run:
        print(f"run:       {run.get('launch_name', '?')} (id {run.get('run_id', '?')}, "
              f"{run.get('clock', '?')} clock) on {run.get('host', '?')}, "
              f"inhand {run.get('inhand_version', '?')}"
              + ("" if info["launch_attached"] else ", no launch file attached"))
    print(f"duration:  {info['duration_s']:.3f} s, {info['messages']} messages")
    rows = info["topics"]
    if rows:
        width = max(len(t) for t in rows)
        print("topics:")
        print(f"  {'topic':<{width}}  {'count':>8}  {'rate Hz':>8}  type")
        for topic, row in rows.items():
            kind = row["type"] + (f"  (Foxglove view of {row['view_of']})" if row["view_of"]
                                  else "")
            print(f"  {topic:<{width}}  {row['count']:>8}  {row['rate_hz']:>8.2f}  {kind}")
    nodes = info["nodes"]
    if nodes:
        width = max(len(n) for n in nodes)
        print("nodes (from heartbeats):")
        print(f"  {'node':<{width}}  {'ticks':>7}  {'rate Hz':>8}  {'overruns':>8}  "
              f"{'skipped':>7}  {'untrig':>6}  {'late p50 ms':>11}  {'late p99 ms':>11}  "
              f"{'exec p99 ms':>11}  {'rejected':>8}  {'NaN/Inf':>7}  {'bad bus':>7}")
        for name, n in nodes.items():
            restarts = f"  ({n['processes']} processes)" if n["processes"] > 1 else ""
            bus = "-" if n["bus_rejected"] is None else n["bus_rejected"]
            untrig = "-" if n["untriggered"] is None else n["untriggered"]
            print(f"  {name:<{width}}  {n['ticks']:>7}  {n['rate_hz']:>8.2f}  "
                  f"{n['overruns']:>8}  {n['skipped']:>7}  {untrig:>6}  {n['late_p50_ms']:>11.3f}  "
                  f"{n['late_p99_ms']:>11.3f}  {n['exec_p99_ms']:>11.3f}  {n['rejected']:>8}  "
                  f"{n['nonfinite']:>7}  {bus:>7}{restarts}")
    else:
        print("nodes:     no status heartbeats in the log")
    latency = info["sensor_to_command"]
    if latency is not None:
        print(f"sensor to command: p50 {latency['p50_ms']:.3f} ms, p99 {latency['p99_ms']:.3f} ms, "
              f"max {latency['max_ms']:.3f} ms over {latency['count']} {latency['topic']} "
              "(the age of the joint_state each answers when it was published)")
    hosts = info["cross_host_latency"]
    if hosts:
        width = max(len(t) for t in hosts)
        print("latency by host (publisher's stamp to the recorder, clock offsets taken out):")
        print(f"  {'topic':<{width}}  {'from host':<12}  {'p50 ms':>8}  {'p99 ms':>8}")
        for topic, row in hosts.items():
            where = (row["host"] or "supervisor") + (" *" if row["cross_host"] else "")
            print(f"  {topic:<{width}}  {where:<12}  {row['latency_p50_ms']:>8.3f}  "
                  f"{row['latency_p99_ms']:>8.3f}")
        print("  (* crosses hosts)")
    events = info["events"]
    counts = ", ".join(f"{k} {v}" for k, v in info["event_counts"].items()) or "none"
    print(f"events:    {counts}")
    for e in events[:50]:
        print(f"  +{e['t_s']:9.3f} s  {e['kind']:<12} {e['node']:<12} {e['text']}")
    if len(events) > 50:
        print(f"  ... {len(events) - 50} more (--json lists all)")
    drops = info["drops"]
    dropped = "unknown (no final count)" if drops["dropped"] is None else str(drops["dropped"])
    gaps = sum(drops["seq_gaps"].values())
    detail = ", ".join(f"{t} {n}" for t, n in drops["seq_gaps"].items())
    print(f"drops:     recorder dropped {dropped}, lost on the bus {drops['bus_lost']}; "
          f"missing by sequence numbers {gaps}" + (f" ({detail})" if detail else "")
          + f"; bad bus input dropped by the nodes {drops['bus_rejected']}")


def run(args: argparse.Namespace) -> int:
    if args.log is None:  # `inhand info --repair LOG`: argparse gave LOG to --repair
        if not args.repair:
            raise UserError("give the log to read: inhand info LOG [--repair [OUT]]")
        args.log, args.repair = args.repair, ""
    size = os.path.getsize(args.log) if os.path.isfile(args.log) else 0
    with Progress(size, "reading log") as bar:
        # the summary decodes only heartbeats and events; --repair needs everything
        keep = None if args.repair is not None else summarized
        reader = open_log(args.log, progress=lambda done, _total: bar.update(done), keep=keep)
    if args.repair is not None:
        out = Path(args.repair) if args.repair else \
            reader.path.with_name(reader.path.stem + ".repaired.mcap")
        n = repair(reader, out)
        print(f"repaired {reader.path} -> {out}: {n} messages ({reader.recovery.summary()})")
        return 0
    info = summarize(reader)
    if args.json:
        print(json.dumps(info))
    else:
        _print(info)
    return 0
