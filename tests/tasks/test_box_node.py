"""The open-box task node on a LoopbackBus: the lid's target-angle goal and its reach summary."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from nodectx import node_context, publish_angles

from inhand.core import messages
from inhand.core.errors import UserError
from inhand.core.goal import FIXED_TARGET, read_goal
from inhand.runtime.loopback import LoopbackBus
from inhand.tasks.box_node import OpenBoxTask

S = 1_000_000_000


def test_goal_is_the_lid_angle_and_a_lid_that_falls_back_is_not_open(tmp_path: Path,
                                                                      capsys) -> None:
    bus = LoopbackBus()
    report = tmp_path / "summary.json"
    node = OpenBoxTask(node_context(bus, OpenBoxTask, "task", report=str(report)))
    goal = bus.subscriber("goal", messages.goal())
    target = node.target
    angles = [0.0, 0.1, target - 0.05, target + 0.01, target - 0.2]   # falls back at the end
    publish_angles(bus, angles)
    node.step(0)
    g = read_goal(goal.latest())
    assert g.mode == FIXED_TARGET and g.position[0] == pytest.approx(target)
    s = node.summary()
    assert s["success"] and s["time_to_success"] == pytest.approx(2.0)   # 0.05 rad < 8 deg
    assert s["min_error"] == pytest.approx(0.01, abs=1e-6)
    assert s["final_error"] == pytest.approx(0.2, abs=1e-6) and not s["final_within"]
    node.close()
    assert json.loads(report.read_text())["final_within"] is False
    assert "open box summary:" in capsys.readouterr().err


def test_bad_settings_are_one_line_errors() -> None:
    with pytest.raises(UserError, match="open-box task turns a hinge"):
        OpenBoxTask(node_context(LoopbackBus(), OpenBoxTask, "t", scene="rotate_sphere"))
    with pytest.raises(UserError, match=r"outside the lid's range \[0, 1.6\]"):
        OpenBoxTask(node_context(LoopbackBus(), OpenBoxTask, "t", target=2.0))
    for key, value in (("target", "open"), ("target", np.inf), ("threshold_deg", 0)):
        with pytest.raises(UserError, match=f"task: {key}"):
            OpenBoxTask(node_context(LoopbackBus(), OpenBoxTask, "t", **{key: value}))


def test_no_lid_angle_says_so() -> None:
    node = OpenBoxTask(node_context(LoopbackBus(), OpenBoxTask, "t"))
    assert node.describe(node.summary()) == ["  no lid angle received"]
