"""The recorder: lossless, counts drops and gaps, flushes often, survives SIGKILL (real
processes, real zenoh bus, real MCAP files)."""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from inhand.bench.recorder import default_topics
from inhand.core import messages
from inhand.runtime.logread import LogReader
from inhand.runtime.recorder import (
    McapRecorder,
    default_path,
    launch_name_of,
    launch_text,
    unused_path,
)


def _js(seq: int, stamp: int, n: int = 16) -> np.ndarray:
    rec = messages.joint_state(n).zeros()
    rec["header"]["seq"], rec["header"]["stamp"] = seq, stamp
    rec["q"] = np.linspace(-1, 1, n) * seq
    rec["q"][0] = np.nan
    rec["dq"][1] = -np.inf
    return rec


def _wait(predicate, timeout: float = 20.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.02)
    return predicate()


def test_records_read_back_bit_identical(tmp_path: Path) -> None:
    path = tmp_path / "a.mcap"
    rec = McapRecorder(path)
    mtype = messages.joint_state(16)
    sent = [_js(i, 1_000 + i) for i in range(1, 301)]
    for r in sent:
        rec.feed("joint_state", mtype, r)
    rec.close()
    reader = LogReader(path)
    times, got, bad = reader.decode("joint_state")
    assert bad == 0 and reader.recovery.complete
    assert got.tobytes() == b"".join(r.tobytes() for r in sent)
    assert times.tolist() == [1_000 + i for i in range(1, 301)]  # log time = header stamp
    assert reader.metadata["recorder"]["dropped"] == "0"
    assert reader.metadata["recorder"]["written"] == "300"


def test_unstamped_records_get_the_receive_time_under_the_wall_clock(tmp_path: Path) -> None:
    mtype = messages.joint_state(4)
    for wall, path in ((True, tmp_path / "w.mcap"), (False, tmp_path / "l.mcap")):
        rec = McapRecorder(path, wall_clock=wall)
        before = time.time_ns()
        rec.feed("joint_state", mtype, _js(1, 0, 4))
        rec.close()
        times = LogReader(path).decode("joint_state")[0]
        assert (times[0] >= before) if wall else (times[0] == 0)


def test_full_queue_drops_and_counts(tmp_path: Path) -> None:
    rec = McapRecorder(tmp_path / "d.mcap", queue_max=0)
    mtype = messages.joint_state(4)
    for i in range(1, 11):
        rec.feed("joint_state", mtype, _js(i, i, 4))
    rec.close()
    assert rec.dropped == 10 and rec.dropped_by_topic["joint_state"] == 10
    reader = LogReader(tmp_path / "d.mcap")
    assert reader.message_count == 0
    assert reader.metadata["recorder"]["dropped"] == "10"
    assert reader.metadata["recorder"]["dropped.joint_state"] == "10"


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="no /dev/full on this system")
def test_a_full_disk_stops_writing_and_counts_drops() -> None:
    rec = McapRecorder("/dev/full", flush_period=0.01, exclusive=False)
    mtype = messages.joint_state(4)
    rec.feed("joint_state", mtype, _js(1, 1, 4))
    assert _wait(lambda: rec.error is not None)
    assert isinstance(rec.error, OSError)
    for i in range(2, 6):
        rec.feed("joint_state", mtype, _js(i, i, 4))
    assert rec.dropped >= 4
    rec.close()  # does not raise


def test_sequence_gaps_are_counted(tmp_path: Path) -> None:
    rec = McapRecorder(tmp_path / "g.mcap")
    mtype = messages.joint_state(4)
    for seq in (1, 2, 5, 6, 10):
        rec.feed("joint_state", mtype, _js(seq, seq, 4))
    rec.close()
    assert rec.seq_gaps == {"joint_state": 2 + 3}
    assert LogReader(tmp_path / "g.mcap").metadata["recorder"]["seq_gaps.joint_state"] == "5"


def test_flushed_data_is_readable_while_recording(tmp_path: Path) -> None:
    """After a flush the file on disk (no summary yet) already holds every fed record."""
    path = tmp_path / "live.mcap"
    rec = McapRecorder(path, flush_period=0.05)
    try:
        mtype = messages.joint_state(16)
        for i in range(1, 51):
            rec.feed("joint_state", mtype, _js(i, i))
        assert _wait(lambda: rec.pending == 0 and rec.flushes >= 2)
        reader = LogReader(path)
        assert reader.recovery.truncated
        assert reader.decode("joint_state")[1]["header"]["seq"].tolist() == list(range(1, 51))
    finally:
        rec.close()
    assert LogReader(path).recovery.complete


