"""The LEAP Hand driver against the servo emulator, through the real dynamixel-sdk."""

from __future__ import annotations

import contextlib
import logging
import math
import signal
import subprocess
import sys
import time
import uuid

import dynamixel_sdk as dxl
import numpy as np
import pytest
from waiting import until

from inhand.core import messages
from inhand.core.errors import DeviceLostError, UserError
from inhand.drivers import dxl_protocol as dp
from inhand.drivers.dxl_emulator import DxlEmulator
from inhand.drivers.leap import (
    Command,
    LeapConfig,
    LeapHand,
    LeapLoop,
    SafetyConfig,
    hand_model,
    model_to_pulses,
    motor_of_joint,
    pulses_to_model,
)
from inhand.drivers.leap_driver import LeapDriver, health_type
from inhand.runtime.bus import Bus
from inhand.runtime.clock import make_clock
from inhand.runtime.node import NodeBus, NodeContext

MODEL = hand_model("leap_right")
LOWER, UPPER, MOTORS = MODEL.q_lower, MODEL.q_upper, MODEL.motor_ids
MS = 1_000_000  # ns
WAIT = 10.0  # s: a generous bound for things to happen, never a timing assertion
FAST = 1e6  # rad/s: a slew limit that never binds, for tests of where a command goes
PULSE = 2 * math.pi / 4096  # rad
# Bus Watchdog settings of the tests [ms]: the tests of anything else keep it off (a pause of
# the test process on a loaded machine must not stop the servos under them); the watchdog
# tests that want no expiry use the longest, those that stall on purpose a long one
NO_EXPIRY_MS, STALL_MS = 2540, 400


def _inside(fraction: np.ndarray) -> np.ndarray:
    return LOWER + fraction * (UPPER - LOWER)


@pytest.fixture(autouse=True)
def _quick_thread_switch():
    """The emulator thread answers while the SDK polls the port in this process: let the GIL
    change hands every 0.5 ms instead of 5 ms (a separate process needs no such thing)."""
    before = sys.getswitchinterval()
    sys.setswitchinterval(0.0005)
    yield
    sys.setswitchinterval(before)


@pytest.fixture
def emu():
    rng = np.random.default_rng(0)
    q0 = _inside(rng.uniform(0.2, 0.8, 16))  # model order
    positions = np.zeros(16)
    positions[list(MOTORS)] = model_to_pulses(q0)  # by motor ID
    emulator = DxlEmulator(ids=range(16), positions=positions).start()
    emulator.q0 = q0
    try:
        yield emulator
    finally:
        emulator.stop()


def _hand(emu, **config) -> LeapHand:
    """A hand on the emulator, its bus watchdog off unless `watchdog_ms` is given."""
    return LeapHand(LeapConfig(port=emu.port, **{"watchdog_ms": 0, **config}), LOWER, UPPER,
                    MOTORS)


@pytest.fixture
def hand(emu):
    h = _hand(emu)
    h.connect()
    try:
        yield h
    finally:
        h.close()


def _goals(emu, hand: LeapHand) -> np.ndarray:
    """The servos' goal positions in model order [pulses], after every packet sent so far
    was handled (a sync write has no reply: a read behind it is the barrier)."""
    hand.read()
    return np.array([emu.get(m, "goal_position") for m in MOTORS])


def test_angle_convention() -> None:
    assert model_to_pulses(np.zeros(1))[0] == 2048  # hardware = model + pi
    assert pulses_to_model(np.array([3072]))[0] == pytest.approx(math.pi / 2)
    q = np.linspace(-2, 2, 16)
    assert np.allclose(pulses_to_model(model_to_pulses(q)), q, atol=math.pi / 4096)


def test_model_joints_map_onto_all_motors() -> None:
    assert sorted(MOTORS) == list(range(16))
    assert MOTORS == tuple(motor_of_joint(n) for n in MODEL.joint_names)
    scene = hand_model(scene="leap_open_door")  # the scene's motor_ids agree with the names
    assert scene.motor_ids == MOTORS and scene.joint_names == MODEL.joint_names
    assert np.array_equal(scene.q_lower, LOWER) and np.array_equal(scene.q_upper, UPPER)
    assert motor_of_joint("if_side") == 0 and motor_of_joint("if_flex") == 1
    assert motor_of_joint("th_ipl") == 15
    assert np.all(LOWER < UPPER)
    with pytest.raises(UserError, match=r"on a wrist .*no arm driver") as info:
        hand_model(scene="leap_open_door_wrist")      # an arm's joints: not the LEAP's
    assert "\n" not in str(info.value)


