"""Warm start (App. D.1)."""

from __future__ import annotations

import numpy as np

from inhand.planners.costs import ControlRegulation, CostSum
from inhand.planners.ddp import LinearDynamics, ShootingProblem
from inhand.planners.warmstart import shift_controls, warm_start

N, H = 10, 0.1


def _problem(x0):
    dyn = LinearDynamics(np.eye(3), np.eye(3))
    return ShootingProblem(x0, dyn, CostSum(3, 3, N, [ControlRegulation(1.0, N, 3)]), N, -1, 1)


def test_tau_zero_reproduces_u_star_with_the_zero_pad():
    rng = np.random.default_rng(0)
    U = rng.uniform(-0.05, 0.05, (N, 4))
    U0 = shift_controls(U, 0.0, H)
    np.testing.assert_allclose(U0[:-1], U[:-1], atol=1e-15)
    assert np.all(U0[-1] == 0)


def test_shift_follows_the_spline_and_pads_past_its_end():
    t = np.arange(N) * H
    U = np.stack([np.sin(t), t**2], axis=1)   # smooth: the spline reproduces it closely
    tau = 0.1
    U0 = shift_controls(U, tau, H, beta1=0.5)
    s = t[:-1] + 0.05
    np.testing.assert_allclose(U0[:-1, 0], np.sin(s), atol=1e-3)
    np.testing.assert_allclose(U0[:-1, 1], s**2, atol=1e-12)   # exact on quadratics
    late = shift_controls(U, 1.0, H, beta1=0.5)   # shifted by 5 knots: the rest is zero
    np.testing.assert_allclose(late[:5], U[5:], atol=1e-12)
    assert np.all(late[5:] == 0)


def test_warm_start_rollout_starts_exactly_at_the_current_state():
    x_now = np.array([0.1234567890123, -2.0, 3.5])
    pb = _problem(x_now)
    U = np.full((N, 3), 0.5)
    U[3] = 5.0   # outside the bounds: clipped
    ro = warm_start(pb, U, 0.0, H)
    assert np.array_equal(ro.X[0], x_now)
    assert np.all(np.abs(ro.U) <= 1.0)
    np.testing.assert_allclose(ro.X[1:], x_now + np.cumsum(ro.U, axis=0))
    cold = warm_start(pb, None, 0.0, H)
    assert np.all(cold.U == 0) and np.array_equal(cold.X[0], x_now)