def test_launch_text_round_trips_a_resolved_launch_file() -> None:
    from inhand.runtime import launchfile

    source = """
name: t
clock: lockstep
duration: 2
nodes:
  sensor: {class: "inhand.runtime.demo:Sensor", rate: 60, params: {n_joints: 4}, realtime: spin}
  controller: {class: "inhand.runtime.demo:Controller", rate: 30, budget: 0.02, realtime: 5,
               trigger: joint_state}
"""
    spec = launchfile.load_text(source, overrides=["controller.gain=0.5"])
    again = launchfile.load_text(launch_text(spec))
    assert again.nodes == spec.nodes and again.clock == "lockstep" and again.duration == 2
    assert again.node("sensor").realtime == launchfile.SPIN
    assert again.node("controller").params["gain"] == 0.5
    assert again.node("controller").trigger == "joint_state" and \
        again.node("sensor").trigger == ""


def test_launch_name_from_a_supervisor_run_id() -> None:
    assert launch_name_of("sim_rotate_sphere-20261213-084723-dba774") == "sim_rotate_sphere"
    assert launch_name_of("custom") == "custom"


def test_bench_reports_throughput(inhand_cmd: list[str]) -> None:
    result = subprocess.run([*inhand_cmd, "bench", "recorder", "--json", "--seconds", "1",
                             "--info-minutes", "0", "--bus-x", "0"], capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    figures = json.loads(result.stdout)
    assert figures["records"] == sum(int(rate) for _, rate in default_topics().values())
    assert figures["dropped"] == 0 and figures["msgs_per_s"] > 0
    assert figures["payload_mb_per_s"] > 0


def test_a_planted_symlink_is_refused_and_nothing_is_written_through_it(tmp_path: Path) -> None:
    from nodectx import node_context

    from inhand.core.errors import UserError
    from inhand.runtime.loopback import LoopbackBus
    from inhand.runtime.recorder import RecorderNode

    runs = tmp_path / "runs"
    runs.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    (runs / "old.mcap").symlink_to(victim)                        # to a file of someone's
    planted = default_path(runs, "demo", when=0.0)
    planted.symlink_to(tmp_path / "elsewhere.mcap")                # dangling: would create it
    assert default_path(runs, "demo", when=0.0) == planted          # not stepped over
    for path in (runs / "old.mcap", planted):
        with pytest.raises(UserError, match=r"is a symbolic link \(to .*\): refusing to write "
                           r"through it; nothing was written") as info:
            McapRecorder(path)
        assert "\n" not in str(info.value) and str(path) in str(info.value)
    ctx = node_context(LoopbackBus(), RecorderNode, "recorder", clock="wall",
                       path=str(runs / "old.mcap"))
    with pytest.raises(UserError, match=r"old\.mcap is a symbolic link"):
        RecorderNode(ctx)                                          # exit code 2 in its host
    assert victim.read_text() == "precious" and not (tmp_path / "elsewhere.mcap").exists()
    assert sorted(p.name for p in runs.iterdir()) == sorted(["old.mcap", planted.name])


def test_a_name_taken_as_the_recorder_creates_its_file_is_stepped_over(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Another recorder creates the same name between this one's look (`unused_path`) and its
    exclusive create: this one takes the next name, the other's file is left alone."""
    from nodectx import node_context

    from inhand.runtime import recorder
    from inhand.runtime.loopback import LoopbackBus

    look, taken = recorder.unused_path, []

    def racing(path: str | Path) -> Path:
        free = look(path)
        if not taken:                                              # the other recorder
            free.write_bytes(b"theirs")
            taken.append(free)
        return free

    monkeypatch.setattr(recorder, "unused_path", racing)
    ctx = node_context(LoopbackBus(), recorder.RecorderNode, "recorder", clock="wall",
                       path=str(tmp_path / "run.mcap"))
    node = recorder.RecorderNode(ctx)
    node.close()
    assert taken == [tmp_path / "run.mcap"] and taken[0].read_bytes() == b"theirs"
    assert node.recorder.path == tmp_path / "run-1.mcap"
    assert LogReader(node.recorder.path).recovery.complete


def test_default_path_names_launch_and_utc_time(tmp_path: Path) -> None:
    first = default_path(tmp_path, "demo", when=0.0)
    assert first == tmp_path / "demo-19700101T000000Z.mcap"
    first.touch()
    assert default_path(tmp_path, "demo", when=0.0) == tmp_path / "demo-19700101T000000Z-1.mcap"
    (tmp_path / "x.mcap").touch()
    (tmp_path / "x-1.mcap").touch()
    assert unused_path(tmp_path / "x.mcap") == tmp_path / "x-2.mcap"


# --- real processes -----------------------------------------------------------------------------

def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start_recorder(run_id: str, endpoint: str, params: dict) -> subprocess.Popen:
    from inhand.runtime.launchfile import NodeSpec

    spec = NodeSpec(name="recorder", target="inhand.runtime.recorder:RecorderNode", kind="class",
                    period=0.5, budget=0.5, params=params)
    return subprocess.Popen([sys.executable, "-P", "-m", "inhand.runtime.host", "--run-id", run_id,
                             "--connect", endpoint, "--spec", spec.to_json()],
                            stderr=subprocess.PIPE, text=True)


def _stop(proc: subprocess.Popen, run_id: str) -> str:
    """Make sure the process is gone and its shared memory too (as the supervisor does)."""
    from inhand.runtime.shm import remove_segments

    if proc.poll() is None:
        proc.kill()
    try:
        _, err = proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
    remove_segments(run_id, proc.pid)
    return err or ""


def _publish_until(pub, predicate, stamps: list[int], period: float = 0.01,
                   timeout: float = 30.0) -> None:
    end = time.monotonic() + timeout
    while not predicate() and time.monotonic() < end:
        rec = pub.loan()
        rec["q"] = np.arange(rec["q"].size) * 0.1
        rec["q"][0] = np.nan
        stamp = time.time_ns()
        pub.publish(stamp=stamp)
        stamps.append(stamp)
        time.sleep(period)


@pytest.mark.slow
def test_recorder_node_records_the_bus(tmp_path: Path) -> None:
    from inhand.runtime.bus import Bus

    endpoint, run_id = f"tcp/127.0.0.1:{_port()}", f"rec{os.getpid()}a"
    out = tmp_path / "node.mcap"
    bus = Bus(run_id, listen=endpoint)
    proc = _start_recorder(run_id, endpoint, {"path": str(out), "launch": "name: t\n",
                                              "launch_name": "t"})
    try:
        pub = bus.publisher("joint_state", messages.joint_state(16))
        status = bus.subscriber("status/recorder", messages.status())
        assert _wait(lambda: status.latest() is not None), "recorder never came up"
        stamps: list[int] = []
        _publish_until(pub, lambda: len(stamps) >= 100, stamps)
        time.sleep(1.0)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
    finally:
        err = _stop(proc, run_id)
        bus.close()
    reader = LogReader(out)
    assert reader.recovery.complete, err
    times, recs, _ = reader.decode("joint_state")
    assert len(recs) >= 90, err  # the first records may precede the recorder's subscription
    assert set(times.tolist()) <= set(stamps)
    assert np.isnan(recs["q"][:, 0]).all() and (recs["q"][:, 1:] == np.arange(1, 16) * 0.1).all()
    assert "status/recorder" in reader.topics()
    assert reader.metadata["run"]["launch_name"] == "t"
    assert reader.metadata["run"]["inhand_version"]
    assert reader.attachments == [("launch.yaml", "application/yaml", b"name: t\n")]


@pytest.mark.slow
def test_sigkill_loses_at_most_about_a_second(tmp_path: Path) -> None:
    from inhand.runtime.bus import Bus

    endpoint, run_id = f"tcp/127.0.0.1:{_port()}", f"rec{os.getpid()}k"
    out = tmp_path / "killed.mcap"
    bus = Bus(run_id, listen=endpoint)
    proc = _start_recorder(run_id, endpoint, {"path": str(out)})  # default flush period
    try:
        pub = bus.publisher("joint_state", messages.joint_state(16))
        status = bus.subscriber("status/recorder", messages.status())
        assert _wait(lambda: status.latest() is not None), "recorder never came up"
        stamps: list[int] = []
        _publish_until(pub, lambda: len(stamps) >= 300, stamps)
        killed_at = time.time_ns()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        _stop(proc, run_id)
        bus.close()
    reader = LogReader(out)
    assert reader.recovery.truncated
    times, _, bad = reader.decode("joint_state")
    assert bad == 0 and len(times) > 0
    lost_s = (killed_at - int(times.max())) * 1e-9
    print(f"recovered {len(times)} of {len(stamps)} records; last {lost_s:.3f} s lost")
    assert lost_s <= 1.5, reader.recovery.summary()


def test_a_recorder_whose_start_fails_leaves_a_complete_file(tmp_path: Path) -> None:
    """A start cut short once the file exists (here its bus subscription refused; in a run,
    the node host's StartInterrupted on a SIGTERM while the node is built) still closes the
    file with its summary and stops its live view: never a truncated stub among the run's
    logs, nor a server serving nothing."""
    from nodectx import node_context

    from inhand.core.errors import UserError
    from inhand.runtime.bus import Bus
    from inhand.runtime.recorder import RecorderNode

    out = tmp_path / "cut.mcap"
    bus = Bus(f"rec{os.getpid()}c")
    port = _port()
    ctx = node_context(bus, RecorderNode, "recorder", path=str(out),
                       foxglove=importlib.util.find_spec("foxglove") is not None,
                       foxglove_port=port)
    bus.close()
    with pytest.raises(UserError, match="closed"):
        RecorderNode(ctx)
    reader = LogReader(out)
    assert reader.recovery.complete and reader.metadata["run"]["run_id"] == bus.run_id
    def free() -> bool:
        with socket.socket() as probe:
            try:
                probe.bind(("127.0.0.1", port))
            except OSError:
                return False
            return True

    assert _wait(free, 10.0)            # the live view's port is free again (its server stopped)
