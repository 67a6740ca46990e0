"""``inhand bench recorder``: how many messages/s and MB/s the recorder sustains.

A synthetic run with the default run's topics and rates (joint_state 60 Hz, tactile 30 Hz,
object_pose and object_pose_true 30 Hz, joint_command 30 Hz, plan 10 Hz, goal 1 Hz, heartbeats
of five nodes at 4 Hz; LEAP/Allegro sizes: 16 joints, 4 fingertips, plan N = 10 over x = 20)
is fed to a
:class:`McapRecorder` as fast as it takes it; the figure is records written per second of
wall time until the file is closed (encode + Foxglove views + zstd + write), against the
default run's rate. It also writes a 10-minute default-rate log and times ``inhand info`` on
it (target < 2 s). :func:`synthetic_run` is reused by the tests to make real logs.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from inhand.core import messages
from inhand.core.messages import MessageType
from inhand.core.topics import (
    GOAL,
    JOINT_COMMAND,
    JOINT_STATE,
    OBJECT_POSE,
    OBJECT_POSE_TRUE,
    PLAN,
    TACTILE,
)
from inhand.runtime.recorder import McapRecorder

NODES = ("sim", "planner", "tracker", "recorder", "goal")
HEARTBEAT_HZ = 4.0


def default_topics(n_joints: int = 16, n_contacts: int = 4, nx: int = 20,
                   horizon: int = 10) -> dict[str, tuple[MessageType, float]]:
    """topic -> (type, rate Hz) of the default run."""
    topics = {
        JOINT_STATE: (messages.joint_state(n_joints), 60.0),
        TACTILE: (messages.tactile(n_contacts), 30.0),
        OBJECT_POSE: (messages.object_pose(), 30.0),
        OBJECT_POSE_TRUE: (messages.object_pose(), 30.0),
        JOINT_COMMAND: (messages.joint_command(n_joints), 30.0),
        PLAN: (messages.plan(nx, n_joints, n_contacts, horizon), 10.0),
        GOAL: (messages.goal(), 1.0),
    }
    for node in NODES:
        topics[f"status/{node}"] = (messages.status(), HEARTBEAT_HZ)
    return topics


def _fill(topic: str, mtype: MessageType, rec: np.ndarray, t: float,
          rng: np.random.Generator) -> None:
    """Plausible values: a rotating object, oscillating joints, some contacts."""
    name = mtype.name
    if name == "joint_state":
        n = rec["q"].shape[0]
        rec["q"] = 0.5 + 0.3 * np.sin(t + np.arange(n))
        rec["dq"] = 0.3 * np.cos(t + np.arange(n))
        rec["effort"] = rng.normal(0, 0.05, n)
    elif name == "joint_command":
        n = rec["q_d"].shape[0]
        rec["q_d"] = 0.5 + 0.3 * np.sin(t + 0.05 + np.arange(n))
        rec["state_age"] = 1e-3 * (1 + round(t * 30) % 5)     # 1, 2, ... 5 ms, in turn
    elif name == "object_pose":
        angle = 0.2 * t
        rec["position"] = [-0.06, 0.0, 0.072]
        rec["quaternion"] = [0.0, 0.0, np.sin(angle / 2), np.cos(angle / 2)]
    elif name == "goal":
        rec["position"] = [-0.06, 0.0, 0.072]
        rec["quaternion"] = [0.0, 0.0, np.sin(0.5), np.cos(0.5)]
    elif name == "tactile":
        nc = rec["in_contact"].shape[0]
        on = (np.sin(t + np.arange(nc)) > 0).astype(np.uint8)
        rec["in_contact"] = on
        rec["normal"] = np.tile([0.0, 0.0, 1.0], (nc, 1))
        rec["force"] = (on * (1.0 + 0.5 * np.sin(3 * t)))[:, None] * rec["normal"]
        rec["point"] = rng.normal(0, 0.01, (nc, 3)) + np.array([-0.06, 0.0, 0.072])
    elif name == "plan":
        rec["t0"] = rec["header"]["stamp"]
        rec["h"] = 0.1
        rec["x"] = rng.normal(size=rec["x"].shape)
        rec["u"] = rng.normal(0, 0.01, rec["u"].shape)
        rec["forces"] = np.abs(rng.normal(size=rec["forces"].shape))
        rec["phi"] = rng.normal(0, 0.01, rec["phi"].shape)
        rec["iterations"] = 2
        rec["solve_time"] = 0.05
    elif name == "status":
        node = topic.split("/", 1)[1]
        rec["node"] = node.encode()
        rec["pid"] = 1000 + NODES.index(node) if node in NODES else 999
        rec["period"] = rec["budget"] = 1 / 30
        rec["late_p50"], rec["late_p99"] = 2e-4, 1e-3 + 1e-4 * rng.random()
        rec["exec_p50"], rec["exec_p99"] = 5e-3, 9e-3
        rec["ticks"] = int(t * 30)
        rec["state"] = 1
        rec["rate"] = 30.0


def synthetic_run(seconds: float, t0: int = 1_700_000_000_000_000_000,
                  topics: dict[str, tuple[MessageType, float]] | None = None,
                  seed: int = 0) -> Iterator[tuple[str, MessageType, np.ndarray]]:
    """(topic, type, record) of a default-rate run of ``seconds``, in stamp order.

    The record is reused between items of one topic: copy it to keep it."""
    topics = default_topics() if topics is None else topics
    rng = np.random.default_rng(seed)
    items = []
    for topic, (_, rate) in topics.items():
        n = int(seconds * rate)
        items += [(round(k * 1e9 / rate), topic) for k in range(n)]
    items.sort()
    seqs = dict.fromkeys(topics, 0)
    templates = {topic: mtype.zeros() for topic, (mtype, _) in topics.items()}
    for offset, topic in items:
        mtype = topics[topic][0]
        rec = templates[topic]
        seqs[topic] += 1
        rec["header"]["stamp"] = t0 + offset
        rec["header"]["seq"] = seqs[topic]
        _fill(topic, mtype, rec, offset * 1e-9, rng)
        yield topic, mtype, rec


def write_synthetic(path: str | Path, seconds: float, **recorder_args: object) -> McapRecorder:
    """Record a synthetic default-rate run into ``path`` (closed on return)."""
    rec = McapRecorder(path, **recorder_args)
    try:
        for topic, mtype, record in synthetic_run(seconds):
            rec.feed(topic, mtype, record)
            while rec.pending > 10_000:  # keep the queue bounded while generating
                time.sleep(0.001)
    finally:
        rec.close()
    return rec


def default_rate_hz() -> float:
    """Records per second of the default run."""
    return sum(rate for _, rate in default_topics().values())


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=20.0,
                        help="length of the synthetic run fed at full speed (default 20)")
    parser.add_argument("--info-minutes", type=float, default=10.0,
                        help="length of the log `inhand info` is timed on (0 = skip; default 10)")
    parser.add_argument("--bus-x", type=float, default=10.0,
                        help="also publish the synthetic run on a real bus at this multiple of "
                             "the default rate to a recorder process (0 = skip; default 10)")
    parser.add_argument("--bus-seconds", type=float, default=5.0,
                        help="wall time of the bus measurement (default 5)")


def bench_bus(speedup: float, seconds: float, tmp: Path) -> dict:
    """Publish the synthetic run ``speedup`` x faster than real time on a real zenoh bus to a
    RecorderNode in its own process; count what reached the file."""
    import os
    import signal
    import subprocess
    import sys

    from inhand.runtime.bus import Bus
    from inhand.runtime.launchfile import NodeSpec
    from inhand.runtime.logread import LogReader
    from inhand.runtime.session import free_port
    from inhand.runtime.shm import remove_segments

    run_id, endpoint = f"benchrec{os.getpid()}", f"tcp/127.0.0.1:{free_port()}"
    out = tmp / "bus.mcap"
    spec = NodeSpec(name="recorder_under_test", target="inhand.runtime.recorder:RecorderNode",
                    kind="class", period=0.5, budget=0.5, params={"path": str(out)})
    bus = Bus(run_id, listen=endpoint)
    proc = subprocess.Popen([sys.executable, "-P", "-m", "inhand.runtime.host", "--run-id", run_id,
                             "--connect", endpoint, "--spec", spec.to_json()],
                            stderr=subprocess.DEVNULL)
    try:
        pubs = {t: bus.publisher(t, m) for t, (m, _) in default_topics().items()}
        ready = bus.subscriber("status/recorder_under_test", messages.status())
        deadline = time.monotonic() + 30
        while ready.latest() is None and time.monotonic() < deadline:
            ready.wait(0.1)
        time.sleep(0.5)  # let the recorder discover the publishers
        published = 0
        start = time.perf_counter()
        for topic, _, rec in synthetic_run(seconds * speedup):
            due = (int(rec["header"]["stamp"]) - 1_700_000_000_000_000_000) * 1e-9 / speedup
            lag = due - (time.perf_counter() - start)
            if lag > 0:
                time.sleep(lag)
            pubs[topic].publish(rec, stamp=int(rec["header"]["stamp"]))
            published += 1
        elapsed = time.perf_counter() - start
        time.sleep(1.0)
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        bus.close()
        remove_segments(run_id)
    reader = LogReader(out)
    recorded = sum(len(reader.decode(t)[0]) for t in pubs if t in reader.topics())
    return {"bus_x_default_rate": speedup, "bus_published": published,
            "bus_recorded": recorded, "bus_lost": published - recorded,
            "bus_publish_msgs_per_s": published / elapsed,
            "bus_recorded_msgs_per_s": recorded / elapsed}


def run(args: argparse.Namespace) -> dict:
    from inhand.runtime.loginfo import summarize
    from inhand.runtime.logread import open_log

    records = list(synthetic_run(args.seconds))
    copies = [(t, m, np.array(r, copy=True)) for t, m, r in records]
    payload = sum(m.itemsize for _, m, _ in copies)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        rec = McapRecorder(path)
        start = time.perf_counter()
        for topic, mtype, record in copies:
            rec.feed(topic, mtype, record)
        rec.close()
        elapsed = time.perf_counter() - start
        size = path.stat().st_size
        stats = rec.stats()
        figures = {
            "records": len(copies),
            "dropped": stats["dropped"],
            "msgs_per_s": len(copies) / elapsed,
            "mcap_msgs_per_s": stats["written"] / elapsed,
            "payload_mb_per_s": payload / elapsed / 1e6,
            "file_mb_per_s": size / elapsed / 1e6,
            "default_rate_msgs_per_s": default_rate_hz(),
            "x_default_rate": len(copies) / elapsed / default_rate_hz(),
            "compression_ratio": payload / size,
        }
        if args.info_minutes > 0:
            long_path = Path(tmp) / "long.mcap"
            write_synthetic(long_path, args.info_minutes * 60)
            start = time.perf_counter()
            info = summarize(open_log(long_path))
            figures["info_s"] = time.perf_counter() - start
            figures["info_log_mb"] = long_path.stat().st_size / 1e6
            figures["info_log_messages"] = info["messages"]
        if args.bus_x > 0:
            figures.update(bench_bus(args.bus_x, args.bus_seconds, Path(tmp)))
    return figures
