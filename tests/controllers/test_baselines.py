"""The force-tracking baselines (App. G.10) on a hand-made one-finger contact."""

from __future__ import annotations

import numpy as np

from inhand.controllers.baselines import ForceFeedback, ForceFeedforward

# one finger of three joints whose contact point moves by J dq; the object's normal is +z,
# so pressing harder moves the point along -z
J_C = np.array([[[1.0, 0.0, 0.2], [0.0, 1.0, 0.0], [0.3, 0.0, 0.5]]])
NORMAL = np.array([[0.0, 0.0, 1.0]])
LOW, HIGH = np.full(3, -1.0), np.full(3, 1.0)
K_P = 4.0


def test_feedforward_commands_the_pd_offset_of_the_desired_force():
    q_c = np.array([0.1, -0.2, 0.3])
    q_d = ForceFeedforward(K_P, LOW, HIGH).command(q_c, J_C, NORMAL, np.array([2.0]))
    # the PD torque K_P (q_d - q_c) equals J^T (-n) f
    np.testing.assert_allclose(K_P * (q_d - q_c), J_C[0].T @ (-NORMAL[0]) * 2.0)
    assert (J_C[0] @ (q_d - q_c))[2] < 0  # the contact point goes into the object
    far = ForceFeedforward(K_P, LOW, HIGH).command(q_c, J_C, NORMAL, np.array([100.0]))
    assert np.all(far >= LOW) and np.all(far <= HIGH) and np.any(far == LOW)


def test_feedback_converges_below_the_stability_bound_and_oscillates_above():
    """A linear contact f = c (-n . J (q_d - q0)): FB's error shrinks by the factor
    1 - gain dt c |J^T n|^2 / K_P per tick, so it converges for a loop gain in (0, 2)
    and grows (alternating sign) beyond 2."""
    dt, c, f_des = 1 / 30, 300.0, np.array([1.0])
    q0 = np.zeros(3)
    jn2 = float(np.sum((J_C[0].T @ NORMAL[0]) ** 2))

    def errors(loop_gain: float, ticks: int = 40) -> np.ndarray:
        fb = ForceFeedback(K_P, loop_gain * K_P / (dt * c * jn2), LOW, HIGH)
        q_d, out = q0.copy(), []
        for _ in range(ticks):
            f = np.array([c * -(NORMAL[0] @ J_C[0] @ (q_d - q0))])
            out.append(float(f_des[0] - f[0]))
            q_d = fb.command(q_d, J_C, NORMAL, f, f_des, dt)
        return np.array(out)

    calm = errors(0.5)
    np.testing.assert_allclose(calm[1:10] / calm[:9], 0.5, rtol=1e-6)
    assert abs(calm[-1]) < 1e-9
    wild = errors(2.5, ticks=8)
    assert np.all(np.abs(wild[1:]) > np.abs(wild[:-1]))  # the error grows ...
    assert np.all(np.sign(wild[1:]) != np.sign(wild[:-1]))  # ... and alternates in sign
    # no error, no motion
    fb = ForceFeedback(K_P, 20.0, LOW, HIGH)
    np.testing.assert_array_equal(fb.command(q0, J_C, NORMAL, f_des, f_des, dt), q0)
