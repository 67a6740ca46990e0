"""The tracking QP (eq. 6) on OSQP and the Table III weights."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from inhand.controllers import force_motion as fm
from inhand.controllers.mpc import (
    MpcParams,
    TrackerMPC,
    jsc_joint_weight,
    linear_model,
    state_weight,
    table3_weights,
    tangent_bases,
)

PRECISE = replace(MpcParams(), eps=1e-9, max_iter=20000)


def _one_contact(seed: int = 0, ref_force: float = 1.5):
    """One finger (3 joints) on a fixed object: J_tip (1, 6, 3), normal n, measured force f,
    the discrete model (A_d, B_d, c_d) and the state weight H."""
    rng = np.random.default_rng(seed)
    J_tip = rng.normal(size=(1, 6, 3)) * 0.05
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    W = table3_weights(n[None], np.array([ref_force]), 3, PRECISE)
    f = (0.8 * n + 0.1 * rng.normal(size=3))[None]
    A_d, B_d, c_d = linear_model(J_tip[:, :3], f, W, PRECISE, fm.grasp_matrix(
        np.zeros((1, 3)), np.zeros(3)), np.zeros((6, 0)))
    H = state_weight(W, J_tip)
    return SimpleNamespace(rng=rng, J_tip=J_tip, n=n, f=f, model=(A_d, B_d, c_d), H=H)


def _least_squares(s0, A_d, B_d, c_d, H, r, Q_u, N):
    """argmin_U sum_k |s_k - r_k|^2_H + Q_u |u_k|^2 by the normal equations of the rollout."""
    ns, nu = B_d.shape
    S_u = np.zeros((N * ns, N * nu))
    s_free = np.zeros(N * ns)
    s = s0
    for k in range(N):
        s = A_d @ s + c_d
        s_free[k * ns : (k + 1) * ns] = s
        for j in range(k + 1):
            blk = np.linalg.matrix_power(A_d, k - j) @ B_d
            S_u[k * ns : (k + 1) * ns, j * nu : (j + 1) * nu] = blk
    Hb = np.kron(np.eye(N), H)
    lhs = S_u.T @ Hb @ S_u + Q_u * np.eye(N * nu)
    rhs = S_u.T @ Hb @ (r.ravel() - s_free)
    return np.linalg.solve(lhs, rhs).reshape(N, nu)


def test_qp_equals_unconstrained_least_squares_when_no_bound_is_active():
    c = _one_contact()
    rng, n, f, H = c.rng, c.n, c.f, c.H
    A_d, B_d, c_d = c.model
    mpc = TrackerMPC(3, 1, np.full(3, -10.0), np.full(3, 10.0),
                     replace(PRECISE, du_max=100.0))
    q = rng.normal(size=3) * 0.1
    s0 = np.concatenate([q, q + 0.01, [n @ f[0]]])
    r = np.zeros((mpc.N, mpc.ns))
    r[:, :3] = q + 0.05
    r[:, 6] = 1.5
    u = mpc.solve(s0, A_d, B_d, c_d, H, r)
    assert mpc.last_status == "solved"
    expected = _least_squares(s0, A_d, B_d, c_d, H, r, PRECISE.Q_u, mpc.N)
    assert np.abs(u).max() < 0.5 * 100.0  # no rate bound active
    np.testing.assert_allclose(u, expected, rtol=1e-4, atol=1e-5 * np.abs(expected).max())
    # solved again in place with other data (same pattern): still the least-squares solution
    r[:, 6] = 0.9
    u2 = mpc.solve(s0, A_d, B_d, c_d, H, r)
    np.testing.assert_allclose(u2, _least_squares(s0, A_d, B_d, c_d, H, r, PRECISE.Q_u, mpc.N),
                               rtol=1e-4, atol=1e-5 * np.abs(expected).max())
    assert not np.allclose(u, u2)


def test_rate_and_joint_limits_are_respected():
    c = _one_contact(seed=4)
    n, f, H = c.n, c.f, c.H
    A_d, B_d, c_d = c.model
    params = replace(PRECISE, du_max=0.5)
    upper = np.array([0.02, 10.0, 10.0])
    mpc = TrackerMPC(3, 1, np.full(3, -10.0), upper, params)
    s0 = np.concatenate([np.zeros(3), np.zeros(3), [n @ f[0]]])
    r = np.zeros((mpc.N, mpc.ns))
    r[:, :3] = [1.0, -1.0, 1.0]  # far away: unconstrained it would move fast
    u = mpc.solve(s0, A_d, B_d, c_d, H, r)
    assert np.abs(u).max() <= 0.5 + 1e-5
    assert np.isclose(np.abs(u).max(), 0.5, atol=1e-4)  # the rate limit binds
    q_d = np.cumsum(u, axis=0) * params.dt
    assert q_d[:, 0].max() <= 0.02 + 1e-6  # the joint limit binds
    assert q_d[:, 0].max() > 0.019


def test_force_tracking_pushes_along_the_normal():
    # the force error alone (no position weight along n) makes the fingertip advance into
    # the object along -n when the measured normal force is below the reference
    c = _one_contact(seed=5, ref_force=1.5)
    J_tip, n, H = c.J_tip, c.n, c.H
    A_d, B_d, c_d = c.model
    mpc = TrackerMPC(3, 1, np.full(3, -10.0), np.full(3, 10.0), PRECISE)
    s0 = np.concatenate([np.zeros(3), np.zeros(3), [0.5]])
    r = np.zeros((mpc.N, mpc.ns))
    r[:, 6] = 1.5
    u = mpc.solve(s0, A_d, B_d, c_d, H, r)
    dp = J_tip[0, :3] @ u[0]
    assert dp @ n < 0


def test_table3_weights_above_and_below_the_threshold():
    p = MpcParams()
    normals = np.array([[0.0, 0.0, 2.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    W = table3_weights(normals, np.array([1.0, 0.2, 0.5]), 16, p, "hfmc")
    assert list(W.active) == [True, False, True]
    np.testing.assert_allclose(W.W_q, 0.0)
    # above: force along n, position in the tangent plane, K_e = k_e n n^T
    nn = np.diag([0.0, 0.0, 1.0])
    np.testing.assert_allclose(W.W_f[0], p.Q_f * nn, atol=1e-12)
    np.testing.assert_allclose(W.K_e[0], p.k_e * nn + p.k_t * (np.eye(3) - nn), atol=1e-12)
    frictionless = table3_weights(normals, np.array([1.0, 0.2, 0.5]), 16, replace(p, k_t=0.0))
    np.testing.assert_allclose(frictionless.K_e[0], p.k_e * nn, atol=1e-12)
    np.testing.assert_allclose(W.W_p[0, :3, :3], p.Q_p * (np.eye(3) - nn), atol=1e-12)
    np.testing.assert_allclose(W.W_p[0, 3:, 3:], p.Q_p_ori * np.eye(3))
    # below: position tracking only
    np.testing.assert_allclose(W.W_f[1], 0.0)
    np.testing.assert_allclose(W.K_e[1], 0.0)
    np.testing.assert_allclose(W.W_p[1, :3, :3], p.Q_p * np.eye(3))
    # JSC (Table III): joint-space motion, the normal forces above the threshold tracked
    J = table3_weights(normals, np.array([1.0, 0.2, 0.5]), 16, p, "jsc")
    np.testing.assert_allclose(J.W_q, p.Q_q * np.eye(16))
    assert not J.W_p.any() and J.active.tolist() == W.active.tolist()
    np.testing.assert_allclose(J.W_f, W.W_f)
    np.testing.assert_allclose(J.K_e, W.K_e)
    # joints only (no usable tactile reading): no force terms at all
    B = table3_weights(normals, np.array([1.0, 0.2, 0.5]), 16, p, "joints")
    np.testing.assert_allclose(B.W_q, p.Q_q * np.eye(16))
    assert not B.active.any() and not B.W_p.any() and not B.W_f.any() and not B.K_e.any()


def test_contact_below_threshold_gets_position_tracking_only():
    # the same QP with the reference force just below/above the threshold: below, the
    # force error has no weight, the model no contact stiffness, and the solution does not
    # depend on the force reference at all
    c = _one_contact(seed=6)
    J_tip, n, f = c.J_tip, c.n, c.f
    mpc = TrackerMPC(3, 1, np.full(3, -10.0), np.full(3, 10.0), PRECISE)
    s0 = np.concatenate([np.zeros(3), np.zeros(3), [0.2]])

    def solve(ref: float, shown: float):
        W = table3_weights(n[None], np.array([ref]), 3, PRECISE)
        A_d, B_d, c_d = linear_model(J_tip[:, :3], f, W, PRECISE,
                                     fm.grasp_matrix(np.zeros((1, 3)), np.zeros(3)),
                                     np.zeros((6, 0)))
        H = state_weight(W, J_tip)
        r = np.zeros((mpc.N, mpc.ns))
        r[:, 6] = shown
        return W, B_d, mpc.solve(s0, A_d, B_d, c_d, H, r)

    W, B_d, u_low = solve(0.49, 0.49)
    assert not W.active[0]
    np.testing.assert_allclose(B_d[6], 0.0)  # K_e = 0: no force response in the model
    _, _, u_other = solve(0.49, 5.0)
    np.testing.assert_allclose(u_low, u_other, atol=1e-7)
    W, _, u_high = solve(0.51, 0.51)
    assert W.active[0] and np.abs(u_high).max() > 1e-3


def test_tangent_bases_are_orthonormal_and_right_handed():
    n = np.random.default_rng(7).normal(size=(5, 3))
    n[0] = [0.0, 0.0, 1.0]
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    T = tangent_bases(n)
    for i in range(5):
        Q = np.column_stack([n[i], T[i]])
        np.testing.assert_allclose(Q.T @ Q, np.eye(3), atol=1e-12)
        assert np.linalg.det(Q) == pytest.approx(1.0)


def _stretched_finger_jsc(Q_q_normal: float | None):
    """One 3-joint finger on a fixed object, nearly singular along the normal n = e_z with the
    x-z coupling of the card's stretched fingers (J J^T as theirs, in m^2), 1.5 N missing:
    the JSC solution's predicted fingertip displacement at the horizon's end [m] and the
    joint weight."""
    JJt = np.array([[0.0282, 0.0, 0.0034], [0.0, 0.0072, 0.0], [0.0034, 0.0, 0.00094]])
    J_c = np.linalg.cholesky(JJt)[None]                    # (1, 3, 3)
    J_tip = np.concatenate([J_c, np.zeros((1, 3, 3))], axis=1)
    n = np.array([[0.0, 0.0, 1.0]])
    p = replace(PRECISE, Q_q=10.0, Q_q_normal=Q_q_normal, k_t=0.0)
    W = table3_weights(n, np.array([1.5]), 3, p, "jsc")
    W = replace(W, W_q=jsc_joint_weight(W, J_c, p))
    A_d, B_d, c_d = linear_model(J_c, np.zeros((1, 3)), W, p,
                                 fm.grasp_matrix(np.zeros((1, 3)), np.zeros(3)), np.zeros((6, 0)))
    mpc = TrackerMPC(3, 1, np.full(3, -10.0), np.full(3, 10.0), p)
    r = np.zeros((mpc.N, mpc.ns))
    r[:, 6] = 1.5
    s = np.zeros(mpc.ns)
    for u in mpc.solve(s, A_d, B_d, c_d, state_weight(W, J_tip), r):
        s = A_d @ s + B_d @ u + c_d
    return J_c[0] @ s[:3], W.W_q, J_c[0]


def test_jsc_normal_joint_weight_frees_the_pure_normal_motion():
    # Table III's W_q = Q_q I: the joint motion that builds the missing force (J^T n) moves
    # the fingertip mostly sideways (J J^T n); with the weight along J^+ n at 0 it moves
    # along -n, into the object (docs/paper.md, "JSC")
    tip_iso, W_iso, J = _stretched_finger_jsc(None)
    tip_free, W_free, _ = _stretched_finger_jsc(0.0)
    np.testing.assert_allclose(W_iso, 10.0 * np.eye(3))
    assert tip_iso[2] < 0 and abs(tip_iso[0]) > 2 * abs(tip_iso[2])
    assert tip_free[2] < 0 and abs(tip_free[0]) < 0.5 * abs(tip_free[2])
    b = np.linalg.pinv(J) @ [0.0, 0.0, 1.0]
    assert b @ W_free @ b == pytest.approx(0.0, abs=1e-9)
    side = np.cross(b, [0.0, 1.0, 0.0])                    # orthogonal to b: weight Q_q
    assert side @ W_free @ side == pytest.approx(10.0 * (side @ side))
    # a contact below the force threshold keeps Table III's weight
    p = replace(PRECISE, Q_q_normal=0.0)
    below = table3_weights(np.array([[0.0, 0.0, 1.0]]), np.array([0.1]), 3, p, "jsc")
    np.testing.assert_allclose(jsc_joint_weight(below, J[None], p), p.Q_q * np.eye(3))
    # contacts whose joints overlap (a wrist moving both): W_q stays positive semidefinite,
    # and the weight is Q_q_normal along both pure normal motions
    rng = np.random.default_rng(3)
    shared = rng.normal(size=(2, 3, 4)) * 0.05
    normals = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    p = replace(PRECISE, Q_q=10.0, Q_q_normal=0.0)
    both = table3_weights(normals, np.array([1.0, 1.0]), 4, p, "jsc")
    W = jsc_joint_weight(both, shared, p)
    assert np.linalg.eigvalsh(W).min() > -1e-9
    for i in range(2):
        b = np.linalg.pinv(shared[i]) @ normals[i]
        assert b @ W @ b == pytest.approx(0.0, abs=1e-9 * (b @ b))
