"""The force estimate of controllers/force_filter.py on synthetic readings and a hand-made hand."""

from __future__ import annotations

import numpy as np
import pytest

from inhand.controllers.force_filter import ForceFilter, servo_forces

DT = 1 / 30
UP = np.outer([1.0, 1.0], [0.0, 0.0, 1.0])  # two contacts, unit forces along z


def test_the_gain_is_the_time_constant_and_white_noise_is_cut_as_predicted():
    """K = 1 - exp(-dt/tau): a change nobody predicted decays by 1 - K per tick, and white
    noise on a constant force leaves the estimate sigma sqrt(K / (2 - K)) (0.24 sigma at
    tau = 0.3 s)."""
    K = 1 - np.exp(-DT / 0.3)
    filt = ForceFilter(0.3, DT)
    assert filt.K == pytest.approx(K)
    filt.update(np.zeros((2, 3)))
    errors = [np.abs(UP - filt.update(UP)).max() for _ in range(5)]
    np.testing.assert_allclose(errors, (1 - K) ** np.arange(1, 6), rtol=1e-9)

    rng = np.random.default_rng(0)
    sigma, truth = 0.05, UP * np.array([1.0, 0.6])[:, None]
    servo = 0.3 * UP  # constant servo forces: nothing predicted
    filt = ForceFilter(0.3, DT)
    est = np.array([filt.update(truth + sigma * rng.standard_normal(truth.shape), servo)
                    for _ in range(20000)])  # fmt: skip
    std = float(np.std(est[200:] - truth))
    assert std == pytest.approx(sigma * np.sqrt(K / (2 - K)), rel=0.05)
    assert std < 0.3 * sigma


def test_a_change_the_servos_make_shows_at_once_and_an_offset_is_corrected():
    """A force step the servo forces see enters the estimate in the same tick; without them it
    lags by tau. Servo forces with a wrong level (joint friction, a wrong K_P) only shift what
    is predicted, not the estimate's steady value."""
    step = UP * np.array([0.8, -0.2])[:, None]
    f0 = 0.5 * UP
    for with_servo in (True, False):
        filt = ForceFilter(0.3, DT)
        filt.update(f0, f0 + 0.1 if with_servo else None)
        est = filt.update(f0 + step, f0 + 0.1 + step if with_servo else None)
        error = np.abs(est - (f0 + step)).max()
        assert (error < 1e-12) == with_servo, (with_servo, error)
    filt = ForceFilter(0.3, DT)
    filt.update(f0, np.zeros((2, 3)))
    for _ in range(200):  # the servos make 80 % of the real step (a K_P 20 % too low)
        est = filt.update(f0 + step, 0.8 * step)
    np.testing.assert_allclose(est, f0 + step, atol=1e-6)


def test_servo_forces_balance_the_servo_torques_finger_by_finger():
    """Two fingers of three joints each: servo_forces inverts J_i^T f_i = -K_P (q_d - q) on each
    finger's own joints (the other finger's joints do not move its contact)."""
    rng = np.random.default_rng(1)
    nq, K_P = 6, np.array([4.0, 4.0, 4.0, 3.0, 3.0, 3.0])
    J_mask = np.zeros((2, nq), bool)
    J_mask[0, :3] = J_mask[1, 3:] = True
    J_c = rng.normal(size=(2, 3, nq)) * J_mask[:, None, :]
    forces = rng.normal(size=(2, 3))
    torque = -np.einsum("iaq,ia->q", J_c, forces)
    q = rng.normal(size=nq)
    q_d = q + torque / K_P
    np.testing.assert_allclose(servo_forces(J_c, K_P, q_d, q, J_mask), forces, atol=1e-9)
    np.testing.assert_allclose(servo_forces(J_c, K_P, q, q, J_mask), 0.0, atol=1e-12)
    # pressing harder (q_d further into the object, along J^T (-n)) raises the force along n
    n = np.array([0.0, 0.0, 1.0])
    press = q + 1e-3 * (J_c[0].T @ -n) * J_mask[0]
    assert servo_forces(J_c, 4.0, press, q, J_mask)[0] @ n > 0


def test_the_joint_low_pass_cuts_encoder_noise_and_leaves_a_creep_unbiased():
    """joints(): q itself without joint_tau; with it a first-order low-pass of q. Fingers
    creeping at a constant rate with their command (q and q_d alike) then give servo forces
    whose change dies out (the lag is a constant offset of q_d - q): no force change is
    predicted for a creep, however long it lasts."""
    q = np.array([0.1, -0.2, 0.3])
    np.testing.assert_array_equal(ForceFilter(0.3, DT).joints(q), q)
    filt = ForceFilter(0.3, DT, joint_tau=0.1)
    K_q = 1 - np.exp(-DT / 0.1)
    np.testing.assert_array_equal(filt.joints(q), q)
    np.testing.assert_allclose(filt.joints(q + 1.0), q + K_q)
    J_c = np.array([[[1.0, 0.0, 0.2], [0.0, 1.0, 0.0], [0.3, 0.0, 0.5]]])
    J_mask = np.ones((1, 3), bool)
    filt = ForceFilter(0.3, DT, joint_tau=0.1)
    offset, rate = np.array([0.01, 0.0, -0.02]), np.array([0.01, -0.02, 0.005]) * DT
    servo = [servo_forces(J_c, 4.0, q + offset + k * rate, filt.joints(q + k * rate), J_mask)
             for k in range(150)]  # fmt: skip
    assert np.abs(servo[-1] - servo[-2]).max() < 1e-8
    assert np.abs(servo[1] - servo[0]).max() > 1e-4  # the lag builds up first
    rng = np.random.default_rng(2)  # white encoder noise: cut to sqrt(K_q / (2 - K_q))
    noisy = np.array([filt.joints(1e-3 * rng.standard_normal(3)) for _ in range(20000)])
    assert np.std(noisy[100:]) == pytest.approx(1e-3 * np.sqrt(K_q / (2 - K_q)), rel=0.05)


def test_first_reading_nonfinite_readings_and_bad_input():
    filt = ForceFilter(0.3, DT)
    first = np.arange(6.0).reshape(2, 3)
    np.testing.assert_array_equal(filt.update(first, np.ones((2, 3))), first)
    bad = first.copy()
    bad[1, 0] = np.nan
    assert np.isnan(filt.update(bad)[1, 0])  # returned as it is, and the filter restarts
    assert filt.estimate is None
    np.testing.assert_array_equal(filt.update(first + 1), first + 1)
    np.testing.assert_array_equal(filt.update(first, np.full((2, 3), np.inf)), first)
    assert filt.estimate is None
    with pytest.raises(ValueError):
        filt.update(first, np.ones((3, 3)))
    for tau, dt, joint_tau in ((0.0, DT, 0.0), (-1.0, DT, 0.0), (np.inf, DT, 0.0),
                               (0.3, 0.0, 0.0), (0.3, DT, -0.1), (0.3, DT, np.nan)):  # fmt: skip
        with pytest.raises(ValueError):
            ForceFilter(tau, dt, joint_tau)
    est = filt.update(first)
    est += 100.0  # the returned estimate is a copy
    assert np.abs(filt.estimate - first).max() < 2
    filt.reset()
    assert filt.estimate is None
