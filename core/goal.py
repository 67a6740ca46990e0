"""The desired object motion: its record on the bus (the one codec).

A :class:`Goal` is what the task publishes and the planners follow (``messages.goal``):
:func:`write_goal` fills a ``goal`` record, :func:`read_goal` reads one back (copies, the
quaternion normalised) or says it is unusable.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from inhand.core.so3 import IDENTITY

FIXED_TARGET, CONSTANT_VELOCITY = 0, 1   # Goal.mode, as in the goal message


@dataclass
class Goal:
    """The desired object motion (the goal message).

    mode 0: fixed target pose (position (3,), quaternion (4,) x,y,z,w); mode 1: constant
    angular velocity (3,) rad/s in the hand frame and ``velocity`` (3,) m/s for positions.
    Euclidean object joints (hinge, slide, planar) take their target from position[:nq_u] and
    their constant rate from velocity[:nq_u].
    """

    mode: int = FIXED_TARGET
    position: np.ndarray | None = None
    quaternion: np.ndarray | None = None
    angular_velocity: np.ndarray | None = None
    velocity: np.ndarray | None = None


def write_goal(record: np.ndarray, goal: Goal) -> None:
    """Fill a 0-d ``goal`` record (e.g. a publisher's loan) from ``goal``: every field; a field
    that is None goes out as zeros (the identity for the quaternion)."""
    record["mode"] = goal.mode
    record["position"] = 0.0 if goal.position is None else goal.position
    record["quaternion"] = IDENTITY if goal.quaternion is None else goal.quaternion
    record["angular_velocity"] = 0.0 if goal.angular_velocity is None else goal.angular_velocity
    record["velocity"] = 0.0 if goal.velocity is None else goal.velocity


def read_goal(record: np.ndarray) -> Goal | None:
    """A Goal (float64 copies, quaternion normalised) from a ``goal`` record; None if the record
    is unusable (a mode other than 0 or 1, a non-finite value, a quaternion of norm < 0.5)."""
    quat = np.array(record["quaternion"], float)
    pos = np.array(record["position"], float)
    omega = np.array(record["angular_velocity"], float)
    vel = np.array(record["velocity"], float)
    qn = np.linalg.norm(quat)
    mode = int(record["mode"])
    if mode not in (FIXED_TARGET, CONSTANT_VELOCITY) or not (
            np.isfinite(qn) and qn > 0.5 and np.all(np.isfinite(pos))
            and np.all(np.isfinite(omega)) and np.all(np.isfinite(vel))):
        return None
    return Goal(mode, position=pos, quaternion=quat / qn, angular_velocity=omega, velocity=vel)
