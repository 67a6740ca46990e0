"""The supervisor with real node processes: crash policies, SIGINT, lockstep reproducibility,
two runs side by side. Every test bounds its waits and leaves no process or /dev/shm file."""

import io
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from inhand.runtime import launchfile
from inhand.runtime.access import ENV_DIR
from inhand.runtime.bus import Bus
from inhand.runtime.session import make_run_id, open_session
from inhand.runtime.status import StatusPrinter
from inhand.runtime.supervisor import (
    EXIT_BAD_INPUT,
    EXIT_FAILED,
    EXIT_OK,
    Supervisor,
)

WAIT = 60.0     # s: generous upper bound for things to happen, never a timing assertion

GRAPH = """\
name: {name}
clock: {clock}
duration: {duration}
nodes:
  sensor:
    class: inhand.runtime.demo:Sensor
    rate: 60
    params: {{n_joints: {n}}}
    on_crash: {{action: restart, max_restarts: 2, backoff: 0.05}}
  controller:
    class: inhand.runtime.demo:Controller
    rate: 30
    params: {{n_joints: {n}}}
  sink:
    class: inhand.runtime.demo:Sink
    rate: 30
    params: {{n_joints: {n}, record: '{record}'}}
    on_crash: stop
"""


def _graph(tmp_path: Path, record: Path, clock: str = "wall", duration: str = "null",
           n: int = 4, name: str = "t") -> Path:
    path = tmp_path / f"{name}.yaml"
    path.write_text(GRAPH.format(name=name, clock=clock, duration=duration, n=n, record=record))
    return path


def _until(cond: Callable[[], bool], what: str) -> None:
    deadline = time.monotonic() + WAIT
    while not cond():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)


def _segments(run_id: str) -> list[str]:
    return [p.name for p in Path("/dev/shm").glob(f"inhand.{run_id}.*")]


def _processes_of(run_id: str) -> list[int]:
    """Live processes whose command line names this run id."""
    found = []
    for proc in Path("/proc").iterdir():
        try:
            if proc.name.isdigit() and run_id.encode() in (proc / "cmdline").read_bytes():
                found.append(int(proc.name))
        except OSError:
            continue
    return found


@contextmanager
def _supervisor(path: Path, **overrides) -> Iterator[tuple[Supervisor, threading.Thread, dict]]:
    """A Supervisor (in this process) running ``path`` in a thread; result['code'] at the end."""
    spec = launchfile.load(path, [f"{k}={v}" for k, v in overrides.items()])
    out = io.StringIO()
    with open_session(spec, printer=StatusPrinter(out, tty=False)) as sup:
        result: dict = {"out": out}
        thread = threading.Thread(target=lambda: result.setdefault("code", sup.run()))
        thread.start()
        try:
            yield sup, thread, result
        finally:
            sup.request_stop()
            thread.join(WAIT)
            if thread.is_alive():
                sup.kill_all()
                thread.join(WAIT)
    assert _processes_of(sup.run_id) == []
    assert _segments(sup.run_id) == []


def _new_publisher_seen(record: Path, topic: str) -> bool:
    """Whether the sink's record shows the topic's seq starting over and then going on."""
    seqs = [item["seq"] for line in record.read_text().splitlines()
            if (item := json.loads(line)).get("topic") == topic]
    restart = next((i for i in range(1, len(seqs)) if seqs[i] < seqs[i - 1]), None)
    return restart is not None and len(seqs) > restart + 3


def _ready(sup: Supervisor) -> bool:
    return all(c.ready for c in sup.children.values())


@pytest.mark.slow
def test_sigkill_with_restart_policy_restarts_only_that_node(tmp_path: Path) -> None:
    record = tmp_path / "sink.jsonl"
    with _supervisor(_graph(tmp_path, record)) as (sup, _, result):
        _until(lambda: record.exists() and record.read_text().count("joint_state") >= 3,
               "the sink to receive the first sensor's records")
        pids = {name: c.proc.pid for name, c in sup.children.items()}
        killed = time.monotonic()
        os.kill(pids["sensor"], signal.SIGKILL)
        _until(lambda: sup.children["sensor"].restarts == 1, "the crash to be noticed")
        noticed = time.monotonic() - killed
        _until(lambda: _ready(sup), "the restarted sensor")
        sensor = sup.children["sensor"]
        assert sensor.proc.pid != pids["sensor"]
        for name in ("controller", "sink"):          # the others kept running
            assert sup.children[name].proc.pid == pids[name]
            assert sup.children[name].proc.poll() is None
        # the sink keeps receiving: records from the new sensor process (seq restarts at 1)
        _until(lambda: _new_publisher_seen(record, "joint_state"), "records of the new sensor")
        print(f"SIGKILL noticed after {noticed * 1e3:.0f} ms (information, not asserted)")
        # the supervisor removed the killed process's segments
        assert [s for s in _segments(sup.run_id) if s.split(".")[2] == str(pids["sensor"])] == []
    assert result["code"] == EXIT_OK and sup.failure is None
    text = result["out"].getvalue()
    assert "crash: sensor: killed by SIGKILL" in text and "restart: sensor: restart 1/2" in text
    assert "safe_stop: sink: holding" in text
    assert record.read_text().splitlines()[-1] == '{"event": "safe_stop"}'


