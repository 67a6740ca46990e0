"""The tracker node on a real Bus (one process, lockstep clock): plan + state -> joint_command,
degradations counted for the heartbeat."""

from __future__ import annotations

import logging

import numpy as np
from waiting import until

from inhand.runtime import clock as clock_mod
from inhand.runtime import messages
from inhand.runtime import node as node_mod

S = 1_000_000_000


def test_tracker_node_commands_and_counts_degradations(bus):
    from inhand.controllers.tracker_node import TrackerNode

    clock = clock_mod.make_clock("lockstep")
    ctx = node_mod.NodeContext(name="tracker", run_id=bus.run_id,
                               params=dict(TrackerNode.defaults), bus=node_mod.NodeBus(bus, clock),
                               clock=clock, log=logging.getLogger("test.tracker"), period=1 / 30)
    node = TrackerNode(ctx)
    nq, nc = node.tracker.nq, node.tracker.nc
    cmd_sub = bus.subscriber("joint_command", messages.joint_command(nq))
    js = bus.publisher("joint_state", messages.joint_state(nq))
    tac = bus.publisher("tactile", messages.tactile(nc))
    plan = bus.publisher("plan", node.plan_sub.mtype)

    clock.advance(S)
    node.step(clock.now())  # nothing received: nothing commanded, nothing counted
    assert cmd_sub.latest() is None and not node.counters

    from inhand.models import load_scene

    x0 = load_scene("rotate_sphere").x_init()
    q = x0[4:]
    rec = js.loan()
    rec["q"], rec["dq"], rec["effort"] = q, 0.0, 0.0
    js.publish(stamp=clock.now())
    until(lambda: node.joint_state.latest() is not None)
    node.step(clock.now())  # no plan yet: holds the current pose
    until(lambda: cmd_sub.latest() is not None)
    np.testing.assert_allclose(cmd_sub.latest()["q_d"], q)
    assert node.counters["no_plan"] == 1

    kin = node.tracker.kin.update(q, x0[:4])
    normals = (kin.p_tip - kin.center) / np.linalg.norm(kin.p_tip - kin.center, axis=1,
                                                         keepdims=True)  # fmt: skip
    rec = plan.loan()
    rec["t0"], rec["h"], rec["x"] = clock.now(), 0.1, np.tile(x0, (11, 1))
    rec["forces"], rec["normals"] = np.tile(60 * normals, (10, 1, 1)), normals
    plan.publish(stamp=clock.now())
    rec = tac.loan()
    rec["force"], rec["normal"], rec["point"], rec["in_contact"] = normals, normals, kin.p_tip, 1
    tac.publish(stamp=clock.now())
    until(lambda: node.plan_sub.latest() is not None and node.tactile_sub.latest() is not None)
    seq = cmd_sub.latest()["header"]["seq"]
    clock.advance(clock.now() + S // 30)
    node.step(clock.now())  # normal operation: HFMC
    until(lambda: cmd_sub.latest()["header"]["seq"] > seq)
    assert node.tracker.last_event == "" and node.tracker.last_weights.active.all()
    assert not np.allclose(cmd_sub.latest()["q_d"], q)

    rec = js.loan()
    rec["q"], rec["dq"], rec["effort"] = np.nan, 0.0, 0.0
    js.publish(stamp=clock.now())
    until(lambda: np.isnan(node.joint_state.latest()["q"][0]))
    last = np.array(cmd_sub.latest()["q_d"])
    seq = cmd_sub.latest()["header"]["seq"]
    clock.advance(clock.now() + S // 30)
    node.step(clock.now())  # NaN joints: the last command again, counted as nonfinite
    until(lambda: cmd_sub.latest()["header"]["seq"] > seq)
    np.testing.assert_array_equal(cmd_sub.latest()["q_d"], last)
    assert node.counters["nonfinite"] == 1

    rec = plan.loan()
    rec["t0"], rec["h"], rec["x"] = clock.now(), 0.1, np.nan
    plan.publish(stamp=clock.now())
    until(lambda: np.isnan(node.plan_sub.latest()["x"][0, 0]))
    clock.advance(clock.now() + S // 30)
    node.step(clock.now())  # a plan with NaN is rejected, the old one stays
    assert node.counters["rejected_plan"] == 1
