"""The pose sequence that stands in for planner + tracker on the LEAP launch files."""

from __future__ import annotations

import numpy as np

from inhand.drivers.leap import hand_model
from inhand.tasks.leap_poses import CURL, OPEN, PINCH, SPREAD, PoseSequence, blend

S = 1_000_000_000  # ns


def test_blend_ends_and_middle() -> None:
    a, b = np.zeros(3), np.array([1.0, -2.0, 4.0])
    assert np.array_equal(blend(a, b, 0.0), a) and np.array_equal(blend(a, b, 1.0), b)
    assert np.allclose(blend(a, b, 0.5), b / 2)
    assert np.array_equal(blend(a, b, 7.0), b)  # clamped
    eps = 1e-4  # zero slope at both ends (no velocity jump)
    assert np.abs(blend(a, b, eps) - a).max() < 1e-6
    assert np.abs(blend(a, b, 1 - eps) - b).max() < 1e-6


def test_sequence_starts_at_the_measured_pose_and_cycles() -> None:
    poses = np.array([CURL, SPREAD])
    start = np.full(16, 0.05)
    seq = PoseSequence(poses, move=1.0, hold=0.5, start=start, t0=10 * S)
    assert np.allclose(seq.target(10 * S), start)  # no jump at the start
    assert np.allclose(seq.target(10 * S + S), poses[0])  # arrived
    assert np.allclose(seq.target(10 * S + 1.4 * S), poses[0])  # holding
    assert np.allclose(seq.target(10 * S + 2.5 * S), poses[1])
    assert np.allclose(seq.target(10 * S + 4.0 * S), poses[0])  # and around again


def test_default_poses_are_inside_the_leap_limits() -> None:
    model = hand_model("leap_right")
    for pose in (OPEN, CURL, SPREAD, PINCH):
        q = np.asarray(pose)
        assert q.shape == (16,)
        assert np.all(q >= model.q_lower) and np.all(q <= model.q_upper)