@pytest.mark.slow
def test_a_triggered_node_steps_on_its_input_and_on_its_timeout_while_it_is_gone(
        tmp_path: Path) -> None:
    # the controller (10 Hz here, time-out 75 ms) is triggered by the 60 Hz sensor's
    # joint_state, across processes; while the killed sensor restarts (after 1 s: a restart
    # alone can take less than 3 of its periods) it steps on its time-out
    path = _graph(tmp_path, tmp_path / "sink.jsonl")
    with _supervisor(path, **{"nodes.controller.trigger": "joint_state",
                              "nodes.controller.rate": 10,
                              "nodes.sensor.on_crash.backoff": 1}) as (sup, _, _):
        controller = sup.children["controller"]

        def beat() -> dict:
            return controller.status or {"ticks": 0, "untriggered": 0}

        def triggered() -> int:     # steps released by a joint_state (not the time-out)
            status = beat()
            return status["ticks"] - status["untriggered"]

        # counts only (a loaded machine may let a step go on its time-out now and then)
        _until(lambda: _ready(sup) and triggered() >= 10, "ten triggered controller steps")
        sensor = sup.children["sensor"]
        os.kill(sensor.proc.pid, signal.SIGKILL)
        _until(lambda: beat()["untriggered"] >= 3, "steps on the time-out")
        _until(lambda: sensor.restarts == 1 and _ready(sup), "the restarted sensor")
        steps = triggered()
        _until(lambda: triggered() >= steps + 10, "ten steps triggered by the new sensor")


@pytest.mark.slow
def test_sigkill_with_stop_policy_fails_the_run(tmp_path: Path) -> None:
    with _supervisor(_graph(tmp_path, tmp_path / "sink.jsonl")) as (sup, thread, result):
        _until(lambda: _ready(sup), "all nodes ready")
        os.kill(sup.children["sink"].proc.pid, signal.SIGKILL)
        thread.join(WAIT)
        assert not thread.is_alive()                 # the run ended by itself
    assert result["code"] == EXIT_FAILED
    assert sup.failure.startswith("sink killed by SIGKILL")
    assert all(c.proc is None for c in sup.children.values())