def test_connect_configures_every_servo(emu, hand) -> None:
    for m in range(16):
        side = m in (0, 4, 8)
        assert emu.get(m, "operating_mode") == 5
        assert emu.get(m, "return_delay_time") == 0
        assert emu.get(m, "position_p_gain") == (600 if side else 800)
        assert emu.get(m, "position_d_gain") == (150 if side else 200)
        assert emu.get(m, "position_i_gain") == 0
        assert emu.get(m, "goal_current") == 350
    assert set(emu.torque().values()) == {1}
    assert hand.fast  # the emulated firmware answers the fast sync read
    assert np.allclose(pulses_to_model(_goals(emu, hand)), emu.q0, atol=1e-3)  # holds still


def test_missing_servo_is_a_clear_error(emu) -> None:
    emu.silence(11)
    with pytest.raises(UserError, match=r"servos \[11\] do not answer"):
        _hand(emu).connect()


def test_plain_sync_read_when_fast_is_not_answered() -> None:
    with DxlEmulator(ids=range(16), fast_sync_read=False) as emu:
        h = _hand(emu)
        state = h.connect()
        try:
            assert not h.fast
            assert np.allclose(state.q, 0.0)  # 2048 pulses everywhere
        finally:
            h.close()


def test_positions_round_trip_with_the_offset(emu, hand) -> None:
    state = hand.read()
    assert np.allclose(state.q, emu.q0, atol=2 * math.pi / 4096)  # per joint, model order
    q = _inside(np.linspace(0.1, 0.9, 16))
    assert hand.write(q) == 0
    assert np.array_equal(_goals(emu, hand), model_to_pulses(q))
    assert np.array_equal(_goals(emu, hand) - 2048, np.round(q * 4096 / (2 * math.pi)))


def test_limits_clip_and_count(emu, hand) -> None:
    q = _inside(np.full(16, 0.5))
    q[[0, 5, 13]] = [UPPER[0] + 1.0, LOWER[5] - 0.5, 10.0]
    assert hand.write(q) == 3
    sent = pulses_to_model(_goals(emu, hand))
    assert np.all(sent >= LOWER - 1e-3) and np.all(sent <= UPPER + 1e-3)
    assert sent[0] == pytest.approx(UPPER[0], abs=1e-3)
    assert sent[5] == pytest.approx(LOWER[5], abs=1e-3)
    assert hand.clipped_joints == 3
    before = _goals(emu, hand)
    with pytest.raises(ValueError):
        hand.write(np.full(16, np.nan))
    assert np.array_equal(_goals(emu, hand), before)  # nothing sent


def _loop(hand: LeapHand, **safety) -> LeapLoop:
    return LeapLoop(hand, SafetyConfig(**safety), hand.read())


def test_fresh_command_then_stale_holds(emu, hand) -> None:
    loop = _loop(hand, max_joint_speed=FAST)
    q_d = _inside(np.full(16, 0.3))
    t0 = 1000 * MS
    assert loop.cycle(t0 + 10 * MS, Command(t0, 1, q_d)) is not None
    assert np.array_equal(_goals(emu, hand), model_to_pulses(q_d))
    state = loop.cycle(t0 + 101 * MS, Command(t0, 1, q_d))  # > 3 x 1/30 s old
    assert loop.take()[0]["stale"] == 1
    assert np.array_equal(_goals(emu, hand), model_to_pulses(np.clip(state.q, LOWER, UPPER)))


def test_bad_commands_are_rejected_or_clipped(emu, hand) -> None:
    loop = _loop(hand, max_joint_speed=FAST)
    before = _goals(emu, hand)
    loop.cycle(5 * MS, Command(0, 1, np.full(16, np.inf)))
    loop.cycle(6 * MS, Command(0, 2, np.zeros(3)))
    counts, _ = loop.take()
    assert counts["rejected"] == 2
    assert np.abs(_goals(emu, hand) - before).max() <= 1  # still holding
    wild = np.full(16, 5.0)
    loop.cycle(7 * MS, Command(0, 3, wild))
    assert loop.take()[0]["clipped"] == 1
    assert np.array_equal(_goals(emu, hand), model_to_pulses(UPPER))


@pytest.mark.parametrize("fault", ["drop", "corrupt"])
def test_lost_or_corrupt_reply_is_retried(emu, hand, fault) -> None:
    loop = _loop(hand)
    (emu.drop_replies if fault == "drop" else emu.corrupt_replies)(1)
    assert loop.cycle(10 * MS, None) is None  # no exception, no state
    assert loop.failures == 1
    assert loop.cycle(20 * MS, None) is not None  # the next cycle works again
    counts, events = loop.take()
    assert (counts["comm_error"], loop.failures, loop.lost, events) == (1, 0, False, [])
    assert set(emu.torque().values()) == {1}


