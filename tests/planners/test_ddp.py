"""Box-DDP against closed-form LQ solutions, a QP of the whole problem, and its own invariants."""

from __future__ import annotations

import itertools
import time

import numpy as np
import osqp
import pytest
from scipy import sparse

from inhand.core import so3
from inhand.core.scene_params import LINE_SEARCHES as SCENE_LINE_SEARCHES
from inhand.planners.costs import (
    ControlRegulation,
    CostSum,
    FingerRegulation,
    ObjectRegulation,
    StateLayout,
)
from inhand.planners.ddp import LINE_SEARCHES, BoxDDP, LinearDynamics, ShootingProblem, box_qp

N = 10


def _lq(seed: int = 0, n: int = 4, m: int = 2):
    rng = np.random.default_rng(seed)
    A = np.eye(n) + 0.1 * rng.standard_normal((n, n))
    B = 0.2 * rng.standard_normal((n, m))
    c = 0.01 * rng.standard_normal(n)
    dyn = LinearDynamics(A, B, c)
    layout = StateLayout("fixed", 0, 0, n)
    ref = rng.standard_normal((N + 1, n))
    wx = rng.uniform(0.5, 2.0, (N + 1, n))
    wx[N] *= 10
    wu = rng.uniform(0.1, 1.0, (N, m))
    costs = CostSum(n, m, N, [FingerRegulation(layout, ref, wx, N),
                              ControlRegulation(wu, N, m)])
    x0 = rng.standard_normal(n)
    return dyn, costs, x0, ref, wx, wu


def _riccati(dyn, x0, ref, wx, wu):
    """Textbook affine LQR: 1/2 (x-r)'Q(x-r) + 1/2 u'Ru, x+ = Ax + Bu + c."""
    A, B, c = dyn.A, dyn.B, dyn.c
    P = np.diag(wx[N])
    p = -P @ ref[N]
    gains = []
    for t in range(N - 1, -1, -1):
        Q, R = np.diag(wx[t]), np.diag(wu[t])
        Pc = P @ c + p
        Quu = R + B.T @ P @ B
        Qux = B.T @ P @ A
        qu = B.T @ Pc
        K = -np.linalg.solve(Quu, Qux)
        k = -np.linalg.solve(Quu, qu)
        qx = A.T @ Pc - Q @ ref[t]
        P = Q + A.T @ P @ A + Qux.T @ K
        p = qx + Qux.T @ k
        gains.append((K, k))
    gains.reverse()
    x, U = x0.copy(), []
    for K, k in gains:
        u = K @ x + k
        U.append(u)
        x = A @ x + B @ u + c
    return np.array(U)


def _condensed(dyn, costs, x0):
    """The whole problem as 1/2 U'HU + g'U (U stacked), by exact quadratic expansion."""
    m = dyn.nu
    n_u = N * m

    def total(U):
        ro = ShootingProblem(x0, dyn, costs, N, -np.inf, np.inf).rollout(U.reshape(N, m))
        return ro.cost

    # cost is exactly quadratic in U: recover H and g by differences at unit vectors
    f0 = total(np.zeros(n_u))
    E = np.eye(n_u)
    fe = np.array([total(E[i]) for i in range(n_u)])
    H = np.empty((n_u, n_u))
    for i in range(n_u):
        for j in range(i, n_u):
            H[i, j] = H[j, i] = total(E[i] + E[j]) - fe[i] - fe[j] + f0
    g = fe - f0 - 0.5 * np.diag(H)
    return H, g


def test_lq_equals_riccati():
    dyn, costs, x0, ref, wx, wu = _lq()
    pb = ShootingProblem(x0, dyn, costs, N, -np.inf, np.inf)
    res = BoxDDP(pb, reg_init=0.0, reg_min=0.0).solve(np.zeros((N, dyn.nu)), max_iter=5)
    U_ric = _riccati(dyn, x0, ref, wx, wu)
    np.testing.assert_allclose(res.rollout.U, U_ric, atol=1e-8)
    assert res.stop == "converged"
    assert res.iterations <= 2  # one Newton step is exact on an LQ problem


def test_lq_with_active_bounds_equals_qp():
    dyn, costs, x0, *_ = _lq(seed=3)
    free = ShootingProblem(x0, dyn, costs, N, -np.inf, np.inf)
    U_free = BoxDDP(free).solve(np.zeros((N, dyn.nu)), max_iter=5).rollout.U
    bound = 0.5 * np.abs(U_free).max()
    pb = ShootingProblem(x0, dyn, costs, N, -bound, bound)
    res = BoxDDP(pb).solve(np.zeros((N, dyn.nu)), max_iter=100)

    H, g = _condensed(dyn, costs, x0)
    solver = osqp.OSQP()
    solver.setup(sparse.csc_matrix(np.triu(H)), g, sparse.eye(len(g), format="csc"),
                 np.full(len(g), -bound), np.full(len(g), bound), eps_abs=1e-10, eps_rel=1e-10,
                 polishing=True, verbose=False, max_iter=100000)
    U_qp = solver.solve(raise_error=True).x.reshape(N, dyn.nu)
    active = np.isclose(np.abs(U_qp), bound, atol=1e-7)
    assert active.sum() >= 2, "the test needs active bounds"
    np.testing.assert_allclose(res.rollout.U, U_qp, atol=1e-5)
    assert res.stop == "converged"


