"""The CIMPC on the real CQDC model of the rotate-sphere scene."""

from __future__ import annotations

import itertools
import time

import numpy as np
import pytest

from inhand import models
from inhand.core import so3
from inhand.core.goal import Goal
from inhand.planners import cqdc
from inhand.planners.cimpc import STATUS, Cimpc, PlannerState
from inhand.planners.ddp import LINE_SEARCHES


@pytest.fixture(scope="module")
def scene():
    return models.load_scene("rotate_sphere")


@pytest.fixture(scope="module")
def model(scene):
    return cqdc.CqdcModel(scene)


def _target(x, deg, axis=(0.0, 0.0, 1.0)):
    return so3.mul(so3.exp(np.deg2rad(deg) * np.asarray(axis)), x[:4])


def _err_deg(q, target):
    return np.rad2deg(np.linalg.norm(so3.log(so3.mul(so3.conj(target), q))))


def test_one_tick_plan(scene, model):
    mpc = Cimpc(scene, model)
    x0 = scene.x_init()
    goal = Goal(0, quaternion=_target(x0, 30))
    seen = []
    plan = mpc.plan(PlannerState(123, x0), goal, callbacks=[seen.append])
    N, nc = mpc.N, model.nc
    costs = [i.cost for i in seen]
    assert len(seen) == 2 and all(b <= a for a, b in itertools.pairwise(costs))
    assert costs[-1] == pytest.approx(plan.cost)
    assert plan.x.shape == (N + 1, model.nq) and plan.u.shape == (N, model.nu)
    assert plan.forces.shape == (N, nc, 3) and plan.points.shape == (N, nc, 3)
    assert plan.normals.shape == (nc, 3) and plan.phi.shape == (N, nc)
    assert np.array_equal(plan.x[0], x0)                      # starts at the current state
    assert np.all(np.abs(plan.u) <= mpc.u_bound)               # control bounds
    assert plan.iterations == 2 and plan.status == STATUS["max_iter"]
    assert plan.t0 == 123 and plan.h == pytest.approx(0.1)
    # the plan is a CQDC rollout and its cost is the problem's cost
    data = model.make_data()
    x = x0
    for t in range(N):
        res = model.step(data, x, plan.u[t])
        np.testing.assert_allclose(res.x_next, plan.x[t + 1], atol=1e-9)
        np.testing.assert_allclose(res.forces, plan.forces[t], atol=1e-6)
        x = res.x_next
    pb = mpc.problem(x0, goal)
    assert plan.cost == pytest.approx(pb.costs.calc(plan.x, plan.u).sum())
    assert plan.cost < pb.rollout(np.zeros((N, model.nu))).cost   # better than doing nothing
    assert sum(plan.terms.values()) == pytest.approx(plan.cost)
    n = np.linalg.norm(plan.normals, axis=1)
    assert np.all((np.abs(n - 1) < 1e-9) | (n == 0))
    assert plan.forces.any()                                   # the fingers hold the sphere


def test_the_scene_picks_crocoddyls_line_search(scene, model):
    """``line_search: crocoddyl``: the tick's steps are Crocoddyl's halvings (none of this
    solver's 0.0625 floor), and the plan still improves on doing nothing."""
    mpc = Cimpc(scene, model, line_search="crocoddyl")
    assert mpc.line_search == LINE_SEARCHES["crocoddyl"] and Cimpc(scene, model).line_search == {}
    x0 = scene.x_init()
    goal = Goal(0, quaternion=_target(x0, 30))
    seen = []
    plan = mpc.plan(PlannerState(0, x0), goal, callbacks=[seen.append])
    halvings = [2.0 ** -k for k in range(10)]
    assert all(i.alpha in halvings for i in seen if i.accepted) and any(i.accepted for i in seen)
    pb = mpc.problem(x0, goal)
    assert plan.cost < pb.rollout(np.zeros((mpc.N, model.nu))).cost


def test_deadline_returns_the_warm_start(scene, model):
    mpc = Cimpc(scene, model)
    x0 = scene.x_init()
    plan = mpc.plan(PlannerState(0, x0), Goal(0, quaternion=_target(x0, 30)),
                    deadline=time.perf_counter() - 1.0)
    assert plan.iterations == 0 and plan.status == STATUS["deadline"]
    assert np.all(plan.u == 0) and np.array_equal(plan.x[0], x0)


