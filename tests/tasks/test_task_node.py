"""The harness nodes on a real Bus (one process, lockstep clock)."""

from __future__ import annotations

import json
import logging
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from waiting import WAIT, until

from inhand.controllers.openloop_node import OpenLoopNode
from inhand.core import messages
from inhand.core.errors import UserError
from inhand.models import load_scene
from inhand.runtime.bus import Bus
from inhand.runtime.clock import make_clock
from inhand.runtime.node import NodeBus, NodeContext
from inhand.tasks.task_node import TaskNode

S = 1_000_000_000


def _ctx(bus: Bus, cls, name: str, **params) -> tuple[NodeContext, object]:
    clock = make_clock("lockstep")
    ctx = NodeContext(name=name, run_id=bus.run_id, params={**cls.defaults, **params},
                      bus=NodeBus(bus, clock), clock=clock, log=logging.getLogger(name),
                      period=0.1)
    return ctx, clock


@pytest.mark.parametrize("command", ["state", "commanded"])
def test_openloop_sends_planned_joints(bus: Bus, command: str) -> None:
    ctx, clock = _ctx(bus, OpenLoopNode, "openloop", command=command)
    node = OpenLoopNode(ctx)
    cmd = bus.subscriber("joint_command", messages.joint_command(16))
    plan_pub = bus.publisher("plan", node.plan_sub.mtype)
    clock.advance(S)
    node.step(clock.now())                       # no plan yet: nothing sent
    assert cmd.latest() is None
    rng = np.random.default_rng(0)
    rec = plan_pub.loan()
    rec["x"] = rng.normal(size=rec["x"].shape)
    rec["u"] = rng.normal(size=rec["u"].shape)
    x, u = np.array(rec["x"]), np.array(rec["u"])
    plan_pub.publish(stamp=clock.now())
    until(lambda: node.plan_sub.latest() is not None)
    node.step(clock.now())
    until(lambda: cmd.latest() is not None)
    expected = x[1, 4:] if command == "state" else x[0, 4:] + u[0]
    np.testing.assert_allclose(cmd.latest()["q_d"], expected)
    node.step(clock.now())                       # the same plan again: no new command
    assert int(cmd.latest()["header"]["seq"]) == 1
    with pytest.raises(UserError):
        OpenLoopNode(_ctx(bus, OpenLoopNode, "ol2", command="bogus")[0])


def test_task_node_publishes_goal_and_summarizes(bus: Bus, tmp_path: Path, capsys) -> None:
    target = Rotation.from_rotvec([0.0, 0.0, 0.5]).as_quat()
    report = tmp_path / "summary.json"
    ctx, clock = _ctx(bus, TaskNode, "task", target=target.tolist(), report=str(report))
    node = TaskNode(ctx)
    goal = bus.subscriber("goal", messages.goal())
    pose = bus.publisher("object_pose", messages.object_pose())
    angles = [0.5, 0.3, 0.1, 0.05, 0.08]          # error to the target at t = 0..4 s
    for k, a in enumerate(angles):
        rec = pose.loan()
        rec["quaternion"] = Rotation.from_rotvec([0.0, 0.0, 0.5 - a]).as_quat()
        pose.publish(stamp=k * S)
    node.step(0)
    until(lambda: goal.latest() is not None)
    np.testing.assert_allclose(goal.latest()["quaternion"], target)
    deadline = time.monotonic() + WAIT
    while len(node.t) < len(angles) and time.monotonic() < deadline:
        node.step(clock.now())
        time.sleep(0.01)
    s = node.summary()
    assert s["success"] and s["time_to_success"] == pytest.approx(2.0)   # 0.1 rad < 8 deg
    assert s["min_error"] == pytest.approx(0.05) and s["final_error"] == pytest.approx(0.08)
    node.close()
    assert json.loads(report.read_text())["min_error"] == pytest.approx(0.05)
    assert "success yes" in capsys.readouterr().err
    other = Bus("t" + uuid.uuid4().hex[:10])      # one publisher of a topic per process bus
    try:
        seeded = TaskNode(_ctx(other, TaskNode, "task2", seed=4)[0]).target
    finally:
        other.close()
    start = load_scene("rotate_sphere").x_init()[:4]
    angle = (Rotation.from_quat(start).inv() * Rotation.from_quat(seeded)).magnitude()
    assert 0 < angle <= np.pi / 2
