"""The rotate-card task node on a LoopbackBus: the card's (x, y, yaw) goal and its summary."""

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
from inhand.tasks.table_node import RotateCardTask


def publish_card(bus, states) -> None:
    pub = bus.publisher("object_state", messages.object_state(4, 4))
    for k, q in enumerate(states):
        rec = pub.loan()
        rec["q"], rec["dq"] = q, np.zeros(4)
        pub.publish(stamp=k * 1_000_000_000)


def test_goal_is_the_target_pose_and_success_needs_the_centre(tmp_path: Path, capsys) -> None:
    bus = LoopbackBus()
    report = tmp_path / "summary.json"
    node = RotateCardTask(node_context(bus, RotateCardTask, "task", report=str(report)))
    goal = bus.subscriber("goal", messages.goal())
    np.testing.assert_allclose(node.target, [0.0, 0.0, 3.1416])   # the scene's task.target
    publish_card(bus, [[0.0, 0.0, 0.0, 0.0], [0.015, 0.0, 3.1, 0.0], [0.002, 0.001, 3.13, 0.0],
                       [0.002, 0.001, 3.0, 0.0]])
    node.step(0)
    g = read_goal(goal.latest())
    assert g.mode == FIXED_TARGET
    np.testing.assert_allclose(g.position, node.target)
    s = node.summary()
    assert s["success"] and s["time_to_success"] == pytest.approx(2.0)   # not at 1 s: 1.5 cm
    assert s["final_error"] == pytest.approx(0.1416, abs=1e-6) and not s["final_within"]
    assert s["max_drift"] == pytest.approx(0.015)
    node.close()
    assert json.loads(report.read_text())["success"] is True
    err = capsys.readouterr().err
    assert "rotate card summary:" in err and "position error final 0.22 cm" in err


def test_bad_targets_and_scenes_are_one_line_errors() -> None:
    bus = LoopbackBus()
    for params, match in (({"target": [0.0, 3.0]}, r"target must be \[x, y, yaw\]"),
                          ({"max_drift": 0}, "max_drift must be a number > 0"),
                          ({"scene": "leap_open_box"}, "has a hinge object")):
        with pytest.raises(UserError, match=match):
            RotateCardTask(node_context(bus, RotateCardTask, "task", **params))


def test_the_board_task_wants_five_degrees_and_one_centimetre() -> None:
    """The slide-board task: the board's target 27 cm along y, success within 1 cm and 5 deg
    (6 deg off the target yaw is not yet there)."""
    from inhand.tasks.table_node import SlideBoardTask

    bus = LoopbackBus()
    node = SlideBoardTask(node_context(bus, SlideBoardTask, "task"))
    np.testing.assert_allclose(node.target, [0.0, 0.27, 0.0])
    yaw6, yaw4 = np.deg2rad(6.0), np.deg2rad(4.0)
    publish_card(bus, [[0.0, 0.0, 0.0, 0.0], [0.0, 0.265, yaw6, 0.0], [0.0, 0.268, yaw4, 0.0]])
    node.step(0)
    s = node.summary()
    assert s["success"] and s["time_to_success"] == pytest.approx(2.0)
    assert s["max_drift"] == pytest.approx(0.27) and s["min_drift"] == pytest.approx(0.002)
