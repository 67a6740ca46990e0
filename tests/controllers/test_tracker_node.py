"""The tracker node on a LoopbackBus, tick by tick (lockstep clock): plan + state ->
joint_command and tracker/reference, degradations counted for the heartbeat."""

from __future__ import annotations

import numpy as np
from nodectx import node_context

from inhand.core import messages
from inhand.runtime.loopback import LoopbackBus

S = 1_000_000_000


def test_tracker_node_commands_and_counts_degradations():
    from inhand.controllers.tracker_node import TrackerNode

    bus = LoopbackBus()
    ctx = node_context(bus, TrackerNode, "tracker", period=1 / 30)
    clock = ctx.clock
    node = TrackerNode(ctx)
    nq, nc = node.tracker.nq, node.tracker.nc
    cmd_sub = bus.subscriber("joint_command", messages.joint_command(nq))
    js = bus.publisher("joint_state", messages.joint_state(nq))
    tac = bus.publisher("tactile", messages.tactile(nc))
    plan = bus.publisher("plan", node.plan_sub.mtype)
    ref_sub = bus.subscriber("tracker/reference", messages.tracker_reference(nc), queue=16)

    clock.advance(S)
    node.step(clock.now())  # nothing received: nothing commanded, nothing counted
    assert cmd_sub.latest() is None and not node.counters

    from inhand.models import load_scene

    x0 = load_scene("rotate_sphere").x_init()
    q = x0[4:]
    rec = js.loan()
    rec["q"], rec["dq"], rec["effort"] = q, 0.0, 0.0
    js.publish(stamp=clock.now())
    node.step(clock.now())  # no plan yet: holds the current pose
    np.testing.assert_allclose(cmd_sub.latest()["q_d"], q)
    assert node.counters["no_plan"] == 1
    assert ref_sub.take() == []  # a hold is no solve: no reference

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
    seq = cmd_sub.latest()["header"]["seq"]
    clock.advance(clock.now() + S // 30)
    node.step(clock.now())  # normal operation: HFMC
    assert cmd_sub.latest()["header"]["seq"] > seq
    assert node.tracker.last_event == "" and node.tracker.last_weights.active.all()
    assert not np.allclose(cmd_sub.latest()["q_d"], q)
    # the solve's reference: eq. (24) of the planned 60 N, along the plan normals, measured
    # normal force 1 N (unit tactile forces along the normals), Table III: all force-tracked
    (ref,) = ref_sub.take()
    cfg = node.tracker.cfg
    expected = cfg.force_soft_cap * (2 / (1 + np.exp(-cfg.force_soft_k * 60.0)) - 1)
    assert int(ref["header"]["stamp"]) == clock.now()
    np.testing.assert_allclose(ref["force_ref"], expected, rtol=1e-9)
    np.testing.assert_allclose(ref["normal"], normals, atol=1e-12)
    np.testing.assert_allclose(ref["force_measured"], 1.0, rtol=1e-9)
    assert ref["active"].tolist() == [1] * nc and ref["mode"] == 0
    assert ref["iterations"] > 0 and ref["status"] in (1, 2, 7)

    rec = js.loan()
    rec["q"], rec["dq"], rec["effort"] = np.nan, 0.0, 0.0
    js.publish(stamp=clock.now())
    last = np.array(cmd_sub.latest()["q_d"])
    seq = cmd_sub.latest()["header"]["seq"]
    clock.advance(clock.now() + S // 30)
    node.step(clock.now())  # NaN joints: the last command again, counted as nonfinite
    assert cmd_sub.latest()["header"]["seq"] > seq
    np.testing.assert_array_equal(cmd_sub.latest()["q_d"], last)
    assert node.counters["nonfinite"] == 1
    assert ref_sub.take() == []

    rec = plan.loan()
    rec["t0"], rec["h"], rec["x"] = clock.now(), 0.1, np.nan
    plan.publish(stamp=clock.now())
    clock.advance(clock.now() + S // 30)
    node.step(clock.now())  # a plan with NaN is rejected, the old one stays
    assert node.counters["rejected_plan"] == 1

    rec = js.loan()
    rec["q"], rec["dq"], rec["effort"] = q, 0.0, 0.0
    js.publish(stamp=clock.now())
    clock.advance(clock.now() + S // 2)
    node.step(clock.now())  # tactile 0.5 s old: JSC, forces ignored, nothing force-tracked
    (ref,) = ref_sub.take()
    assert node.tracker.last_event == "tactile_stale" and ref["mode"] == 1
    assert ref["active"].tolist() == [0] * nc and ref["force_measured"].tolist() == [0.0] * nc
    np.testing.assert_allclose(ref["force_ref"], expected, rtol=1e-9)