def test_constant_velocity_goal_and_optional_terms(scene, model):
    mpc = Cimpc(scene, model, weights={**scene.params["weights"], "joint_limits": 10.0,
                                       "self_collision": 10.0, "self_collision_gamma": 0.5})
    x0 = scene.x_init()
    goal = Goal(1, angular_velocity=np.array([0.0, 0.0, 0.5]))
    ref = mpc.references(x0, goal)
    assert _err_deg(ref[-1], x0[:4]) == pytest.approx(np.rad2deg(0.5 * 1.0))
    assert "joint_limits" in [t.name for t in mpc.problem(x0, goal).costs.terms]
    assert mpc.monitored == []                  # auto: nothing monitored before a solve
    mpc.plan(PlannerState(0, x0), goal)
    assert len(mpc.monitored) == 6              # gamma 0.5 m: every fingertip pair is close
    names = [t.name for t in mpc.problem(x0, goal).costs.terms]
    assert "self_collision" in names


@pytest.mark.slow
def test_planning_only_closed_loop_rotates_the_sphere_with_finger_gaiting(scene, model):
    """The paper's "ours (planning)": the first planned state becomes the next state."""
    mpc = Cimpc(scene, model)
    x = scene.x_init()
    target = _target(x, 60, axis=(0.0, 1.0, 1.0) / np.sqrt(2))
    goal = Goal(0, quaternion=target)
    warm, errors, forces = None, [], []
    for k in range(120):
        plan = mpc.plan(PlannerState(int(k * 1e8), x), goal, warm)
        assert np.all(np.abs(plan.u) <= mpc.u_bound)
        forces.append(np.linalg.norm(plan.forces[0], axis=1))
        x, warm = plan.x[1].copy(), plan
        errors.append(_err_deg(x[:4], target))
        if errors[-1] < 2.0:
            break
    assert min(errors) < 8.0, f"orientation error {min(errors):.1f} deg"
    # finger gaiting: some finger presses, lets go (its planned force falls below a tenth of
    # what it was; the smoothed model keeps a little force at a distance), and presses again
    f = np.array(forces)                       # (ticks, nc) force magnitudes [N]

    def breaks_and_makes(series):
        peak, broken = 0.0, False
        for v in series:
            if not broken:
                peak = max(peak, v)
                broken = peak > 5.0 and v < 0.1 * peak
            elif v > 0.5 * peak:
                return True
        return False

    gaits = [i for i in range(f.shape[1]) if breaks_and_makes(f[:, i])]
    assert gaits, f"no finger broke and made contact; forces per finger:\n{f.round(1)}"


@pytest.mark.slow
def test_planning_only_closed_loop_opens_the_door():
    """A Euclidean object (hinge): the reference moves by task.step per knot toward 180 deg."""
    scene = models.load_scene("leap_open_door")
    mpc = Cimpc(scene)
    assert mpc.layout.object_joint == "hinge" and mpc.ref_step == pytest.approx(0.0785)
    x = scene.x_init()
    goal = Goal(0, position=np.r_[np.pi, 0.0, 0.0])
    warm = None
    for k in range(30):
        plan = mpc.plan(PlannerState(int(k * 1e8), x), goal, warm)
        assert np.all(np.abs(plan.u) <= mpc.u_bound)
        x, warm = plan.x[1].copy(), plan
    assert x[0] > np.pi / 4, f"handle angle {x[0]:.2f} rad after 3 s"


def test_goal_hold_regulates_the_fingers_where_they_are_with_hysteresis() -> None:
    from inhand.core.goal import FIXED_TARGET, Goal
    from inhand.core.so3 import exp, mul
    from inhand.models import load_scene

    scene = load_scene("rotate_sphere").with_params(hold_deg=[2.0, 5.0], hold_gap=None)
    mpc = Cimpc(scene)
    x0 = scene.x_init()
    target = x0[:4]
    goal = Goal(FIXED_TARGET, position=np.zeros(3), quaternion=target)
    far = x0.copy()
    far[:4] = mul(exp(np.array([0.0, 0.0, np.deg2rad(10.0)])), target)
    np.testing.assert_array_equal(mpc.finger_reference(far, goal), mpc.x_ref_a)   # not there
    near = x0.copy()
    near[4:] += 0.01
    np.testing.assert_array_equal(mpc.finger_reference(near, goal), near[4:])     # reached
    mid = far.copy()
    mid[:4] = mul(exp(np.array([0.0, 0.0, np.deg2rad(3.0)])), target)
    np.testing.assert_array_equal(mpc.finger_reference(mid, goal), near[4:])      # hysteresis
    np.testing.assert_array_equal(mpc.finger_reference(far, goal), mpc.x_ref_a)   # pushed away
    off = Cimpc(load_scene("rotate_sphere").with_params(hold_deg=None))         # switched off
    np.testing.assert_array_equal(off.finger_reference(near, goal), off.x_ref_a)


