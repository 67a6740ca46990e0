"""The open-door task node on a LoopbackBus: its target-angle goal and its reach summary."""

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
from inhand.tasks.door_node import OpenDoorTask

S = 1_000_000_000


def test_goal_is_the_latch_angle_and_the_summary_its_reach(tmp_path: Path, capsys) -> None:
    bus = LoopbackBus()
    report = tmp_path / "summary.json"
    node = OpenDoorTask(node_context(bus, OpenDoorTask, "task", report=str(report)))
    goal = bus.subscriber("goal", messages.goal())
    angles = [0.0, 1.5, 3.05, np.pi - 0.01, np.pi - 0.3]    # pushed off at the end
    publish_angles(bus, angles)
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
    for key, value in (("target", "open"), ("target", np.nan), ("threshold_deg", 0),
                       ("open_deg", -5), ("door", "yes")):
        with pytest.raises(UserError, match=f"task: {key}"):
            OpenDoorTask(node_context(LoopbackBus(), OpenDoorTask, "t", **{key: value}))


def test_with_the_door_success_needs_the_opening_too(tmp_path: Path, capsys) -> None:
    """The handle reaches the latch at 2 s, the latch releases, the door passes 30 deg at 4 s
    and swings back to 20 deg: success, with the door's figures; a door that stays below 30
    deg fails the run although the handle got there."""
    def run(door_angles: list[float]) -> dict:
        bus = LoopbackBus()
        node = OpenDoorTask(node_context(bus, OpenDoorTask, "task"))
        state = bus.publisher("object_state", messages.object_state(1, 1))
        door = bus.publisher("door_state_true", messages.door_state())
        for k, (a, d) in enumerate(zip([0.0, 1.5, 3.1, 3.14, 3.14, 3.14], door_angles,
                                       strict=True)):
            rec = state.loan()
            rec["q"], rec["dq"] = [a], [0.0]
            state.publish(stamp=k * S)
            rec = door.loan()
            rec["angle"], rec["latched"] = np.deg2rad(d), int(k < 2)
            door.publish(stamp=k * S)
        node.step(0)
        s = node.summary()
        node.close()
        return s

    s = run([0.0, 0.0, 0.0, 10.0, 35.0, 20.0])
    assert s["success"] and s["handle_success"] and s["door_opened"]
    assert s["latch_released_at"] == pytest.approx(2.0)
    assert s["door_open_time"] == pytest.approx(4.0)
    assert s["door_max"] == pytest.approx(np.deg2rad(35.0))
    assert s["door_final"] == pytest.approx(np.deg2rad(20.0)) and s["open_deg"] == 30.0
    err = capsys.readouterr().err
    assert "latch released at 2.00 s, past 30 deg at 4.00 s" in err and "max 35.0 deg" in err
    s = run([0.0, 0.0, 0.0, 10.0, 25.0, 20.0])
    assert s["handle_success"] and not s["door_opened"] and not s["success"]
    assert s["door_open_time"] is None
    assert "not past 30 deg" in capsys.readouterr().err


def test_without_the_door_topic_only_the_handle_is_judged() -> None:
    assert "door_state_true" in OpenDoorTask.optional
    node = OpenDoorTask(node_context(LoopbackBus(), OpenDoorTask, "task"))
    node.angle, node.t = [np.pi], [0.0]
    s = node.summary()
    assert s["success"] and "door_opened" not in s


def test_a_run_that_should_have_the_door_fails_without_its_state(capsys) -> None:
    """``door: true`` (sim_open_door.yaml): a lost door topic is not judged on the handle."""
    node = OpenDoorTask(node_context(LoopbackBus(), OpenDoorTask, "task", door=True))
    node.angle, node.t = [np.pi], [0.0]
    s = node.summary()
    assert s["handle_success"] and not s["success"] and s["door_received"] is False
    node.close()
    assert "no door state received" in capsys.readouterr().err


def test_a_non_finite_door_sample_is_counted_and_left_out() -> None:
    bus = LoopbackBus()
    node = OpenDoorTask(node_context(bus, OpenDoorTask, "task"))
    door = bus.publisher("door_state_true", messages.door_state())
    for k, angle in enumerate((0.1, np.nan, 0.6)):
        rec = door.loan()
        rec["angle"], rec["latched"] = angle, 0
        door.publish(stamp=k * S)
    node.step(0)
    node.angle, node.t = [np.pi], [0.0]
    s = node.summary()
    assert node.counters["nonfinite"] == 1
    assert s["door_max"] == pytest.approx(0.6) and s["door_opened"] and s["success"]
