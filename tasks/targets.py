"""Random task targets: orientations within an angle of the start (paper Sec. III, Table II)."""

from __future__ import annotations

import numpy as np


def random_targets(n: int, seed: int, start: np.ndarray, max_angle_deg: float = 90.0,
                   dist: str = "haar") -> np.ndarray:
    """n target quaternions (n, 4) (x,y,z,w) within max_angle_deg of ``start`` (4,).

    ``haar``: uniform on SO(3) restricted to the ball (rejection sampling); ``uniform``: a
    uniform axis and an angle uniform in [0, max_angle]."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    base = Rotation.from_quat(start)
    limit = np.deg2rad(max_angle_deg)
    if dist == "uniform":
        axis = rng.normal(size=(n, 3))
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        rel = Rotation.from_rotvec(axis * rng.uniform(0, limit, size=(n, 1)))
    else:
        found: list[np.ndarray] = []
        while len(found) < n:
            r = Rotation.random(4 * n, random_state=rng)
            found.extend(r.as_quat()[r.magnitude() <= limit])
        rel = Rotation.from_quat(np.array(found[:n]))
    return (base * rel).as_quat()
