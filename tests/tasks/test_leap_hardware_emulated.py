"""launch/leap_hardware_emulated.yaml end to end (wall clock, CI-sized): the hardware graph's
own drivers, planner and tracker against a simulated hand behind the servo protocol, Tac3D
frames of its contacts and a rendered camera; the run stops with every servo's torque off
and everything recorded."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
from ports import free_udp_port

from inhand.evals.grasp import SIM_K_E
from inhand.models import load_scene
from inhand.runtime.launchfile import load, resolve
from inhand.runtime.logread import open_log


def _launch(inhand_cmd: list[str], tmp_path, name: str, seconds: float,
            report) -> subprocess.CompletedProcess:
    """``inhand launch NAME`` for ``seconds``, its log in ``tmp_path``, its Tac3D frames on a
    free UDP port. The rendered camera renders and detects at ~30 Hz on a quiet machine, at
    10 Hz beside other work, where a fast object and the fingers over its tags can hide it for
    2 s (the camera's default lost_after: the run would stop, as it should on hardware; that
    policy is tests/drivers' camera tests'): here it gets 6 s."""
    port = free_udp_port()
    return subprocess.run(
        [*inhand_cmd, "launch", name, "--duration", str(seconds),
         "--set", f"recorder.dir={tmp_path}", "--set", f"task.report={report}",
         "--set", f"world.tac3d.port={port}", "--set", f"tactile.port={port}",
         "--set", "camera.lost_after=6.0"],
        capture_output=True, text=True, timeout=400, cwd=tmp_path)


def _tracker_k_e(launch: str) -> float:
    """The contact stiffness the tracker of launch file ``launch`` runs with: its scene's
    tracker block under the node's ``scene_params`` (as the tracker node merges them)."""
    node = next(n for n in load(resolve(launch)).nodes if n.name == "tracker")
    block = {**load_scene(node.params["scene"]).params["tracker"],
             **node.params.get("scene_params", {}).get("tracker", {})}
    return float(block["K_e"])


def test_the_twin_tracker_models_the_simulated_fingertips_not_the_tac3d_pads() -> None:
    """Issue #15: the twin's fingertips are MuJoCo contacts (SIM_K_E, as in sim_open_door);
    with the Tac3D's K_e the tracker over-pushed, the servos' current limit saturated and the
    grasp flicked the handle backward at start-up. The hardware keeps the scene's value."""
    assert _tracker_k_e("leap_hardware_emulated") == SIM_K_E
    assert _tracker_k_e("sim_open_door") == SIM_K_E
    assert _tracker_k_e("leap_hardware") == load_scene("leap_open_door").params["tracker"]["K_e"]
    assert _tracker_k_e("leap_hardware") != SIM_K_E


@pytest.mark.slow
def test_the_hardware_graph_turns_the_handle_of_a_simulated_hand(tmp_path, inhand_cmd) -> None:
    report = tmp_path / "summary.json"
    proc = _launch(inhand_cmd, tmp_path, "leap_hardware_emulated", 15, report)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-3000:]
    assert "every servo has its torque off" in out          # the driver's safe stop
    assert "'dropped': 0" in out                             # the recorder lost nothing
    summary = json.loads(report.read_text())
    log = open_log(next(tmp_path.glob("*.mcap")))
    # the camera's handle angle is the truth it rendered, to a degree (same stamps)
    t_cam, cam, _ = log.decode("object_state")
    t_true, true, _ = log.decode("object_state_true")
    angle = dict(zip(np.array(t_true).tolist(), np.array(true["q"])[:, 0], strict=True))
    pairs = np.array([(q[0], angle[t]) for t, q in zip(np.array(t_cam).tolist(),
                                                          np.array(cam["q"]), strict=True)])
    assert len(pairs) > 100
    assert np.median(np.abs(pairs[:, 0] - pairs[:, 1])) < np.deg2rad(1.0)
    # the fingers turned the handle (the planner read the camera, the tracker the Tac3Ds)
    # (wall clock on a shared machine: a slow start can flick the handle backward first)
    handle = np.array(true["q"])[:, 0]
    trace = f"handle [deg] every 0.5 s: {np.rad2deg(handle[::12]).round(1)}; {summary}"
    assert handle.max() > np.deg2rad(20), trace
    assert summary["min_error"] < np.pi - np.deg2rad(15), trace
    _, tactile, _ = log.decode("tactile")
    contact = np.array(tactile["in_contact"]).astype(bool)
    force = np.linalg.norm(np.array(tactile["force"]), axis=2)
    assert contact.any(axis=0).sum() >= 2                    # at least two fingertips touched
    assert np.all(np.isfinite(force)) and force[contact].max() > 0.5
    _, commands, _ = log.decode("joint_command")
    assert len(commands) > 100


@pytest.mark.slow
@pytest.mark.parametrize("task", ["open_box", "rotate_card", "slide_board"])
def test_each_task_twin_runs_the_hardware_graph_and_stops_torque_off(tmp_path, inhand_cmd,
                                                                       task) -> None:
    """launch/leap_<task>_emulated.yaml, a short run: the task's hardware graph (leap,
    camera_pose, tac3d, planner, tracker) against its simulated twin exits 0, the servos'
    torque off, nothing dropped, the camera's object state, the fingertips and the commands
    recorded."""
    proc = _launch(inhand_cmd, tmp_path, f"leap_{task}_emulated", 6, tmp_path / "s.json")
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-3000:]
    assert "every servo has its torque off" in out and "'dropped': 0" in out, out[-3000:]
    log = open_log(next(tmp_path.glob("*.mcap")))
    counts = {t: sum(c.count for c in chans) for t, chans in log.topics().items()}
    assert counts["object_state"] > 10 and counts["tactile"] > 30, counts
    assert counts["joint_command"] > 50 and counts["joint_state"] > 100, counts
