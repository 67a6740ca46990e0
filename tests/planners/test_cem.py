"""CEM predictive sampling (the MJPC baseline): spline, delta clamp, and real MuJoCo closed loop."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from inhand.core.errors import UserError
from inhand.drivers.mujoco_sim import MujocoSim
from inhand.models import load_scene
from inhand.planners.cem import CemConfig, CemPlanner, clamp_deltas, spline_basis
from inhand.tasks.metrics import orientation_error


def test_spline_basis_interpolates() -> None:
    b2 = spline_basis(2, 60)
    s = np.arange(60) / 60
    np.testing.assert_allclose(b2, np.column_stack([1 - s, s]), atol=1e-12)  # 2 knots: a line
    b4 = spline_basis(4, 30)
    np.testing.assert_allclose(b4.sum(axis=1), 1.0, atol=1e-12)    # reproduces constants
    knots = np.array([0.0, 1.0, 2.0, 3.0])                        # and straight lines
    np.testing.assert_allclose(b4 @ knots, 3 * np.arange(30) / 30, atol=1e-12)
    np.testing.assert_allclose(b4[0], [1, 0, 0, 0], atol=1e-12)   # passes through knot 0


def test_clamp_deltas() -> None:
    rng = np.random.default_rng(0)
    u = rng.normal(0, 1, (5, 40, 3))
    u_prev = np.zeros(3)
    out = clamp_deltas(u, u_prev, 0.1)
    steps = np.diff(np.concatenate([np.zeros((5, 1, 3)), out], axis=1), axis=1)
    assert np.abs(steps).max() <= 0.1 + 1e-12
    small = 0.01 * u                                          # already within the bound
    np.testing.assert_allclose(clamp_deltas(np.cumsum(small, 1), u_prev, 0.1),
                               np.cumsum(small, 1))


def test_config_rejects_bad_settings() -> None:
    with pytest.raises(UserError, match="unknown"):
        CemConfig.from_params({"rolouts": 3})
    with pytest.raises(UserError):
        CemConfig.from_params({"rollouts": 4, "elites": 9})
    assert CemConfig.from_params({"rollouts": "8", "elites": 2}).rollouts == 8


def _run(planner: CemPlanner | None, sim: MujocoSim, goal: np.ndarray, seconds: float,
         replan: int = 10) -> tuple[float, float]:
    """Closed loop at 100 Hz actions, re-planning every ``replan`` steps; (max |du|, error)."""
    max_du, last = 0.0, sim.x()[4:]
    for k in range(round(seconds * 100)):
        if planner is not None:
            if k % replan == 0:
                u = planner.plan(sim.time, sim.x(), goal, sim.data.qvel.copy())
            else:
                u = planner.action(sim.time)
            max_du = max(max_du, float(np.abs(u - last).max()))
            last = u
            sim.command(u)
        sim.advance_to((k + 1) / 100)
    return max_du, float(orientation_error(sim.x()[:4], goal)[0])


def test_cem_reduces_orientation_error_in_mujoco() -> None:
    scene = load_scene("rotate_sphere")
    goal = Rotation.from_rotvec(np.deg2rad(30.0) * np.array([0.0, 0.0, 1.0])).as_quat()
    start = float(orientation_error(scene.x_init()[:4], goal)[0])
    _, held = _run(None, MujocoSim(scene), goal, 1.0)         # no planner: the sphere stays
    assert held == pytest.approx(start, abs=np.deg2rad(2))
    cfg = CemConfig(rollouts=16, elites=4, horizon=0.3)
    planner = CemPlanner(scene, cfg, seed=1)
    max_du, err = _run(planner, MujocoSim(scene), goal, 1.5)
    assert err < 0.5 * start, f"CEM left {np.rad2deg(err):.1f} of {np.rad2deg(start):.1f} deg"
    assert max_du <= cfg.max_delta + 1e-9
    planner.close()
