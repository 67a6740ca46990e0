"""Compiled kernels of the CQDC model: the log-barrier smoothed SOCP of paper eq. (8).

One problem per state of a batch, in the velocity form of Pang et al. (the form the authors'
code solves; the configuration step is ``dx = h v``)::

    min_v  1/2 v^T Q v + c^T v - (1/kappa) sum_i wt_i log(alpha_i),
    w_i = J_i v + g_i n_i,   alpha_i = w_i^T W_i w_i = (n_i.w_i)^2 - mu_i^2 |w_i - (n_i.w_i) n_i|^2

with, per active contact i, ``J_i`` (3, n) the relative velocity Jacobian of the witness points
in the world (hand) frame, ``n_i`` the unit normal, ``g_i = phi_i / h`` and
``W_i = (1 + mu_i^2) n_i n_i^T - mu_i^2 I`` and the barrier weight ``wt_i = kappa / kappa_i``
(1 for the paper's single kappa; a table's contacts get their own kappa_i); ``W_i`` is the
paper's ``W_FC = blkdiag(1, -mu^2 I_2)`` written without a tangent basis (the problem does not
depend on one). The cone is the nappe
``n_i.w_i > 0``. Stationarity gives the duals (Pang et al.)
``lambda_i = 2 wt_i W_i w_i / (kappa alpha_i)``: an impulse on body A of the pair, in the friction
cone ``|lambda_t| <= mu lambda_n``, and ``Q v + c = sum_i J_i^T lambda_i``.

Newton's method with backtracking (Armijo alpha 0.4, beta 0.5; the first trial step is the
full step or 0.7 of the largest step that stays in the cones, whichever is shorter) on
``kappa`` times the objective (the scaling of the reference implementation), stopping when the
Newton decrement^2 / 2 < tol; the Newton step computed last is still taken when it stays
feasible (free, and Newton's quadratic convergence makes the result far more accurate). When
``v = 0`` is infeasible (a penetrating contact) a phase-1 problem in ``(v, s)`` with
``w_i + s n_i`` in the cones finds a strictly feasible start first (stopping as soon as
``s < 0``). The Newton systems are factorised within the envelope of the hand's tree
structure (``profile``: each finger's joints couple only with each other and the object).
"""

from __future__ import annotations

import numpy as np
from numba import njit

ARMIJO_ALPHA = 0.4
ARMIJO_BETA = 0.5
MAX_NEWTON = 50
MAX_LINE_SEARCH = 60
PHASE1_WEIGHT = 1e5  # weight of the slack s in the phase-1 objective (first round)
PHASE1_ROUNDS = 4  # rounds of phase 1, the weight x10 each

# status codes of a solve
CONVERGED = 0
MAX_ITERATIONS = 1
LINE_SEARCH_FAILED = 2
INFEASIBLE = 3


@njit(cache=True, error_model="numpy")
def _cone_terms(Jz, cols, ncol, n, g, mu, wt, active, z, w, ww):
    """w_i = J_i z + g_i n_i and W_i w_i for active contacts; returns (feasible,
    sum_i wt_i log alpha_i).

    Jz: (P, 3, m) Jacobians, nonzero only in the columns cols[i, :ncol[i]] (the dofs that move
    pair i: the object's and its finger's); w, ww: (P, 3) outputs; inactive rows untouched.
    """
    logsum = 0.0
    for i in range(Jz.shape[0]):
        if not active[i]:
            continue
        for k in range(3):
            s = g[i] * n[i, k]
            for q in range(ncol[i]):
                a = cols[i, q]
                s += Jz[i, k, a] * z[a]
            w[i, k] = s
        wn = w[i, 0] * n[i, 0] + w[i, 1] * n[i, 1] + w[i, 2] * n[i, 2]
        w2 = w[i, 0] * w[i, 0] + w[i, 1] * w[i, 1] + w[i, 2] * w[i, 2]
        mu2 = mu[i] * mu[i]
        alpha = (1.0 + mu2) * wn * wn - mu2 * w2
        if wn <= 0.0 or alpha <= 0.0:
            return False, 0.0
        for k in range(3):
            ww[i, k] = (1.0 + mu2) * wn * n[i, k] - mu2 * w[i, k]
        logsum += wt[i] * np.log(alpha)
    return True, logsum


