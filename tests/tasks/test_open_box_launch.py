"""launch/sim_open_box.yaml end to end (lockstep, CI-sized): from the closed lid, the hand,
planner and tracker lift it toward its 30 deg target; the lid's true angle goes to the log."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from inhand.runtime.logread import open_log


@pytest.mark.slow
def test_the_fingers_lift_the_lid(tmp_path, inhand_cmd) -> None:
    report = tmp_path / "summary.json"
    proc = subprocess.run([*inhand_cmd, "launch", "open_box", "--clock", "lockstep",
                           "--duration", "12", "--set", f"task.report={report}",
                           "--set", f"recorder.dir={tmp_path}"],
                          capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    s = json.loads(report.read_text())
    assert "open box summary:" in proc.stderr
    log = open_log(next(tmp_path.glob("*.mcap")))
    _, states, _ = log.decode("object_state_true")
    lid = np.array(states["q"])[:, 0]
    assert abs(lid[0]) < np.deg2rad(1.0)                      # closed at the start
    assert lid.max() > np.deg2rad(10.0)                       # lifted a third of the way
    # the task node judged the lid the log has (its object_state: the truth, no noise here)
    assert s["min_error"] == pytest.approx(np.min(np.abs(lid - s["target"])),
                                           abs=np.deg2rad(2.0))
