"""Warm start of the CIMPC (paper App. D.1): pure functions over arrays and time stamps.

The receiver's side, the plan shift of App. D.2, is ``inhand.core.plan.shift_plan``.
"""

from __future__ import annotations

import numpy as np

from inhand.core.scene_params import BETA1
from inhand.planners.ddp import Rollout, ShootingProblem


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
