"""`inhand info` and the log reader on complete, truncated, damaged and foreign files."""

from __future__ import annotations

import json
import os
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import Writer

from inhand.bench.recorder import synthetic_run, write_synthetic
from inhand.core import messages
from inhand.core.errors import UserError
from inhand.runtime.loginfo import repair, summarize
from inhand.runtime.logread import LogReader, open_log
from inhand.runtime.recorder import McapRecorder

SECONDS = 3.0


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A complete log: the synthetic default run plus supervisor events, in small chunks."""
    path = tmp_path_factory.mktemp("info") / "run.mcap"
    rec = McapRecorder(path, chunk_size=20_000)
    rec.metadata("run", {"launch_name": "synthetic", "run_id": "r1", "clock": "wall"})
    rec.attachment("launch.yaml", "application/yaml", b"name: synthetic\n")
    t0 = None
    for topic, mtype, record in synthetic_run(SECONDS):
        t0 = t0 or int(record["header"]["stamp"])
        rec.feed(topic, mtype, record)
    for i, (kind, node) in enumerate([("restart", "planner"), ("safe_stop", "supervisor")]):
        ev = messages.event().zeros()
        ev["header"]["stamp"], ev["header"]["seq"] = t0 + (i + 1) * 10**9, i + 1
        ev["kind"], ev["node"], ev["text"] = kind.encode(), node.encode(), b"why"
        rec.feed("events", messages.event(), ev)
    rec.close()
    return path


def _chunks(path: Path, lengths: bool = False) -> list:
    """Offsets (or (offset, record length)) of the chunk records of a file."""
    data = path.read_bytes()
    pos, out = 8, []
    while pos < len(data) - 8:
        op, length = struct.unpack_from("<BQ", data, pos)
        if op == 0x06:
            out.append((pos, 9 + length) if lengths else pos)
        if op == 0x0F:
            break
        pos += 9 + length
    return out


def _ages(path: Path) -> np.ndarray:
    """The joint commands' state_age values of a log [s]."""
    _, commands, _ = LogReader(path).decode("joint_command")
    return np.asarray(commands["state_age"], dtype=float)


def _cli(inhand_cmd: list[str], *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*inhand_cmd, *args], capture_output=True, text=True, timeout=120)


def test_info_of_a_complete_log(log: Path, inhand_cmd: list[str]) -> None:
    result = _cli(inhand_cmd, "info", str(log), "--json")
    assert result.returncode == 0, result.stderr
    info = json.loads(result.stdout)
    assert not info["truncated"] and info["bad_chunks"] == []
    topics = info["topics"]
    assert topics["joint_state"]["count"] == int(SECONDS * 60)
    assert topics["joint_state"]["rate_hz"] == pytest.approx(60.0)
    assert topics["plan"]["rate_hz"] == pytest.approx(10.0)
    assert topics["object_pose/tf"]["view_of"] == "object_pose"
    assert info["duration_s"] == pytest.approx(SECONDS - 1 / 60, abs=0.05)
    planner = info["nodes"]["planner"]
    assert planner["heartbeats"] == int(SECONDS * 4)
    assert planner["late_p50_ms"] == pytest.approx(0.2)
    assert 1.0 <= planner["late_p99_ms"] <= 1.1
    assert info["event_counts"] == {"restart": 1, "safe_stop": 1}
    assert [e["node"] for e in info["events"]] == ["planner", "supervisor"]
    assert info["drops"]["dropped"] == 0
    assert info["run"]["launch_name"] == "synthetic" and info["launch_attached"]
    latency = info["sensor_to_command"]        # the synthetic commands' ages: 1 .. 5 ms
    ages = _ages(log)
    assert latency["count"] == len(ages) == topics["joint_command"]["count"]
    assert latency["p50_ms"] == pytest.approx(np.percentile(ages, 50) * 1e3)
    assert latency["p99_ms"] == pytest.approx(np.percentile(ages, 99) * 1e3)
    assert latency["max_ms"] == pytest.approx(5.0)
    text = _cli(inhand_cmd, "info", str(log))
    assert "sensor to command: p50" in text.stdout
    assert text.returncode == 0 and "complete" in text.stdout and "planner" in text.stdout
    assert "restart 1" in text.stdout


