"""The model-predicted force estimate (controllers/force_filter.py) on synthetic readings."""

from __future__ import annotations

import numpy as np
import pytest

from inhand.controllers.force_filter import ForceFilter, ForceFilterParams

DT = 1 / 30
NORMALS = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])


def test_the_fixed_gain_is_the_time_constant_and_cuts_white_noise_as_predicted():
    """Without model_error the gain is K = 1 - exp(-dt/tau): an unpredicted step decays by 1 - K
    per tick, and white noise on a constant force leaves the estimate the steady-state
    error std sigma sqrt(K / (2 - K)) (0.41 sigma at tau = 0.1 s), far below the reading's."""
    params = ForceFilterParams(tau=0.1)
    K = 1 - np.exp(-DT / 0.1)
    assert params.gain(DT) == pytest.approx(K)
    filt = ForceFilter(params, DT)
    filt.update(np.zeros((2, 3)))
    step = np.ones((2, 3))
    errors = [np.abs(step - filt.update(step)).max() for _ in range(5)]
    np.testing.assert_allclose(errors, (1 - K) ** np.arange(1, 6), rtol=1e-9)

    rng = np.random.default_rng(0)
    sigma, truth = 0.05, np.outer([1.0, 0.6], [0.0, 0.0, 1.0])
    filt = ForceFilter(params, DT)
    est = np.array([filt.update(truth + sigma * rng.standard_normal(truth.shape))
                    for _ in range(20000)])  # fmt: skip
    std = float(np.std(est[100:] - truth))
    assert std == pytest.approx(sigma * np.sqrt(K / (2 - K)), rel=0.05)
    assert std < 0.45 * sigma


def test_a_predicted_change_shows_at_once_and_an_unpredicted_one_lags():
    """The model's predicted change enters the estimate in the same tick (no lag behind the
    command); the same change left to the correction alone lags by tau."""
    params = ForceFilterParams(tau=0.2)
    f0 = np.outer([0.3, 0.3], [0.0, 0.0, 1.0])
    change = NORMALS * np.array([0.8, -0.2])[:, None]
    for predicted, lagging in ((True, False), (False, True)):
        filt = ForceFilter(params, DT)
        filt.update(f0)
        if predicted:
            filt.predict(change)
        est = filt.update(f0 + change)
        error = np.abs(est - (f0 + change)).max()
        assert (error > 0.1) == lagging, (predicted, error)
        if predicted:
            np.testing.assert_allclose(est, f0 + change, atol=1e-12)


def test_model_error_trusts_the_reading_more_after_a_large_predicted_change():
    """With model_error, a large predicted change makes the prediction uncertain: a reading
    that disagrees with it pulls the estimate further than the fixed gain would; with no
    predicted change the gain is the fixed one."""
    f0 = np.zeros((2, 3))
    change = NORMALS * 1.0
    reading = 0.8 * change  # the real contact is softer than the model
    pulls = {}
    for eps in (0.0, 0.3):
        filt = ForceFilter(ForceFilterParams(tau=0.2, model_error=eps, sensor_std=0.05), DT)
        filt.update(f0)
        filt.predict(change)
        pulls[eps] = float(np.abs(filt.update(reading) - change).max())
        for _ in range(300):  # then no change predicted: back to the fixed gain
            filt.update(reading)
        est = filt.update(reading + 0.1)
        np.testing.assert_allclose(est - reading, 0.1 * filt.K, rtol=1e-3)
    assert pulls[0.0] == pytest.approx(0.2 * ForceFilterParams(tau=0.2).gain(DT))
    assert pulls[0.3] > 3 * pulls[0.0], pulls


def test_the_gate_restarts_only_the_contact_whose_reading_jumped():
    filt = ForceFilter(ForceFilterParams(tau=0.3, gate=0.3), DT)
    filt.update(np.outer([1.0, 1.0], [0.0, 0.0, 1.0]))
    reading = np.outer([0.0, 1.1], [0.0, 0.0, 1.0])  # contact 0 broke, contact 1 is noise
    est = filt.update(reading)
    np.testing.assert_array_equal(est[0], reading[0])
    assert 1.0 < est[1, 2] < 1.05


def test_first_reading_nonfinite_readings_and_bad_input():
    filt = ForceFilter(ForceFilterParams(), DT)
    filt.predict(np.ones((2, 3)))  # nothing to predict from yet: ignored
    first = np.arange(6.0).reshape(2, 3)
    np.testing.assert_array_equal(filt.update(first), first)
    bad = first.copy()
    bad[1, 0] = np.nan
    assert np.isnan(filt.update(bad)[1, 0])  # returned as it is, and the filter restarts
    assert filt.estimate is None
    np.testing.assert_array_equal(filt.update(first + 1), first + 1)
    with pytest.raises(ValueError):
        filt.predict(np.ones((3, 3)))
    with pytest.raises(ValueError):
        filt.predict(np.full((2, 3), np.inf))
    for bad_params in (ForceFilterParams(tau=0.0), ForceFilterParams(model_error=-1.0),
                       ForceFilterParams(sensor_std=0.0), ForceFilterParams(gate=0.0)):  # fmt: skip
        with pytest.raises(ValueError):
            ForceFilter(bad_params, DT)
    est = filt.update(first)
    est += 100.0  # the returned estimate is a copy
    assert np.abs(filt.estimate - first).max() < 2
