"""The rotate-valve task node on a LoopbackBus: its constant-rate goal and its speed summary."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from nodectx import node_context, publish_angles

from inhand.core import messages
from inhand.core.errors import UserError
from inhand.core.goal import CONSTANT_VELOCITY, read_goal
from inhand.runtime.loopback import LoopbackBus
from inhand.tasks.valve_node import RotateValveTask

S = 1_000_000_000


def test_goal_is_the_scene_rate_and_the_summary_its_speed(tmp_path: Path, capsys) -> None:
    bus = LoopbackBus()
    report = tmp_path / "summary.json"
    node = RotateValveTask(node_context(bus, RotateValveTask, "task", report=str(report),
                                        window=2.0))
    goal = bus.subscriber("goal", messages.goal())
    angles = [0.0, 0.5, 1.0, 1.0, 1.2]        # at t = 0..4 s: 1.2 rad in 4 s, 0.2 in the last 2
    publish_angles(bus, angles)
    node.step(0)
    g = read_goal(goal.latest())
    assert g.mode == CONSTANT_VELOCITY
    assert g.velocity[0] == pytest.approx(0.0785 / 0.1)        # task.step per h of the scene
    s = node.summary()
    assert s["rotation"] == pytest.approx(1.2) and s["duration"] == pytest.approx(4.0)
    assert s["speed"] == pytest.approx(0.3) and s["speed_final"] == pytest.approx(0.1)
    assert s["success"]                                         # 0.3 >= 0.1 rad/s
    node.close()
    assert json.loads(report.read_text())["speed"] == pytest.approx(0.3)
    err = capsys.readouterr().err
    assert "turned 1.20 rad in 4.0 s" in err and "rotate valve summary:" in err
    named = RotateValveTask(node_context(LoopbackBus(), RotateValveTask, "t", label="sphere"))
    assert named.title == "sphere summary:"


def test_bad_settings_are_one_line_errors() -> None:
    with pytest.raises(UserError, match="rotate-valve task turns a hinge"):
        RotateValveTask(node_context(LoopbackBus(), RotateValveTask, "t", scene="rotate_sphere"))
    for key, value in (("speed", 0.0), ("speed", "fast"), ("min_speed", -1.0),
                       ("window", np.inf)):
        with pytest.raises(UserError, match=f"task: {key} must be"):
            RotateValveTask(node_context(LoopbackBus(), RotateValveTask, "t", **{key: value}))