def test_silent_servo_leads_to_safe_stop(emu, hand) -> None:
    loop = _loop(hand, max_retries=2)
    emu.silence(7)
    for k in range(3):
        assert loop.cycle((k + 1) * 10 * MS, None) is None
    assert loop.lost
    counts, events = loop.take()
    assert counts["comm_error"] == 3 and counts["comm_lost"] == 1
    assert len(events) == 1 and events[0][0] == "safe_stop" and "[7]" in events[0][1]
    assert loop.fault == events[0][1]  # the owner stops on it
    torque = emu.torque()
    assert torque.pop(7) == 1 and set(torque.values()) == {0}  # all reachable ones off
    assert loop.cycle(100 * MS, None) is None  # stays stopped, quietly


def test_overload_is_a_fault_reported_once_and_the_hand_holds(emu, hand) -> None:
    loop = _loop(hand, max_joint_speed=FAST)
    loop.cycle(0, None)  # first health read
    assert loop.fault is None
    emu.set_hardware_error(MOTORS[2], dp.HW_OVERLOAD)
    assert loop.cycle(10 * MS, None) is not None  # the alert bit triggers a health read
    counts, events = loop.take()
    assert counts["hw_error"] == 1
    assert events[0][0] == "hw_error" and f"motor {MOTORS[2]}" in events[0][1]
    assert "overload" in events[0][1] and loop.fault == events[0][1]
    assert loop.hw_error[2] == dp.HW_OVERLOAD
    held = _goals(emu, hand)
    assert loop.cycle(20 * MS, Command(20 * MS, 1, _inside(np.full(16, 0.9)))) is not None
    assert np.array_equal(_goals(emu, hand), held)  # commands are ignored after a fault
    assert loop.take()[0]["hw_error"] == 0  # reported once


def test_an_error_outside_the_shutdown_mask_is_a_warning_and_the_run_goes_on(emu, hand
                                                                           ) -> None:
    loop = _loop(hand, max_joint_speed=FAST)
    loop.cycle(0, None)
    assert set(hand.shutdown.tolist()) == {0x34}             # the XC330's default mask
    emu.set_hardware_error(MOTORS[6], dp.HW_INPUT_VOLTAGE)   # not in it: the torque stays on
    assert loop.cycle(10 * MS, None) is not None
    counts, events = loop.take()
    assert (counts["hw_warning"], counts["hw_error"], loop.fault) == (1, 0, None)
    assert events[0][0] == "hw_warning" and "input voltage" in events[0][1]
    assert f"motor {MOTORS[6]}" in events[0][1] and "keeps its torque" in events[0][1]
    q_d = _inside(np.full(16, 0.6))
    loop.cycle(20 * MS, Command(20 * MS, 1, q_d))
    assert np.array_equal(_goals(emu, hand), model_to_pulses(q_d))   # still followed
    assert set(emu.torque().values()) == {1}


def test_the_shutdown_mask_is_the_servos_own(emu) -> None:
    with _quiet_sdk(emu) as (port, ph):                      # input voltage shuts servo 6 down
        assert ph.write1ByteTxRx(port, MOTORS[6], 63, 0x35) == (dxl.COMM_SUCCESS, 0)
    h = _hand(emu)
    loop = LeapLoop(h, SafetyConfig(), h.connect())
    try:
        assert h.shutdown[6] == 0x35 and h.shutdown[5] == 0x34
        loop.cycle(0, None)
        emu.set_hardware_error(MOTORS[6], dp.HW_INPUT_VOLTAGE)
        assert emu.get(MOTORS[6], "torque_enable") == 0      # the firmware shut it down
        loop.cycle(10 * MS, None)
        counts, _ = loop.take()
        assert counts["hw_error"] == 1 and "input voltage" in (loop.fault or "")
    finally:
        h.close()


def test_temperatures_are_read_and_warned(emu, hand) -> None:
    loop = _loop(hand, temperature_warn=60.0)
    emu.set_temperature(MOTORS[4], 65.0)
    loop.cycle(0, None)
    assert loop.temperature[4] == 65 and loop.temperature[0] < 40
    assert loop.take()[0]["overtemp"] == 1


def test_safe_stop_holds_then_torque_off(emu, hand) -> None:
    loop = _loop(hand)
    loop.cycle(10 * MS, Command(0, 1, _inside(np.full(16, 0.7))))
    loop.hold()
    held = pulses_to_model(_goals(emu, hand))
    assert np.allclose(held, np.clip(hand.read().q, LOWER, UPPER), atol=0.05)
    assert loop.torque_off() == []
    assert set(emu.torque().values()) == {0}


def test_close_turns_the_torque_off(emu) -> None:
    h = _hand(emu)
    h.connect()
    assert set(emu.torque().values()) == {1}
    assert h.close() == []
    assert set(emu.torque().values()) == {0}