@njit(cache=True, error_model="numpy")
def _max_step(Jz, cols, ncol, n, mu, active, w, dz):
    """The largest t with every w_i + t J_i dz still in its cone (inf if none leaves).

    alpha_i(t) = a t^2 + 2 b t + alpha_i(0) for w = w_i + t dw: its smallest positive root.
    The line search starts just inside it instead of at t = 1, which saves the halvings
    that only bring the point back into the cones.
    """
    tmax = np.inf
    for i in range(Jz.shape[0]):
        if not active[i]:
            continue
        dw0 = dw1 = dw2 = 0.0
        for q in range(ncol[i]):
            a_ = cols[i, q]
            dw0 += Jz[i, 0, a_] * dz[a_]
            dw1 += Jz[i, 1, a_] * dz[a_]
            dw2 += Jz[i, 2, a_] * dz[a_]
        mu2 = mu[i] * mu[i]
        wn = w[i, 0] * n[i, 0] + w[i, 1] * n[i, 1] + w[i, 2] * n[i, 2]
        dn = dw0 * n[i, 0] + dw1 * n[i, 1] + dw2 * n[i, 2]
        # x^T W y = (1 + mu^2) (n.x)(n.y) - mu^2 x.y
        a = (1.0 + mu2) * dn * dn - mu2 * (dw0 * dw0 + dw1 * dw1 + dw2 * dw2)
        b = (1.0 + mu2) * wn * dn - mu2 * (w[i, 0] * dw0 + w[i, 1] * dw1 + w[i, 2] * dw2)
        c0 = (1.0 + mu2) * wn * wn - mu2 * (w[i, 0] ** 2 + w[i, 1] ** 2 + w[i, 2] ** 2)
        if abs(a) < 1e-300:
            if b < 0.0:
                tmax = min(tmax, -c0 / (2.0 * b))
            continue
        disc = b * b - a * c0
        if disc < 0.0:
            continue
        r = np.sqrt(disc)
        for root in ((-b - r) / a, (-b + r) / a):
            if root > 0.0:
                tmax = min(tmax, root)
    return tmax


@njit(cache=True, error_model="numpy")
def _objective(Q, c, Jz, cols, ncol, n, g, mu, wt, active, kappa, z, w, ww):
    """kappa (1/2 z^T Q z + c^T z) - sum_i wt_i log(alpha_i); inf outside the cones."""
    ok, logsum = _cone_terms(Jz, cols, ncol, n, g, mu, wt, active, z, w, ww)
    if not ok:
        return np.inf
    m = z.shape[0]
    f = 0.0
    for a in range(m):
        qa = 0.0
        for b in range(m):
            qa += Q[a, b] * z[b]
        f += z[a] * (0.5 * qa + c[a])
    return kappa * f - logsum


@njit(cache=True, error_model="numpy")
def _gradient_hessian(Q, c, Jz, cols, ncol, n, mu, wt, active, kappa, z, w, ww, grad, H, D,
                      JD):
    """Gradient and Hessian of the kappa-scaled objective at z (w, ww from _cone_terms).

    D (3, 3) and JD (m, 3) are workspaces.
    """
    m = z.shape[0]
    for a in range(m):
        s = c[a]
        for b in range(m):
            s += Q[a, b] * z[b]
            H[a, b] = kappa * Q[a, b]
        grad[a] = kappa * s
    for i in range(Jz.shape[0]):
        if not active[i]:
            continue
        mu2 = mu[i] * mu[i]
        alpha = 0.0
        for k in range(3):
            alpha += w[i, k] * ww[i, k]
        # d2(-log alpha)/dw2 = 4 (Ww)(Ww)^T / alpha^2 - 2 W / alpha
        for k in range(3):
            for r in range(3):
                Wkr = (1.0 + mu2) * n[i, k] * n[i, r] - (mu2 if k == r else 0.0)
                D[k, r] = wt[i] * (4.0 * ww[i, k] * ww[i, r] / (alpha * alpha) - 2.0 * Wkr / alpha)
        nci = ncol[i]
        for q in range(nci):
            a = cols[i, q]
            s = 0.0
            for k in range(3):
                s += Jz[i, k, a] * ww[i, k]
            grad[a] -= 2.0 * wt[i] * s / alpha
            for r in range(3):
                t = 0.0
                for k in range(3):
                    t += Jz[i, k, a] * D[k, r]
                JD[q, r] = t
        for q in range(nci):  # the block of the pair's columns (symmetric)
            a = cols[i, q]
            for r in range(nci):
                b = cols[i, r]
                H[a, b] += JD[q, 0] * Jz[i, 0, b] + JD[q, 1] * Jz[i, 1, b] + JD[q, 2] * Jz[i, 2, b]


