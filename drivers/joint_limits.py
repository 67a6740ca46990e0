"""The joint-command check every actuator driver applies before it moves a joint."""

from __future__ import annotations

import numpy as np


def check_joint_command(q_d: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                        tol: float = 1e-9) -> str | None:
    """Why a joint command (n,) is unsafe, or None if it is fine: length, NaN/Inf, limits."""
    q_d = np.asarray(q_d)
    if q_d.shape != lower.shape:
        return f"expected {lower.shape[0]} joints, got shape {q_d.shape}"
    bad = ~np.isfinite(q_d)
    if bad.any():
        return f"non-finite value at joint {int(np.flatnonzero(bad)[0])}"
    out = np.flatnonzero((q_d < lower - tol) | (q_d > upper + tol))
    if out.size:
        j = int(out[0])
        return f"joint {j} = {q_d[j]:.4g} outside [{lower[j]:.4g}, {upper[j]:.4g}]"
    return None
