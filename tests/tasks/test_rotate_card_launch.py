"""launch/sim_rotate_card.yaml end to end (lockstep, CI-sized): the fingers turn the card on
the table toward its 180 deg target, its centre staying near where it started; the card's
true state goes to the log and the task node judges it."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from inhand.runtime.logread import open_log


@pytest.mark.slow
def test_the_fingers_turn_the_card(tmp_path, inhand_cmd) -> None:
    report = tmp_path / "summary.json"
    proc = subprocess.run([*inhand_cmd, "launch", "rotate_card", "--clock", "lockstep",
                           "--duration", "15", "--set", f"task.report={report}",
                           "--set", f"recorder.dir={tmp_path}"],
                          capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    s = json.loads(report.read_text())
    assert "rotate card summary:" in proc.stderr
    _, states, _ = open_log(next(tmp_path.glob("*.mcap"))).decode("object_state_true")
    q = np.array(states["q"])
    assert np.abs(q[0]).max() < 1e-3                        # at rest at the start
    assert q[-1, 2] > np.deg2rad(10.0)                      # turned toward +180 deg
    drift = np.linalg.norm(q[:, :2], axis=1)
    assert drift.max() < 0.02                               # the centre stayed near
    assert np.abs(q[:, 3]).max() < 2e-3                     # on the table
    assert s["max_drift"] == pytest.approx(drift.max(), abs=2e-3)
