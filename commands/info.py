"""``inhand info LOG [--repair [OUT]] [--json]``: what a log holds, and whether it is whole.

Prints the duration, every topic with its count and rate, per-node timing from the status
heartbeats (ticks, overruns, skipped ticks, lateness p50/p99, rejected/NaN counts), the
supervisor's events (restarts, safe stops, ...), the recorder's drops and sequence gaps, and
whether the file was truncated (with what could be recovered). ``--repair`` rewrites a
truncated or damaged file into a complete, indexed one (default ``<LOG stem>.repaired.mcap``).
"""

from __future__ import annotations

import argparse
import json
import os
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from inhand.core.errors import UserError
from inhand.runtime.logread import Channel, LogReader, open_log
from inhand.runtime.mcap_codec import type_from_metadata
from inhand.runtime.mcap_writer import LogWriter
from inhand.runtime.progress import Progress


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", nargs="?", help="an MCAP file written by the recorder")
    parser.add_argument("--repair", nargs="?", const="", default=None, metavar="OUT",
                        help="rewrite the readable part into a complete indexed file "
                             "(default OUT: <LOG stem>.repaired.mcap)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _text(value: Any) -> str:
    return value.decode("utf-8", "replace") if isinstance(value, bytes) else str(value)


def _rate(times: np.ndarray) -> float:
    if len(times) < 2:
        return 0.0
    span = (int(times.max()) - int(times.min())) * 1e-9
    return (len(times) - 1) / span if span > 0 else 0.0


def _nodes(reader: LogReader) -> tuple[dict[str, dict], int]:
    """Per-node figures from the status/<node> heartbeats; and undecodable heartbeats."""
    out: dict[str, dict] = {}
    bad = 0
    for topic in sorted(reader.topics()):
        if not topic.startswith("status/"):
            continue
        try:
            _, hb, n_bad = reader.decode(topic)
        except UserError:
            continue
        bad += n_bad
        if not len(hb) or "late_p99" not in (hb.dtype.names or ()):
            continue
        last: dict[int, np.ndarray] = {}
        for rec in hb:  # counters restart with a new process: keep the last per pid
            last[int(rec["pid"])] = rec
        final = hb[-1]
        out[topic[len("status/"):]] = {
            "heartbeats": len(hb),
            "processes": len(last),
            "ticks": int(sum(int(r["ticks"]) for r in last.values())),
            "rate_hz": float(final["rate"]),
            "period_s": float(final["period"]),
            "overruns": int(sum(int(r["overruns"]) for r in last.values())),
            "skipped": int(sum(int(r["skipped"]) for r in last.values())),
            "rejected": int(sum(int(r["rejected"]) for r in last.values())),
            "nonfinite": int(sum(int(r["nonfinite"]) for r in last.values())),
            "late_p50_ms": float(np.median(hb["late_p50"])) * 1e3,
            "late_p99_ms": float(np.max(hb["late_p99"])) * 1e3,
            "exec_p99_ms": float(np.max(hb["exec_p99"])) * 1e3,
            "state": int(final["state"]),
        }
    return out, bad


def _events(reader: LogReader, t0: int) -> list[dict]:
    events: list[dict] = []
    for topic, chans in reader.topics().items():
        if not any(c.mtype is not None and c.mtype.name == "event" for c in chans):
            continue
        times, recs, _ = reader.decode(topic)
        for t, rec in zip(times, recs, strict=True):
            events.append({"t_s": (int(t) - t0) * 1e-9, "topic": topic,
                           "kind": _text(rec["kind"]), "node": _text(rec["node"]),
                           "text": _text(rec["text"])})
    return sorted(events, key=lambda e: e["t_s"])


def _topic_row(chans: list[Channel]) -> dict:
    times = np.concatenate([c.log_times for c in chans])
    mtype = chans[0].mtype
    view = chans[0].view_of
    if view is not None:
        kind = chans[0].schema.name if chans[0].schema else "?"
    elif mtype is not None:
        kind = mtype.name
    else:
        schema = chans[0].schema
        kind = f"unknown schema ({schema.encoding}:{schema.name})" if schema else "no schema"
    return {"count": len(times), "rate_hz": _rate(times), "type": kind,
            "view_of": view, "decodable": mtype is not None or view is not None}


def summarize(reader: LogReader) -> dict:
    """Everything ``inhand info`` prints, as one JSON-able dict."""
    rec = reader.recovery
    bus_times = [(int(c.log_times.min()), int(c.log_times.max()))
                 for c in reader.channels.values() if c.count and c.view_of is None]
    t0 = min((a for a, _ in bus_times), default=0)
    t1 = max((b for _, b in bus_times), default=0)
    topics = {t: _topic_row(chans) for t, chans in sorted(reader.topics().items())}
    nodes, bad_heartbeats = _nodes(reader)
    events = _events(reader, t0)
    recorder = reader.metadata.get("recorder", {})
    gaps = {k[len("seq_gaps."):]: int(v) for k, v in recorder.items() if k.startswith("seq_gaps.")}
    drops_topic = {k[len("dropped."):]: int(v) for k, v in recorder.items()
                   if k.startswith("dropped.")}
    recorder_node = next((v for k, v in nodes.items() if k.startswith("recorder")), None)
    return {
        "file": str(reader.path),
        "size_bytes": rec.file_size,
        "truncated": rec.truncated,
        "recovery": rec.summary(),
        "bad_chunks": rec.bad_chunks + rec.damaged_records,
        "run": reader.metadata.get("run", {}),
        "launch_attached": any(name.startswith("launch") for name, _, _ in reader.attachments),
        "start_ns": t0,
        "duration_s": (t1 - t0) * 1e-9,
        "messages": rec.messages,
        "topics": topics,
        "nodes": nodes,
        "undecodable_heartbeats": bad_heartbeats,
        "events": events,
        "event_counts": dict(Counter(e["kind"] for e in events)),
        "drops": {
            # final counts (metadata, written on a clean close) or the recorder's heartbeat
            "dropped": int(recorder["dropped"]) if "dropped" in recorder
            else (recorder_node["rejected"] if recorder_node else None),
            "dropped_by_topic": drops_topic,
            "bus_lost": int(reader.metadata.get("bus", {}).get("lost", 0)),
            "seq_gaps": gaps,
        },
    }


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
              f"{'skipped':>7}  {'late p50 ms':>11}  {'late p99 ms':>11}  {'exec p99 ms':>11}  "
              f"{'rejected':>8}  {'NaN/Inf':>7}")
        for name, n in nodes.items():
            restarts = f"  ({n['processes']} processes)" if n["processes"] > 1 else ""
            print(f"  {name:<{width}}  {n['ticks']:>7}  {n['rate_hz']:>8.2f}  "
                  f"{n['overruns']:>8}  {n['skipped']:>7}  {n['late_p50_ms']:>11.3f}  "
                  f"{n['late_p99_ms']:>11.3f}  {n['exec_p99_ms']:>11.3f}  {n['rejected']:>8}  "
                  f"{n['nonfinite']:>7}{restarts}")
    else:
        print("nodes:     no status heartbeats in the log")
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
          f"missing by sequence numbers {gaps}" + (f" ({detail})" if detail else ""))