def test_goal_hold_puts_a_lifted_finger_back_on_the_object() -> None:
    from inhand.core.goal import FIXED_TARGET, Goal
    from inhand.models import load_scene

    scene = load_scene("rotate_sphere").with_params(hold_deg=[2.0, 5.0], hold_gap=0.006)
    mpc = Cimpc(scene)
    x = scene.x_init()
    goal = Goal(FIXED_TARGET, position=np.zeros(3), quaternion=x[:4])
    x[4:8] = [0.2, 0.4, 0.4, 0.4]                       # the index finger opened off the sphere
    gaps = mpc.model.contacts.object_distances(x)
    assert gaps[0] > 0.006 and np.all(gaps[1:] < 0.006), gaps
    ref = mpc.finger_reference(x, goal)
    np.testing.assert_array_equal(ref[:4], mpc.x_ref_a[:4])      # back to its grasp posture
    np.testing.assert_array_equal(ref[4:], x[8:])                # the others stay where they are
    back = x.copy()
    back[4:8] = mpc.x_ref_a[:4]                          # once it is back, it holds there
    np.testing.assert_array_equal(mpc.finger_reference(back, goal), ref)


def test_goal_hold_weighs_a_lifted_finger_back_within_the_horizon() -> None:
    from inhand.core.goal import FIXED_TARGET, Goal
    from inhand.models import load_scene

    scene = load_scene("rotate_sphere").with_params(hold_deg=[2.0, 5.0], hold_gap=0.006,
                                                    hold_finger_reg=3.0)
    mpc = Cimpc(scene)
    profile = mpc.weights.finger_profile(mpc.N, mpc.layout.nq_a)
    x = scene.x_init()
    goal = Goal(FIXED_TARGET, position=np.zeros(3), quaternion=x[:4])
    x[4:8] = [0.2, 0.4, 0.4, 0.4]                       # the index finger opened off the sphere
    mpc.finger_reference(x, goal)                       # at the target: the hold begins
    w = mpc.finger_weights(hold=True)
    assert np.all(w[:mpc.N, :4] >= 3.0) and np.all(w[mpc.N, :4] == profile[mpc.N, :4])
    assert w[0, 0] > profile[0, 0]                      # more than the profile's first knots
    np.testing.assert_array_equal(w[:, 4:], profile[:, 4:])     # the fingers on the sphere
    np.testing.assert_array_equal(mpc.finger_weights(hold=False), profile)   # not holding
    plain = Cimpc(scene.with_params(hold_finger_reg=None))
    plain.finger_reference(x, goal)
    np.testing.assert_array_equal(plain.finger_weights(hold=True), profile)  # switched off


def test_the_goal_hold_solves_with_its_own_iteration_count() -> None:
    """``hold_ddp_iterations``: the plans in the hold take that many Box-DDP iterations, the
    others ``ddp_iterations`` (unset: the same everywhere)."""
    from inhand.core.goal import FIXED_TARGET, Goal
    from inhand.core.so3 import exp, mul
    from inhand.models import load_scene

    scene = load_scene("rotate_sphere").with_params(hold_deg=[2.0, 5.0], ddp_iterations=4,
                                                    hold_ddp_iterations=1)
    x = scene.x_init()
    target = x[:4].copy()
    goal = Goal(FIXED_TARGET, position=np.zeros(3), quaternion=target)
    far = x.copy()
    far[:4] = mul(exp(np.array([0.0, 0.0, np.deg2rad(30.0)])), target)
    for params, holding, approaching in (({}, 1, 4), ({"hold_ddp_iterations": None}, 4, 4)):
        mpc = Cimpc(scene.with_params(**params))
        counts = []
        for state in (far, x):                           # far from the target, then at it
            seen: list = []
            mpc.plan(PlannerState(0, state), goal, callbacks=[seen.append])
            counts.append(len(seen))
        assert counts == [approaching, holding], (params, counts)