class Pendulums:
    """Nonlinear Euclidean test dynamics: nu damped pendulums, x = [angles; rates]."""

    def __init__(self, nu: int = 2, h: float = 0.1) -> None:
        self.nu, self.nq, self.nv, self.h = nu, 2 * nu, 2 * nu, h

    def make_data(self):
        return None

    def step_batch(self, data, X, U):
        th, om = X[:, : self.nu], X[:, self.nu:]
        om2 = om + self.h * (-np.sin(th) - 0.1 * om + 3.0 * U)
        return LinearStepLike(np.concatenate([th + self.h * om2, om2], axis=1))

    def derivatives(self, data, x, u):
        n, h = self.nu, self.h
        th = x[:n]
        dom_dth = np.diag(-h * np.cos(th))
        dom_dom = np.eye(n) * (1 - 0.1 * h)
        A = np.block([[np.eye(n) + h * dom_dth, h * dom_dom], [dom_dth, dom_dom]])
        Bm = np.vstack([h * h * 3 * np.eye(n), h * 3 * np.eye(n)])
        return A, Bm

    def integrate(self, x, dx):
        return x + dx

    def difference(self, x0, x1):
        return x1 - x0


class LinearStepLike:
    def __init__(self, x_next):
        self.x_next = x_next


def _pendulum_problem(bound=0.4):
    dyn = Pendulums()
    layout = StateLayout("fixed", 0, 0, dyn.nq)
    ref = np.tile([0.6, -0.4, 0.0, 0.0], (N + 1, 1))
    wx = np.ones((N + 1, dyn.nq))
    wx[N] = 50
    costs = CostSum(dyn.nv, dyn.nu, N, [FingerRegulation(layout, ref, wx, N),
                                        ControlRegulation(0.01, N, dyn.nu)])
    return ShootingProblem(np.zeros(dyn.nq), dyn, costs, N, -bound, bound)


def test_nonlinear_bounds_hold_and_cost_never_increases():
    pb = _pendulum_problem()
    seen = []
    solver = BoxDDP(pb)
    rng = np.random.default_rng(1)
    init = rng.uniform(-2, 2, (N, pb.nu))   # outside the bounds: the rollout clips
    ro0 = pb.rollout(init)
    assert np.all(np.abs(ro0.U) <= 0.4)
    res = solver.solve(ro0, max_iter=30, callbacks=[seen.append])
    costs = [ro0.cost] + [i.cost for i in seen]
    assert all(b <= a + 1e-12 for a, b in itertools.pairwise(costs))
    assert costs[-1] < 0.5 * costs[0]
    assert any(i.accepted for i in seen)
    assert np.all(np.abs(res.rollout.U) <= 0.4 + 1e-15)
    # the returned rollout is consistent with the dynamics and the costs
    again = pb.rollout(res.rollout.U)
    np.testing.assert_allclose(again.X, res.rollout.X, atol=1e-12)
    assert again.cost == pytest.approx(res.cost)
    # some bounds are active at the optimum and their gains are zero (free set only)
    at_bound = np.isclose(np.abs(res.rollout.U), 0.4)
    assert at_bound.any()
    assert np.all(res.K[at_bound] == 0.0)


def test_without_the_fallback_a_step_that_fails_the_ratio_test_is_not_taken():
    """A ratio test no step can pass (th_accept 1e9): with the fallback the cheapest step that
    lowers the cost is taken; without it (Crocoddyl's rule) none, and the regularisation
    rises."""
    pb = _pendulum_problem()
    init = pb.rollout(np.full((N, pb.nu), 0.1))
    taken = BoxDDP(pb, th_accept=1e9).solve(init, max_iter=1)
    assert taken.history[0].accepted and taken.cost < init.cost
    strict = BoxDDP(pb, th_accept=1e9, fallback=False, reg_init=1e-6)
    res = strict.solve(init, max_iter=1)
    assert not res.history[0].accepted and res.rollout is init
    assert strict.reg == pytest.approx(1e-5)


def test_crocoddyls_line_search_halves_ten_times_and_descends():
    assert set(LINE_SEARCHES) == set(SCENE_LINE_SEARCHES)   # every name a scene may pick
    rules = LINE_SEARCHES["crocoddyl"]
    np.testing.assert_allclose(rules["alphas"], [2.0 ** -k for k in range(10)])
    pb = _pendulum_problem()
    init = pb.rollout(np.zeros((N, pb.nu)))
    seen = []
    res = BoxDDP(pb, **rules).solve(init, max_iter=30, callbacks=[seen.append])
    costs = [init.cost] + [i.cost for i in seen]
    assert all(b <= a + 1e-12 for a, b in itertools.pairwise(costs))
    assert res.cost < 0.5 * init.cost
    # a small accepted step (<= 0.01) raises the regularisation, as Crocoddyl's
    small = BoxDDP(pb, alphas=(0.01,), reg_init=1e-6, reg_increase_at=0.01)
    assert small.solve(init, max_iter=1).history[0].alpha == 0.01
    assert small.reg == pytest.approx(1e-5)