@pytest.mark.parametrize(("field", "value", "named"), [
    ("goal_current", 0, "goal_current must be whole mA from 1 to 2352"),
    ("goal_current", 5000, "goal_current must be whole mA from 1 to 2352"),
    ("goal_current", "350", "goal_current must be whole mA"),
    ("watchdog_ms", 150, "watchdog_ms must be 0 .off. or a multiple of 20 up to 2540"),
    ("watchdog_ms", 3000, "watchdog_ms must be 0 .off. or a multiple of 20"),
    ("max_joint_speed", 0, "max_joint_speed must be a number > 0"),
    ("max_joint_speed", float("nan"), "max_joint_speed must be a number > 0"),
    ("command_period", None, "command_period must be a number > 0"),
    ("stale_periods", None, "stale_periods must be a number > 0"),
    ("stale_periods", 0, "stale_periods must be a number > 0"),
    ("health_period", None, "health_period must be a number > 0"),
    ("health_period", -1.0, "health_period must be a number > 0"),
    ("temperature_warn", None, "temperature_warn must be a number"),
    ("temperature_warn", float("inf"), "temperature_warn must be a number"),
    ("max_retries", -1, "max_retries must be a whole number >= 0"),
    ("max_retries", 2.5, "max_retries must be a whole number >= 0"),
    ("hold_time", None, "hold_time must be a number >= 0"),
    ("hold_time", -0.5, "hold_time must be a number >= 0"),
    ("kp", None, "kp must be a whole number >= 0 and <= 16383"),
    ("kd", 20000, "kd must be a whole number >= 0 and <= 16383"),
    ("side_scale", 0, "side_scale must be a number > 0"),
    ("side_ids", "0,4,8", "side_ids must be a list of motor IDs"),
    ("fast_read", "yes", "fast_read must be true or false"),
    ("latency_timer_ms", None, "latency_timer_ms must be a number >= 0"),
    ("connect_timeout", -1, "connect_timeout must be a number >= 0"),
    ("torque_constant", 0, "torque_constant must be a number > 0"),
    ("baud", None, "baud must be a whole number > 0"),
    ("port", None, "port must be a device path"),
    ("model", None, "model must be a name or a path"),
    ("motor_ids", None, "motor_ids must be a list of motor IDs"),
])
def test_bad_settings_are_one_line_errors_before_connecting(field, value, named) -> None:
    clock = make_clock("wall")
    params = {"port": "/nonexistent/tty", field: value}      # never opened
    ctx = NodeContext(name="leap", run_id="t", params=params, bus=None, clock=clock,
                      log=logging.getLogger("test.leap"), period=0.01)
    with pytest.raises(UserError, match=named) as info:
        LeapDriver(ctx)
    assert "\n" not in str(info.value) and repr(value) in str(info.value)


def test_a_node_period_the_watchdog_would_stop_is_refused_before_connecting() -> None:
    ctx = NodeContext(name="leap", run_id="t", params={"port": "/nonexistent/tty"}, bus=None,
                      clock=make_clock("wall"), log=logging.getLogger("test.leap"), period=0.06)
    with pytest.raises(UserError, match=r"^leap: the node's period 0.06 s is too long for the "
                       r"servos' bus watchdog: at most 0.05 s \(half of watchdog_ms 100\)$"):
        LeapDriver(ctx)


def test_a_node_that_fails_after_connecting_turns_the_torque_off(emu) -> None:
    ctx = NodeContext(name="leap", run_id="t", params={"port": emu.port}, bus=None,  # no bus
                      clock=make_clock("wall"), log=logging.getLogger("test.leap"), period=0.01)
    with pytest.raises(AttributeError):
        LeapDriver(ctx)
    assert set(emu.torque().values()) == {0}


def test_goals_approach_a_far_command_at_the_slew_limit(emu, hand) -> None:
    loop = _loop(hand, max_joint_speed=2.0)
    loop.cycle(0, None)
    start = pulses_to_model(_goals(emu, hand))
    far = np.clip(start + 0.5, LOWER, UPPER)                 # up to 0.5 rad away
    goals = []
    for k in range(1, 30):                                   # 10 ms cycles
        loop.cycle(k * 10 * MS, Command(k * 10 * MS, k, far))
        goals.append(pulses_to_model(_goals(emu, hand)))
    moves = np.abs(np.diff(np.vstack([start, goals]), axis=0))
    assert moves.max() <= 2.0 * 0.010 + 2 * math.pi / 4096  # 2 rad/s x 10 ms, one pulse
    assert moves[:5].max() > 0.015                           # and it does move at that speed
    assert np.allclose(goals[-1], far, atol=2 * math.pi / 4096)   # 0.5 rad in 0.25 s: there
    assert loop.take()[0]["slewed"] > 0                      # the far commands were counted
    loop.cycle(300 * MS, Command(300 * MS, 99, far))
    assert loop.take()[0]["slewed"] == 0                     # one within reach is not