def test_penetration_compensation_treats_a_fingertip_inside_the_object_as_touching() -> None:
    from inhand.core.goal import FIXED_TARGET, Goal
    from inhand.models import load_scene

    scene = load_scene("rotate_sphere")
    x = scene.x_init()
    x[5:8] += 0.15                                   # the index finger closed into the sphere
    goal = Goal(FIXED_TARGET, position=np.zeros(3), quaternion=x[:4])
    plain = Cimpc(scene.with_params(compensate_penetration=False))
    assert plain.model.contacts.object_distances(x)[0] < -0.004     # a few mm inside
    compensated = Cimpc(scene.with_params(compensate_penetration=True))
    f_plain = np.linalg.norm(plain.plan(PlannerState(0, x), goal).forces[0, 0])
    plan = compensated.plan(PlannerState(0, x), goal)
    f_comp = np.linalg.norm(plan.forces[0, 0])
    assert f_comp < 0.5 * f_plain, (f_comp, f_plain)  # no longer the penetration's force
    contacts = compensated.model.contacts
    index_pairs = contacts.tip_object & (contacts.slot == 0)
    assert compensated.data.phi_offset[index_pairs].min() == pytest.approx(
        plain.model.contacts.object_distances(x)[0])
    assert np.all(compensated.data.phi_offset[~contacts.tip_object] == 0.0)


def test_gap_compensation_closes_a_touched_fingertip_s_gap_only() -> None:
    from inhand.core.goal import FIXED_TARGET, Goal
    from inhand.models import load_scene

    scene = load_scene("rotate_sphere")
    x = scene.x_init()
    x[5:8] -= 0.04                                   # the index finger opened off the sphere
    goal = Goal(FIXED_TARGET, position=np.zeros(3), quaternion=x[:4])
    mpc = Cimpc(scene.with_params(compensate_penetration=False, compensate_gap=0.01))
    contacts = mpc.model.contacts
    gap = contacts.object_distances(x)[0]
    assert 0.001 < gap < 0.01, gap
    index_pairs = contacts.tip_object & (contacts.slot == 0)
    touched = np.array([True, False, False, False])
    offset = mpc.phi_offset(x, touched)
    assert offset[index_pairs].max() == pytest.approx(gap)      # closed where it is touched
    assert np.all(offset[~index_pairs] == 0.0)
    assert mpc.phi_offset(x, None) is None                      # no fresh tactile: nothing
    assert np.all(mpc.phi_offset(x, ~touched)[index_pairs] == 0.0)   # not reported touching
    far = Cimpc(scene.with_params(compensate_penetration=False, compensate_gap=0.5 * gap))
    assert np.all(far.phi_offset(x, touched) == 0.0)           # farther than the bound
    with pytest.raises(ValueError, match="4 flags"):
        mpc.phi_offset(x, np.ones(5, bool))
    # the plan uses it: the touched fingertip pushes on the model sphere
    f_plain = np.linalg.norm(Cimpc(scene).plan(PlannerState(0, x), goal).forces[0, 0])
    f_gap = np.linalg.norm(mpc.plan(PlannerState(0, x, touched), goal).forces[0, 0])
    assert f_gap > f_plain + 0.1, (f_gap, f_plain)


def test_the_wrist_door_plans_the_wrist_within_its_own_bounds():
    """Per-joint control bounds (m per step for a slide): the wrist moves, within 4 mm a
    step, the handle turns; the wrist joints are no finger's (a lifted finger leaves them)."""
    scene = models.load_scene("leap_open_door_wrist")
    mpc = Cimpc(scene)
    np.testing.assert_allclose(mpc.u_bound[:4], [0.004, 0.004, 0.004, 0.03])
    np.testing.assert_allclose(mpc.u_bound[4:], 0.08)
    assert not mpc.finger_joints[:, :4].any() and mpc.finger_joints[:, 4:].sum() == 16
    x = scene.x_init()
    goal = Goal(0, position=np.r_[np.pi, 0.0, 0.0])
    warm, moved = None, 0.0
    for k in range(15):
        plan = mpc.plan(PlannerState(int(k * 1e8), x), goal, warm)
        assert np.all(np.abs(plan.u) <= mpc.u_bound + 1e-12)
        moved = max(moved, float(np.abs(plan.u[:, :3]).max()))
        x, warm = plan.x[1].copy(), plan
    assert moved > 1e-4, "the wrist's slides never moved"
    assert x[0] > 0.3, f"handle angle {x[0]:.2f} rad after 1.5 s"
