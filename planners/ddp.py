"""Box-DDP: control-limited differential dynamic programming (Tassa, Mansard, Todorov 2014).

The solver is separate from the problem, in the style of Crocoddyl:

- a *dynamics* object (the :class:`Dynamics` protocol, which ``CqdcModel`` satisfies) steps the
  system, batched, and linearises it in the tangent space of its configuration manifold
  (``integrate`` / ``difference``);
- a *cost model* (the :class:`CostModel` protocol; ``inhand.planners.costs.CostSum`` is one, a sum
  of named terms) evaluates the running costs of knots 0..N-1 and the terminal cost of knot N,
  vectorised over knots and over any leading batch axes, and its derivatives in the tangent space;
- a :class:`ShootingProblem` ties them to an initial state and control bounds;
- :class:`BoxDDP` solves it: backward pass with a projected-Newton box QP on the controls and
  feedback gains on the free set only, forward pass with clamping and a line search whose
  rollouts (all step lengths at once) run through ``step_batch``, a regularisation schedule,
  stopping rules, a deadline and callbacks for logging.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numba import njit

# ---------------------------------------------------------------------------------------------
# Protocols


class Dynamics(Protocol):
    """What the solver needs from a model (``inhand.planners.cqdc.CqdcModel`` is one)."""

    nq: int
    nv: int
    nu: int

    def make_data(self) -> Any: ...

    def step_batch(self, data: Any, X: np.ndarray, U: np.ndarray) -> Any:
        """X (B, nq), U (B, nu) -> a result with ``x_next`` (B, nq) (and model extras)."""

    def derivatives(self, data: Any, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A (nv, nv), B (nv, nu): d(x_next) w.r.t. tangent perturbations of x and u.

        A model may also offer ``derivatives_batch(data, X (B, nq), U (B, nu))`` -> (A (B, nv, nv),
        B (B, nv, nu)); the solver then linearises all knots in one call.
        """

    def integrate(self, x: np.ndarray, dx: np.ndarray) -> np.ndarray: ...

    def difference(self, x0: np.ndarray, x1: np.ndarray) -> np.ndarray: ...


@dataclass
class CostDerivatives:
    """Cost derivatives at every knot, in the tangent space: running knots 0..N-1, terminal N.

    lx (N+1, nv), lxx (N+1, nv, nv), lu (N, nu), luu (N, nu, nu), lux (N, nu, nv).
    """

    lx: np.ndarray
    lxx: np.ndarray
    lu: np.ndarray
    luu: np.ndarray
    lux: np.ndarray


