"""Cost terms: analytic tangent-space derivatives against finite differences; references."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from inhand.core import so3
from inhand.core.errors import UserError
from inhand.planners.costs import (
    ControlRegulation,
    CostSum,
    CostWeights,
    FingerRegulation,
    JointLimits,
    LinkKinematics,
    ObjectRegulation,
    SelfCollision,
    StateLayout,
    colliding_pairs,
    object_reference,
)

N = 4


def _hand_model(object_joint: str):
    """Object joint first, then a two-finger planar 'hand' of 4 revolute joints
    (docs/conventions.md)."""
    m = pin.Model()
    if object_joint == "free":
        m.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "object")
    else:
        m.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "object")
    tips = {}
    for f, y in (("a", 0.03), ("b", -0.03)):
        parent = 0
        for k in range(2):
            place = pin.SE3(np.eye(3), np.array([0.05 if k else 0.0, y if not k else 0.0, 0.1]))
            parent = m.addJoint(parent, pin.JointModelRY(), place, f"{f}{k}")
        tips[f] = (parent, pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.04])))
    return m, tips


def _integrate(m, x, dx):
    return pin.integrate(m, x, dx)


def _random_x(m, rng):
    x = pin.randomConfiguration(m, -np.ones(m.nq), np.ones(m.nq))
    return x


def _fd_check(cost: CostSum, m, X, U, eps=1e-6, hess=True):
    d = cost.calc_diff(X, U)
    nv = m.nv
    for t in range(N + 1):
        def f(dx, t=t):
            Xp = X.copy()
            Xp[t] = _integrate(m, X[t], dx)
            return cost.calc(Xp, U)[t]
        g = np.array([(f(eps * e) - f(-eps * e)) / (2 * eps) for e in np.eye(nv)])
        np.testing.assert_allclose(d.lx[t], g, atol=1e-5, rtol=1e-4)
    for t in range(N):
        def fu(du, t=t):
            Up = U.copy()
            Up[t] += du
            return cost.calc(X, Up)[t]
        g = np.array([(fu(eps * e) - fu(-eps * e)) / (2 * eps) for e in np.eye(U.shape[1])])
        np.testing.assert_allclose(d.lu[t], g, atol=1e-6)
    return d


@pytest.mark.parametrize("object_joint", ["ball", "free"])
def test_object_and_finger_regulation_derivatives(object_joint):
    m, _ = _hand_model(object_joint)
    rng = np.random.default_rng(0)
    nq_u = 4 if object_joint == "ball" else 7
    nv_u = 3 if object_joint == "ball" else 6
    lay = StateLayout(object_joint, nq_u, nv_u, 4)
    assert (lay.nq, lay.nv) == (m.nq, m.nv)
    X = np.stack([_random_x(m, rng) for _ in range(N + 1)])
    ref = np.stack([_random_x(m, rng)[:nq_u] for _ in range(N + 1)])
    U = rng.standard_normal((N, 4))
    cost = CostSum(m.nv, 4, N, [
        ObjectRegulation(lay, ref, rng.uniform(1, 3, (N + 1, nv_u))),
        FingerRegulation(lay, rng.standard_normal(4), rng.uniform(1, 3, (N + 1, 4)), N),
        ControlRegulation(rng.uniform(1, 3, (N, 4)), N, 4),
    ])
    d = _fd_check(cost, m, X, U)
    # Gauss-Newton Hessian equals the true Hessian at the reference (zero residual)
    Xr = X.copy()
    Xr[:, :nq_u] = ref
    d = cost.calc_diff(Xr, U)
    eps = 1e-5
    for t in (0, N):
        def grad(dx, t=t):
            Xp = Xr.copy()
            Xp[t] = _integrate(m, Xr[t], dx)
            return cost.calc_diff(Xp, U).lx[t]
        Hfd = np.stack([(grad(eps * e) - grad(-eps * e)) / (2 * eps) for e in np.eye(m.nv)])
        np.testing.assert_allclose(d.lxx[t], Hfd, atol=1e-5)
    np.testing.assert_allclose(d.luu, np.stack([np.diag(w) for w in cost.terms[2].weight]))


def test_joint_limits_barrier_eq12():
    m, _ = _hand_model("ball")
    lay = StateLayout("ball", 4, 3, 4)
    lo, hi = -0.3 * np.ones(4), 0.3 * np.ones(4)
    term = JointLimits(lay, lo, hi, 10.0, N)
    cost = CostSum(m.nv, 4, N, [term])
    X = np.tile(np.r_[0, 0, 0, 1.0, 0.0, 0.5, -0.6, 0.1], (N + 1, 1))
    U = np.zeros((N, 4))
    v = term.value(X, U)
    np.testing.assert_allclose(v, 0.5 * 10 * (0.2**2 + 0.3**2))  # eq. 12, two violations
    inside = X.copy()
    inside[:, 4:] = 0.1
    assert np.all(term.value(inside, U) == 0)
    _fd_check(cost, m, X, U)
    d = cost.calc_diff(X, U)
    np.testing.assert_allclose(np.diag(d.lxx[0])[3:], [0, 10, 10, 0])


def test_self_collision_barrier_eqs13_14():
    m, tips = _hand_model("ball")
    lay = StateLayout("ball", 4, 3, 4)
    kin = LinkKinematics(m, tips)
    gamma = 0.1
    term = SelfCollision(lay, kin, [("a", "b")], gamma, 5.0, N)
    cost = CostSum(m.nv, 4, N, [term])
    rng = np.random.default_rng(2)
    # fingers bent toward each other: tips closer than gamma
    X = np.tile(np.r_[0, 0, 0, 1.0, 0.3, 0.2, 0.3, 0.2], (N + 1, 1))
    X[:, 4:] += 0.02 * rng.standard_normal((N + 1, 4))
    U = np.zeros((N, 4))
    P = kin.positions(X)
    dist = np.linalg.norm(P[:, 0] - P[:, 1], axis=-1)
    assert np.all(dist < gamma)
    np.testing.assert_allclose(term.value(X, U), 5.0 * 0.5 * (dist - gamma) ** 2)  # eq. 14
    _fd_check(cost, m, X, U)
    # kinematics agree with pinocchio's own placement of the tip
    data = m.createData()
    pin.forwardKinematics(m, data, X[0])
    joint, place = tips["a"]
    np.testing.assert_allclose(P[0, 0], (data.oMi[joint] * place).translation)
    # fingers apart: no cost, and colliding_pairs finds only the close configuration
    Xfar = X.copy()
    Xfar[:, 4:] = np.r_[-0.5, 0.0, 0.5, 0.0]
    assert np.all(term.value(Xfar, U) == 0)
    assert colliding_pairs(kin, Xfar, gamma) == []
    assert colliding_pairs(kin, np.concatenate([Xfar, X[:1]]), gamma) == [("a", "b")]


def test_references_fixed_target_and_constant_velocity():
    lay = StateLayout("ball", 4, 3, 16)
    q_init = so3.exp(np.array([0.0, 0.3, 0.0]))
    target = so3.mul(q_init, so3.exp(np.array([np.pi / 3, 0.0, 0.0])))
    ref = object_reference(lay, q_init, 10, 0.1, target=target)
    assert ref.shape == (11, 4)
    np.testing.assert_allclose(ref[0], q_init)
    np.testing.assert_allclose(np.abs(ref[-1] @ target), 1.0, atol=1e-12)
    angles = [np.linalg.norm(so3.log(so3.mul(np.r_[-q_init[:3], q_init[3]], r))) for r in ref]
    np.testing.assert_allclose(np.diff(angles), np.pi / 30, atol=1e-12)  # uniform along the horizon
    omega = np.array([0.0, 0.0, 0.5])
    ref = object_reference(lay, q_init, 10, 0.1, angular_velocity=omega)
    for k, r in enumerate(ref):  # world-frame rate: R(t) = exp(omega t) R0
        np.testing.assert_allclose(so3.to_matrix(r), pin.exp3(omega * 0.1 * k)
                                   @ so3.to_matrix(q_init), atol=1e-12)
    free = StateLayout("free", 7, 6, 16)
    x0 = np.r_[0.0, 0.0, 0.1, q_init]
    ref = object_reference(free, x0, 10, 0.1, target=np.r_[0.1, 0.0, 0.1, target])
    np.testing.assert_allclose(ref[5, :3], [0.05, 0.0, 0.1])


def test_weights_profile_and_params():
    w = CostWeights()
    prof = w.finger_profile(10, 1)[:, 0]
    np.testing.assert_allclose(prof[:8], 0.03)   # last quarter of 10 running knots: 8, 9
    np.testing.assert_allclose(prof[8:10], 3.0)
    assert prof[10] == 3e3
    assert CostWeights.from_params({"weights": {"control": 0.1}}).control == 0.1


def test_joint_scale_weighs_a_slide_like_a_finger_joint():
    w = CostWeights.from_params({"weights": {"joint_scale": [0.08, 1.0]}})
    prof = w.finger_profile(10, 2)
    np.testing.assert_allclose(prof[:, 0] * 0.08 ** 2, prof[:, 1])   # 8 cm = one radian
    np.testing.assert_allclose(w.control_weight(2), [0.04 / 0.08 ** 2, 0.04])
    np.testing.assert_allclose(CostWeights().control_weight(3), 0.04)
    with pytest.raises(UserError, match="joint_scale: one number or 3"):
        w.joint_scales(3)
    for bad in (0.0, [1.0, -1.0], "x"):
        with pytest.raises(UserError, match=r"weights\.joint_scale: a number > 0"):
            CostWeights.from_params({"weights": {"joint_scale": bad}})


def test_scene_file_weights_are_understood():
    from inhand import models

    w = CostWeights.from_params(models.load_scene("rotate_sphere").params)
    assert w.object_rot_terminal == 1e3 and w.finger_reg == 0.03 and w.control == 0.04
    with pytest.raises(ValueError, match="unknown cost weights"):
        CostWeights.from_params({"weights": {"contorl": 0.1}})


def test_window_gives_each_knot_cost_of_the_full_horizon():
    m, tips = _hand_model("ball")
    lay = StateLayout("ball", 4, 3, 4)
    rng = np.random.default_rng(5)
    X = np.stack([_random_x(m, rng) for _ in range(N + 1)])
    U = rng.standard_normal((N, 4))
    cost = CostSum(m.nv, 4, N, [
        ObjectRegulation(lay, np.stack([_random_x(m, rng)[:4] for _ in range(N + 1)]),
                         rng.uniform(1, 3, (N + 1, 3))),
        FingerRegulation(lay, rng.standard_normal(4), rng.uniform(1, 3, (N + 1, 4)), N),
        ControlRegulation(rng.uniform(1, 3, (N, 4)), N, 4),
        JointLimits(lay, -0.2 * np.ones(4), 0.2 * np.ones(4), rng.uniform(1, 3, N + 1), N),
        SelfCollision(lay, LinkKinematics(m, tips), [("a", "b")], 0.5, rng.uniform(1, 3, N + 1), N),
    ])
    full = cost.calc(X, U)
    d = cost.calc_diff(X, U)
    for t in range(N):
        w = cost.window(t)
        Xw, Uw = np.stack([X[t], X[t]]), U[t:t + 1]
        assert w.calc(Xw, Uw)[0] == pytest.approx(full[t])
        dw = w.calc_diff(Xw, Uw)
        np.testing.assert_allclose(dw.lx[0], d.lx[t], atol=1e-12)
        np.testing.assert_allclose(dw.lu[0], d.lu[t], atol=1e-12)
    w = cost.window(N - 1)
    Xw = np.stack([X[N], X[N]])
    assert w.calc(Xw, np.zeros((1, 4)))[1] == pytest.approx(full[N])


def test_batched_difference_equals_pinocchio():
    m, _ = _hand_model("ball")
    lay = StateLayout("ball", 4, 3, 4)
    rng = np.random.default_rng(6)
    x0 = _random_x(m, rng)
    X1 = np.stack([_random_x(m, rng) for _ in range(7)])
    np.testing.assert_allclose(lay.difference(x0, X1),
                               np.stack([pin.difference(m, x0, x1) for x1 in X1]), atol=1e-12)
    assert not StateLayout("free", 7, 6, 4).batch_difference
    hinge = StateLayout("hinge", 1, 1, 2)
    np.testing.assert_allclose(hinge.difference(np.r_[0.1, 0.2, 0.3], np.array([[0.5, 0.0, 1.0]])),
                               [[0.4, -0.2, 0.7]])


def test_reference_step_cap_for_far_targets():
    hinge = StateLayout("hinge", 1, 1, 16)
    ref = object_reference(hinge, np.r_[0.0], 10, 0.1, target=np.r_[np.pi], max_step=0.0785)
    np.testing.assert_allclose(np.diff(ref[:, 0]), 0.0785)       # capped: 0.785 rad at knot N
    near = object_reference(hinge, np.r_[0.0], 10, 0.1, target=np.r_[0.5], max_step=0.0785)
    np.testing.assert_allclose(near[-1], [0.5])                  # within reach: interpolation
    ball = StateLayout("ball", 4, 3, 16)
    q0 = np.r_[0.0, 0.0, 0.0, 1.0]
    far = so3.exp(np.array([0.0, 2.0, 0.0]))
    ref = object_reference(ball, q0, 10, 0.1, target=far, max_step=0.05)
    np.testing.assert_allclose(so3.log(ref[-1]), [0.0, 0.5, 0.0], atol=1e-12)


def test_per_coordinate_object_weights_of_a_planar_object():
    """A card's x, y, yaw and height take their own weights (one number still fills all);
    a wrong count or a bad value is a one-line error naming the key."""
    lay = StateLayout("planar", 4, 4, 16)
    w = CostWeights.from_params({"weights": {"object_pos": [1e4, 1e4, 10.0, 0.0],
                                             "object_pos_terminal": 5.0}})
    prof = w.object_profile(lay, 10)
    np.testing.assert_array_equal(prof[3], [1e4, 1e4, 10.0, 0.0])
    np.testing.assert_array_equal(prof[10], [5.0] * 4)
    with pytest.raises(UserError, match=r"weights.object_pos: one number or 4"):
        CostWeights.from_params({"weights": {"object_pos": [1.0, 2.0]}}).object_profile(lay, 10)
    for bad in ({"object_pos": [1.0, "x"]}, {"finger_reg": [1.0]}, {"control": -1.0},
                {"object_pos_terminal": []}):
        with pytest.raises(UserError, match=f"weights.{next(iter(bad))}: a number >= 0"):
            CostWeights.from_params({"weights": bad})


def test_a_free_object_takes_per_coordinate_position_weights() -> None:
    """object_pos: one number or three for a free object's position; the rotation keeps
    object_rot; numeric text (PyYAML reads 1e3 without a dot as text) is a number."""
    w = CostWeights.from_params({"weights": {"object_pos": [1.0, 2.0, 3.0],
                                             "object_rot": "5e0"}})
    prof = w.object_profile(StateLayout("free", 7, 6, 16), 4)
    np.testing.assert_array_equal(prof[0], [1.0, 2.0, 3.0, 5.0, 5.0, 5.0])
    with pytest.raises(UserError, match=r"weights.object_pos: one number or 3"):
        CostWeights.from_params({"weights": {"object_pos": [1.0, 2.0]}}).object_profile(
            StateLayout("free", 7, 6, 16), 4)
    with pytest.raises(UserError, match=r"weights.object_pos: a number >= 0 or a list"):
        CostWeights.from_params({"weights": {"object_pos": [[1.0], 2.0, 3.0]}})
