"""A force estimate for the tracker's MPC: tactile readings fused with the servos' deflection.

The MPC of eq. (6) starts every solve from the measured normal forces (``lam_0`` of the state
``s = [q; q_d; lam]``, eq. 5). A raw tactile reading puts the sensor's noise into that initial
state, and every solve then commands a correction of noise. :class:`ForceFilter` gives the MPC
an estimate instead, a complementary (fixed-gain Kalman) filter of two measurements:

- **predict** with proprioception: the fingers are position servos, and at (quasi-static)
  equilibrium each finger's servo torque balances its contact force,
  ``K_P (q_d - q) + J_i^T f_i = 0`` (:func:`servo_forces`). The change of these servo forces
  since the last tick (from the joint readings and the command in effect) is added to the
  estimate: a force change the fingers make shows in the estimate at once, without lag;
- **correct** with the tactile reading: ``f_hat <- f_hat + K (f_meas - f_hat)``, with the fixed
  gain ``K = 1 - exp(-dt / tau)``. What the servo forces miss (their absolute level, joint
  friction, the PD's damping in a fast motion, a wrong K_P) is corrected with the time
  constant ``tau``; white noise on the reading is cut to ``sqrt(K / (2 - K))`` of its std
  (the steady-state Kalman gain of a random-walk force whose variance per tick is
  ``K^2 / (1 - K)`` times the reading's).

Without servo forces :meth:`ForceFilter.update` is a first-order low-pass filter of the
readings (time constant ``tau``), which lags.

The servo forces carry the joint encoders' noise (``K_P`` times it, through the Jacobians'
pseudo-inverse: a normal force std of ~0.025 N per 0.5 mrad on the Allegro grasps here), and
the prediction passes it into the estimate nearly one to one. ``joint_tau`` low-passes the
joints they are computed from (:meth:`ForceFilter.joints`): less encoder noise, but the
joints' part of a commanded change then arrives late, which costs accuracy in a transient.

The prediction from the MPC's own force-motion model (``d lam = -F^T K_coup J dq_d``, eq. 5)
was tried first: in a held grasp the fingers and the object creep together, the model
predicts force changes for that creeping command that never come, and the fixed-gain
correction leaves an offset of ``(1 - K) / K`` times the per-tick misprediction (1-3 % of the
force at tau = 0.1-0.3 s in the grasp experiment). The servo deflection does not move when
fingers and object move together.
"""

from __future__ import annotations

import numpy as np


def servo_forces(
    J_c: np.ndarray, K_P: np.ndarray | float, q_d: np.ndarray, q: np.ndarray, J_mask: np.ndarray
) -> np.ndarray:
    """The contact forces (nc, 3) [N] (on the fingertips, docs/conventions.md) that balance the
    position servos' torques ``K_P (q_d - q)`` through each finger's contact Jacobian,
    ``J_i^T f_i = -K_P (q_d - q)`` on the joints J_mask[i] in least squares.

    J_c (nc, 3, nq) contact point Jacobians; K_P (nq,) or scalar [N m/rad]; q_d, q (nq,) the
    command in effect and the measured joints; J_mask (nc, nq) bool, the joints of each finger.
    """
    torque = np.broadcast_to(np.asarray(K_P, float), q.shape) * (np.asarray(q_d) - q)
    out = np.zeros((J_c.shape[0], 3))
    for i in range(J_c.shape[0]):
        joints = np.asarray(J_mask[i], bool)
        out[i] = -np.linalg.lstsq(J_c[i][:, joints].T, torque[joints], rcond=1e-6)[0]
    return out


class ForceFilter:
    """Force estimate (nc, 3) [N] from tactile readings and servo forces (module docstring).

    tau [s] the correction's time constant (> 0); dt [s] the period of :meth:`update`;
    joint_tau [s] the time constant of the low-pass filter :meth:`joints` puts on the joint
    readings the servo forces are computed from (0: none, the readings as they are).
    """

    def __init__(self, tau: float, dt: float, joint_tau: float = 0.0) -> None:
        if not (np.isfinite(tau) and tau > 0 and np.isfinite(dt) and dt > 0
                and np.isfinite(joint_tau) and joint_tau >= 0):  # fmt: skip
            raise ValueError(f"force filter: tau and dt must be positive, joint_tau not "
                             f"negative, got {tau}, {dt}, {joint_tau}")  # fmt: skip
        self.tau, self.dt, self.joint_tau = float(tau), float(dt), float(joint_tau)
        self.K = float(-np.expm1(-dt / tau))
        self.K_q = float(-np.expm1(-dt / joint_tau)) if joint_tau > 0 else 1.0
        self.estimate: np.ndarray | None = None
        self._servo: np.ndarray | None = None
        self._q: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the estimate: the next reading is taken as it is."""
        self.estimate = self._servo = self._q = None

    def joints(self, q: np.ndarray) -> np.ndarray:
        """The joints (nq,) to compute this tick's servo forces from: the reading q (nq,)
        low-passed with joint_tau (encoder noise would pass into the estimate one to one:
        its change from tick to tick is the prediction; a creeping grasp moves q and q_d
        alike, so a lag here leaves the change of q_d - q, and the estimate, unbiased)."""
        q = np.asarray(q, float)
        if self._q is None or self._q.shape != q.shape or not np.isfinite(q.sum()):
            self._q = q.copy()
        else:
            self._q += self.K_q * (q - self._q)
        return self._q.copy()

    def update(self, measured: np.ndarray, servo: np.ndarray | None = None) -> np.ndarray:
        """The estimate after a tactile reading ``measured`` (nc, 3), given the servo forces
        ``servo`` (nc, 3) at the same instant (:func:`servo_forces`; None: no prediction).
        Returns a copy.

        The first reading (and one of another shape) starts the estimate; a reading or servo
        forces that are not finite reset the filter and the reading is returned as it is (the
        caller degrades as without one).
        """
        z = np.asarray(measured, float)
        s = None if servo is None else np.asarray(servo, float)
        if not np.isfinite(z.sum()) or (s is not None and not np.isfinite(s.sum())):
            self.reset()
            return z.copy()
        if s is not None and s.shape != z.shape:
            raise ValueError(f"force filter: servo forces of shape {z.shape} expected, "
                             f"got {s.shape}")  # fmt: skip
        if self.estimate is None or self.estimate.shape != z.shape:
            self.estimate = z.copy()
        else:
            if s is not None and self._servo is not None:
                self.estimate += s - self._servo
            self.estimate += self.K * (z - self.estimate)
        self._servo = None if s is None else s.copy()
        return self.estimate.copy()