def repair(reader: LogReader, out: Path) -> int:
    """Rewrite every recovered message (log-time order), schema, channel, metadata and
    attachment of ``reader`` into a complete indexed MCAP at ``out``; returns messages written."""
    if out.resolve() == reader.path.resolve():
        raise UserError(f"--repair would overwrite its input {out}; give another OUT")
    writer = LogWriter(out)
    try:
        ids: dict[int, int] = {}
        columns = []  # per channel: log times, publish times, sequences, payloads
        for ch in reader.channels.values():
            sid = 0
            if ch.schema is not None:
                sid = writer.schema(ch.schema.name, ch.schema.encoding, ch.schema.data)
            ids[ch.id] = writer.raw_channel(ch.topic, ch.message_encoding, sid, ch.metadata)
            columns.append((ch.id, ch.log_times, ch.publish_times, ch.sequences, ch.payloads()))
        if columns:
            t = np.concatenate([c[1] for c in columns])
            which = np.concatenate([np.full(len(c[1]), k) for k, c in enumerate(columns)])
            index = np.concatenate([np.arange(len(c[1])) for c in columns])
            for i in np.argsort(t, kind="stable"):
                cid, times, pubs, seqs, payloads = columns[which[i]]
                j = index[i]
                writer.write(ids[cid], int(times[j]), payloads[j], int(pubs[j]), int(seqs[j]))
        for name, meta in reader.metadata.items():
            writer.metadata(name, meta)
        for name, media, data in reader.attachments:
            writer.attachment(name, media, data)
        writer.metadata("repair", {"source": str(reader.path),
                                   "recovery": reader.recovery.summary()})
        return writer.messages
    finally:
        writer.close()


def _summarized(channel: Channel) -> bool:
    """Channels whose records the summary decodes: heartbeats and events."""
    mtype = type_from_metadata(channel.metadata)
    return mtype is not None and mtype.name in ("status", "event")


def run(args: argparse.Namespace) -> int:
    if args.log is None:  # `inhand info --repair LOG`: argparse gave LOG to --repair
        if not args.repair:
            raise UserError("give the log to read: inhand info LOG [--repair [OUT]]")
        args.log, args.repair = args.repair, ""
    size = os.path.getsize(args.log) if os.path.isfile(args.log) else 0
    with Progress(size, "reading log") as bar:
        # the summary decodes only heartbeats and events; --repair needs everything
        keep = None if args.repair is not None else _summarized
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
