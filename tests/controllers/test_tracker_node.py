"""The tracker node on a LoopbackBus, tick by tick (lockstep clock): plan + state ->
joint_command and tracker/reference, degradations counted for the heartbeat."""

from __future__ import annotations

import numpy as np
import pytest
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
    # the command answers the joint_state stamped a tick ago: its sensor-to-command latency
    assert cmd_sub.latest()["state_age"] == pytest.approx(S // 30 * 1e-9)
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
    node.step(clock.now())  # tactile 0.5 s old: joints only, forces ignored, nothing tracked
    (ref,) = ref_sub.take()
    assert node.tracker.last_event == "tactile_stale" and ref["mode"] == 2
    assert ref["active"].tolist() == [0] * nc and ref["force_measured"].tolist() == [0.0] * nc
    np.testing.assert_allclose(ref["force_ref"], expected, rtol=1e-9)


@pytest.mark.parametrize("lead_knots", [0, 1])
def test_a_late_plan_is_shifted_at_its_age(lead_knots):
    """Under a planner latency the plan arrives one latency after its t0: the receiver shift
    (App. D.2) blends it at the tick it arrives, where it is already that old (plus the
    tracker's lead, where the reference is sampled)."""
    from inhand.controllers.tracker_node import TrackerNode
    from inhand.core.plan import BETA2, shift_plan
    from inhand.models import load_scene

    bus = LoopbackBus()
    nq, h = 16, 0.1
    ctx = node_context(bus, TrackerNode, "tracker", period=1 / 30,
                       scene_params={"tracker": {"lead": lead_knots * h}})
    node = TrackerNode(ctx)
    assert node.tracker.nq == nq
    plan = bus.publisher("plan", node.plan_sub.mtype)
    x0 = load_scene("rotate_sphere").x_init()
    ramp = np.linspace(0.0, 0.2, 11)[:, None] * np.ones(nq)
    plans = {}
    for name, t0, offset in (("old", S, 0.0), ("new", S + S // 10, 0.05)):
        x = np.tile(x0, (11, 1))
        x[:, -nq:] += ramp + offset
        rec = plan.loan()
        rec["t0"], rec["h"], rec["x"] = t0, h, x
        rec["forces"], rec["normals"] = 0.0, 0.0
        plan.publish(stamp=t0)
        plans[name] = (t0, x[:, -nq:].copy())
        now = t0 + S // 10            # received one planner budget (0.1 s) after its t0
        ctx.clock.advance(now)
        node.step(now)
    (t_old, q_old), (t_new, q_new) = plans["old"], plans["new"]
    lead = lead_knots * S // 10
    expected = shift_plan(q_new, t_new, q_old, t_old, h, t_new + S // 10 + lead, BETA2)
    np.testing.assert_allclose(node.tracker.plan.q, expected)
    # at the receive time the shifted plan is 1 - beta2 of the way from the old to the new
    # one, each sampled at its own age: the new plan at 0.1 s (knot 1, or 2 with a one-knot
    # lead), not at its knot 0
    at_recv = node.tracker.plan.joints(t_new + S // 10 - S // 30, 1, 1 / 30)[0]
    old_at, new_at = q_old[2 + lead_knots], q_new[1 + lead_knots]
    np.testing.assert_allclose(at_recv, old_at + (1 - BETA2) * (new_at - old_at), atol=1e-9)


def test_scene_params_merge_into_the_scene_tracker_block():
    from inhand.controllers.tracker_node import TrackerNode

    ctx = node_context(LoopbackBus(), TrackerNode, "tracker", period=1 / 30,
                       scene_params={"tracker": {"K_e": 2000.0}, "beta2": 0.5})
    cfg = TrackerNode(ctx).tracker.cfg
    assert cfg.mpc.k_e == 2000.0 and cfg.mpc.k_t == 2000.0   # K_t follows K_e
    assert cfg.mpc.Q_f == 0.2 and cfg.beta2 == 0.5           # the rest of the block stays