def test_deadline_returns_best_so_far():
    pb = _pendulum_problem()
    init = pb.rollout(np.zeros((N, pb.nu)))
    res = BoxDDP(pb).solve(init, max_iter=10, deadline=time.perf_counter() - 1.0)
    assert res.stop == "deadline" and res.iterations == 0
    assert res.rollout is init


def test_box_qp_matches_osqp():
    rng = np.random.default_rng(7)
    for _ in range(20):
        n = 6
        M = rng.standard_normal((n, n))
        H = M @ M.T + 0.1 * np.eye(n)
        g = 3 * rng.standard_normal(n)
        lo, hi = -rng.uniform(0.1, 1, n), rng.uniform(0.1, 1, n)
        res = box_qp(H, g, lo, hi)
        s = osqp.OSQP()
        s.setup(sparse.csc_matrix(np.triu(H)), g, sparse.eye(n, format="csc"), lo, hi,
                eps_abs=1e-10, eps_rel=1e-10, polishing=True, verbose=False)
        np.testing.assert_allclose(res.x, s.solve(raise_error=True).x, atol=1e-6)
        assert res.ok and np.all(res.x >= lo) and np.all(res.x <= hi)
        at = np.isclose(res.x, lo) | np.isclose(res.x, hi)
        assert np.all(res.free | at)


def test_box_qp_reports_indefinite_hessian():
    H = np.diag([1.0, -1.0])
    res = box_qp(H, np.array([0.1, 0.1]), -np.ones(2), np.ones(2))
    assert not res.ok


class Rotor:
    """A free rotation on SO(3): x = quaternion (x, y, z, w), x+ = x exp(h u) (body rate u)."""

    nq, nv, nu, h = 4, 3, 3, 0.1

    def make_data(self):
        return None

    def step_batch(self, data, X, U):
        return LinearStepLike(so3.mul(X, so3.exp(self.h * U)))

    def derivatives(self, data, x, u):
        Rt = so3.to_matrix(so3.exp(self.h * u)).T  # Ad of exp(-h u) on body rates
        # d/du of log(exp(h u) exp(d)) ~ right Jacobian of h u times h
        Jr = np.linalg.inv(so3.jlog(self.h * u))
        return Rt, self.h * Jr

    def integrate(self, x, dx):
        return so3.mul(x, so3.exp(dx))

    def difference(self, x0, x1):
        return so3.log(so3.mul(np.concatenate([-x0[:3], x0[3:]]), x1))


def test_manifold_orientation_reaches_target():
    dyn = Rotor()
    layout = StateLayout("ball", 4, 3, 0)
    target = so3.exp(np.array([0.0, 0.0, 1.0]))  # 57 degrees about z
    ref = np.tile(target, (N + 1, 1))
    w = np.ones((N + 1, 3))
    w[N] = 100
    costs = CostSum(3, 3, N, [ObjectRegulation(layout, ref, w), ControlRegulation(0.01, N, 3)])
    pb = ShootingProblem(np.array([0.0, 0.0, 0.0, 1.0]), dyn, costs, N, -2.0, 2.0)
    res = BoxDDP(pb).solve(np.zeros((N, 3)), max_iter=30)
    err = np.linalg.norm(dyn.difference(res.rollout.X[-1], target))
    assert err < 0.02
    assert res.cost < 0.05 * pb.rollout(np.zeros((N, 3))).cost


class _FakeClock:
    """time.perf_counter() of the solver, advanced by one 'second' per dynamics call."""

    def __init__(self) -> None:
        self.now = 0.0

    def perf_counter(self) -> float:
        return self.now


def test_deadline_inside_the_line_search_keeps_the_last_accepted_iterate(monkeypatch):
    import inhand.planners.ddp as ddp_mod

    clock = _FakeClock()
    monkeypatch.setattr(ddp_mod, "time", clock)
    dyn, costs, x0, *_ = _lq(seed=5)

    class Ticking(LinearDynamics):
        def step_batch(self, data, X, U):
            clock.now += 1.0
            return super().step_batch(data, X, U)

    pb = ShootingProblem(x0, Ticking(dyn.A, dyn.B, dyn.c), costs, N, -0.05, 0.05)
    init = pb.rollout(np.zeros((N, dyn.nu)))          # 10 calls: t = 10
    seen = []
    res = BoxDDP(pb).solve(init, max_iter=5, deadline=25.0, callbacks=[seen.append])
    # iteration 1's line search ends at t = 20; iteration 2's passes the deadline at t = 26
    assert res.stop == "deadline" and len(seen) == 1 and seen[0].accepted
    assert res.cost == pytest.approx(seen[0].cost) and res.cost < init.cost
    assert clock.now == 26.0