def test_a_stalled_loop_does_not_jump_when_it_resumes(emu, hand) -> None:
    loop = _loop(hand, max_joint_speed=2.0, stale_periods=100)   # 10 ms cycles
    far = np.clip(loop.target + 0.5, LOWER, UPPER)
    loop.cycle(10 * MS, Command(10 * MS, 1, far))
    before = pulses_to_model(_goals(emu, hand))
    loop.cycle(2000 * MS, Command(10 * MS, 1, far))          # 2 s later: two cycles' worth
    step = np.abs(pulses_to_model(_goals(emu, hand)) - before).max()
    assert 0.03 < step <= 2.0 * 0.020 + PULSE


def test_a_command_stamped_in_the_future_goes_stale_on_the_drivers_clock(emu, hand) -> None:
    loop = _loop(hand, max_joint_speed=FAST)
    q_d = _inside(np.full(16, 0.3))
    future = Command(3600_000 * MS, 1, q_d)                  # an hour ahead
    loop.cycle(1000 * MS, future)
    assert np.array_equal(_goals(emu, hand), model_to_pulses(q_d))  # taken on arrival
    state = loop.cycle(1101 * MS, future)                    # > 3/30 s after it arrived
    counts, _ = loop.take()
    assert counts["future_stamp"] == 1 and counts["stale"] == 1
    assert np.array_equal(_goals(emu, hand), model_to_pulses(np.clip(state.q, LOWER, UPPER)))


def _watchdogs(emu) -> set[int]:
    return {emu.get(m, "bus_watchdog") for m in range(16)}


def _watched(emu, watchdog_ms: int, **safety) -> tuple[LeapHand, LeapLoop]:
    h = _hand(emu, watchdog_ms=watchdog_ms)
    return h, LeapLoop(h, SafetyConfig(**safety), h.connect())


def test_the_loop_arms_the_watchdog_and_close_clears_it(emu) -> None:
    h, loop = _watched(emu, NO_EXPIRY_MS)
    assert _watchdogs(emu) == {0}                            # connect leaves it off
    loop.cycle(10 * MS, None)
    assert _watchdogs(emu) == {127}                          # 2540 ms
    assert h.close() == []
    until(lambda: _watchdogs(emu) == {0})


def test_no_watchdog_when_it_is_off(emu, hand) -> None:
    loop = _loop(hand)
    loop.cycle(10 * MS, None)
    assert _watchdogs(emu) == {0}


def _stall_until_every_servo_stopped(emu, loop: LeapLoop, far: np.ndarray) -> np.ndarray:
    """One cycle toward `far` (it arms the watchdog), then nothing until every servo stopped;
    returns where they stopped [pulses] (n,) by motor ID."""
    loop.cycle(10 * MS, Command(10 * MS, 1, far))
    assert emu.watchdog_trips() == []
    until(lambda: _watchdogs(emu) == {-1})                   # the driver stalls meanwhile
    assert sorted(i for i, _ in emu.watchdog_trips()) == list(range(16))
    return emu.positions()


def test_a_stall_expires_the_watchdog_and_the_loop_recovers(emu) -> None:
    h, loop = _watched(emu, STALL_MS, max_joint_speed=FAST)
    try:
        stopped = _stall_until_every_servo_stopped(emu, loop, _inside(np.full(16, 0.95)))
        state = loop.cycle(20 * MS, Command(20 * MS, 2, _inside(np.full(16, 0.6))))
        counts, events = loop.take()
        assert counts["watchdog"] == 1
        assert [kind for kind, _ in events] == ["watchdog"] and "pause" in events[0][1]
        assert _watchdogs(emu) == {20}                       # armed again
        held = model_to_pulses(np.clip(state.q, LOWER, UPPER))
        assert np.array_equal(_goals(emu, h), held)          # holds what it measured
        assert np.abs(emu.positions() - stopped).max() <= 1  # where it stopped
        q_d = _inside(np.full(16, 0.7))
        loop.cycle(30 * MS, Command(30 * MS, 3, q_d))        # the next new command
        assert np.array_equal(_goals(emu, h), model_to_pulses(q_d))   # goals accepted again
    finally:
        h.close()