@njit(cache=True, error_model="numpy")
def profile(Q, cols, ncol, perm, first):
    """Elimination order and envelope of the Hessian's sparsity (fixed for a model).

    The Hessian couples the dofs of a pair's columns, plus Q's (structural) pattern. Dofs moved
    by few pairs (a finger's joints) are eliminated first, those moved by all (the object's)
    last, so the Cholesky factor has no fill outside each row's envelope [first[r], r]
    (permuted indices): the hand's tree structure makes the factorisation nearly block-diagonal.
    """
    m = Q.shape[0]
    P = cols.shape[0]
    count = np.zeros(m)
    for i in range(P):
        for q in range(ncol[i]):
            count[cols[i, q]] += 1.0
    for r in range(m):  # stable insertion sort of the dofs by count
        perm[r] = r
        k = r
        while k > 0 and count[perm[k - 1]] > count[perm[k]]:
            perm[k - 1], perm[k] = perm[k], perm[k - 1]
            k -= 1
    pos = np.empty(m, dtype=np.int64)
    for r in range(m):
        pos[perm[r]] = r
    for r in range(m):
        first[r] = r
    for a in range(m):
        for b in range(m):
            if Q[a, b] != 0.0 and pos[b] < first[pos[a]]:
                first[pos[a]] = pos[b]
    for i in range(P):
        lo = m
        for q in range(ncol[i]):
            lo = min(lo, pos[cols[i, q]])
        for q in range(ncol[i]):
            r = pos[cols[i, q]]
            first[r] = min(first[r], lo)


@njit(cache=True, error_model="numpy")
def _cholesky(H, perm, first, L):
    """L L^T = H[perm][:, perm] within the envelope (L's diagonal holds 1 / L_rr).

    Returns False when H is not numerically positive definite.
    """
    m = H.shape[0]
    for r in range(m):
        pr = perm[r]
        for c in range(first[r], r + 1):
            s = H[pr, perm[c]]
            for k in range(max(first[r], first[c]), c):
                s -= L[r, k] * L[c, k]
            if c < r:
                L[r, c] = s * L[c, c]
            elif s <= 0.0:
                return False
            else:
                L[r, r] = 1.0 / np.sqrt(s)
    return True


@njit(cache=True, error_model="numpy")
def _cholesky_solve(L, perm, first, b, x, y):
    """x = H^-1 b from the envelope factor of _cholesky (y: workspace of size m)."""
    m = L.shape[0]
    for r in range(m):
        s = b[perm[r]]
        for k in range(first[r], r):
            s -= L[r, k] * y[k]
        y[r] = s * L[r, r]
    for r in range(m - 1, -1, -1):
        s = y[r]
        for k in range(r + 1, m):
            if first[k] <= r:
                s -= L[k, r] * y[k]
        y[r] = s * L[r, r]
    for r in range(m):
        x[perm[r]] = y[r]


