"""The open-door task node on a LoopbackBus: its target-angle goal and its reach summary."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from nodectx import node_context

from inhand.core import messages
from inhand.core.errors import UserError
from inhand.core.goal import FIXED_TARGET, read_goal
from inhand.runtime.loopback import LoopbackBus
from inhand.tasks.door_node import OpenDoorTask

S = 1_000_000_000


def test_goal_is_the_latch_angle_and_the_summary_its_reach(tmp_path: Path, capsys) -> None:
    bus = LoopbackBus()
    report = tmp_path / "summary.json"
    node = OpenDoorTask(node_context(bus, OpenDoorTask, "task", report=str(report)))
    goal = bus.subscriber("goal", messages.goal())
    state = bus.publisher("object_state", messages.object_state(1, 1))
    angles = [0.0, 1.5, 3.05, np.pi - 0.01, np.pi - 0.3]    # pushed off at the end
    for k, a in enumerate(angles):
        rec = state.loan()
        rec["q"], rec["dq"] = [a], [0.0]
        state.publish(stamp=k * S)
    node.step(0)
    g = read_goal(goal.latest())
    assert g.mode == FIXED_TARGET and g.position[0] == pytest.approx(np.pi, abs=1e-5)
    s = node.summary()
    assert s["success"] and s["time_to_success"] == pytest.approx(2.0)   # 0.09 rad < 8 deg
    assert s["min_error"] == pytest.approx(0.01, abs=1e-5)
    assert s["final_error"] == pytest.approx(0.3, abs=1e-5) and not s["final_within"]
    node.close()
    assert json.loads(report.read_text())["success"] is True
    assert "success yes" in capsys.readouterr().err


def test_bad_settings_are_one_line_errors() -> None:
    with pytest.raises(UserError, match="open-door task turns a hinge"):
        OpenDoorTask(node_context(LoopbackBus(), OpenDoorTask, "t", scene="rotate_sphere"))
    for key, value in (("target", "open"), ("target", np.nan), ("threshold_deg", 0)):
        with pytest.raises(UserError, match=f"task: {key}"):
            OpenDoorTask(node_context(LoopbackBus(), OpenDoorTask, "t", **{key: value}))