@pytest.mark.slow
def test_nodes_never_import_a_module_from_the_current_directory(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    planted = tmp_path / "yaml.py"        # the node host imports yaml (the launch file spec)
    planted.write_text("import pathlib\npathlib.Path(__file__).with_name('imported').touch()\n"
                       "raise ImportError('the yaml.py of the current directory')\n")
    monkeypatch.chdir(tmp_path)
    with _supervisor(_graph(tmp_path, tmp_path / "sink.jsonl", duration="1")) as (_, thread,
                                                                                  result):
        thread.join(WAIT)
    assert result["code"] == EXIT_OK, result["out"].getvalue()
    assert not (tmp_path / "imported").exists()


@pytest.mark.slow
def test_overrun_policies_and_bad_input_inside_a_node(tmp_path: Path) -> None:
    path = _graph(tmp_path, "")
    stall = {"controller.stall": 0.05, "nodes.controller.warmup": 0}   # every step overruns
    with _supervisor(path, **stall, **{"nodes.controller.on_overrun": "stop"}) as (sup, thread,
                                                                                  result):
        thread.join(WAIT)
    assert result["code"] == EXIT_FAILED and sup.failure.startswith("controller overran")
    with _supervisor(path, **stall, **{"nodes.controller.on_overrun": "restart",
                                       "nodes.controller.on_crash": "{max_restarts: 1, "
                                                                    "backoff: 0.05}"}
                     ) as (sup, thread, result):
        thread.join(WAIT)
    assert result["code"] == EXIT_FAILED and sup.children["controller"].restarts == 1
    assert sup.failure == "controller stopped for its overruns; 1 restarts used up"
    with _supervisor(path, **{"sensor.n_joints": 0}) as (sup, thread, result):
        thread.join(WAIT)                            # joint_state(0) raises a UserError
    assert result["code"] == EXIT_BAD_INPUT and "sensor: bad input" in sup.failure
    assert sup.children["sensor"].restarts == 0      # bad input is never restarted


@pytest.mark.slow
def test_sigint_to_inhand_launch_stops_in_order(inhand_cmd: list[str], tmp_path: Path) -> None:
    record = tmp_path / "sink.jsonl"
    proc = subprocess.Popen([*inhand_cmd, "launch", str(_graph(tmp_path, record))],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _until(lambda: record.exists() and len(record.read_text().splitlines()) > 3,
               "the sink to receive records")
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=WAIT)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    run_id = err.split("run ", 1)[1].split(":", 1)[0]
    assert proc.returncode == 0, err
    assert "safe_stop: sink: holding" in err and "stop: interrupted" in err
    assert record.read_text().splitlines()[-1] == '{"event": "safe_stop"}'
    assert "Traceback" not in err
    assert _processes_of(run_id) == [] and _segments(run_id) == []


@pytest.mark.slow
def test_lockstep_runs_reproduce_bit_for_bit_and_parallel_runs_do_not_cross(
        inhand_cmd: list[str], tmp_path: Path) -> None:
    def launch(name: str, n: int, *flags: str) -> tuple[subprocess.Popen, Path]:
        record = tmp_path / f"{name}.jsonl"
        path = _graph(tmp_path, record, clock="lockstep", duration="1.5", n=n, name=name)
        return subprocess.Popen([*inhand_cmd, "launch", str(path), *flags],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                text=True), record

    first, record_1 = launch("a1", 4)
    assert first.wait(WAIT) == 0
    # the same graph again, its records over zenoh's network transport this time, side by side
    # with another run of the same node and topic names
    (second, record_2), (other, record_b) = launch("a2", 4, "--no-shm"), launch("b", 8)
    assert second.wait(WAIT) == 0 and other.wait(WAIT) == 0, second.stderr.read()
    for p in (first, second, other):
        p.stderr.close()
    lines = record_1.read_text().splitlines()
    assert len(lines) > 80
    assert lines == record_2.read_text().splitlines()            # identical message streams
    items = [json.loads(line) for line in lines[:-1]]
    assert {i["topic"] for i in items} == {"joint_state", "joint_command"}
    assert all(i["stamp"] == i["now"] for i in items)            # each tick sees this tick's data
    assert [i["sha"] for i in items] != [json.loads(x).get("sha") for x in
                                         record_b.read_text().splitlines()[:-1]]


@pytest.mark.slow
def test_nodes_exit_and_clean_up_when_the_supervisor_is_killed(inhand_cmd: list[str],
                                                                tmp_path: Path) -> None:
    record = tmp_path / "sink.jsonl"
    proc = subprocess.Popen([*inhand_cmd, "launch", str(_graph(tmp_path, record))],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        run_id = proc.stderr.readline().split("run ", 1)[1].split(":", 1)[0]
        _until(lambda: record.exists() and len(record.read_text().splitlines()) > 3,
               "the sink to receive records")
        nodes = _processes_of(run_id)
        assert len(nodes) == 3                           # the three nodes
        environ = dict(e.split(b"=", 1) for e in Path(f"/proc/{nodes[0]}/environ")
                       .read_bytes().split(b"\0") if b"=" in e)
        run_dir = Path(environ[ENV_DIR.encode()].decode())
        assert (run_dir / "pid").read_text() == f"{proc.pid}\n"
        proc.kill()
        proc.wait(WAIT)
        _until(lambda: _processes_of(run_id) == [], "the orphaned nodes to exit")
        _until(lambda: _segments(run_id) == [], "their shared memory to be removed")
        _until(lambda: not run_dir.exists(), "the run directory to be removed")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stderr.close()


def test_crash_policy_backs_off_doubling_then_gives_up() -> None:
    """Real child processes that crash at once; the supervisor's clock is a test variable."""
    spec = launchfile.load_text("nodes:\n  sensor:\n    class: inhand.runtime.demo:Sensor\n"
                                "    on_crash: {action: restart, max_restarts: 2, backoff: 1}\n")
    now = [0.0]
    spawned: list[subprocess.Popen] = []

    def spawn(_spec: launchfile.NodeSpec) -> subprocess.Popen:
        spawned.append(subprocess.Popen([sys.executable, "-c", "raise SystemExit(3)"]))
        return spawned[-1]

    run_id = make_run_id("policy")
    bus = Bus(run_id)
    try:
        out = io.StringIO()
        sup = Supervisor(spec, bus, run_id, spawn, printer=StatusPrinter(out, tty=False),
                         monotonic=lambda: now[0])
        sup.start()
        for t, expect_spawns in [(0.0, 1), (0.5, 1), (1.0, 2), (2.9, 2), (3.0, 3), (9.0, 3)]:
            now[0] = t
            sup.poll()                 # starts the restart that is due, if one is
            spawned[-1].wait(WAIT)
            sup.poll()                 # sees the exit at the same time t
            assert len(spawned) == expect_spawns, t
        assert sup.failure == "sensor exited with code 3; 2 restarts used up"
        assert sup.exit_code == EXIT_FAILED and sup.finished()
        text = out.getvalue()
        assert "restart 1/2 in 1.00 s" in text and "restart 2/2 in 2.00 s" in text
    finally:
        bus.close()


def test_nodes_render_offscreen_where_no_display_is() -> None:
    from inhand.runtime.supervisor import node_environment

    env = node_environment({"PATH": "/bin"}, "name: x")
    assert env == {"PATH": "/bin", "INHAND_LAUNCH": "name: x", "MUJOCO_GL": "egl"}
    assert "MUJOCO_GL" not in node_environment({"DISPLAY": ":0"}, "")
    assert node_environment({"MUJOCO_GL": "osmesa"}, "")["MUJOCO_GL"] == "osmesa"
