"""Tracker references from a plan (App. D.2, F.2): splines on the MPC grid, eq. (24) forces.

A plan has knots ``t0 + i h`` (i = 0..N) for the joints ``x_a`` and contact forces for its N
steps; force i is the quasi-static force at the END of step i (time ``t0 + (i+1) h``). Both go
through C1 cubic Hermite splines on the uniform knots, held constant outside the plan: joints
with Catmull-Rom tangents, force magnitudes with Fritsch-Carlson (PCHIP) tangents, which keep
each interval monotone (no overshoot below zero at a contact break). Closed-form tangents keep
a new plan cheap (scipy's CubicSpline costs ~0.3 ms to build, at every plan). On each new plan
the receiver shifts it toward the old one by beta2 (``core.plan.shift_plan``, Fig. 6).

A reference may lead the clock: sampled at ``t + lead`` instead of ``t``. The servos lag their
commands (K_D / K_P = 0.25 s with the paper's gains; the paper's Fig. 6 notes that the real
state "always falls behind"), so a tracker that follows the plan at the clock's time stays
about a knot behind it; a lead of about one knot makes up for that, and makes the loop's
behaviour independent of when the plan arrives (docs/evaluation.md, "Latency models").
"""

from __future__ import annotations

import numpy as np
from numba import njit

from inhand.core.plan import BETA2, shift_plan

FORCE_SOFT_K = 0.04  # eq. (24) k
FORCE_SOFT_L = 2.0  # eq. (24) L [N]


@njit(cache=True)
def catmull_rom_tangents(Y: np.ndarray, h: float) -> np.ndarray:
    """Tangents (K, m) of knots Y (K, m), K >= 2, spaced h: central differences, one-sided at
    the ends."""
    M = np.empty_like(Y)
    M[1:-1] = (Y[2:] - Y[:-2]) / (2 * h)
    M[0], M[-1] = (Y[1] - Y[0]) / h, (Y[-1] - Y[-2]) / h
    return M


@njit(cache=True)
def pchip_tangents(Y: np.ndarray, h: float) -> np.ndarray:
    """Fritsch-Carlson tangents (K, m) of knots Y (K, m), K >= 2: zero at local extrema, else
    the harmonic mean of the neighbouring slopes (monotone intervals stay monotone); one-sided
    slopes at the ends."""
    K, m = Y.shape
    M = np.empty_like(Y)
    for j in range(m):
        M[0, j], M[K - 1, j] = (Y[1, j] - Y[0, j]) / h, (Y[K - 1, j] - Y[K - 2, j]) / h
        for i in range(1, K - 1):
            a, b = (Y[i, j] - Y[i - 1, j]) / h, (Y[i + 1, j] - Y[i, j]) / h
            M[i, j] = 2 * a * b / (a + b) if a * b > 0 else 0.0
    return M


class HermiteSpline:
    """Cubic Hermite spline through knots Y (K, ...) at ``i h`` with tangents M (K, ...), held
    at its end values outside ``[0, (K-1) h]``. The per-interval polynomial coefficients are
    computed once, and an evaluation is one compiled loop (it runs at every tracker tick)."""

    def __init__(self, Y: np.ndarray, M: np.ndarray, h: float) -> None:
        Y, M = np.asarray(Y, float), np.asarray(M, float)
        self.h, self._shape = float(h), Y.shape[1:]
        self._c = _coefficients(np.ascontiguousarray(Y.reshape(Y.shape[0], -1)),
                                np.ascontiguousarray(M.reshape(M.shape[0], -1)), self.h)

    def __call__(self, s: np.ndarray) -> np.ndarray:
        """Values (n, ...) at times s (n,)."""
        x = np.asarray(s, float) / self.h
        return _evaluate(self._c, x).reshape(x.shape[0], *self._shape)


@njit(cache=True)
def _coefficients(Y: np.ndarray, M: np.ndarray, h: float) -> np.ndarray:
    """c (max(K-1, 1), 4, m) of ``p(u) = c0 + c1 u + c2 u^2 + c3 u^3`` on interval i, with
    u = s / h - i in [0, 1], through knots Y (K, m) with tangents M (K, m); one knot: held."""
    K, m = Y.shape
    c = np.zeros((max(K - 1, 1), 4, m))
    if K == 1:
        c[0, 0] = Y[0]
    for i in range(K - 1):
        dY, hM0, hM1 = Y[i + 1] - Y[i], h * M[i], h * M[i + 1]
        c[i, 0], c[i, 1] = Y[i], hM0
        c[i, 2], c[i, 3] = 3 * dY - 2 * hM0 - hM1, hM0 + hM1 - 2 * dY
    return c