class CostModel(Protocol):
    """Running (knots 0..N-1) and terminal (knot N) costs of one horizon."""

    def calc(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """X (..., N+1, nq), U (..., N, nu) -> cost of every knot (..., N+1)."""

    def calc_diff(self, X: np.ndarray, U: np.ndarray) -> CostDerivatives:
        """X (N+1, nq), U (N, nu) -> derivatives (Gauss-Newton Hessians) at every knot."""


# ---------------------------------------------------------------------------------------------
# A Euclidean reference dynamics (the protocol's simplest implementation)


@dataclass
class LinearStep:
    x_next: np.ndarray


class LinearDynamics:
    """x+ = A x + B u + c on R^n: the :class:`Dynamics` protocol on a vector space.

    A (n, n), B (n, m), c (n,). Used by the tests (LQ problems) and as a template for models.
    """

    def __init__(self, A: np.ndarray, B: np.ndarray, c: np.ndarray | None = None) -> None:
        self.A = np.asarray(A, float)
        self.B = np.asarray(B, float)
        self.c = np.zeros(len(self.A)) if c is None else np.asarray(c, float)
        self.nq = self.nv = self.A.shape[0]
        self.nu = self.B.shape[1]

    def make_data(self) -> None:
        return None

    def step_batch(self, data: None, X: np.ndarray, U: np.ndarray) -> LinearStep:
        return LinearStep(X @ self.A.T + U @ self.B.T + self.c)

    def derivatives(self, data: None, x: np.ndarray,
                    u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.A, self.B

    def integrate(self, x: np.ndarray, dx: np.ndarray) -> np.ndarray:
        return x + dx

    def difference(self, x0: np.ndarray, x1: np.ndarray) -> np.ndarray:
        return x1 - x0


# ---------------------------------------------------------------------------------------------
# Problem


@dataclass
class Rollout:
    """A trajectory and what the dynamics said along it.

    X (N+1, nq), U (N, nu), knot_costs (N+1,), cost = knot_costs.sum(); ``steps[t]`` is the
    model's batch result of step t and ``index`` the row of this trajectory in it.
    """

    X: np.ndarray
    U: np.ndarray
    knot_costs: np.ndarray
    steps: list[Any]
    index: int = 0

    @property
    def cost(self) -> float:
        return float(self.knot_costs.sum())

    def field(self, name: str) -> np.ndarray:
        """A per-step field of the model's results along this trajectory, shape (N, ...)."""
        return np.stack([np.asarray(getattr(s, name))[self.index] for s in self.steps])


class ShootingProblem:
    """min sum_t l(x_t, u_t) + l_f(x_N) s.t. x_0 = x0, x_t+1 = f(x_t, u_t), lower <= u_t <= upper.

    x0 (nq,); u_lower, u_upper (nu,) or (N, nu).
    """

    def __init__(self, x0: np.ndarray, dynamics: Dynamics, costs: CostModel, horizon: int,
                 u_lower: np.ndarray, u_upper: np.ndarray, data: Any = None,
                 difference: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None) -> None:
        """difference(x0 (nq,), X1 (B, nq)) -> (B, nv): a vectorised ``dynamics.difference`` for
        the line-search feedback (optional; default: one ``dynamics.difference`` per row)."""
        self.x0 = np.array(x0, float)
        self.dynamics = dynamics
        self.costs = costs
        self.N = int(horizon)
        self.nu = dynamics.nu
        self.u_lower = np.broadcast_to(np.asarray(u_lower, float), (self.N, self.nu))
        self.u_upper = np.broadcast_to(np.asarray(u_upper, float), (self.N, self.nu))
        if np.any(self.u_lower > self.u_upper):
            raise ValueError("control bounds: lower > upper")
        self.data = dynamics.make_data() if data is None else data
        self.difference = difference or (
            lambda x0, X1: np.stack([dynamics.difference(x0, x1) for x1 in X1]))

    def clip(self, U: np.ndarray) -> np.ndarray:
        return np.clip(U, self.u_lower, self.u_upper)

    def rollout(self, U: np.ndarray) -> Rollout:
        """Open-loop rollout of U (N, nu) (clipped to the bounds) from x0."""
        ro = self.rollout_feedback(None, self.clip(np.asarray(U, float))[None], None, None)
        assert ro is not None
        return _pick(ro, 0)

    def rollout_feedback(self, nominal: Rollout | None, U: np.ndarray,
                         K: np.ndarray | None,
                         deadline: float | None = None) -> BatchRollout | None:
        """B closed-loop rollouts at once, through ``step_batch``.

        u_t^b = clip(U[b, t] + K_t (x_t^b (-) nominal.X_t)); U (B, N, nu), K (N, nu, nv) or None
        (open loop). Returns None if the deadline (time.perf_counter() seconds) passes.
        """
        dyn = self.dynamics
        nb = U.shape[0]
        X = np.empty((nb, self.N + 1, dyn.nq))
        Uc = np.empty((nb, self.N, self.nu))
        X[:, 0] = self.x0
        steps = []
        for t in range(self.N):
            u = U[:, t]
            if K is not None and nominal is not None:
                u = u + self.difference(nominal.X[t], X[:, t]) @ K[t].T
            Uc[:, t] = np.clip(u, self.u_lower[t], self.u_upper[t])
            res = dyn.step_batch(self.data, X[:, t], Uc[:, t])
            X[:, t + 1] = res.x_next
            steps.append(res)
            if deadline is not None and time.perf_counter() > deadline:
                return None
        return BatchRollout(X, Uc, self.costs.calc(X, Uc), steps)

    def linearize(self, ro: Rollout) -> tuple[np.ndarray, np.ndarray, CostDerivatives]:
        """fx (N, nv, nv), fu (N, nv, nu) and the cost derivatives along a rollout."""
        dyn = self.dynamics
        batch = getattr(dyn, "derivatives_batch", None)
        if batch is not None:
            fx, fu = batch(self.data, ro.X[:-1], ro.U)
        else:
            fx = np.empty((self.N, dyn.nv, dyn.nv))
            fu = np.empty((self.N, dyn.nv, self.nu))
            for t in range(self.N):
                fx[t], fu[t] = dyn.derivatives(self.data, ro.X[t], ro.U[t])
        return fx, fu, self.costs.calc_diff(ro.X, ro.U)


@dataclass
class BatchRollout:
    X: np.ndarray           # (B, N+1, nq)
    U: np.ndarray           # (B, N, nu)
    knot_costs: np.ndarray  # (B, N+1)
    steps: list[Any]


def _pick(batch: BatchRollout, b: int) -> Rollout:
    return Rollout(batch.X[b], batch.U[b], batch.knot_costs[b], batch.steps, b)


# ---------------------------------------------------------------------------------------------
# Box QP


@dataclass
class BoxQPResult:
    x: np.ndarray        # (n,) minimiser
    free: np.ndarray     # (n,) bool: not clamped at a bound
    inv_free: np.ndarray  # (n, n): inverse of H on the free set, zero rows/columns elsewhere
    ok: bool             # False: H not positive definite on the free set


def box_qp(H: np.ndarray, g: np.ndarray, lower: np.ndarray, upper: np.ndarray,
           x0: np.ndarray | None = None, max_iter: int = 100) -> BoxQPResult:
    """min_x 0.5 x'Hx + g'x  s.t. lower <= x <= upper, by projected Newton (Tassa et al. 2014).

    H (n, n) symmetric, g, lower, upper, x0 (n,). Newton steps on the free set (variables not
    clamped at a bound with the gradient pushing outward), projected Armijo line search.
    Compiled (numba): the backward pass calls it once per knot.
    """
    n = len(g)
    x0 = np.zeros(n) if x0 is None else np.asarray(x0, float)
    x, free, inv, ok = _box_qp(np.ascontiguousarray(H, float), np.asarray(g, float),
                               np.asarray(lower, float), np.asarray(upper, float), x0, max_iter)
    return BoxQPResult(x, free, inv, ok)


# projected-Newton settings (Tassa et al. 2014)
_QP_MIN_GRAD = 1e-10
_QP_MIN_REL_IMPROVE = 1e-12
_QP_ARMIJO = 0.1
_QP_STEP_DEC = 0.6
_QP_MIN_STEP = 1e-20


@njit(cache=True)
def _inverse_on(H, free, out):
    """out = inverse of H[free][:, free] scattered into (n, n) (zeros elsewhere); False if the
    block is not positive definite (own Cholesky: no exceptions in compiled code)."""
    idx = np.nonzero(free)[0]
    m = idx.shape[0]
    L = np.zeros((m, m))
    for i in range(m):
        for j in range(i + 1):
            s = H[idx[i], idx[j]]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if s <= 0.0:
                    return False
                L[i, i] = np.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    Li = np.zeros((m, m))   # L^-1 by forward substitution
    for c in range(m):
        Li[c, c] = 1.0 / L[c, c]
        for i in range(c + 1, m):
            s = 0.0
            for k in range(c, i):
                s -= L[i, k] * Li[k, c]
            Li[i, c] = s / L[i, i]
    inv = Li.T @ Li
    out[:, :] = 0.0
    for i in range(m):
        for j in range(m):
            out[idx[i], idx[j]] = inv[i, j]
    return True


@njit(cache=True)
def _box_qp(H, g, lower, upper, x0, max_iter):
    n = g.shape[0]
    x = np.minimum(np.maximum(x0, lower), upper)
    value = x @ g + 0.5 * x @ (H @ x)
    inv = np.zeros((n, n))
    free = np.ones(n, np.bool_)
    old_clamped = np.zeros(n, np.bool_)
    have_inv = False
    for _ in range(max_iter):
        grad = g + H @ x
        clamped = ((x <= lower) & (grad > 0)) | ((x >= upper) & (grad < 0))
        free = ~clamped
        if not free.any():
            return x, free, np.zeros((n, n)), True
        if not have_inv or (clamped != old_clamped).any():
            if not _inverse_on(H, free, inv):
                return x, free, inv, False
            have_inv = True
        old_clamped = clamped
        if np.sqrt(np.sum(grad[free] ** 2)) < _QP_MIN_GRAD:
            break
        # Newton step on the free set, holding the clamped variables
        grad_clamped = g + H @ np.where(clamped, x, 0.0)
        search = np.where(free, -(inv @ grad_clamped) - x, 0.0)
        sdotg = search @ grad
        if sdotg >= 0:  # no descent left (round-off)
            break
        step = 1.0
        xc = np.minimum(np.maximum(x + search, lower), upper)
        vc = xc @ g + 0.5 * xc @ (H @ xc)
        while (vc - value) / (step * sdotg) < _QP_ARMIJO and step >= _QP_MIN_STEP:
            step *= _QP_STEP_DEC
            xc = np.minimum(np.maximum(x + step * search, lower), upper)
            vc = xc @ g + 0.5 * xc @ (H @ xc)
        if step < _QP_MIN_STEP:
            break
        improve = value - vc
        x, value = xc, vc
        if improve < _QP_MIN_REL_IMPROVE * abs(value):
            break
    grad = g + H @ x
    clamped = ((x <= lower) & (grad > 0)) | ((x >= upper) & (grad < 0))
    if (clamped != ~free).any():
        free = ~clamped
        if not free.any():
            return x, free, np.zeros((n, n)), True
        if not _inverse_on(H, free, inv):
            return x, free, inv, False
    return x, free, inv, True


@njit(cache=True)
def _backward(lx, lxx, lu, luu, lux, fx, fu, U, u_lower, u_upper, k_prev, reg):
    """Riccati-like sweep with a box QP per knot (Tassa et al. 2014).

    Returns k (N, nu), K (N, nu, nv), dV1, dV2 (expected change: alpha dV1 + alpha^2 dV2),
    the number of free controls, ok (False: Quu + reg I not PD on a free set).
    """
    N, nu = U.shape
    nv = fx.shape[1]
    k = np.zeros((N, nu))
    K = np.zeros((N, nu, nv))
    Vx = lx[N].copy()
    Vxx = lxx[N].copy()
    dV1 = 0.0
    dV2 = 0.0
    nfree = 0
    eye = np.eye(nu)
    for t in range(N - 1, -1, -1):
        A = np.ascontiguousarray(fx[t])
        B = np.ascontiguousarray(fu[t])
        Qx = lx[t] + A.T @ Vx
        Qu = lu[t] + B.T @ Vx
        VxxA = Vxx @ A
        Qxx = lxx[t] + A.T @ VxxA
        Qux = lux[t] + B.T @ VxxA
        Quu = luu[t] + B.T @ Vxx @ B
        Quu = 0.5 * (Quu + Quu.T)
        x, free, inv, ok = _box_qp(Quu + reg * eye, Qu, u_lower[t] - U[t], u_upper[t] - U[t],
                                   k_prev[t], 100)
        if not ok:
            return k, K, 0.0, 0.0, 0, False
        k[t] = x
        nfree += free.sum()
        Kt = -(inv @ Qux)        # zero rows on the clamped controls: gains on the free set only
        K[t] = Kt
        dV1 += x @ Qu
        dV2 += 0.5 * x @ (Quu @ x)
        # value function update, as Crocoddyl does: exact when no control is clamped; Tassa's
        # full form adds (Qux_c - Quu_cf Quu_ff^-1 Qux_f)' k_c to Vx for the clamped controls
        # (the same at convergence, k -> 0), and measured higher costs after 2 iterations on
        # the rotate-sphere ticks (bench planner).
        Vx = Qx + Kt.T @ Qu
        Vxx = Qxx + Qux.T @ Kt
        Vxx = 0.5 * (Vxx + Vxx.T)
    return k, K, dV1, dV2, nfree, True


# ---------------------------------------------------------------------------------------------
# Solver


@dataclass
class IterationInfo:
    """What a callback sees after each iteration."""

    iteration: int
    cost: float
    accepted: bool
    alpha: float          # accepted step length (0 when rejected)
    reg: float            # regularisation used in the backward pass
    expected: float       # expected cost change of a full step (dV1 + dV2 <= 0)
    free: int             # number of free controls summed over the horizon


@dataclass
class SolveResult:
    rollout: Rollout      # the best trajectory found (accepted iterations only)
    iterations: int       # DDP iterations run (backward + forward pass)
    stop: str             # "converged", "max_iter", "deadline", "reg_max"
    K: np.ndarray | None  # (N, nu, nv) feedback gains of the last backward pass
    history: list[IterationInfo] = field(default_factory=list)

    @property
    def cost(self) -> float:
        return self.rollout.cost


# Line-search rules (BoxDDP keyword arguments; the scene's ``line_search``, named in
# inhand.core.scene_params.LINE_SEARCHES): this solver's, and
# Crocoddyl's SolverDDP (which its Box-DDP inherits; the paper's solver): ten halvings from 1,
# the first that passes the ratio test or none, the regularisation lowered after a full step
# and raised after a step of at most 0.01 or none
LINE_SEARCHES: dict[str, dict[str, Any]] = {
    "inhand": {},
    "crocoddyl": {"alphas": tuple(0.5 ** np.arange(10)), "fallback": False,
                  "reg_decrease_at": 1.0, "reg_increase_at": 0.01},
}


class BoxDDP:
    """Control-limited DDP on a :class:`ShootingProblem`.

    alphas: line-search step lengths, all rolled out in one batch; accept the longest whose
    actual/expected reduction ratio >= th_accept, else (``fallback``) the cheapest that lowers
    the cost, else none. Regularisation: Quu + reg I, multiplied by reg_factor when no step
    passed the ratio test or the accepted one is at most ``reg_increase_at`` long, divided when
    it is at least ``reg_decrease_at``, within [reg_min, reg_max]. Stops on max_iter, expected
    reduction < tol, reg > reg_max, deadline. :data:`LINE_SEARCHES` ``["crocoddyl"]``:
    Crocoddyl's rules.
    """

    def __init__(self, problem: ShootingProblem, *,
                 alphas: Sequence[float] = (1.0, 0.5, 0.25, 0.125, 0.0625),
                 th_accept: float = 0.1, reg_init: float = 1e-6, reg_min: float = 1e-9,
                 reg_max: float = 1e9, reg_factor: float = 10.0, tol: float = 1e-9,
                 fallback: bool = True, reg_decrease_at: float = 0.5,
                 reg_increase_at: float = 0.0) -> None:
        self.problem = problem
        self.alphas = np.asarray(alphas, float)
        self.th_accept = th_accept
        self.fallback = fallback
        self.reg_decrease_at, self.reg_increase_at = reg_decrease_at, reg_increase_at
        self.reg = reg_init
        self.reg_min, self.reg_max, self.reg_factor = reg_min, reg_max, reg_factor
        self.tol = tol

    def solve(self, init: Rollout | np.ndarray, max_iter: int = 2, deadline: float | None = None,
              callbacks: Sequence[Callable[[IterationInfo], None]] = ()) -> SolveResult:
        """Improve an initial guess (a Rollout from x0, or controls U (N, nu) to roll out).

        deadline: time.perf_counter() seconds; checked between iterations, before the line search
        and between knots of the line-search rollouts: the best plan so far is returned.
        """
        pb = self.problem
        ro = init if isinstance(init, Rollout) else pb.rollout(init)
        history: list[IterationInfo] = []
        stop = "max_iter"
        K = None
        k_prev = np.zeros((pb.N, pb.nu))
        it = 0
        while it < max_iter:
            if deadline is not None and time.perf_counter() > deadline:
                stop = "deadline"
                break
            fx, fu, cd = pb.linearize(ro)
            bw = self._backward(ro, fx, fu, cd, k_prev)
            while bw is None:  # Quu not positive definite on the free set
                self._increase_reg()
                if self.reg > self.reg_max:
                    break
                bw = self._backward(ro, fx, fu, cd, k_prev)
            if bw is None:
                stop = "reg_max"
                break
            k, K, dV1, dV2, nfree = bw
            k_prev = k
            it += 1
            if -(dV1 + dV2) < self.tol:
                history.append(IterationInfo(it, ro.cost, False, 0.0, self.reg, dV1 + dV2, nfree))
                _call(callbacks, history[-1])
                stop = "converged"
                break
            if deadline is not None and time.perf_counter() > deadline:
                stop = "deadline"
                break
            a = self.alphas[:, None, None]
            trials = pb.rollout_feedback(ro, ro.U[None] + a * k[None], K, deadline)
            if trials is None:
                stop = "deadline"
                break
            costs = trials.knot_costs.sum(axis=1)
            costs = np.where(np.isfinite(costs), costs, np.inf)   # a failed model step: reject
            expected = -(self.alphas * dV1 + self.alphas**2 * dV2)  # > 0
            ratio = (ro.cost - costs) / np.maximum(expected, 1e-300)
            good = np.flatnonzero((ratio >= self.th_accept) & (costs < ro.cost))
            if good.size:
                b = int(good[0])
            else:
                b = int(np.argmin(costs))
                if not (self.fallback and costs[b] < ro.cost):
                    b = -1
            accepted = b >= 0
            reg_used = self.reg
            if accepted:
                ro = _pick(trials, b)
            if good.size and self.alphas[b] >= self.reg_decrease_at:
                self.reg = max(self.reg / self.reg_factor, self.reg_min)
            elif not good.size or self.alphas[b] <= self.reg_increase_at:
                self._increase_reg()
            history.append(IterationInfo(it, ro.cost, accepted,
                                         float(self.alphas[b]) if accepted else 0.0,
                                         reg_used, dV1 + dV2, nfree))
            _call(callbacks, history[-1])
            if self.reg > self.reg_max:
                stop = "reg_max"
                break
        return SolveResult(ro, it, stop, K, history)

    def _increase_reg(self) -> None:
        self.reg = max(self.reg * self.reg_factor, self.reg_min, 1e-9)

    def _backward(self, ro: Rollout, fx: np.ndarray, fu: np.ndarray, cd: CostDerivatives,
                  k_prev: np.ndarray):
        """(k, K, dV1, dV2, n_free), or None if Quu is not PD on a free set."""
        pb = self.problem
        k, K, dV1, dV2, nfree, ok = _backward(
            cd.lx, cd.lxx, cd.lu, cd.luu, cd.lux, np.ascontiguousarray(fx),
            np.ascontiguousarray(fu), ro.U, np.ascontiguousarray(pb.u_lower),
            np.ascontiguousarray(pb.u_upper), k_prev, float(self.reg))
        return (k, K, dV1, dV2, int(nfree)) if ok else None


def _call(callbacks: Sequence[Callable[[IterationInfo], None]], info: IterationInfo) -> None:
    for cb in callbacks:
        cb(info)
