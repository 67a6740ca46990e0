"""Warm start of the CIMPC (paper App. D.1) and the receiver's plan shift (App. D.2, Fig. 6).

Both are pure functions over arrays and time stamps; the planner uses ``warm_start``, the tracker
``shift_plan``.
"""

from __future__ import annotations

import math

import numpy as np

from inhand.planners.ddp import Rollout, ShootingProblem

BETA1 = 0.5    # warm-start shift factor (App. D.1)
BETA2 = 0.75   # receiver shift factor (App. D.2)


def shift_controls(U_prev: np.ndarray, tau: float, h: float, beta1: float = BETA1) -> np.ndarray:
    """The initial guess U_0 (N, nu) from the last solution U_prev (N, nu) (App. D.1).

    A cubic spline through U_prev (knot i at time i h; C1 cubic Hermite with second-order
    finite-difference slopes, exact on quadratics) is shifted by beta1 * tau along time (tau:
    seconds since the last solve) and sampled at the knots; the last step, and any sample past
    the spline's end, is zero (the zero pad: without it the solution may diverge).
    """
    U_prev = np.asarray(U_prev, float)
    N = len(U_prev)
    U0 = np.zeros_like(U_prev)
    if N < 2:
        return U0
    s = np.arange(N - 1) + beta1 * max(float(tau), 0.0) / h   # sample times in knot units
    inside = s <= N - 1 + 1e-9
    if inside.any():
        U0[: N - 1][inside] = _hermite(U_prev, np.minimum(s[inside], N - 1))
    return U0


def _hermite(Y: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Cubic Hermite spline through Y (N, d) at unit-spaced knots, at times s (K,) in [0, N-1]."""
    m = np.gradient(Y, axis=0, edge_order=2) if len(Y) > 2 else np.gradient(Y, axis=0)
    i = np.clip(np.floor(s).astype(int), 0, len(Y) - 2)
    a = (s - i)[:, None]
    a2, a3 = a * a, a * a * a
    return ((2 * a3 - 3 * a2 + 1) * Y[i] + (a3 - 2 * a2 + a) * m[i]
            + (3 * a2 - 2 * a3) * Y[i + 1] + (a3 - a2) * m[i + 1])


def warm_start(problem: ShootingProblem, U_prev: np.ndarray | None, tau: float, h: float,
               beta1: float = BETA1) -> Rollout:
    """Initial guess (X_0, U_0): shifted controls (clipped to the bounds) rolled out from the
    problem's x0, the current state, so that X_0[0] == x0 exactly. No previous plan: zeros."""
    if U_prev is None:
        U0 = np.zeros((problem.N, problem.nu))
    else:
        U0 = shift_controls(U_prev, tau, h, beta1)
    return problem.rollout(U0)


def sample_plan(X: np.ndarray, t0: int, h: float, t: int) -> np.ndarray:
    """The plan X (N+1, nx) (knot i at t0 + i h) at time t, linear between knots, held outside.

    t0, t: int ns of the run clock (as on the bus); h: s.
    """
    s = (t - t0) * 1e-9 / h
    i = min(max(math.floor(s), 0), len(X) - 2)
    a = min(max(s - i, 0.0), 1.0)
    return (1.0 - a) * X[i] + a * X[i + 1]


def shift_plan(X_new: np.ndarray, t0_new: int, X_old: np.ndarray, t0_old: int, h: float,
               t_recv: int, beta2: float = BETA2) -> np.ndarray:
    """X*_new = X* + beta2 (X*_old(t_recv) - X*(t_recv)) (App. D.2, Fig. 6).

    X_new, X_old (N+1, nx) with knots at t0 + i h; t0_new, t0_old, t_recv: int ns; h: s.
    Returns the shifted new plan (N+1, nx); a constant offset, so the new plan's shape is kept
    and the jump at t_recv shrinks to (1 - beta2) of what it was. Meant for joint coordinates
    (the tracker's use): quaternion blocks would need re-normalising.
    """
    offset = sample_plan(X_old, t0_old, h, t_recv) - sample_plan(X_new, t0_new, h, t_recv)
    return np.asarray(X_new, float) + beta2 * offset
