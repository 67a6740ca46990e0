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
    their constant rate from velocity[:nq_u]; coordinates past the third (a planar object's
    height z) target 0 at rate 0 (:func:`joint_target`).
    """

    mode: int = FIXED_TARGET
    position: np.ndarray | None = None
    quaternion: np.ndarray | None = None
    angular_velocity: np.ndarray | None = None
    velocity: np.ndarray | None = None


def joint_target(values: np.ndarray, nq_u: int) -> np.ndarray:
    """The target (or rate) (nq_u,) of a Euclidean object joint from a goal's position (or
    velocity) (3,): its first nq_u entries, 0 past the third."""
    out = np.zeros(nq_u)
    k = min(nq_u, 3)
    out[:k] = np.asarray(values, float)[:k]
    return out


def joint_position(xu: np.ndarray) -> np.ndarray:
    """A goal position (3,) holding a Euclidean object's joint state xu (nq_u,) (the inverse
    of :func:`joint_target` for an object at height 0)."""
    out = np.zeros(3)
    k = min(len(xu), 3)
    out[:k] = np.asarray(xu, float)[:k]
    return out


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
