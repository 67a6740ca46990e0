"""The plan record codec and the receiver shift (App. D.2)."""

from __future__ import annotations

import numpy as np

from inhand.core import messages
from inhand.core.plan import Plan, read_plan, sample_plan, shift_plan, write_plan

N, H = 10, 0.1


def test_a_plan_survives_its_record_bit_for_bit() -> None:
    rng = np.random.default_rng(3)
    nx, nu, nc = 7, 5, 2
    plan = Plan(t0=123_456_789, h=0.1, x=rng.normal(size=(N + 1, nx)), u=rng.normal(size=(N, nu)),
                forces=rng.normal(size=(N, nc, 3)), normals=rng.normal(size=(nc, 3)),
                points=rng.normal(size=(N, nc, 3)), phi=rng.normal(size=(N, nc)), cost=1.5,
                iterations=2, solve_time=0.01, status=1, stop="max_iter", terms={"a": 1.0})
    record = messages.plan(nx, nu, nc, N).zeros()
    assert plan.message_type() == messages.plan(nx, nu, nc, N)
    write_plan(record, plan)
    back = read_plan(record)
    for name in ("x", "u", "forces", "normals", "points", "phi"):
        np.testing.assert_array_equal(getattr(back, name), getattr(plan, name))
    assert (back.t0, back.h, back.cost, back.iterations, back.solve_time, back.status) == \
        (plan.t0, plan.h, plan.cost, plan.iterations, plan.solve_time, plan.status)
    record["x"][0, 0] = 99.0        # a copy: the record can be reused
    assert back.x[0, 0] == plan.x[0, 0]


def test_shift_plan_blends_toward_the_old_plan_at_receive_time():
    rng = np.random.default_rng(1)
    X_old = rng.standard_normal((N + 1, 5))
    X_new = rng.standard_normal((N + 1, 5))
    t0_old, t0_new = 1_000_000_000, 1_100_000_000
    t_recv = 1_150_000_000
    out = shift_plan(X_new, t0_new, X_old, t0_old, H, t_recv, beta2=0.75)
    old_at = sample_plan(X_old, t0_old, H, t_recv)
    new_at = sample_plan(X_new, t0_new, H, t_recv)
    np.testing.assert_allclose(old_at, 0.5 * (X_old[1] + X_old[2]))   # 0.15 s into the old plan
    np.testing.assert_allclose(new_at, 0.5 * (X_new[0] + X_new[1]))
    np.testing.assert_allclose(out - X_new, np.broadcast_to(0.75 * (old_at - new_at), out.shape))
    # the jump at t_recv shrinks to (1 - beta2)
    jump = sample_plan(out, t0_new, H, t_recv) - old_at
    np.testing.assert_allclose(jump, 0.25 * (new_at - old_at), atol=1e-12)
    np.testing.assert_allclose(shift_plan(X_new, t0_new, X_old, t0_old, H, t_recv, 0.0), X_new)
    # past the end of the old plan it holds its last knot
    np.testing.assert_allclose(sample_plan(X_old, t0_old, H, t0_old + 5_000_000_000), X_old[-1])