@njit(cache=True, error_model="numpy")
def _newton(Q, c, Jz, cols, ncol, n, g, mu, wt, active, kappa, z, tol, phase1, perm, first):
    """Damped Newton on the kappa-scaled barrier objective from a feasible z (updated in place).

    phase1: stop as soon as the last coordinate (the slack s) is negative. perm, first: the
    Hessian's elimination order and envelope (``profile``).
    Returns (status, iterations).
    """
    m = z.shape[0]
    P = Jz.shape[0]
    w = np.zeros((P, 3))
    ww = np.zeros((P, 3))
    grad = np.empty(m)
    H = np.empty((m, m))
    L = np.empty((m, m))
    dz = np.empty(m)
    zt = np.empty(m)
    y = np.empty(m)
    D = np.empty((3, 3))
    JD = np.empty((m, 3))
    f = _objective(Q, c, Jz, cols, ncol, n, g, mu, wt, active, kappa, z, w, ww)
    quad = (f + _cone_terms(Jz, cols, ncol, n, g, mu, wt, active, z, w, ww)[1]) / kappa
    for it in range(MAX_NEWTON):
        _gradient_hessian(Q, c, Jz, cols, ncol, n, mu, wt, active, kappa, z, w, ww, grad, H, D,
                          JD)
        if not _cholesky(H, perm, first, L):
            for a in range(m):
                H[a, a] += 1e-12 * (1.0 + abs(H[a, a]))
            if not _cholesky(H, perm, first, L):
                return LINE_SEARCH_FAILED, it
        _cholesky_solve(L, perm, first, grad, dz, y)
        dec2 = 0.0
        for a in range(m):
            dz[a] = -dz[a]
            dec2 -= grad[a] * dz[a]
        if not phase1 and dec2 / 2.0 < tol:
            for a in range(m):
                zt[a] = z[a] + dz[a]
            ft = _objective(Q, c, Jz, cols, ncol, n, g, mu, wt, active, kappa, zt, w, ww)
            if ft < np.inf:
                z[:] = zt
            return CONVERGED, it
        # along the line: quad(z + t dz) = quad + t g1 + t^2 q2 / 2 (only the barrier varies)
        g1 = 0.0  # (Q z + c).dz = (z.Q dz) + c.dz, Q symmetric
        q2 = 0.0
        for a in range(m):
            s = 0.0
            for b in range(m):
                s += Q[a, b] * dz[b]
            g1 += z[a] * s + c[a] * dz[a]
            q2 += dz[a] * s
        t = min(1.0, 0.7 * _max_step(Jz, cols, ncol, n, mu, active, w, dz))
        accepted = False
        qt = quad
        for _ in range(MAX_LINE_SEARCH):
            for a in range(m):
                zt[a] = z[a] + t * dz[a]
            ok, logsum = _cone_terms(Jz, cols, ncol, n, g, mu, wt, active, zt, w, ww)
            qt = quad + t * g1 + 0.5 * t * t * q2
            ft = kappa * qt - logsum if ok else np.inf
            if ft < f - ARMIJO_ALPHA * t * dec2:
                accepted = True
                break
            t *= ARMIJO_BETA
        if not accepted:
            _cone_terms(Jz, cols, ncol, n, g, mu, wt, active, z, w, ww)
            return LINE_SEARCH_FAILED, it
        z[:] = zt
        f = ft
        quad = qt
        if phase1 and z[m - 1] < 0.0:
            return CONVERGED, it + 1
        if phase1 and dec2 / 2.0 < tol:
            return INFEASIBLE, it + 1
    return MAX_ITERATIONS, MAX_NEWTON


@njit(cache=True, error_model="numpy")
def _phase1_problem(Q, c, Jz, cols, ncol, n, g, active, perm, first):
    """The slack problem in (v, s): eq. (8)'s objective plus a weight times s, w_i + s n_i in
    the cones, started at v = 0 and s above every penetration (the weight is set per round).

    Once s < 0, v is strictly feasible and close to the central path of the real problem.
    """
    P, _, m = Jz.shape
    Ja = np.zeros((P, 3, m + 1))
    colsa = np.empty((P, cols.shape[1] + 1), dtype=np.int64)
    Qa = np.zeros((m + 1, m + 1))
    ca = np.zeros(m + 1)
    za = np.zeros(m + 1)
    smax = 0.0
    for i in range(P):
        for k in range(3):
            for a in range(m):
                Ja[i, k, a] = Jz[i, k, a]
            Ja[i, k, m] = n[i, k]
        colsa[i, :ncol[i]] = cols[i, :ncol[i]]
        colsa[i, ncol[i]] = m
        if active[i] and -g[i] > smax:
            smax = -g[i]
    for a in range(m):
        ca[a] = c[a]
        for b in range(m):
            Qa[a, b] = Q[a, b]
    za[m] = 2.0 * smax + 1e-3
    perma = np.empty(m + 1, dtype=np.int64)  # the slack couples to every pair: eliminated last
    firsta = np.zeros(m + 1, dtype=np.int64)
    perma[:m] = perm
    perma[m] = m
    firsta[:m] = first
    return Qa, ca, Ja, colsa, ncol + 1, za, perma, firsta


