"""A model-predicted force estimate for the tracker's MPC (a per-component Kalman filter).

The MPC of eq. (6) starts every solve from the measured contact force (``lam_0``, eq. 5/6). A
raw tactile reading puts the sensor's noise into that initial state, and each solve then
commands a correction of noise. :class:`ForceFilter` replaces the reading by an estimate:

- **predict** with the force-motion model: ``f_hat <- f_hat + df``, where ``df`` (nc, 3) is the
  change of the contact forces that the model predicts for the command just sent (eq. 5:
  ``d lam = -F^T K_coup J dq_d``, along each contact normal). A commanded force change shows
  in the estimate at once, so the filter adds no lag to the tracking of a reference;
- **correct** with the measurement: ``f_hat <- f_hat + K (f_meas - f_hat)``, per component.

Without ``model_error`` the gain is fixed, ``K = 1 - exp(-dt / tau)``: the estimate follows
whatever the model does not predict (model error, the object settling, a disturbance) with the
time constant ``tau``. That is the steady-state Kalman gain of a random-walk force with process
to measurement variance ratio ``K^2 / (1 - K)`` per tick. With ``model_error = eps > 0`` the
filter is the time-varying Kalman filter of the same model whose prediction is also uncertain
in proportion to its size: the variance ``(eps df)^2`` is added at each prediction, so after a
large commanded change the estimate trusts the measurement more (``sensor_std`` [N], the
reading's assumed noise, scales that term). ``gate`` [N] restarts a contact's estimate from the
reading when the innovation ``|f_meas,i - f_hat,i|`` exceeds it (a contact made or broken
rather than noise).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ForceFilterParams:
    """Settings of :class:`ForceFilter` (SI units)."""

    tau: float = 0.1  # s, the time constant of the correction without model_error (> 0)
    model_error: float = 0.0  # relative error of a predicted force change (0: fixed gain)
    sensor_std: float = 0.05  # N, the reading's assumed noise (only with model_error > 0)
    gate: float = np.inf  # N, innovation above which a contact's estimate restarts

    def gain(self, dt: float) -> float:
        """The steady correction gain per tick of length dt [s]."""
        return float(-np.expm1(-dt / self.tau))


class ForceFilter:
    """Force estimate (nc, 3) from tactile readings and the model's predicted changes.

    Call :meth:`update` with each reading (it returns the estimate to give the MPC), then
    :meth:`predict` with the force change the model expects from the command sent.
    """

    def __init__(self, params: ForceFilterParams, dt: float) -> None:
        if not (params.tau > 0 and dt > 0 and params.model_error >= 0 and params.sensor_std > 0
                and params.gate > 0):  # fmt: skip
            raise ValueError(f"force filter: tau, dt, sensor_std, gate must be positive and "
                             f"model_error not negative, got {params}, dt={dt}")  # fmt: skip
        self.params, self.dt = params, float(dt)
        self.K = params.gain(dt)
        r = params.sensor_std**2
        self._r = r
        self._q = r * self.K**2 / (1.0 - self.K)  # random-walk variance per tick
        self._P_ss = r * self.K  # steady variance after a correction (gain K)
        self.estimate: np.ndarray | None = None
        self._P: np.ndarray | None = None  # variance per component since the last correction

    def reset(self) -> None:
        """Forget the estimate: the next reading is taken as it is."""
        self.estimate = self._P = None

    def update(self, measured: np.ndarray) -> np.ndarray:
        """Correct the estimate with a reading (nc, 3) [N] and return a copy of it.

        The first reading (and one of another shape) starts the estimate; a reading that is not
        finite resets the filter and is returned as it is (the caller degrades as without one).
        """
        z = np.asarray(measured, float)
        if not np.isfinite(z.sum()):
            self.reset()
            return z.copy()
        if self.estimate is None or self.estimate.shape != z.shape:
            self.estimate, self._P = z.copy(), np.full(z.shape, self._P_ss)
            return z.copy()
        assert self._P is not None
        innovation = z - self.estimate
        jump = np.linalg.norm(innovation.reshape(len(z), -1), axis=1) > self.params.gate
        P = self._P + self._q  # the random walk since the last reading
        K = P / (P + self._r)
        self.estimate += K * innovation
        self._P = (1.0 - K) * P
        self.estimate[jump] = z[jump]
        self._P[jump] = self._P_ss
        return self.estimate.copy()

    def predict(self, change: np.ndarray) -> None:
        """Add the model's predicted force change (nc, 3) [N] for the command just sent."""
        if self.estimate is None or self._P is None:
            return
        d = np.asarray(change, float)
        if d.shape != self.estimate.shape or not np.isfinite(d.sum()):
            raise ValueError(f"force filter: a predicted change of shape {self.estimate.shape} "
                             f"with finite entries expected, got {d.shape}")  # fmt: skip
        self.estimate += d
        self._P += (self.params.model_error * d) ** 2
