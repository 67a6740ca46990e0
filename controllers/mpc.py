"""Tactile-feedback MPC of eq. (6) as one OSQP problem, weights by Table III (Appendix F).

The force-motion model (eq. 5, :mod:`inhand.controllers.force_motion`) is linearised once per
tick (Jacobians and coupled stiffness at the measured state) and discretised on the grid
``t0 + k dt``, k = 0..N (N = T/dt = 10), in the state ``s = [q; q_d; lam]`` (lam: the normal
forces)::

    min  sum_k |s_k - r_k|^2_H + |u_{k-1}|^2_{W_u}                            (6)
    s.t. s_{k+1} = A s_k + B u_k + c,  q_lower <= q_d,k <= q_upper,  |u_k| <= du_max

``H`` collects the joint error ``W_q``, the fingertip pose error through the linearised forward
kinematics (``FK_i(q) - FK_i(q_ref) ~= J_i (q - q_ref)``, ``J_i`` the 6 x nq fingertip Jacobian)
and the normal-force error ``W_Lambda``. The QP's variables are the states s_1 .. s_N (the
control is eliminated, ``u_k = (q_d,k+1 - q_d,k) / dt``), so every matrix is block-sparse with
a pattern fixed at construction: each tick only the values of P and A and the vectors q, l, u
change (one numeric refactorisation, no new symbolic analysis), and the solver is warm started
with the previous solution shifted by one knot. The command is ``q_d(t0) + u*_0 dt = q_d,1``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp
from numba import njit

from inhand.controllers import force_motion
from inhand.core.scene_params import per_joint


@dataclass(frozen=True)
class MpcParams:
    """Tracker settings (docs/paper.md: paper and authors' code); all SI units."""

    horizon: float = 0.3  # T [s]
    dt: float = 0.03  # grid step [s]
    # the hand's PD, scalar or per joint: stiffness [N m/rad; N/m for a slide] and damping
    # [N m s/rad; N s/m]
    K_P: float | tuple[float, ...] = 4.0
    K_D: float | tuple[float, ...] = 1.0
    k_e: float = 200.0  # environment stiffness along the normal [N/m]
    # tangential contact stiffness (sticking friction) in the coupling through the object
    # [N/m]; 0 gives Table III's K_e = k_e n n^T, with which a free object held by fewer
    # than 7 frictionless point contacts has K_coup = 0 (no internal force exists): no
    # finger motion could change a force. k_t = k_e is the isotropic K_e = 200 I of docs/paper.md.
    k_t: float = 200.0
    force_threshold: float = 0.5  # Table III threshold on |lambda_ref| [N]
    Q_q: float = 1.0  # joint error weight (JSC)
    # JSC's joint weight along the joint motion that moves a force-tracked fingertip along its
    # normal alone (None: Q_q, Table III's W_q = Q_q I); see jsc_joint_weight
    Q_q_normal: float | None = None
    Q_f: float = 2.0  # normal force error weight
    Q_p: float = 50.0  # fingertip position weight
    Q_p_ori: float = 3.0  # fingertip orientation weight (w_ori)
    Q_u: float = 0.02  # control weight (u = dq_d/dt [rad/s])
    du_max: float = 2.0  # command-rate limit |dq_d/dt| [rad/s]
    eps: float = 1e-3  # OSQP absolute and relative tolerance (1e-4: ~30 iterations, up to 70)
    max_iter: int = 40  # caps the worst tick (deterministically); its iterate is still used
    osqp_scaling: int = 1  # Ruiz equilibration passes; each one costs on every matrix update
    osqp_rho: float = 0.1  # ADMM step size at setup (OSQP's default)
    # iterations between termination checks: a check costs most of an iteration, and a
    # warm-started tick converges in 15-40 (lower rho converges sooner but less accurately)
    osqp_check_every: int = 5

    @property
    def n_knots(self) -> int:
        return round(self.horizon / self.dt)


@dataclass
class Weights:
    """Per-tick weights of eq. (6) and the contact stiffness they imply (Table III).

    W_q (nq, nq); W_p (nc, 6, 6); W_f (nc, 3, 3); K_e (nc, 3, 3); active (nc,) bool;
    normals (nc, 3) unit normals (e_z where a contact has none; it then carries no weight).
    """

    W_q: np.ndarray
    W_p: np.ndarray
    W_f: np.ndarray
    K_e: np.ndarray
    active: np.ndarray
    normals: np.ndarray


@njit(cache=True)
def tangent_bases(normals: np.ndarray) -> np.ndarray:
    """Tangent bases T = [t1, t2] (nc, 3, 2) of unit normals (nc, 3), {n, t1, t2} orthonormal
    and right-handed (App. F.2): the QR decomposition of [n, a] (a the coordinate axis least
    aligned with n) by Gram-Schmidt, in closed form."""
    nc = normals.shape[0]
    T = np.zeros((nc, 3, 2))
    for i in range(nc):
        n = normals[i]
        t1 = np.zeros(3)
        t1[np.argmin(np.abs(n))] = 1.0
        t1 -= (t1 @ n) * n
        t1 /= np.sqrt(t1 @ t1)
        T[i, :, 0] = t1
        T[i, :, 1] = np.cross(n, t1)
    return T


# Table III: hybrid force-motion control, joint-space control, and joint-space motion alone
TRACKER_MODES = ("hfmc", "jsc", "joints")


def table3_weights(
    normals: np.ndarray, ref_force: np.ndarray, nq: int, params: MpcParams, mode: str = "hfmc"
) -> Weights:
    """Weights of Table III / eq. (22) for every contact.

    normals (nc, 3) contact normals; ref_force (nc,) reference force magnitudes [N]; mode
    "hfmc" (W_q = 0), "jsc" (W_q = I, W_p = 0: joint-space motion, normal forces tracked as in
    HFMC) or "joints" (W_q = I, no force terms: the fallback without a usable tactile reading).
    A contact whose reference is at least ``force_threshold`` gets W_Lambda = n n^T,
    K_e = k_e n n^T (+ k_t T T^T, see MpcParams.k_t) and, in HFMC, W_p = [T T^T, 0; 0, w_ori I];
    below it W_Lambda = 0, K_e = 0 and, in HFMC, W_p = I (position tracking only).
    """
    if mode not in TRACKER_MODES:
        raise ValueError(f"unknown tracker mode {mode!r}; valid: {', '.join(TRACKER_MODES)}")
    unit, has_normal = _unit_normals(np.ascontiguousarray(normals, dtype=float))
    nc = unit.shape[0]
    if mode == "joints":
        zero = np.zeros((nc, 3, 3))
        return Weights(params.Q_q * np.eye(nq), np.zeros((nc, 6, 6)), zero, zero.copy(),
                       np.zeros(nc, bool), unit)  # fmt: skip
    active = (np.asarray(ref_force, float) >= params.force_threshold) & has_normal
    W_p, W_f, K_e = _hfmc_weights(unit, active, params.Q_f, params.Q_p, params.Q_p_ori,
                                  params.k_e, params.k_t)  # fmt: skip
    if mode == "jsc":
        return Weights(params.Q_q * np.eye(nq), np.zeros((nc, 6, 6)), W_f, K_e, active, unit)
    return Weights(np.zeros((nq, nq)), W_p, W_f, K_e, active, unit)


@njit(cache=True)
def _unit_normals(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals (nc, 3), e_z where a contact has none (zero, tiny or not finite), and
    which contacts have one (nc,) bool."""
    nc = normals.shape[0]
    unit, has = np.zeros((nc, 3)), np.zeros(nc, np.bool_)
    for i in range(nc):
        norm = np.sqrt(normals[i] @ normals[i])
        has[i] = np.isfinite(norm) and norm > 1e-9
        if has[i]:
            unit[i] = normals[i] / norm
        else:
            unit[i, 2] = 1.0
    return unit, has


@njit(cache=True)
def _hfmc_weights(unit: np.ndarray, active: np.ndarray, Q_f: float, Q_p: float, Q_p_ori: float,
                  k_e: float, k_t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """W_p (nc, 6, 6), W_Lambda (nc, 3, 3), K_e (nc, 3, 3) of Table III (see table3_weights)."""
    nc = unit.shape[0]
    W_p, W_f, K_e = np.zeros((nc, 6, 6)), np.zeros((nc, 3, 3)), np.zeros((nc, 3, 3))
    T = tangent_bases(unit)
    for i in range(nc):
        nn = np.outer(unit[i], unit[i])
        TT = T[i] @ np.ascontiguousarray(T[i].T)
        if active[i]:
            W_f[i] = Q_f * nn
            K_e[i] = k_e * nn + k_t * TT
            W_p[i, :3, :3] = Q_p * TT
        else:
            W_p[i, :3, :3] = Q_p * np.eye(3)
        W_p[i, 3:, 3:] = Q_p_ori * np.eye(3)
    return W_p, W_f, K_e


# solved, solved inaccurate, iteration limit (an ADMM iterate within the bounds' tolerance)
_USABLE = (
    osqp.SolverStatus.OSQP_SOLVED,
    osqp.SolverStatus.OSQP_SOLVED_INACCURATE,
    osqp.SolverStatus.OSQP_MAX_ITER_REACHED,
)


class _Pattern:
    """A sparse matrix with a fixed pattern assembled from blocks; values refilled per tick."""

    def __init__(self, shape: tuple[int, int]) -> None:
        self.shape = shape
        self._rows: list[np.ndarray] = []
        self._cols: list[np.ndarray] = []
        self.size = 0

    def add(self, rows: np.ndarray, cols: np.ndarray) -> slice:
        """Reserve entries (rows[i], cols[i]); returns their slice in the value vector."""
        self._rows.append(np.asarray(rows, np.int64).ravel())
        self._cols.append(np.asarray(cols, np.int64).ravel())
        start = self.size
        self.size += self._rows[-1].size
        return slice(start, self.size)

    def build(self, values: np.ndarray) -> sp.csc_matrix:
        """The CSC matrix of a value vector; fixes the COO -> CSC order of :meth:`csc_values`."""
        rows, cols = np.concatenate(self._rows), np.concatenate(self._cols)
        order = sp.coo_matrix(
            (np.arange(1, self.size + 1, dtype=float), (rows, cols)), shape=self.shape
        ).tocsc()
        order.sort_indices()
        if order.nnz != self.size:
            raise ValueError("duplicate entries in a fixed sparsity pattern")
        self._perm = order.data.astype(np.int64) - 1
        self._csc = np.empty(self.size)
        return sp.csc_matrix((values[self._perm], order.indices, order.indptr), shape=self.shape)

    def csc_values(self, values: np.ndarray) -> np.ndarray:
        return np.take(values, self._perm, out=self._csc)


class TrackerMPC:
    """The QP of eq. (6) on OSQP with a fixed sparsity pattern (built once, updated in place).

    nq joints, nc contacts; q_lower, q_upper (nq,) joint limits for q_d; J_mask (nc, nq) the
    joints that can move each fingertip (kinematic tree; None: all). The state is
    ``s = [q; q_d; lam]`` with lam the nc normal forces (force_motion.continuous_dynamics).

    The control is eliminated: ``q_d,k+1 = q_d,k + dt u_k`` is exact, so the QP's variables are
    the states ``s_1 .. s_N`` alone and ``u_k = (q_d,k+1 - q_d,k) / dt`` (its cost is a banded
    difference penalty, its rate limit a row per joint and knot). This keeps the KKT system
    small: one tick factorises it once and needs ~20 ADMM iterations.
    """

    def __init__(
        self,
        nq: int,
        nc: int,
        q_lower: np.ndarray,
        q_upper: np.ndarray,
        params: MpcParams,
        J_mask: np.ndarray | None = None,
    ) -> None:
        self.nq, self.nc, self.p = nq, nc, params
        N = params.n_knots
        ns = 2 * nq + nc
        self.N, self.ns = N, ns
        self.q_lower = np.asarray(q_lower, float)
        self.q_upper = np.asarray(q_upper, float)
        J_mask = np.ones((nc, nq), bool) if J_mask is None else np.asarray(J_mask, bool)
        self.nz = N * ns
        eye = np.eye(nq, dtype=bool)
        # "other" states o = [q; lam] (rows of the dynamics); q_d is the decision per knot
        self._o = np.r_[0:nq, 2 * nq : ns]
        self._d = np.arange(nq, 2 * nq)
        no = nq + nc
        self._oo, self._od = np.ix_(self._o, self._o), np.ix_(self._o, self._d)

        # structural masks of the dynamics rows of knot k+1 (k = 0..N-1):
        #   q rows:   q_{k+1} - B_q/dt q_d,k+1 - A_qo o_k - (A_qd - B_q/dt) q_d,k = c_q
        #   lam rows: lam_{k+1} - B_lam/dt q_d,k+1 = lam_0 - B_lam/dt q_d,0 + (k+1) c_lam
        # The force rows of eq. (5) integrate the command alone (d lam = -F^T K_coup J u), so
        # their chain telescopes: each knot's force row stands alone, which halves its entries
        # and keeps the KKT factor from filling in across knots.
        Aqo = np.zeros((nq, no), bool)
        Aqo[:, :nq] = eye
        Aqo[:, nq:] = J_mask.T
        Bo = np.zeros((no, nq), bool)
        Bo[:nq] = eye
        Bo[nq:] = J_mask.any(axis=0)  # coupling: every contact sees every finger
        H_mask = np.zeros((ns, ns), bool)
        H_mask[:nq, :nq] = eye | np.einsum("iq,ir->qr", J_mask, J_mask)
        H_mask[2 * nq :, 2 * nq :] = np.eye(nc, dtype=bool)
        self._Aqo_idx, self._Bo_idx = np.nonzero(Aqo), np.nonzero(Bo)
        self._Bq_idx = np.nonzero(Bo[:nq])
        self._H_idx = np.nonzero(np.triu(H_mask))

        def cols(k: int, local: np.ndarray) -> np.ndarray:  # column of x_k (k = 1..N) entries
            return (k - 1) * ns + local

        # P: H per knot, plus the control cost 1/2 sum_k |q_d,k+1 - q_d,k|^2_{W_u} / dt^2
        self._P = _Pattern((self.nz, self.nz))
        hr, hc = self._H_idx
        knots = np.arange(1, N + 1)[:, None]
        self._P_H = self._P.add(cols(knots, hr), cols(knots, hc))  # all knots, one slice
        d_diag = np.concatenate([cols(k, self._d) for k in range(1, N + 1)])
        self._P_ud = self._P.add(d_diag, d_diag)
        d_lo = np.concatenate([cols(k, self._d) for k in range(1, N)])
        self._P_uo = self._P.add(d_lo, d_lo + ns)

        # A = [dynamics of o; q_d bounds; rate limits between knots]
        self.m_dyn, self.m_qd, self.m_rate = N * no, N * nq, (N - 1) * nq
        m = self.m_dyn + self.m_qd + self.m_rate
        self._A = _Pattern((m, self.nz))
        oi, oj = self._Aqo_idx
        bi, bj = self._Bo_idx
        qi, qj = self._Bq_idx
        k = np.arange(N)[:, None]  # the rows of knot k+1; each block type is one slice
        self._A_eye = self._A.add(k * no + np.arange(no), cols(k + 1, self._o))
        self._A_B1 = self._A.add(k * no + bi, cols(k + 1, self._d[bj]))
        self._A_A = self._A.add(k[1:] * no + oi, cols(k[1:], self._o[oj]))
        self._A_B0 = self._A.add(k[1:] * no + qi, cols(k[1:], self._d[qj]))
        self._A_bnd = self._A.add(self.m_dyn + np.arange(self.m_qd), d_diag)
        rate_rows = self.m_dyn + self.m_qd + np.arange(self.m_rate)
        self._A_r1 = self._A.add(rate_rows, d_lo + ns)
        self._A_r0 = self._A.add(rate_rows, d_lo)

        # values that never change, and placeholders for the one setup (P > 0, A full rank)
        w = params.Q_u / params.dt**2
        self._Pv = np.full(self._P.size, 1e-3)
        diag = np.nonzero(hr == hc)[0]
        self._Pv[self._P_H.start + (np.arange(N)[:, None] * hr.size + diag).ravel()] = 1.0
        self._Pv[self._P_ud] = np.concatenate([np.full((N - 1) * nq, 2 * w), np.full(nq, w)])
        self._Pv[self._P_uo] = -w
        self._Av = np.full(self._A.size, 1e-3)
        for sl in (self._A_eye, self._A_bnd, self._A_r1):
            self._Av[sl] = 1.0
        self._Av[self._A_r0] = -1.0
        self._w_u = w
        P0 = self._P.build(self._Pv)
        A0 = self._A.build(self._Av)
        self.l = np.zeros(m)
        self.u = np.zeros(m)
        rate = params.du_max * params.dt
        self.l[self.m_dyn + self.m_qd :] = -rate
        self.u[self.m_dyn + self.m_qd :] = rate
        self.l[self.m_dyn : self.m_dyn + self.m_qd] = np.tile(self.q_lower, N)
        self.u[self.m_dyn : self.m_dyn + self.m_qd] = np.tile(self.q_upper, N)
        self._q_lin = np.zeros(self.nz)
        # per-tick values as (knot, entry) views into the value vectors
        self._H_vals = self._Pv[self._P_H].reshape(N, hr.size)
        self._B1_vals = self._Av[self._A_B1].reshape(N, bi.size)
        self._A_vals = self._Av[self._A_A].reshape(N - 1, oi.size)
        self._B0_vals = self._Av[self._A_B0].reshape(N - 1, qi.size)
        self._rhs = self.l[: self.m_dyn].reshape(N, no)
        self._knot_count = np.arange(1, N)[:, None]

        def shifted(start: int, n: int, size: int) -> np.ndarray:  # block i <- block i + 1
            idx = start + np.arange(n * size)
            return np.concatenate([idx[size:], idx[-size:]])

        a, b = self.m_dyn, self.m_dyn + self.m_qd
        self._x_shift = shifted(0, N, ns)
        self._y_shift = np.concatenate([shifted(0, N, no), shifted(a, N, nq),
                                        shifted(b, N - 1, nq)])  # fmt: skip
        self.solver = osqp.OSQP()
        self.solver.setup(
            P0, self._q_lin, A0, self.l, self.u,
            verbose=False, rho=params.osqp_rho, eps_abs=params.eps, eps_rel=params.eps,
            max_iter=params.max_iter, polishing=False, warm_starting=True, adaptive_rho=True,
            adaptive_rho_interval=25, check_termination=params.osqp_check_every,
            scaling=params.osqp_scaling,
        )  # fmt: skip
        # per tick, the extension's solver object directly (osqp 1.x, pinned in pyproject.toml):
        # the wrapper's update() and solve() add ~50 us of bookkeeping (constant lookups, an
        # info namespace) to each tick
        self._osqp = self.solver._solver
        self._x: np.ndarray | None = None
        self._y: np.ndarray | None = None
        self.last_status = ""
        self.last_iterations = 0

    def reset(self) -> None:
        """Forget the warm start (e.g. after a hold)."""
        self._x = self._y = None

    def solve(
        self,
        s0: np.ndarray,
        A_d: np.ndarray,
        B_d: np.ndarray,
        c_d: np.ndarray,
        H: np.ndarray,
        r: np.ndarray,
    ) -> np.ndarray:
        """Solve the QP for one tick.

        s0 (ns,) initial state (q_d0 within the joint limits); A_d (ns, ns), B_d (ns, nq),
        c_d (ns,) discrete model ``s_{k+1} = A_d s_k + B_d u_k + c_d`` whose q_d rows are
        ``q_d + dt u``; H (ns, ns) symmetric state weight (zero outside the fixed pattern);
        r (N, ns) references of s_1 .. s_N. Returns u* (N, nq) [rad/s]; on solver failure the
        shifted warm start (or zeros), and ``last_status`` says why.
        """
        N, ns, nq, dt = self.N, self.ns, self.nq, self.p.dt
        o, d = self._o, self._d
        self._H_vals[:] = H[self._H_idx]
        Bo = B_d[o] / dt
        Aod = A_d[self._od] - Bo
        self._B1_vals[:] = -Bo[self._Bo_idx]
        Aoo = A_d[self._oo]
        self._A_vals[:] = -Aoo[:nq][self._Aqo_idx]
        self._B0_vals[:] = -Aod[:nq][self._Bq_idx]
        q_d0 = s0[d]
        self._q_lin[:] = -(r @ H).ravel()
        self._q_lin[d] -= self._w_u * q_d0  # u_0 = (q_d,1 - q_d0) / dt
        c_o = c_d[o]
        first = c_o + Aoo @ s0[o] + Aod @ q_d0
        self._rhs[0] = first
        self._rhs[1:, :nq] = c_o[:nq]
        self._rhs[1:, nq:] = first[nq:] + self._knot_count * c_o[nq:]  # telescoped forces
        self.u[: self.m_dyn] = self.l[: self.m_dyn]
        rate = self.p.du_max * dt
        first_qd = slice(self.m_dyn, self.m_dyn + nq)
        self.l[first_qd] = np.maximum(self.q_lower, q_d0 - rate)
        self.u[first_qd] = np.minimum(self.q_upper, q_d0 + rate)
        self._osqp.update_data_vec(q=self._q_lin, l=self.l, u=self.u)
        self._osqp.update_data_mat(P_x=self._P.csc_values(self._Pv), P_i=None,
                                   A_x=self._A.csc_values(self._Av), A_i=None)  # fmt: skip
        if self._x is not None:
            self._osqp.warm_start(self._x, self._y)
        self._osqp.solve()
        info, sol = self._osqp.info, self._osqp.solution
        self.last_status = info.status
        self.last_iterations = int(info.iter)
        x = sol.x
        if info.status_val in _USABLE and np.isfinite(x.sum()):
            self._x, self._y = self._shift(x, sol.y)
        else:
            x = self._x if self._x is not None else np.tile(s0, N)
            self.reset()
        q_d = x.reshape(N, ns)[:, d]
        u = np.empty((N, nq))
        u[0] = q_d[0] - q_d0
        np.subtract(q_d[1:], q_d[:-1], out=u[1:])
        return u / dt

    def _shift(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Warm start for the next tick: every per-knot block moved one knot earlier.

        Entries below 1e-14 of the largest are flushed to zero: the duals of inactive
        constraints decay geometrically and, warm started tick after tick, reach subnormal
        numbers, which slow every ADMM iteration down about twofold.
        """
        return _gather_flushed(x, self._x_shift), _gather_flushed(y, self._y_shift)


@njit(cache=True)
def _gather_flushed(v: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """``v[idx]`` with the entries below 1e-14 of its largest magnitude set to zero."""
    out = v[idx]
    tiny = 1e-14 * np.max(np.abs(out)) if out.size else 0.0
    for i in range(out.size):
        if abs(out[i]) < tiny:
            out[i] = 0.0
    return out


@njit(cache=True)
def force_basis(normals: np.ndarray) -> np.ndarray:
    """F = blkdiag(n_1, ..., n_nc) (3nc, nc): normal-force coordinates ``lam = F^T f``."""
    nc = normals.shape[0]
    F = np.zeros((3 * nc, nc))
    for i in range(nc):
        F[3 * i : 3 * i + 3, i] = normals[i]
    return F


def jsc_joint_weight(weights: Weights, J_c: np.ndarray, params: MpcParams) -> np.ndarray:
    """JSC's joint weight (nq, nq) at this tick: ``Q_q I`` with the weight along each
    force-tracked contact's normal-motion direction set to ``Q_q_normal``.

    The direction of contact i is ``b_i = J_i^+ n_i`` (J_c (nc, 3, nq) its contact Jacobian):
    the least joint motion that moves the contact point along its normal n_i and not
    sideways. With ``W_q = Q_q I`` the cheapest joint motion that builds a normal force is
    ``J_i^T n_i`` instead, which moves a nearly stretched finger's tip mostly sideways
    (``J J^T n`` is far from n where the finger is nearly singular along n): on a free object
    the fingertip drags it along. ``W_q = Q_q (I - P) + Q_q_normal P`` with P the orthogonal
    projector onto the span of the b_i (the b_i of different fingers act on different joints
    and are orthogonal already; a joint shared by several fingertips, such as a wrist's, is
    orthogonalised out), so W_q stays positive semidefinite. Returns ``weights.W_q`` itself
    when Q_q_normal is None or Q_q.
    """
    if params.Q_q_normal is None or params.Q_q_normal == params.Q_q:
        return weights.W_q
    return _jsc_joint_weight(np.ascontiguousarray(J_c, dtype=float), weights.normals,
                             weights.active, params.Q_q, params.Q_q_normal)  # fmt: skip


@njit(cache=True)
def _jsc_joint_weight(J_c: np.ndarray, normals: np.ndarray, active: np.ndarray, Q_q: float,
                      Q_q_normal: float) -> np.ndarray:
    nc, _, nq = J_c.shape
    W = Q_q * np.eye(nq)
    basis = np.zeros((nc, nq))      # the orthonormal directions so far (Gram-Schmidt)
    m = 0
    for i in range(nc):
        if not active[i]:
            continue
        b = np.linalg.pinv(J_c[i]) @ normals[i]
        scale = b @ b
        for j in range(m):   # fingers of their own: orthogonal but for rounding, left as they are
            c = basis[j] @ b
            if c * c > 1e-18 * scale:
                b = b - c * basis[j]
        bb = b @ b
        if np.isfinite(bb) and bb > 1e-12 * scale:
            basis[m] = b / np.sqrt(bb)
            W += (Q_q_normal - Q_q) * np.outer(b, b) / bb
            m += 1
    return W


def state_weight(weights: Weights, J_tip: np.ndarray) -> np.ndarray:
    """State weight H of eq. (6) for ``s = [q; q_d; lam]``.

    ``W_q + sum_i J_i^T W_p,i J_i`` on q (linearised fingertip pose error) and
    ``F^T blkdiag(W_Lambda) F`` on the normal forces. J_tip (nc, 6, nq) fingertip Jacobians
    (linear; angular) in the hand frame. Returns (ns, ns), ns = 2 nq + nc.
    """
    return _state_weight(weights.W_q, weights.W_p, weights.W_f, weights.normals, J_tip)


@njit(cache=True)
def _state_weight(W_q: np.ndarray, W_p: np.ndarray, W_f: np.ndarray, normals: np.ndarray,
                  J_tip: np.ndarray) -> np.ndarray:
    nc, _, nq = J_tip.shape
    H = np.zeros((2 * nq + nc, 2 * nq + nc))
    H[:nq, :nq] = W_q
    for i in range(nc):
        J = np.ascontiguousarray(J_tip[i])
        H[:nq, :nq] += np.ascontiguousarray(J.T) @ (W_p[i] @ J)
        H[2 * nq + i, 2 * nq + i] = normals[i] @ (W_f[i] @ normals[i])
    return H


def linear_model(
    J_c: np.ndarray,
    f: np.ndarray,
    weights: Weights,
    params: MpcParams,
    G: np.ndarray,
    motion_basis: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Discrete force-motion model of one tick (eqs. 5, 15-21) in normal-force coordinates.

    J_c (nc, 3, nq) contact point Jacobians; f (nc, 3) measured forces (docs/conventions.md);
    G (6, 3nc) grasp matrix; motion_basis (6, m) object twists its joint allows (None: free).
    Returns A_d (ns, ns), B_d (ns, nq), c_d (ns,).
    """
    nq = J_c.shape[2]
    return _linear_model(np.ascontiguousarray(J_c, dtype=float),
                         np.ascontiguousarray(f, dtype=float).reshape(-1), weights.K_e,
                         weights.normals, per_joint(params.K_P, nq, "tracker.K_P"),
                         per_joint(params.K_D, nq, "tracker.K_D"),
                         force_motion.free_rows(G, motion_basis), params.dt)  # fmt: skip


@njit(cache=True)
def _linear_model(J_c: np.ndarray, f: np.ndarray, K_e: np.ndarray, normals: np.ndarray,
                  K_P: np.ndarray, K_D: np.ndarray, G_S: np.ndarray,
                  dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    nc, _, nq = J_c.shape
    Kbar = force_motion.stacked_stiffness(J_c, K_P, K_e)
    K_coup = force_motion.coupled_stiffness_free_rows(Kbar, G_S)
    A, B, c = force_motion.continuous_dynamics(np.ascontiguousarray(J_c.reshape(3 * nc, nq)),
                                               K_P, K_D, K_coup, force_basis(normals), f)
    return force_motion.discretize(A, B, c, dt)