@njit(cache=True, error_model="numpy")
def _solve_one(Q, c, Jz, cols, ncol, n, g, mu, wt, active, kappa, tol, v, perm, first):
    """Phase 1 if v = 0 is infeasible, then Newton on eq. (8); v (m,) out. (status, iterations).

    A single call site of _newton serves both phases: it keeps the compiled code, and the
    first-call compile time, small.
    """
    m = v.shape[0]
    v[:] = 0.0
    feasible = True
    for i in range(g.shape[0]):
        if active[i] and g[i] <= 0.0:
            feasible = False
    if feasible:
        rounds = 0
        Qa, ca, Ja, colsa, ncola, za, perma, firsta = Q, c, Jz, cols, ncol, v, perm, first
    else:
        rounds = PHASE1_ROUNDS
        Qa, ca, Ja, colsa, ncola, za, perma, firsta = _phase1_problem(Q, c, Jz, cols, ncol, n,
                                                                      g, active, perm, first)
    weight = PHASE1_WEIGHT
    total = 0
    stage = 0
    while True:
        phase1 = stage < rounds
        if phase1:  # a larger weight on s while the optimum keeps s >= 0
            ca[m] = weight / kappa
            weight *= 10.0
            Qs, cs, Js, cl, nc, zs, ps, fs = Qa, ca, Ja, colsa, ncola, za, perma, firsta
        else:
            Qs, cs, Js, cl, nc, zs, ps, fs = Q, c, Jz, cols, ncol, v, perm, first
        status, it = _newton(Qs, cs, Js, cl, nc, n, g, mu, wt, active, kappa, zs, tol, phase1, ps,
                             fs)
        total += it
        if not phase1:
            return status, total
        if status == CONVERGED:
            v[:] = za[:m]
            stage = rounds
        elif status == INFEASIBLE and stage + 1 < rounds:
            stage += 1
        else:
            return INFEASIBLE, total


@njit(cache=True, error_model="numpy")
def solve_batch(Q, c, J, cols, ncol, perm, first, n, g, mu, wt, active, kappa, tol, V, LAM, H,
                STATUS, ITERS):
    """Solve B smoothed CQDC problems.

    Q (B, m, m), c (B, m), J (B, P, 3, m) with nonzero columns cols[i, :ncol[i]] (P, C) int,
    perm, first (m,) int the Hessian's profile (``profile``), n (B, P, 3), g = phi / h (B, P),
    mu (P,), wt (P,) barrier weights,
    active (B, P) bool. Outputs: V (B, m) the velocities, LAM (B, P, 3) the duals (impulses on
    body A, world frame; zero for inactive contacts), H (B, m, m) the Hessian of the unscaled
    objective at the solution (d residual / d v, for the implicit function theorem), STATUS (B,)
    and ITERS (B,) (Newton iterations, phase 1 included).
    """
    B, P = g.shape
    m = Q.shape[1]
    w = np.zeros((P, 3))
    ww = np.zeros((P, 3))
    grad = np.empty(m)
    none = np.zeros(P, dtype=np.bool_)
    D = np.empty((3, 3))
    JD = np.empty((m, 3))
    for bi in range(B):
        v = V[bi]
        status, it1 = _solve_one(Q[bi], c[bi], J[bi], cols, ncol, n[bi], g[bi], mu, wt,
                                 active[bi], kappa, tol, v, perm, first)
        ok, _ = _cone_terms(J[bi], cols, ncol, n[bi], g[bi], mu, wt, active[bi], v, w, ww)
        if not ok:  # no strictly feasible point found: no motion, no force
            status = INFEASIBLE
            v[:] = 0.0
            _cone_terms(J[bi], cols, ncol, n[bi], g[bi], mu, wt, none, v, w, ww)
        STATUS[bi] = status
        ITERS[bi] = it1
        act = active[bi] if ok else none
        _gradient_hessian(Q[bi], c[bi], J[bi], cols, ncol, n[bi], mu, wt, act, kappa, v, w, ww,
                          grad, H[bi], D, JD)
        for a in range(m):
            for b in range(m):
                H[bi, a, b] /= kappa
        _duals(act, wt, kappa, w, ww, LAM[bi])


@njit(cache=True, error_model="numpy")
def _duals(active, wt, kappa, w, ww, lam):
    """lambda_i = 2 wt_i W_i w_i / (kappa alpha_i) (P, 3) from _cone_terms' w, ww; 0 if
    inactive."""
    for i in range(w.shape[0]):
        if not active[i]:
            lam[i, :] = 0.0
            continue
        alpha = w[i, 0] * ww[i, 0] + w[i, 1] * ww[i, 1] + w[i, 2] * ww[i, 2]
        for k in range(3):
            lam[i, k] = 2.0 * wt[i] * ww[i, k] / (kappa * alpha)
