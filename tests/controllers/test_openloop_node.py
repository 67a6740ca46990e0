"""The openloop node on a LoopbackBus, tick by tick: each new plan's joints go to the hand."""

from __future__ import annotations

import numpy as np
import pytest
from nodectx import node_context

from inhand.controllers.openloop_node import OpenLoopNode
from inhand.core import messages
from inhand.core.errors import UserError
from inhand.runtime.loopback import LoopbackBus

S = 1_000_000_000


@pytest.mark.parametrize("command", ["state", "commanded"])
def test_openloop_sends_planned_joints(command: str) -> None:
    bus = LoopbackBus()
    ctx = node_context(bus, OpenLoopNode, "openloop", command=command)
    node = OpenLoopNode(ctx)
    cmd = bus.subscriber("joint_command", messages.joint_command(16))
    plan_pub = bus.publisher("plan", node.plan_sub.mtype)
    ctx.clock.advance(S)
    node.step(ctx.clock.now())                   # no plan yet: nothing sent
    assert cmd.latest() is None
    rng = np.random.default_rng(0)
    rec = plan_pub.loan()
    rec["x"] = rng.normal(size=rec["x"].shape)
    rec["u"] = rng.normal(size=rec["u"].shape)
    x, u = np.array(rec["x"]), np.array(rec["u"])
    plan_pub.publish(stamp=ctx.clock.now())
    node.step(ctx.clock.now())
    expected = x[1, 4:] if command == "state" else x[0, 4:] + u[0]
    np.testing.assert_allclose(cmd.latest()["q_d"], expected)
    node.step(ctx.clock.now())                   # the same plan again: no new command
    assert int(cmd.latest()["header"]["seq"]) == 1
    with pytest.raises(UserError):
        OpenLoopNode(node_context(LoopbackBus(), OpenLoopNode, "ol2", command="bogus"))
