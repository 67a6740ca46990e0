"""Clocks, the lockstep schedule and the tick/reply records."""

import threading

import pytest

from inhand.core.errors import UserError
from inhand.runtime.clock import (
    CONTROL,
    DONE,
    MAX_TOPICS,
    LockstepClock,
    LockstepSchedule,
    WallClock,
    get_seqs,
    make_clock,
    put_seqs,
)


def test_schedule_orders_by_due_time_then_given_order() -> None:
    s = LockstepSchedule([("sensor", 1 / 60), ("controller", 1 / 30), ("planner", 0.1)])
    ticks = [s.pop() for _ in range(10)]
    assert ticks[:3] == [(0, "sensor"), (0, "controller"), (0, "planner")]
    # harmonic rates meet exactly: sensor tick 2 and controller tick 1 share t = 1/30 s
    assert ticks[3:6] == [(16666667, "sensor"), (33333333, "sensor"), (33333333, "controller")]
    assert ticks[-1] == (83333333, "sensor") and s.peek() == (100000000, "sensor")
    assert [s.pop() for _ in range(3)] == [(100000000, n) for n in ("sensor", "controller",
                                                                    "planner")]
    times = [t for t, _ in ticks]
    assert times == sorted(times)


def test_schedule_has_no_drift_over_long_runs() -> None:
    s = LockstepSchedule([("a", 1 / 30)])
    for _ in range(30 * 3600):
        t, _ = s.pop()
    assert t == round((30 * 3600 - 1) / 30 * 1e9)


def test_seqs_round_trip_through_control_and_done_records() -> None:
    seqs = {"joint_state": 7, "status/sensor": 2, "plan": 1 << 40}
    for mtype in (CONTROL, DONE):
        rec = mtype.zeros()
        put_seqs(rec, seqs)
        assert get_seqs(rec) == seqs
    with pytest.raises(UserError, match="at most"):
        put_seqs(CONTROL.zeros(), {f"t{i}": i for i in range(MAX_TOPICS + 1)})


def test_lockstep_clock_moves_only_forward_through_ticks() -> None:
    clock = make_clock("lockstep")
    assert isinstance(clock, LockstepClock) and clock.now() == 0
    clock.advance(5)
    assert clock.now() == 5
    with pytest.raises(ValueError, match="cannot go back"):
        clock.advance(4)


def test_wall_clock_sleep_until_wakes_on_event() -> None:
    clock = make_clock("wall")
    assert isinstance(clock, WallClock)
    wake = threading.Event()
    threading.Timer(0.05, wake.set).start()
    clock.sleep_until(clock.now() + 600 * 10**9, wake)   # would hang the test if not woken
    assert wake.is_set()
    before = clock.now()
    clock.sleep_until(before - 1)                          # a past deadline returns at once
    assert clock.now() >= before