@pytest.mark.parametrize("lost", ["state read", "watchdog read"])
def test_a_pause_whose_cycle_fails_is_checked_once_the_link_is_back(emu, lost) -> None:
    """Issue #15: after a long pause the cycle's state read or its watchdog read can go
    unanswered (a loaded machine stalls the servos' side too); the next cycles' own pauses
    are short, and the expired watchdogs must not wait for the health read (1 s later: the
    servos frozen meanwhile, the commands ran ahead of them, and on the recovery the fingers
    swept to them and flicked the door handle)."""
    h, loop = _watched(emu, STALL_MS, max_joint_speed=FAST)
    try:
        _stall_until_every_servo_stopped(emu, loop, _inside(np.full(16, 0.95)))
        emu.drop_replies(1, after=0 if lost == "state read" else 1)
        assert loop.cycle(20 * MS, None) is None             # failed before its watchdog check
        assert loop.take()[0]["comm_error"] == 1
        assert loop.cycle(30 * MS, None) is not None         # the link back (short pauses now)
        assert loop.take()[0]["watchdog"] == 0
        assert loop.cycle(40 * MS, None) is not None         # no health read due
        counts, events = loop.take()
        assert counts["watchdog"] == 1
        assert [kind for kind, _ in events] == ["watchdog"] and "pause" in events[0][1]
        assert _watchdogs(emu) == {20}                       # armed again
        q_d = _inside(np.full(16, 0.7))
        loop.cycle(50 * MS, Command(50 * MS, 2, q_d))        # the next new command
        assert np.array_equal(_goals(emu, h), model_to_pulses(q_d))   # goals accepted again
    finally:
        h.close()


def test_a_stall_inside_a_bus_call_counts_as_a_pause(emu, monkeypatch) -> None:
    """The driver's process descheduled after the loop decided to send its goals and before
    the packet left (a loaded machine): the servos heard nothing for that long, and the loop
    must count it as a pause, not learn of the expiry from a health read up to 1 s later."""
    h, loop = _watched(emu, STALL_MS, max_joint_speed=FAST)
    try:
        loop.cycle(10 * MS, None)                            # arms the watchdogs
        send = h.write

        def late_write(q_d: np.ndarray) -> int:
            until(lambda: _watchdogs(emu) == {-1})           # stalled before the packet left
            return send(q_d)

        monkeypatch.setattr(h, "write", late_write)
        assert loop.cycle(20 * MS, None) is not None
        monkeypatch.setattr(h, "write", send)
        loop.cycle(30 * MS, None)                            # a short pause, no health read due
        counts, events = loop.take()
        assert counts["watchdog"] == 1
        assert [kind for kind, _ in events] == ["watchdog"] and "pause" in events[0][1]
        q_d = _inside(np.full(16, 0.7))
        loop.cycle(40 * MS, Command(40 * MS, 2, q_d))        # the next new command
        assert np.array_equal(_goals(emu, h), model_to_pulses(q_d))   # goals accepted again
    finally:
        h.close()


def test_a_failed_recovery_is_reported_and_finished_on_the_next_cycle(emu) -> None:
    h, loop = _watched(emu, STALL_MS, max_joint_speed=FAST)
    try:
        _stall_until_every_servo_stopped(emu, loop, _inside(np.full(16, 0.6)))
        # the cycle's state and watchdog reads are answered, then every reply of the re-arm
        # is lost (3 tries of a sync read and 16 single reads each): the re-arm fails
        emu.drop_replies(3 * 17, after=2)
        assert loop.cycle(20 * MS, None) is None
        counts, events = loop.take()
        assert (counts["comm_error"], counts["watchdog"]) == (1, 1)
        assert [kind for kind, _ in events] == ["watchdog"]   # reported all the same
        off = dxl.GroupSyncWrite(h.port, h.ph, 98, 1)         # as if the arming never came
        for m in range(16):
            off.addParam(m, [0])
        assert off.txPacket() == dxl.COMM_SUCCESS
        h.port.is_using = False
        assert loop.cycle(30 * MS, None) is not None           # no pause, no health read due
        assert _watchdogs(emu) == {20}                         # armed again all the same
        assert loop.take()[0]["watchdog_rearmed"] == 1
    finally:
        h.close()


def test_a_watchdog_found_off_by_the_health_read_is_armed_again(emu) -> None:
    h, loop = _watched(emu, NO_EXPIRY_MS, health_period=0.05)
    try:
        loop.cycle(10 * MS, None)
        with _quiet_sdk(emu) as (port, ph):                  # a servo that lost its setting
            assert ph.write1ByteTxRx(port, MOTORS[3], 98, 0) == (dxl.COMM_SUCCESS, 0)
        loop.cycle(20 * MS, None)
        assert emu.get(MOTORS[3], "bus_watchdog") == 0       # not looked at yet
        loop.cycle(70 * MS, None)                            # the health read
        assert _watchdogs(emu) == {127}
        assert loop.take()[0]["watchdog_rearmed"] == 1
    finally:
        h.close()


def test_a_servo_back_on_the_bus_with_its_watchdog_expired_is_found(emu) -> None:
    h, loop = _watched(emu, STALL_MS, max_retries=1000, health_period=0.05)
    try:
        loop.cycle(10 * MS, None)
        emu.silence(MOTORS[5])                               # it hears nothing meanwhile
        k = 2
        while not emu.watchdog_trips():
            loop.cycle(k * 10 * MS, None)                    # the loop's own pauses are short
            k += 1
        emu.silence(MOTORS[5], False)
        assert emu.get(MOTORS[5], "bus_watchdog") == -1
        for j in range(k, k + 20):                           # within a health period or two
            loop.cycle(j * 10 * MS, None)
        counts, events = loop.take()
        # found by the health read (or, on a loaded machine, after a long pause of the loop)
        assert counts["watchdog"] >= 1
        assert any(f"motors [{MOTORS[5]}]" in text for kind, text in events if kind == "watchdog")
        assert emu.get(MOTORS[5], "bus_watchdog") == 20
    finally:
        h.close()


