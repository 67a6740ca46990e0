"""The goal record's codec: write_goal / read_goal round trips, unusable records."""

from __future__ import annotations

import numpy as np
import pytest

from inhand.core import messages, so3
from inhand.core.goal import CONSTANT_VELOCITY, FIXED_TARGET, Goal, read_goal, write_goal


def test_round_trip_normalises_the_quaternion() -> None:
    rec = messages.goal().zeros()
    write_goal(rec, Goal(FIXED_TARGET, position=np.array([0.1, 0.2, 0.3]),
                         quaternion=np.array([0.0, 0.0, 2.0, 0.0])))
    g = read_goal(rec)
    assert g.mode == FIXED_TARGET
    np.testing.assert_array_equal(g.velocity, np.zeros(3))
    np.testing.assert_array_equal(g.position, [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(g.quaternion, [0.0, 0.0, 1.0, 0.0])
    np.testing.assert_array_equal(g.angular_velocity, np.zeros(3))
    rec["quaternion"] = [9.0, 9.0, 9.0, 9.0]           # a copy: the bus buffer may change
    np.testing.assert_array_equal(g.quaternion, [0.0, 0.0, 1.0, 0.0])


def test_missing_fields_go_out_as_zeros_and_the_identity() -> None:
    rec = messages.goal().zeros()
    rec["position"] = 5.0
    write_goal(rec, Goal(CONSTANT_VELOCITY, angular_velocity=np.array([0.0, 0.0, 0.5])))
    assert int(rec["mode"]) == CONSTANT_VELOCITY
    np.testing.assert_array_equal(rec["position"], np.zeros(3))
    np.testing.assert_array_equal(rec["quaternion"], so3.IDENTITY)
    np.testing.assert_array_equal(read_goal(rec).angular_velocity, [0.0, 0.0, 0.5])


@pytest.mark.parametrize(("field", "value"), [
    ("quaternion", 0.0), ("quaternion", np.nan), ("position", np.inf),
    ("angular_velocity", np.nan), ("velocity", np.inf), ("mode", 2)])
def test_unusable_records_read_as_none(field: str, value) -> None:
    rec = messages.goal().zeros()
    write_goal(rec, Goal())
    assert read_goal(rec) is not None
    rec[field] = value
    assert read_goal(rec) is None


def test_a_joint_rate_goes_through_velocity() -> None:
    """A Euclidean object joint (a valve's hinge) takes its constant rate from velocity."""
    rec = messages.goal().zeros()
    write_goal(rec, Goal(CONSTANT_VELOCITY, velocity=np.array([0.785, 0.0, 0.0])))
    np.testing.assert_array_equal(read_goal(rec).velocity, [0.785, 0.0, 0.0])


def test_joint_targets_of_euclidean_objects() -> None:
    """A hinge takes position[0], a planar card (x, y, yaw, z) the three entries and height 0;
    joint_position is the inverse for an object at height 0."""
    from inhand.core.goal import joint_position, joint_target

    position = np.array([0.01, -0.02, 3.0])
    np.testing.assert_array_equal(joint_target(position, 1), [0.01])
    np.testing.assert_array_equal(joint_target(position, 4), [0.01, -0.02, 3.0, 0.0])
    np.testing.assert_array_equal(joint_position(np.array([0.5])), [0.5, 0.0, 0.0])
    np.testing.assert_array_equal(joint_position(joint_target(position, 4)), position)
