"""launch/sim_open_door.yaml end to end (lockstep, CI-sized): started with the handle just short
of its target, the latch releases, the scripted wrist pulls and the hand, planner and tracker
holding the handle, the door opens past 30 deg; the door goes to the log."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from inhand.models import load_scene
from inhand.runtime.logread import open_log


@pytest.mark.slow
def test_the_door_opens_once_the_handle_is_at_the_latch(tmp_path, inhand_cmd) -> None:
    scene = load_scene("leap_open_door")
    x = scene.x_init()
    x[0] = scene.task.target - 0.1          # 6 deg short of 180 deg: within the latch's 8
    report = tmp_path / "summary.json"
    proc = subprocess.run([*inhand_cmd, "launch", "open_door", "--clock", "lockstep",
                           "--duration", "4", "--set", f"sim.x_init={x.tolist()}",
                           "--set", f"task.report={report}", "--set", f"recorder.dir={tmp_path}"],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    s = json.loads(report.read_text())
    assert s["handle_success"] and s["final_within"]
    assert s["latch_released_at"] is not None and s["latch_released_at"] < 0.1
    assert s["door_opened"] and s["success"]
    assert s["door_open_time"] > s["latch_released_at"] + 0.5        # after the pull delay
    assert s["door_final"] > np.deg2rad(30.0)
    assert "door: latch released at" in proc.stderr
    log = open_log(next(tmp_path.glob("*.mcap")))
    _, doors, _ = log.decode("door_state_true")
    assert doors["latched"][0] == 1 and doors["latched"][-1] == 0
    assert np.max(doors["angle"]) >= s["door_max"]      # the log has the last tick too
