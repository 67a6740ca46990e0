"""`inhand bench tracker`: the synthetic ticks and the replay of a recorded run's inputs."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from inhand.bench.tracker import _synthetic_ticks
from inhand.controllers.tracker import Tracker
from inhand.core import messages
from inhand.models import load_scene
from inhand.runtime.recorder import McapRecorder

TICKS = 45


@pytest.fixture(scope="module")
def tracker_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A log of TICKS tracker ticks: the synthetic bench's inputs as the bus carries them."""
    scene = load_scene("rotate_sphere")
    tracker = Tracker.from_scene(scene)
    nq, nc, N = scene.nq_a, tracker.nc, int(scene.params.get("horizon", 10))
    types = {"plan": messages.plan(scene.nq, nq, nc, N), "joint_state": messages.joint_state(nq),
             "tactile": messages.tactile(nc), "joint_command": messages.joint_command(nq)}
    path = tmp_path_factory.mktemp("bench") / "run.mcap"
    rec, seq = McapRecorder(path), dict.fromkeys(types, 0)

    def feed(topic: str, stamp: int, **fields: object) -> None:
        r = types[topic].zeros()
        seq[topic] += 1
        r["header"]["stamp"], r["header"]["seq"] = stamp, seq[topic]
        for name, value in fields.items():
            r[name] = value
        rec.feed(topic, types[topic], r)

    for now, plan, q, tactile in _synthetic_ticks(tracker, scene, TICKS - 20):
        if plan is not None:
            t0, h, x, forces, normals = plan
            feed("plan", now, t0=t0, h=h, x=x, forces=forces, normals=normals)
        feed("joint_state", now, q=q)
        feed("tactile", now, force=tactile.force, normal=tactile.normal, point=tactile.point,
             in_contact=tactile.in_contact)
        feed("joint_command", now, q_d=q)
    rec.close()
    return path


def test_replay_times_every_recorded_tick(tracker_log: Path, inhand_cmd: list[str]) -> None:
    out = subprocess.run([*inhand_cmd, "bench", "tracker", "--json", "--log", str(tracker_log)],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    figures = json.loads(out.stdout)
    assert figures["ticks"] == TICKS - 20  # all but the untimed warm-up ticks
    assert 0 < figures["p50_us"] <= figures["p99_us"] <= figures["max_us"]
    assert figures["osqp_iterations_p50"] >= 1  # every replayed tick solved the MPC


def test_synthetic_bench_reports_its_figures(inhand_cmd: list[str]) -> None:
    out = subprocess.run([*inhand_cmd, "bench", "tracker", "--json", "--ticks", "10"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    figures = json.loads(out.stdout)
    assert figures["ticks"] == 10 and np.isfinite(figures["capacity_hz"])


@pytest.mark.parametrize("args, message", [
    (["--ticks", "3"], "--ticks must be at least 10"),
    (["--log", "/nonexistent/run.mcap"], "run.mcap"),
])
def test_bad_input_is_one_line(args: list[str], message: str, inhand_cmd: list[str]) -> None:
    out = subprocess.run([*inhand_cmd, "bench", "tracker", *args], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 2
    assert message in out.stderr and "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


def test_a_log_without_a_tracker_is_refused(tmp_path: Path, inhand_cmd: list[str]) -> None:
    path = tmp_path / "no_tracker.mcap"
    rec = McapRecorder(path)
    js = messages.joint_state(16).zeros()
    js["header"]["stamp"] = 1
    rec.feed("joint_state", messages.joint_state(16), js)
    rec.close()
    out = subprocess.run([*inhand_cmd, "bench", "tracker", "--log", str(path)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert "no joint_command, plan, tactile in the log" in out.stderr
