"""What a log holds (topics, rates, per-node timing, events, drops) and its repair.

:func:`summarize` is the summary ``inhand info`` prints; :func:`repair` rewrites a truncated
or damaged file into a complete, indexed one.
"""

from __future__ import annotations

import re
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from inhand.core.errors import UserError
from inhand.core.topics import JOINT_COMMAND, JOINT_STATE
from inhand.runtime.logread import Channel, LogReader
from inhand.runtime.mcap_codec import type_from_metadata
from inhand.runtime.mcap_writer import LogWriter, same_file


def _text(value: Any) -> str:
    return value.decode("utf-8", "replace") if isinstance(value, bytes) else str(value)


def _int(value: Any) -> int | None:
    """An integer from metadata text (the file's, unchecked): None if it is not one."""
    try:
        return int(value)
    except (TypeError, ValueError):
        return None


def _has(records: np.ndarray, fields: tuple[str, ...]) -> bool:
    """Whether decoded records carry every field read from them (a log's type is its own)."""
    return set(fields) <= set(records.dtype.names or ())


# heartbeat fields the summary reads (bus_rejected, untriggered: absent from logs before they
# existed)
_HEARTBEAT = ("pid", "ticks", "rate", "period", "overruns", "skipped", "rejected", "nonfinite",
              "late_p50", "late_p99", "exec_p99", "state")
_EVENT = ("kind", "node", "text")


def _rate(times: np.ndarray) -> float:
    if len(times) < 2:
        return 0.0
    span = (int(times.max()) - int(times.min())) * 1e-9
    return (len(times) - 1) / span if span > 0 else 0.0


