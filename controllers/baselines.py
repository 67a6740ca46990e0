"""Force-tracking baselines of the grasp experiment (App. G.10): feedback (FB), feedforward (FF).

Both map Cartesian normal forces to joint motions through the contact Jacobians, as the paper
describes, with the hand's joint stiffness K_P turning a joint torque into a joint-position
offset (the hand is position controlled). Forces follow docs/conventions.md (on the fingertip, a
pressing contact has a positive component along the object's outward normal n); a finger
pushes harder by moving its contact point along -n, i.e. by the torque ``J^T (-n) df``.
"""

from __future__ import annotations

import numpy as np


def _push_torque(J_c: np.ndarray, normals: np.ndarray, df: np.ndarray) -> np.ndarray:
    """``sum_i J_i^T (-n_i) df_i`` (nq,): J_c (nc, 3, nq), normals (nc, 3), df (nc,) [N]."""
    return -np.einsum("iaq,ia,i->q", J_c, normals, df)


class ForceFeedback:
    """FB: integrates the normal-force error through J^T,
    ``q_d <- q_d + gain dt K_P^-1 sum_i J_i^T (-n_i) (f_des,i - f_i)``.

    K_P (nq,) or scalar [N m/rad]; gain [1/s] (too high and the grasp oscillates: the loop
    gain per tick is about ``gain dt`` times the contact-to-finger stiffness ratio, and the
    force error grows once it exceeds 2; in the grasp experiment from about 70 /s).
    """

    def __init__(
        self, K_P: np.ndarray | float, gain: float, q_lower: np.ndarray, q_upper: np.ndarray
    ) -> None:
        self.K_P, self.gain = np.asarray(K_P, float), float(gain)
        self.q_lower, self.q_upper = q_lower, q_upper

    def command(
        self,
        q_d: np.ndarray,
        J_c: np.ndarray,
        normals: np.ndarray,
        f_n: np.ndarray,
        f_des: np.ndarray,
        dt: float,
    ) -> np.ndarray:
        """Next command (nq,) from the last one q_d (nq,), measured normal forces f_n (nc,)."""
        step = self.gain * dt * _push_torque(J_c, normals, f_des - f_n) / self.K_P
        return np.clip(q_d + step, self.q_lower, self.q_upper)


class ForceFeedforward:
    """FF: commands the joint offset whose PD torque equals the desired forces through J^T,
    ``q_d = q_c + K_P^-1 sum_i J_i^T (-n_i) f_des,i`` from the configuration q_c at contact.
    """

    def __init__(self, K_P: np.ndarray | float, q_lower: np.ndarray, q_upper: np.ndarray) -> None:
        self.K_P = np.asarray(K_P, float)
        self.q_lower, self.q_upper = q_lower, q_upper

    def command(
        self, q_c: np.ndarray, J_c: np.ndarray, normals: np.ndarray, f_des: np.ndarray
    ) -> np.ndarray:
        """The command (nq,) for contact configuration q_c (nq,) and desired forces (nc,)."""
        return np.clip(
            q_c + _push_torque(J_c, normals, f_des) / self.K_P, self.q_lower, self.q_upper
        )