@pytest.mark.parametrize("fraction", [0.3, 0.75, 0.999])
def test_truncated_file_is_read_and_flagged(log: Path, tmp_path: Path, fraction: float) -> None:
    data = log.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * fraction)])
    full = LogReader(log)
    reader = LogReader(cut)
    assert reader.recovery.truncated
    assert 0 < reader.message_count <= full.message_count
    assert "TRUNCATED" in reader.recovery.summary()
    # what was recovered is exactly a prefix-in-time of each topic's records
    _, got, bad = reader.decode("joint_state")
    _, want, _ = full.decode("joint_state")
    assert bad == 0 and got.tobytes() == want[: len(got)].tobytes()
    assert summarize(reader)["truncated"]


def test_partial_last_chunk_is_recovered(tmp_path: Path) -> None:
    """An uncompressed chunk cut in the middle yields its complete records (zstd chunks
    yield their complete 128 KiB blocks)."""
    log = tmp_path / "plain.mcap"
    write_synthetic(log, 1.0, compression="none")
    data = log.read_bytes()
    last, length = max(_chunks(log, lengths=True), key=lambda c: c[1])  # the biggest chunk
    cut = tmp_path / "partial.mcap"
    cut.write_bytes(data[: last + length * 3 // 4])
    before = tmp_path / "before.mcap"
    before.write_bytes(data[:last])
    reader = LogReader(cut)
    assert reader.recovery.partial_chunk
    assert reader.message_count > LogReader(before).message_count


def test_flipped_bytes_skip_only_the_bad_chunk(log: Path, tmp_path: Path) -> None:
    data = bytearray(log.read_bytes())
    chunks = _chunks(log)
    assert len(chunks) >= 3
    data[chunks[1] + 100] ^= 0xFF  # inside the compressed records
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(bytes(data))
    full, reader = LogReader(log), LogReader(bad)
    assert len(reader.recovery.bad_chunks) == 1 and f"offset {chunks[1]}" in \
        reader.recovery.bad_chunks[0]
    assert 0 < reader.message_count < full.message_count
    assert reader.recovery.expected_messages == full.message_count
    assert "bad chunk" in reader.recovery.summary()


def test_damaged_chunk_length_resynchronises(log: Path, tmp_path: Path) -> None:
    data = bytearray(log.read_bytes())
    chunks = _chunks(log)
    data[chunks[1] + 5] ^= 0x40  # the record length: the next record start is lost
    bad = tmp_path / "length.mcap"
    bad.write_bytes(bytes(data))
    reader = LogReader(bad)
    assert reader.recovery.damaged_records and reader.recovery.complete
    # everything but the damaged chunk is still there
    full = LogReader(log)
    assert 0 < reader.message_count < full.message_count
    assert reader.message_count > full.message_count * (len(chunks) - 3) / len(chunks)


def test_first_chunk_lost_in_a_truncated_file_keeps_channels(log: Path, tmp_path: Path) -> None:
    """The channel copies outside chunks name the channels when their chunk is lost."""
    data = bytearray(log.read_bytes())
    chunks = _chunks(log)
    data[chunks[0] + 200] ^= 0xFF
    cut = tmp_path / "first.mcap"
    cut.write_bytes(bytes(data[: chunks[-1]]))
    reader = LogReader(cut)
    assert reader.recovery.bad_chunks and reader.recovery.unknown_channel_messages == 0
    assert len(reader.decode("joint_state")[1]) > 0


def test_repair_makes_a_complete_indexed_file(log: Path, tmp_path: Path,
                                              inhand_cmd: list[str]) -> None:
    data = log.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    result = _cli(inhand_cmd, "info", str(cut), "--repair")
    assert result.returncode == 0, result.stderr
    fixed = tmp_path / "cut.repaired.mcap"
    reader, source = LogReader(fixed), LogReader(cut)
    assert reader.recovery.complete and reader.message_count == source.message_count
    for topic in ("joint_state", "plan", "status/planner", "tactile/points"):
        if topic.endswith("points"):
            assert reader.topics()[topic][0].count == source.topics()[topic][0].count
            continue
        assert reader.decode(topic)[1].tobytes() == source.decode(topic)[1].tobytes()
    assert reader.metadata["run"] == source.metadata["run"] == {
        "launch_name": "synthetic", "run_id": "r1", "clock": "wall"}
    assert reader.attachments == source.attachments
    assert "repair" in reader.metadata
    # the standard reader agrees that it is indexed
    from mcap.reader import make_reader

    with open(fixed, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary.statistics.message_count == source.message_count
    assert summary.chunk_indexes
    with pytest.raises(UserError, match="overwrite"):
        repair(source, cut)


def test_repair_refuses_an_out_that_is_a_link_to_its_input(log: Path, tmp_path: Path,
                                                          inhand_cmd: list[str]) -> None:
    data = log.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    hard = tmp_path / "hard.mcap"
    os.link(cut, hard)                                    # another name of the same file
    result = _cli(inhand_cmd, "info", str(cut), "--repair", str(hard))
    assert result.returncode == 2 and result.stderr.count("\n") == 1
    assert "would overwrite its input" in result.stderr
    assert cut.read_bytes() == data[: len(data) * 2 // 3]   # not truncated


def test_unknown_schema_is_listed_not_decoded(tmp_path: Path, inhand_cmd: list[str]) -> None:
    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("thing", "jsonschema", b'{"type": "object"}')
        cid = w.register_channel("thing", "json", sid)
        for i in range(5):
            w.add_message(cid, i, b'{"a": 1}', i)
        w.finish()
    result = _cli(inhand_cmd, "info", str(path), "--json")
    assert result.returncode == 0, result.stderr
    info = json.loads(result.stdout)
    assert info["topics"]["thing"]["count"] == 5
    assert not info["topics"]["thing"]["decodable"]
    assert "unknown schema" in info["topics"]["thing"]["type"]
    with pytest.raises(UserError, match="unknown schema"):
        open_log(path).decode("thing")


@pytest.mark.parametrize("content", [b"", b"hello, this is not a log\n" * 10,
                                     b"\x89MCAP0\r\n", b"\x89MCAP0\r\n\x01\x05"])
def test_bad_files_fail_with_one_line(tmp_path: Path, inhand_cmd: list[str],
                                      content: bytes) -> None:
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    for verb in (["info"], ["info", "--repair"]):
        result = _cli(inhand_cmd, *verb, str(path))
        assert result.returncode == 2
        assert "Traceback" not in result.stderr
        assert result.stderr.startswith("inhand: error:") and result.stderr.count("\n") == 1


def test_a_complete_empty_log_is_not_an_error(tmp_path: Path, inhand_cmd: list[str]) -> None:
    path = tmp_path / "empty.mcap"
    McapRecorder(path).close()
    result = _cli(inhand_cmd, "info", str(path), "--json")
    assert result.returncode == 0, result.stderr
    info = json.loads(result.stdout)
    assert info["messages"] == 0 and not info["truncated"] and info["topics"] == {}
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:-40])  # the same without its footer: nothing to recover
    assert _cli(inhand_cmd, "info", str(cut)).returncode == 2


def test_missing_and_directory_fail_cleanly(tmp_path: Path, inhand_cmd: list[str]) -> None:
    for target in (tmp_path / "nope.mcap", tmp_path):
        result = _cli(inhand_cmd, "info", str(target))
        assert result.returncode == 2 and "Traceback" not in result.stderr
        assert "inhand: error:" in result.stderr


def test_drops_from_the_recorder_show(tmp_path: Path) -> None:
    path = tmp_path / "drops.mcap"
    rec = write_synthetic(path, 1.0)
    assert rec.dropped == 0
    info = summarize(LogReader(path))
    assert info["drops"]["dropped"] == 0 and info["drops"]["seq_gaps"] == {}
    assert np.isclose(info["topics"]["joint_command"]["rate_hz"], 30.0)


def test_damaged_message_index_falls_back_to_walking_the_chunk(log: Path,
                                                              tmp_path: Path) -> None:
    """Message indexes carry no CRC: a wrong offset in one must not lose or invent messages."""
    data = bytearray(log.read_bytes())
    pos, hits = 8, 0
    while pos < len(data) - 8 and hits < 3:
        op, length = struct.unpack_from("<BQ", data, pos)
        if op == 0x07 and length > 6 + 16:
            data[pos + 9 + 6 + 8 + 8] ^= 0x10  # the first entry's offset
            hits += 1
        if op == 0x0F:
            break
        pos += 9 + length
    assert hits == 3
    bad = tmp_path / "index.mcap"
    bad.write_bytes(bytes(data))
    full, reader = LogReader(log), LogReader(bad)
    assert reader.message_count == full.message_count and not reader.recovery.bad_chunks
    for topic in ("joint_state", "plan", "status/sim"):
        assert reader.decode(topic)[1].tobytes() == full.decode(topic)[1].tobytes()


def test_reader_can_keep_only_some_data(log: Path) -> None:
    full = LogReader(log)
    lean = LogReader(log, keep=lambda ch: ch.topic.startswith(("status/", "events")))
    assert lean.message_count == full.message_count
    assert lean.decode("status/sim")[1].tobytes() == full.decode("status/sim")[1].tobytes()
    assert lean.topics()["plan"][0].count == full.topics()["plan"][0].count
    with pytest.raises(UserError, match="not kept"):
        lean.decode("plan")
    assert summarize(lean)["nodes"] == summarize(full)["nodes"]


def test_sensor_to_command_of_a_run_over_two_hosts_takes_the_clock_offset_out(
        tmp_path: Path) -> None:
    """The controller runs on host arm, whose clock is 7 ms ahead of the supervisor's, where
    the sensor runs: its state_age (its clock less the joint_state's stamp) holds those 7 ms,
    which inhand info takes out (the clock event of the run)."""
    path = tmp_path / "split.mcap"
    rec = McapRecorder(path)
    rec.metadata("run", {"launch_name": "split", "run_id": "r2", "clock": "wall"})
    rec.attachment("launch.yaml", "application/yaml", (
        b"name: split\n"
        b"hosts: {arm: {endpoint: 'tcp/10.0.0.2:7448', secret_file: s}}\n"
        b"nodes:\n"
        b"  sensor: {class: 'inhand.runtime.demo:Sensor', params: {n_joints: 4}}\n"
        b"  controller: {class: 'inhand.runtime.demo:Controller', params: {n_joints: 4},"
        b" host: arm}\n"))
    ev = messages.event().zeros()
    ev["header"]["stamp"], ev["header"]["seq"] = 10**9, 1
    ev["kind"], ev["node"] = b"clock", b"supervisor"
    ev["text"] = b"host arm: clock offset +7.000 ms (round trip 0.200 ms)"
    rec.feed("events", messages.event(), ev)
    true_ages = np.linspace(1e-3, 5e-3, 50)
    command = messages.joint_command(4)
    for i, age in enumerate(true_ages):
        cmd = command.zeros()
        cmd["header"]["stamp"], cmd["header"]["seq"] = 2 * 10**9 + i * 10**7, i + 1
        cmd["state_age"] = age + 7e-3
        rec.feed("joint_command", command, cmd)
    rec.close()
    latency = summarize(LogReader(path))["sensor_to_command"]
    assert latency["count"] == len(true_ages)
    assert latency["p50_ms"] == pytest.approx(np.percentile(true_ages, 50) * 1e3)
    assert latency["max_ms"] == pytest.approx(5.0)


def _heartbeats(path: Path, mtype: messages.MessageType, beats: list[tuple[int, int]]) -> None:
    """A log of ``status/tracker`` heartbeats of ``mtype``, one per (pid, count): every count
    field of the type holds the count."""
    rec = McapRecorder(path)
    for i, (pid, count) in enumerate(beats):
        hb = mtype.zeros()
        hb["header"]["stamp"], hb["header"]["seq"] = (i + 1) * 250_000_000, i + 1
        hb["pid"], hb["period"], hb["rate"] = pid, 1 / 30, 30.0
        for field in ("ticks", "overruns", "skipped", "rejected", "untriggered"):
            if field in mtype.dtype.names:
                hb[field] = count
        rec.feed("status/tracker", mtype, hb)
    rec.close()


def test_untriggered_steps_sum_over_processes_and_older_heartbeats_show_none(
        tmp_path: Path, inhand_cmd: list[str]) -> None:
    # counters restart with a process: the last heartbeat of each pid counts
    new = tmp_path / "new.mcap"
    _heartbeats(new, messages.status(), [(10, 1), (10, 4), (11, 2)])
    tracker = summarize(LogReader(new))["nodes"]["tracker"]
    assert (tracker["untriggered"], tracker["ticks"], tracker["bus_rejected"]) == (6, 6, 0)
    # a log from before the heartbeat had untriggered and bus_rejected
    fields = [(n, messages.status().dtype[n]) for n in messages.status().dtype.names
              if n not in ("header", "untriggered", "bus_rejected")]
    old = tmp_path / "old.mcap"
    _heartbeats(old, messages.define("status", fields), [(10, 3)])
    tracker = summarize(LogReader(old))["nodes"]["tracker"]
    assert (tracker["untriggered"], tracker["bus_rejected"], tracker["ticks"]) == (None, None, 3)
    text = _cli(inhand_cmd, "info", str(old))
    assert text.returncode == 0, text.stderr
    header, row = [line.split() for line in text.stdout.splitlines()
                   if line.startswith("  node ") or line.startswith("  tracker ")]
    assert row[header.index("untrig") - 1] == "-"     # ("rate Hz" is two words)