def _total(last: dict[int, np.ndarray], field: str) -> int | None:
    """A heartbeat count summed over a node's processes (the last heartbeat of each pid); None
    when the heartbeats lack the field (older logs)."""
    recs = list(last.values())
    if field not in (recs[0].dtype.names or ()):
        return None
    return int(sum(int(r[field]) for r in recs))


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
        if not len(hb) or not _has(hb, _HEARTBEAT):
            bad += len(hb)
            continue
        last: dict[int, np.ndarray] = {}
        for rec in hb:  # counters restart with a new process: keep the last per pid
            last[int(rec["pid"])] = rec
        final = hb[-1]
        out[topic[len("status/"):]] = {
            "heartbeats": len(hb),
            "processes": len(last),
            "ticks": _total(last, "ticks"),
            "rate_hz": float(final["rate"]),
            "period_s": float(final["period"]),
            "overruns": _total(last, "overruns"),
            "skipped": _total(last, "skipped"),
            "untriggered": _total(last, "untriggered"),
            "rejected": _total(last, "rejected"),
            "nonfinite": _total(last, "nonfinite"),
            "bus_rejected": _total(last, "bus_rejected"),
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
        if not _has(recs, _EVENT):
            continue
        for t, rec in zip(times, recs, strict=True):
            events.append({"t_s": (int(t) - t0) * 1e-9, "topic": topic,
                           "kind": _text(rec["kind"]), "node": _text(rec["node"]),
                           "text": _text(rec["text"])})
    return sorted(events, key=lambda e: e["t_s"])


def _command_latency(reader: LogReader, events: list[dict]) -> dict | None:
    """The sensor-to-command latency of the run's ``joint_command`` producer: the
    ``state_age`` of its records (the age of the joint_state each answers when it was
    published), p50/p99 [ms] over the records that measured it; None when none did (another
    producer, an older log). In a run over several hosts, the clock offset between the
    command's host and the joint_state's (both in ``state_age``) is taken out."""
    if JOINT_COMMAND not in reader.topics():
        return None
    try:
        _, recs, _ = reader.decode(JOINT_COMMAND)
    except UserError:
        return None
    if not len(recs) or not _has(recs, ("state_age",)):
        return None
    age = np.asarray(recs["state_age"], dtype=float)
    clocks = _host_clocks(reader, events)
    if clocks is not None:      # the command's clock at publication less the state's stamp
        producers, _, offsets = clocks
        age = age + (offsets.get(producers.get(JOINT_STATE, ""), 0.0)
                     - offsets.get(producers.get(JOINT_COMMAND, ""), 0.0)) * 1e-3
    age = age[np.isfinite(age) & (age > 0)]
    if not age.size:
        return None
    p50, p99 = np.percentile(age, [50, 99]) * 1e3
    return {"topic": JOINT_COMMAND, "count": int(age.size), "p50_ms": float(p50),
            "p99_ms": float(p99), "max_ms": float(age.max() * 1e3)}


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


_CLOCK_RE = re.compile(r"^host ([A-Za-z][A-Za-z0-9_]*): clock offset ([-+][0-9.]+) ms")


def _placement(reader: LogReader) -> tuple[dict[str, str], str] | None:
    """Of a run over several hosts (its attached launch file has ``hosts:``): the host of
    each topic's producer ("" = the supervisor's) and the recorder's host; None otherwise, or
    when the launch file no longer loads here."""
    import yaml

    from inhand.runtime import graph, launchfile

    text = next((d for n, _, d in reader.attachments if n.startswith("launch")), None)
    try:
        data = yaml.safe_load(text.decode("utf-8")) if text else None
        if not isinstance(data, dict) or not data.get("hosts"):
            return None
        for key in ("hosts", "bus", "extends"):     # files of the run's machines
            data.pop(key, None)
        placed = {name: (node.pop("host", "") or "") for name, node in data["nodes"].items()
                  if isinstance(node, dict)}
        spec = launchfile.load_text(yaml.safe_dump(data))
    except (UserError, yaml.YAMLError, UnicodeDecodeError, AttributeError, TypeError):
        return None
    producers = {p.topic: placed.get(p.node, "") for p in graph.build(spec).producers()}
    recorder = next((placed.get(n.name, "") for n in spec.nodes if n.role == "recorder"), "")
    return producers, recorder


def _host_clocks(reader: LogReader, events: list[dict]
                 ) -> tuple[dict[str, str], str, dict[str, float]] | None:
    """Of a run over several hosts under the wall clock: the host of each topic's producer
    and the recorder's (:func:`_placement`), and each host's clock offset [ms] against the
    supervisor's (the ``clock`` events); None otherwise."""
    placement = _placement(reader)
    if placement is None or reader.metadata.get("run", {}).get("clock") == "lockstep":
        return None
    offsets = {m.group(1): float(m.group(2)) for e in events if e["kind"] == "clock"
               and (m := _CLOCK_RE.match(e["text"]))}
    return (*placement, offsets)


def _cross_host(reader: LogReader, events: list[dict]) -> dict[str, dict]:
    """Per topic of a run over several hosts (wall clock): its producer's host and the latency
    from its stamp (the producer's clock) to its receipt by the recorder (the recorder's
    clock), p50/p99 [ms], with each host's clock offset (the ``clock`` events) taken out."""
    clocks = _host_clocks(reader, events)
    if clocks is None:
        return {}
    producers, recorder, offsets = clocks
    out = {}
    for topic, chans in sorted(reader.topics().items()):
        host = producers.get(topic, producers.get("events", "") if topic == "events" else None)
        chans = [c for c in chans if c.view_of is None and c.count]
        if host is None or not chans:
            continue
        lat = np.concatenate([(c.publish_times.astype(np.int64) - c.log_times.astype(np.int64))
                              for c in chans]) * 1e-6
        lat = lat + offsets.get(host, 0.0) - offsets.get(recorder, 0.0)
        out[topic] = {"host": host, "cross_host": host != recorder,
                      "latency_p50_ms": float(np.percentile(lat, 50)),
                      "latency_p99_ms": float(np.percentile(lat, 99))}
    return out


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
    gaps = {k[len("seq_gaps."):]: n for k, v in recorder.items()
            if k.startswith("seq_gaps.") and (n := _int(v)) is not None}
    drops_topic = {k[len("dropped."):]: n for k, v in recorder.items()
                   if k.startswith("dropped.") and (n := _int(v)) is not None}
    dropped = _int(recorder.get("dropped"))
    recorder_node = next((v for k, v in nodes.items() if k.startswith("recorder")), None)
    return {
        "file": str(reader.path),
        "size_bytes": rec.file_size,
        "truncated": rec.truncated,
        "recovery": rec.summary(),
        "bad_chunks": rec.bad_chunks + rec.damaged_records,
        "bad_indexes": rec.bad_indexes,
        "run": reader.metadata.get("run", {}),
        "launch_attached": any(name.startswith("launch") for name, _, _ in reader.attachments),
        "start_ns": t0,
        "duration_s": (t1 - t0) * 1e-9,
        "messages": rec.messages,
        "topics": topics,
        "nodes": nodes,
        "undecodable_heartbeats": bad_heartbeats,
        "events": events,
        "cross_host_latency": _cross_host(reader, events),
        "event_counts": dict(Counter(e["kind"] for e in events)),
        "sensor_to_command": _command_latency(reader, events),
        "drops": {
            # final counts (metadata, written on a clean close) or the recorder's heartbeat
            "dropped": dropped if dropped is not None
            else (recorder_node["rejected"] if recorder_node else None),
            "dropped_by_topic": drops_topic,
            "bus_lost": _int(reader.metadata.get("bus", {}).get("lost", 0)) or 0,
            "seq_gaps": gaps,
            # bad bus input dropped by the nodes' processes (their last heartbeats)
            "bus_rejected": sum(n["bus_rejected"] or 0 for n in nodes.values()),
        },
    }


def repair(reader: LogReader, out: Path) -> int:
    """Rewrite every recovered message (log-time order), schema, channel, metadata and
    attachment of ``reader`` into a complete indexed MCAP at ``out``; returns messages written."""
    if same_file(out, reader.path):  # the same path, or a link to it: truncating it loses it
        raise UserError(f"--repair would overwrite its input {out}; give another OUT")
    writer = LogWriter(out, exclusive=False)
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


def summarized(channel: Channel) -> bool:
    """Channels whose records the summary decodes: heartbeats, events and joint commands."""
    mtype = type_from_metadata(channel.metadata)
    return mtype is not None and mtype.name in ("status", "event", "joint_command")
