"""launch/sim_open_door_wrist.yaml end to end (lockstep, CI-sized): from the scene's start the
hand, on its wrist, turns the handle toward 180 deg, and the planner moves the wrist (within
its range) as well as the fingers."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from inhand.models import load_scene
from inhand.runtime.logread import open_log


@pytest.mark.slow
def test_the_hand_on_its_wrist_turns_the_handle(tmp_path, inhand_cmd) -> None:
    scene = load_scene("leap_open_door_wrist")
    report = tmp_path / "summary.json"
    proc = subprocess.run([*inhand_cmd, "launch", "open_door_wrist", "--clock", "lockstep",
                           "--duration", "4", "--set", f"task.report={report}",
                           "--set", f"recorder.dir={tmp_path}"],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads(report.read_text())
    start = abs(scene.task.target - scene.x_init()[0])
    assert summary["min_error"] < start - np.deg2rad(60), summary   # 60 deg of the 180 turned
    log = open_log(next(tmp_path.glob("*.mcap")))
    _, states, _ = log.decode("joint_state")
    q = np.array(states["q"])
    assert q.shape[1] == scene.nq_a == 20
    wrist = q[:, :4]
    assert np.abs(wrist[:, :3]).max() > 1e-3, "the wrist's slides did not move"
    assert np.all(wrist >= scene.q_lower[:4] - 1e-3) and np.all(wrist <= scene.q_upper[:4] + 1e-3)