@njit(cache=True)
def _evaluate(c: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Piecewise cubic with coefficients c (K-1, 4, m) at knot coordinates x (n,): (n, m)."""
    n_int, m = c.shape[0], c.shape[2]
    out = np.empty((x.shape[0], m))
    for k in range(x.shape[0]):
        xk = min(max(x[k], 0.0), float(n_int))
        i = min(int(xk), n_int - 1)
        u = xk - i
        for j in range(m):
            out[k, j] = c[i, 0, j] + u * (c[i, 1, j] + u * (c[i, 2, j] + u * c[i, 3, j]))
    return out


def soft_threshold(
    magnitude: np.ndarray, k: float = FORCE_SOFT_K, L: float = FORCE_SOFT_L
) -> np.ndarray:
    """Reference force magnitude, eq. (24): ``L (2 / (1 + exp(-k |lambda|)) - 1)``, in [0, L)."""
    return L * (2.0 / (1.0 + np.exp(-k * np.abs(magnitude))) - 1.0)


class PlanReference:
    """Joint and force references of one received plan.

    t0 int ns plan start; h s knot spacing; q (N+1, nq) planned hand joints; forces (N, nc, 3)
    planned contact forces (docs/conventions.md: on the fingertip); normals (nc, 3) planned contact
    normals (object outward). ``k``, ``L``: eq. (24). ``lead`` [s]: the reference at time t is
    the plan's at t + lead.
    """

    def __init__(
        self,
        t0: int,
        h: float,
        q: np.ndarray,
        forces: np.ndarray,
        normals: np.ndarray,
        k: float = FORCE_SOFT_K,
        L: float = FORCE_SOFT_L,
        lead: float = 0.0,
    ) -> None:
        self.t0, self.h, self.lead = int(t0), float(h), float(lead)
        self.q = np.ascontiguousarray(q, dtype=float)
        N = self.q.shape[0] - 1
        self._q_spline = HermiteSpline(self.q, catmull_rom_tangents(self.q, self.h), self.h)
        forces = np.asarray(forces, float)
        mags = np.sqrt(np.einsum("kia,kia->ki", forces, forces))  # (N, nc), knot i at (i+1) h
        f_tangents = pchip_tangents(mags, self.h) if N >= 2 else np.zeros_like(mags)
        self._f_spline = HermiteSpline(mags, f_tangents, self.h)
        n = np.asarray(normals, float)
        norms = np.linalg.norm(n, axis=1, keepdims=True)
        ok = np.isfinite(norms) & (norms > 1e-9)
        self.normals = np.where(ok, n / np.where(ok, norms, 1.0), 0.0)
        self.k, self.L = k, L

    @classmethod
    def received(
        cls,
        t0: int,
        h: float,
        q: np.ndarray,
        forces: np.ndarray,
        normals: np.ndarray,
        previous: PlanReference | None,
        t_recv: int,
        beta2: float = BETA2,
        k: float = FORCE_SOFT_K,
        L: float = FORCE_SOFT_L,
        lead: float = 0.0,
    ) -> PlanReference:
        """A new plan as the receiver uses it: joints shifted by beta2 toward ``previous``
        where the reference is sampled at t_recv (int ns), t_recv + lead (App. D.2); no
        previous plan, no shift."""
        if previous is not None:
            at = t_recv + round(lead * 1e9)
            q = shift_plan(q, t0, previous.q, previous.t0, h, at, beta2)
        return cls(t0, h, q, forces, normals, k, L, lead)

    def _times(self, t: int, n: int, dt: float) -> np.ndarray:
        return (t - self.t0) * 1e-9 + self.lead + dt * np.arange(1, n + 1)

    def joints(self, t: int, n: int, dt: float) -> np.ndarray:
        """q_ref (n, nq) at ``t + lead + k dt``, k = 1..n (t int ns)."""
        return self._q_spline(self._times(t, n, dt))

    def force_magnitudes(self, t: int, n: int, dt: float) -> np.ndarray:
        """Soft-thresholded reference normal-force magnitudes (n, nc) [N] at ``t + lead + k dt``."""
        mags = self._f_spline(self._times(t, n, dt) - self.h)
        return soft_threshold(np.maximum(mags, 0.0), self.k, self.L)

    def age(self, t: int) -> float:
        """Seconds from the plan's start to t (int ns)."""
        return (t - self.t0) * 1e-9
