"""launch/sim_slide_board.yaml end to end (lockstep, CI-sized): the fingers, their servos at
the LEAP current limit, slide the board along y toward its target 27 cm away; the board's true
state goes to the log."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from inhand.runtime.logread import open_log


@pytest.mark.slow
def test_the_fingers_slide_the_board(tmp_path, inhand_cmd) -> None:
    report = tmp_path / "summary.json"
    proc = subprocess.run([*inhand_cmd, "launch", "slide_board", "--clock", "lockstep",
                           "--duration", "10", "--set", f"task.report={report}",
                           "--set", f"recorder.dir={tmp_path}"],
                          capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    s = json.loads(report.read_text())
    assert "slide board summary:" in proc.stderr
    _, states, _ = open_log(next(tmp_path.glob("*.mcap"))).decode("object_state_true")
    q = np.array(states["q"])
    assert np.abs(q[0]).max() < 1e-3                        # at rest at the start
    assert q[-1, 1] > 0.05                                  # slid 5 cm or more along +y
    assert np.abs(q[:, 2]).max() < np.deg2rad(15.0)         # without turning much
    # the task node judged the board the log has (its last samples may end a tick or two
    # earlier, while the board still moves some 3 cm/s)
    closest = np.min(np.linalg.norm(q[:, :2] - [0.0, 0.27], axis=1))
    assert s["min_drift"] == pytest.approx(closest, abs=6e-3)
