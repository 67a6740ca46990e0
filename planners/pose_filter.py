"""A low-pass filter of the measured object pose for the planner (plain object, no bus).

A camera's or a tracker's pose is noisy, and each planning tick starts from the latest one:
with 0.05-0.2 rad of orientation noise the goal hold's exit threshold is crossed by noise
alone and the fingers regrasp. :class:`PoseFilter` smooths every measurement it is given
with a first-order filter of time constant ``tau`` on SO(3) (and on the position), after
predicting the estimate forward with the object's velocity in the last plan (its knots 0 and
1), so that a turning object is not lagged by ``tau``.
"""

from __future__ import annotations

import math

import numpy as np

from inhand.core import so3


class PoseFilter:
    """tau [s] > 0: the time constant. ``update(t, position, quaternion)`` -> the estimate;
    ``velocity`` (linear (3,) [m/s], angular (3,) [rad/s], hand frame) predicts it forward."""

    def __init__(self, tau: float) -> None:
        if not (math.isfinite(tau) and tau > 0):
            raise ValueError(f"pose filter: tau must be > 0 s, got {tau!r}")
        self.tau = float(tau)
        self.t: float | None = None
        self.position = np.zeros(3)
        self.quaternion = np.array(so3.IDENTITY, float)
        self.linear = np.zeros(3)
        self.angular = np.zeros(3)

    def set_velocity(self, linear: np.ndarray, angular: np.ndarray) -> None:
        """The object's velocity the prediction uses (the last plan's), hand frame."""
        self.linear, self.angular = np.asarray(linear, float), np.asarray(angular, float)

    def update(self, t: float, position: np.ndarray, quaternion: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
        """Fold in a measurement at time t [s] (x, y, z, w quaternion); the estimate."""
        quaternion = np.asarray(quaternion, float) / np.linalg.norm(quaternion)
        if self.t is None:
            self.t, self.position, self.quaternion = t, np.array(position, float), quaternion
            return self.position.copy(), self.quaternion.copy()
        dt = max(0.0, t - self.t)
        self.t = t
        predicted_q = so3.mul(so3.exp(self.angular * dt), self.quaternion)   # world-frame rate
        predicted_p = self.position + self.linear * dt
        alpha = 1.0 - math.exp(-dt / self.tau)
        residual = so3.log(so3.mul(quaternion, so3.conj(predicted_q)))
        q = so3.mul(so3.exp(alpha * residual), predicted_q)
        self.quaternion = q / np.linalg.norm(q)
        self.position = predicted_p + alpha * (np.asarray(position, float) - predicted_p)
        return self.position.copy(), self.quaternion.copy()
