"""`inhand bench planner` through the CLI, and the Crocoddyl side of it when installed."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest


@pytest.mark.slow
def test_bench_planner_cli_json(inhand_cmd):
    out = subprocess.run([*inhand_cmd, "bench", "planner", "--json", "--ticks", "3",
                          "--no-crocoddyl"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    figures = json.loads(out.stdout.strip().splitlines()[-1])
    assert figures["ticks"] == 3
    assert 0 < figures["p50_ms"] <= figures["p95_ms"]
    assert figures["cost_mean"] > 0 and np.isfinite(figures["final_error_deg"])


def test_bench_planner_on_the_valve():
    """A hinge task: the valve turned at the scene's rate; the ticks timed, the travel given."""
    import argparse

    from inhand.bench import planner

    figures = planner.run(argparse.Namespace(scene="allegro_valve", ticks=4, angle=60.0,
                                             no_crocoddyl=True))
    assert figures["ticks"] == 4 and 0 < figures["p50_ms"] <= figures["p95_ms"]
    assert figures["object_travel"] > 0 and "final_error_deg" not in figures


def test_bench_planner_bad_input_is_a_user_error(inhand_cmd):
    out = subprocess.run([*inhand_cmd, "bench", "planner", "--ticks", "1"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert out.stderr.startswith("inhand: error:") and "Traceback" not in out.stderr


def test_crocoddyl_solves_the_same_tick():
    try:
        import crocoddyl  # noqa: F401
    except ImportError:
        pytest.skip("crocoddyl is not installed (the 'bench' extra)")
    from inhand.bench.planner import crocoddyl_tick
    from inhand.core import so3
    from inhand.core.goal import Goal
    from inhand.models import load_scene
    from inhand.planners.cimpc import Cimpc, PlannerState

    scene = load_scene("rotate_sphere")
    mpc = Cimpc(scene)
    x0 = scene.x_init()
    goal = Goal(0, quaternion=so3.mul(so3.exp(np.array([0.0, 0.0, 0.5])), x0[:4]))
    state = PlannerState(0, x0)
    res = crocoddyl_tick(mpc, state, goal, None)
    pb = mpc.problem(x0, goal)
    assert np.all(np.abs(res["U"]) <= mpc.u_bound + 1e-12)
    np.testing.assert_allclose(res["X"], pb.rollout(res["U"]).X, atol=1e-9)   # a CQDC rollout
    assert res["cost"] < pb.rollout(np.zeros_like(res["U"])).cost
    ours = mpc.plan(state, goal)
    assert ours.cost <= 1.5 * res["cost"]     # same problem, same iterations: comparable costs