def test_connect_after_a_killed_driver_does_not_follow_its_last_goal(emu) -> None:
    """A dead driver's servos stopped on their way to its last goal, their watchdogs expired:
    the next driver connects without moving them (it turns the torque off before clearing
    the watchdog, so none goes back to that goal) and its goals are accepted."""
    first, loop = _watched(emu, STALL_MS, max_joint_speed=FAST)
    stopped = _stall_until_every_servo_stopped(emu, loop, _inside(np.full(16, 0.95)))
    first.close_port()                                       # died: no torque off
    second = _hand(emu)
    state = second.connect()
    try:
        assert np.abs(emu.positions() - stopped).max() <= 1  # [pulses]: nothing moved
        assert np.all(np.isfinite(state.q)) and _watchdogs(emu) == {0}
        q_d = _inside(np.full(16, 0.5))
        second.write(q_d)
        assert np.array_equal(_goals(emu, second), model_to_pulses(q_d))
        assert set(emu.torque().values()) == {1}
    finally:
        second.close()


@pytest.mark.slow
def test_sigkill_of_the_driver_node_stops_every_servo_within_200_ms(emu, node_bus) -> None:
    """The issue asked for every servo's torque off within 200 ms of a SIGKILL; the firmware's
    Bus Watchdog does not do that: it stops the servo (torque on, holding) and refuses goals.
    That is asserted, from the emulator's own time stamps: each servo stopped 100 ms (the
    driver's setting) after the last packet it heard, which was before the process was gone."""
    from inhand.runtime.launchfile import NodeSpec

    spec = NodeSpec(name="leap", target="leap", kind="driver", period=0.01, budget=0.01,
                    params={"port": emu.port, "model": "leap_right"})
    proc = subprocess.Popen([sys.executable, "-P", "-m", "inhand.runtime.host", "--run-id",
                             node_bus.run_id, "--spec", spec.to_json()],
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while _watchdogs(emu) != {5}:                        # armed: 100 ms
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
            time.sleep(0.02)
        time.sleep(0.3)                                      # a few cycles
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        gone = time.monotonic()
        until(lambda: _watchdogs(emu) == {-1})
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stderr.close()
    last_trip = dict(emu.watchdog_trips())                   # motor -> its newest expiry
    heard = emu.heard()
    assert sorted(last_trip) == list(range(16))              # every servo stopped
    for m in range(16):
        assert heard[m] <= gone                              # its last packet: the driver's
        assert last_trip[m] == pytest.approx(heard[m] + 0.100, abs=1e-9)   # 100 ms later
    assert set(emu.torque().values()) == {1}                 # the firmware holds, torque on
    with _quiet_sdk(emu) as (port, ph):                      # a goal written now is refused
        assert ph.write4ByteTxRx(port, 3, 116, 2048) == (dxl.COMM_SUCCESS, dp.ERR_DATA_RANGE)
        assert ph.read1ByteTxRx(port, 3, 98) == (255, dxl.COMM_SUCCESS, 0)   # -1


@contextlib.contextmanager
def _quiet_sdk(emu):
    port = dxl.PortHandler(emu.port)
    assert port.openPort() and port.setBaudRate(4_000_000)
    try:
        yield port, dxl.PacketHandler(2.0)
    finally:
        port.closePort()


def test_the_bring_up_tool_refuses_a_rate_the_watchdog_would_stop() -> None:
    import argparse

    from inhand.commands import leap as tool

    parser = argparse.ArgumentParser()
    tool.add_arguments(parser)
    args = parser.parse_args(["--port", "/nonexistent/tty", "--rate", "5"])
    with pytest.raises(UserError, match=r"--rate must be at least 20 cycles per second: the "
                                        r"servos' bus watchdog stops them after 100 ms"):
        tool.run(args)


@pytest.mark.slow
def test_sigterm_leaves_every_servo_torque_off(emu) -> None:
    proc = subprocess.Popen([sys.executable, "-P", "-m", "inhand.commands.cli", "leap",
                             "--port", emu.port],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.startswith("connected"), line + proc.stderr.read()
        assert set(emu.torque().values()) == {1}
        time.sleep(0.2)  # a few cycles
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()
    assert set(emu.torque().values()) == {0}


@pytest.fixture
def node_bus():
    bus = Bus("t" + uuid.uuid4().hex[:10])
    try:
        yield bus
    finally:
        bus.close()


def _driver(emu, bus: Bus, **params) -> LeapDriver:
    """The driver node on the emulator, its bus watchdog off unless `watchdog_ms` is given."""
    clock = make_clock("wall")
    params = {"port": emu.port, "watchdog_ms": 0, **params}
    ctx = NodeContext(name="leap", run_id=bus.run_id, params=params,
                      bus=NodeBus(bus, clock, "leap", LeapDriver.topics_for(params)), clock=clock,
                      log=logging.getLogger("test.leap"), period=0.01)
    return LeapDriver(ctx)


def test_driver_node_publishes_state_and_follows_commands(emu, node_bus) -> None:
    node = _driver(emu, node_bus, max_joint_speed=FAST)
    try:
        states = node_bus.subscriber("joint_state", messages.joint_state(16))
        health = node_bus.subscriber("leap_health", health_type(16))
        commands = node_bus.publisher("joint_command", messages.joint_command(16))
        q_d = _inside(np.full(16, 0.4))
        rec = commands.loan()
        rec["q_d"] = q_d
        commands.publish(stamp=node.ctx.clock.now())
        assert node.command.wait_for_seq(1, WAIT)
        node.step(node.ctx.clock.now())
        assert states.wait_for_seq(1, WAIT)
        assert np.allclose(states.latest()["q"], emu.q0, atol=2 * math.pi / 4096)
        assert np.array_equal(_goals(emu, node.loop.hand), model_to_pulses(q_d))
        assert health.wait_for_seq(1, WAIT)  # the first cycle reads the temperatures
        h = health.latest()
        assert tuple(h["motor_ids"]) == MOTORS and np.all(h["temperature"] > 20)
    finally:
        node.close()
    assert set(emu.torque().values()) == {0}


def test_driver_node_fails_on_a_lost_link_after_its_event(emu, node_bus) -> None:
    node = _driver(emu, node_bus, max_retries=1)
    events = node_bus.subscriber("events/leap", messages.event(), queue=8)
    try:
        emu.silence(3)
        node.step(node.ctx.clock.now())  # a failed cycle: retried
        with pytest.raises(DeviceLostError, match=r"^leap: serial link to the LEAP hand lost"):
            node.step(node.ctx.clock.now())  # the supervisor sees the node fail
        assert events.wait_for_seq(1, WAIT)
        (event,) = events.take()
        assert event["kind"] == b"safe_stop" and b"[3]" in event["text"].item()
        assert node.counters["comm_lost"] == 1 and node.counters["comm_error"] == 2
    finally:
        node.close()


def test_driver_node_safe_stop_holds_then_turns_torque_off(emu, node_bus) -> None:
    node = _driver(emu, node_bus, hold_time=0.05)
    try:
        node.safe_stop()
        until(lambda: set(emu.torque().values()) == {0})
    finally:
        node.close()


def test_driver_node_keeps_the_watchdog_fed_while_the_safe_stop_holds(emu, node_bus) -> None:
    node = _driver(emu, node_bus, watchdog_ms=STALL_MS, hold_time=1.0)
    try:
        node.step(node.ctx.clock.now())                      # arms it
        assert _watchdogs(emu) == {20}
        node.safe_stop()                                     # the node steps no more
        until(lambda: set(emu.torque().values()) == {0})     # after the hold time
        assert emu.watchdog_trips() == []                    # fed all along the hold
    finally:
        node.close()
    until(lambda: _watchdogs(emu) == {0})                   # cleared once the torque is off


@pytest.mark.parametrize("read", ["shutdown masks", "present state"])
def test_a_lost_reply_to_a_read_while_connecting_is_asked_again(emu, read) -> None:
    """The connect's last two reads (the Shutdown masks, then the present state; only the 16
    torque-on acknowledgements come after them) each survive one lost reply: a busy host or a
    noisy cable at start-up does not fail the start."""
    before = emu.stats.replies + emu.stats.dropped
    first = _hand(emu)
    first.connect()
    per_connect = emu.stats.replies + emu.stats.dropped - before
    first.close()
    lost = per_connect - 16 - (2 if read == "shutdown masks" else 1)
    emu.drop_replies(1, after=lost)
    dropped = emu.stats.dropped
    hand = _hand(emu)
    hand.connect()
    assert emu.stats.dropped == dropped + 1              # that read's reply was lost
    assert set(emu.torque().values()) == {1}
    assert np.allclose(pulses_to_model(_goals(emu, hand)), emu.q0, atol=1e-3)
    hand.close()


def test_a_lost_ping_reply_is_asked_again(emu) -> None:
    emu.drop_replies(2)                  # the first two pings go unanswered
    hand = _hand(emu)
    hand.connect()
    assert set(emu.torque().values()) == {1}
    hand.close()
