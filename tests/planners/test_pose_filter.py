"""The planner's object-pose filter: less noise, no lag with the plan's velocity."""

from __future__ import annotations

import numpy as np
import pytest

from inhand.core import so3
from inhand.planners.pose_filter import PoseFilter

RATE = 30.0


def _run(filt: PoseFilter, omega: np.ndarray, sigma: float, seconds: float = 4.0,
         seed: int = 0) -> np.ndarray:
    """Orientation errors [rad] of the estimate after 1 s, for a sphere turning at omega."""
    rng = np.random.default_rng(seed)
    errors = []
    for k in range(round(seconds * RATE)):
        t = k / RATE
        truth = so3.exp(omega * t)
        _, est = filt.update(t, np.zeros(3), so3.perturb(truth, sigma, rng))
        if t >= 1.0:
            errors.append(float(so3.angle(est, truth)))
    return np.array(errors)


def test_the_filter_takes_most_of_the_noise_out() -> None:
    raw = _run(PoseFilter(1e-6), np.zeros(3), 0.1)            # tau ~ 0: the raw measurement
    filtered = _run(PoseFilter(0.15), np.zeros(3), 0.1)
    assert filtered.mean() < 0.45 * raw.mean()


def test_the_plans_velocity_removes_the_lag_of_a_turning_object() -> None:
    omega = np.array([0.0, 0.0, 0.8])                         # rad/s
    lagging = _run(PoseFilter(0.15), omega, 0.0)
    predicted = PoseFilter(0.15)
    predicted.set_velocity(np.zeros(3), omega)
    assert lagging.mean() == pytest.approx(0.8 * 0.15, rel=0.2)     # lag ~ omega tau
    assert _run(predicted, omega, 0.0).max() < 1e-9


def test_position_is_filtered_too_and_bad_tau_is_refused() -> None:
    filt = PoseFilter(0.1)
    filt.update(0.0, np.zeros(3), np.r_[0.0, 0, 0, 1])
    p, _ = filt.update(1 / RATE, np.r_[0.01, 0, 0], np.r_[0.0, 0, 0, 1])
    assert 0 < p[0] < 0.01
    for bad in (0.0, -1.0, np.inf, np.nan):
        with pytest.raises(ValueError, match="tau"):
            PoseFilter(bad)
