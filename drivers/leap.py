"""LEAP Hand device logic: 16 Dynamixel XC330-M288-T over dynamixel-sdk (Protocol 2.0, 4 Mbps).

`LeapHand` is the servo I/O and `LeapLoop` one driver cycle with its safety reactions, both
plain objects (no processes; tested against `inhand.drivers.dxl_emulator`);
`inhand.drivers.leap_driver.LeapDriver` is the thin node (entry point ``leap``) and
``inhand leap --port ...`` a bring-up tool (connect, hold, print the joints, torque off on
Ctrl-C / SIGTERM).

Angles: model angle = hardware angle - pi (hardware 2048 pulses = model 0; 4096 pulses/rev).
Joint order: the hand model's file order; `motor_ids[j]` is the motor of model joint j (LEAP
motors: index 0-3, middle 4-7, ring 8-11, thumb 12-15; per finger side, forward, PIP, DIP).
Every array of this module is in model order, shape (n,) with n = 16.

On connect: open the port (waiting up to `connect_timeout` for it to appear), ping every
motor, torque off, clear the Bus Watchdog (an expired one, left by a dead driver, refuses
goals; cleared with the torque off, a servo cannot move toward the dead driver's last goal),
operating mode 5 (current-based position), return delay 0, P/I/D gains (side joints scaled),
goal current, read the Shutdown masks, goal = present position (clipped), torque on. Per
cycle: one sync read of present current, velocity and position (addresses 126-135; the fast
sync read when the servos answer it, else the plain one) and one sync write of the goal
positions.

Bus Watchdog (address 98, ``watchdog_ms``, 0: off): `LeapLoop` arms it on its first cycle, so
a servo that hears nothing for longer (the driver killed, SIGKILL included, or stalled) stops
on its own. What the firmware does then (ROBOTIS e-manual, Bus Watchdog): the servo stops and
holds where it is with its torque ON (it does not turn the torque off), the watchdog reads -1
and the goal items refuse writes until 0 is written. The port measures the pauses between
the packets it writes (from the start of one write to the end of the next, so that a stall
of the driver's process just before or inside a write counts too), the longest since the
watchdogs were last read and set; after one longer than half the timeout (kept until then:
a loaded machine that stalls the driver often stalls the servos' side too and fails the
cycles after the pause; it is checked on the first cycle after one without a bus error, as
a late reply to a failed read would fail the watchdogs' read), at every health read and
after any recovery that did not finish, it reads the watchdogs: an expired one is counted
(``watchdog``), logged and reported as an event (before any bus call), and recovered: the
clear and the goals = the measured position in one write (back to back on the wire, so the
servo has no time to follow its old goal), then re-armed; it then holds until the next new
command. A watchdog reading anything else than the configured timeout (a re-arm that failed)
is armed again. Caveat: ROBOTIS reproduced (forum, XC330-T288-T, firmware 51) that 330-sized servos
set -1 but keep moving in current control; whether they stop in current-based position mode
is to be checked on the hand (docs/hardware.md).

Safety reactions (`LeapLoop`; the node forwards counts to its heartbeat and events to
``events/<node>``):
- a command older than ``stale_periods * command_period`` -> hold the measured position
  (count ``stale``); its age is judged on the driver's clock: from the earlier of its stamp
  and the driver's time when it arrived, so a command stamped in the future goes stale too
  (and is counted, ``future_stamp``); a command with NaN/Inf or the wrong size -> rejected,
  hold (``rejected``);
- a command outside the joint limits -> clipped to them, never sent (``clipped``);
- slew limit: the goal sent moves toward the command at most ``max_joint_speed`` [rad/s]
  (per cycle: that speed times the time since the last cycle, at most two cycle periods),
  so a jump in the commands (or a new command after a hold) is approached, not jumped to
  (a command farther than one command period at that speed is counted, ``slewed``);
- a failed read or write -> retried on the next cycles; after ``max_retries`` consecutive
  failures: hold, torque off, an event on ``events/<node>``, no more commands (``comm_lost``)
  and `LeapLoop.fault` set;
- a servo hardware error bit in its Shutdown mask (address 63, read on connect; by default
  overload, electrical shock, overheating: the firmware has turned that servo's torque off) ->
  an event and ``hw_error`` per new bit, hold, and `LeapLoop.fault` set; a bit outside it (by
  default input voltage, motor encoder: the servo keeps its torque) -> a warning event and
  ``hw_warning``, and the run goes on; temperatures are read every ``health_period``
  (``overtemp`` above ``temperature_warn``) and published with the error bits on
  ``leap_health``; the node fails on a fault (`DeviceLostError`), so the supervisor applies
  its ``on_crash`` policy (stop: the run stops, the other actuators safe-stop), and the
  node's shutdown turns the torque off;
- supervisor safe stop -> hold (the node keeps the bus watchdog fed, `LeapLoop.keep_alive`),
  then torque off after ``hold_time``; shutdown (``close``,
  also on SIGTERM through the node host) -> torque off.
"""

from __future__ import annotations

import contextlib
import logging
import math
import select
import termios
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeVar

import dynamixel_sdk as dxl
import numpy as np
import serial

from inhand.core.errors import UserError
from inhand.drivers.dxl_protocol import WATCHDOG_MAX, WATCHDOG_UNIT_MS, hw_error_text

T = TypeVar("T")

N_JOINTS = 16
PULSES_PER_REV = 4096
VELOCITY_UNIT = 0.229 * 2 * math.pi / 60  # rad/s per unit (XC330 Present Velocity)
# XC330-M288-T: stall torque 0.93 N m at 1.8 A (5 V) -> about 0.52 N m/A at the output
TORQUE_CONSTANT = 0.93 / 1.8

ADDR_RETURN_DELAY, ADDR_OPERATING_MODE, ADDR_SHUTDOWN, ADDR_TORQUE = 9, 11, 63, 64
ADDR_HW_ERROR, ADDR_D, ADDR_I, ADDR_P, ADDR_WATCHDOG = 70, 80, 82, 84, 98
ADDR_GOAL_CURRENT, ADDR_GOAL_POSITION = 102, 116
ADDR_PRESENT = 126  # current (2) + velocity (4) + position (4)
PRESENT_LEN = 10
ADDR_TEMPERATURE = 146
CURRENT_BASED_POSITION = 5
CURRENT_LIMIT_MAX = 2352  # mA, the XC330's Current Limit (38) range; Goal Current stays within it
GAIN_MAX = 16383  # the XC330's Position P/I/D Gain (80-85) range
ALERT = 0x80
PING_TRIES = 3  # pings of a servo before it counts as missing
# what the SDK raises on a broken port or a malformed reply (it indexes short packets)
_IO_ERRORS = (OSError, termios.error, ValueError, IndexError)

# LEAP motor of each joint of the model file (finger_flex / _side / _pip / _dip, thumb)
_FINGER_MOTORS = {"side": 0, "flex": 1, "pip": 2, "dip": 3}
_THUMB_MOTORS = {"th_cmc": 12, "th_axl": 13, "th_mcp": 14, "th_ipl": 15}


def motor_of_joint(name: str) -> int:
    """The LEAP motor ID of a joint of `models/mjcf/leap_right.xml` (by its name)."""
    if name in _THUMB_MOTORS:
        return _THUMB_MOTORS[name]
    finger, _, part = name.partition("_")
    base = {"if": 0, "mf": 4, "rf": 8}.get(finger)
    if base is None or part not in _FINGER_MOTORS:
        raise UserError(f"joint {name!r} is not a LEAP Hand joint (no motor ID known)")
    return base + _FINGER_MOTORS[part]


def model_to_pulses(q: np.ndarray) -> np.ndarray:
    """Model angles [rad] (n,) -> goal positions [pulses] (n,) int64 (hardware = model + pi)."""
    return np.round((np.asarray(q, float) + math.pi) * PULSES_PER_REV / (2 * math.pi)).astype(
        np.int64)


def pulses_to_model(p: np.ndarray) -> np.ndarray:
    """Present positions [pulses] (n,) -> model angles [rad] (n,)."""
    return np.asarray(p, float) * (2 * math.pi / PULSES_PER_REV) - math.pi


class DxlCommError(Exception):
    """A read or write on the servo bus failed (timeout, corrupt reply, port error)."""


def check_number(name: str, value: object, low: float = 0.0, *, inclusive: bool = False,
                 integer: bool = False, high: float = math.inf) -> None:
    """A setting `name` must be a finite number (a whole one if `integer`) above `low` (or at
    least `low` if `inclusive`) and at most `high`; else a one-line UserError."""
    kind = "a whole number" if integer else "a number"
    ok = isinstance(value, int if integer else int | float) and not isinstance(value, bool)
    ok = ok and math.isfinite(value) and (value >= low if inclusive else value > low)
    if not ok or value > high:
        bounds = " and ".join(([f"{'>=' if inclusive else '>'} {low:g}"] if low > -math.inf
                               else []) + ([f"<= {high:g}"] if high < math.inf else []))
        what = f"{kind} {bounds}" if bounds else kind
        raise UserError(f"leap: {name} must be {what}, got {value!r}")


def max_period(watchdog_ms: int) -> float:
    """The longest cycle period [s] the bus watchdog tolerates: half its timeout (inf: off)."""
    return watchdog_ms / 2000 if watchdog_ms else math.inf


@dataclass(frozen=True)
class LeapConfig:
    """Bus and servo settings (defaults: the LEAP Hand's)."""

    port: str = "/dev/ttyUSB0"
    baud: int = 4_000_000
    kp: int = 800
    ki: int = 0
    kd: int = 200
    side_ids: tuple[int, ...] = (0, 4, 8)  # side-to-side motors: P and D scaled (LEAP_Hand_API)
    side_scale: float = 0.75
    goal_current: int = 350  # mA
    fast_read: bool = True  # try the fast sync read first
    latency_timer_ms: float = 16.0  # the SDK's reply timeout allowance (2x this + 2 ms)
    connect_timeout: float = 5.0  # s to wait for the port to appear
    torque_constant: float = TORQUE_CONSTANT  # N m / A
    watchdog_ms: int = 100  # Bus Watchdog timeout, a multiple of 20 ms; 0: off

    def __post_init__(self) -> None:
        if not isinstance(self.port, str) or not self.port:
            raise UserError(f"leap: port must be a device path, got {self.port!r}")
        check_number("baud", self.baud, integer=True)
        for name in ("kp", "ki", "kd"):
            check_number(name, getattr(self, name), inclusive=True, integer=True, high=GAIN_MAX)
        if not isinstance(self.side_ids, tuple) or not all(map(_is_int, self.side_ids)):
            raise UserError(f"leap: side_ids must be a list of motor IDs, got {self.side_ids!r}")
        check_number("side_scale", self.side_scale, high=GAIN_MAX / max(self.kp, self.kd, 1))
        if not isinstance(self.fast_read, bool):
            raise UserError(f"leap: fast_read must be true or false, got {self.fast_read!r}")
        check_number("latency_timer_ms", self.latency_timer_ms, inclusive=True)
        check_number("connect_timeout", self.connect_timeout, inclusive=True)
        check_number("torque_constant", self.torque_constant)
        g = self.goal_current
        if not _is_int(g) or not 0 < g <= CURRENT_LIMIT_MAX:
            raise UserError(f"leap: goal_current must be whole mA from 1 to "
                            f"{CURRENT_LIMIT_MAX} (the XC330's current limit), got {g!r}")
        w = self.watchdog_ms
        if not _is_int(w) or w % WATCHDOG_UNIT_MS or not 0 <= w <= WATCHDOG_MAX * WATCHDOG_UNIT_MS:
            raise UserError(f"leap: watchdog_ms must be 0 (off) or a multiple of "
                            f"{WATCHDOG_UNIT_MS} up to {WATCHDOG_MAX * WATCHDOG_UNIT_MS}, "
                            f"got {w!r}")


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


@dataclass
class Reading:
    """One sync read, model order: q [rad], dq [rad/s], current [A], error status bytes (n,)."""

    q: np.ndarray
    dq: np.ndarray
    current: np.ndarray
    error: np.ndarray


@dataclass
class Health:
    """Temperatures [C], Hardware Error Status bits and Bus Watchdog values (n,), model
    order."""

    temperature: np.ndarray
    hw_error: np.ndarray
    watchdog: np.ndarray


class _Port(dxl.PortHandler):
    """The SDK's PortHandler with three changes: the reply-timeout allowance is a parameter
    (the SDK fixes it at 2 x 16 ms + 2 ms for the FTDI default latency timer of 16 ms; at 1 ms
    a few ms do), waiting for reply bytes blocks in select() (up to 1 ms) instead of spinning,
    so a 100 Hz loop does not burn a core (the bytes are returned as soon as they arrive), and
    it measures the pauses between the packets it writes (`silence`)."""

    def __init__(self, name: str, latency_ms: float) -> None:
        super().__init__(name)
        self.latency_ms = latency_ms
        self._queued: bytearray | None = None  # packets of a `burst`, not yet written
        self.write_started: float | None = None  # monotonic s when the last write began
        self.silence = 0.0  # the longest pause between two writes since it was reset [s]

    def _write(self, data: bytes) -> int:
        """Write `data`; the pause since the previous write is taken from that write's start
        to this one's end, an upper bound of what the servos heard (a stall of this process
        just before or inside a write counts)."""
        started = time.monotonic()
        n = self.ser.write(data)
        if self.write_started is not None:
            self.silence = max(self.silence, time.monotonic() - self.write_started)
        self.write_started = started
        return n

    @contextlib.contextmanager
    def burst(self):
        """The packets sent inside go out in one write at the end, back to back on the wire
        (the driver's scheduling cannot put time between them). DxlCommError if it fails."""
        self._queued = bytearray()
        try:
            yield
            data = bytes(self._queued)
        finally:
            self._queued = None
        try:
            self._write(data)
        except _IO_ERRORS as exc:
            raise DxlCommError(f"write: {exc}") from None

    def writePort(self, packet):  # SDK name
        if self._queued is not None:
            self._queued += bytes(packet)
            return len(packet)
        return self._write(bytes(packet))

    def readPort(self, length):  # SDK name
        if not self.ser.in_waiting:
            select.select([self.ser.fd], [], [], 0.001)
        return self.ser.read(length)

    def setPacketTimeout(self, packet_length):  # SDK name
        self.packet_start_time = self.getCurrentTime()
        self.packet_timeout = self.tx_time_per_byte * packet_length + 2 * self.latency_ms + 2.0


@dataclass
class LeapHand:
    """The LEAP Hand's servos through dynamixel-sdk. Not thread safe: one user at a time.

    `q_lower`, `q_upper` (n,): joint limits [rad] in model order; `motor_ids` (n,): motor ID
    of each model joint.
    """

    config: LeapConfig
    q_lower: np.ndarray
    q_upper: np.ndarray
    motor_ids: tuple[int, ...] = tuple(range(N_JOINTS))
    fast: bool = field(init=False, default=False)
    clipped_joints: int = field(init=False, default=0)  # joints clipped in all commands so far
    torque_on: bool = field(init=False, default=False)  # we enabled it and it is not yet off
    shutdown: np.ndarray = field(init=False)  # Shutdown masks (n,) uint8, read on connect

    def __post_init__(self) -> None:
        self.q_lower = np.asarray(self.q_lower, float)
        self.q_upper = np.asarray(self.q_upper, float)
        self.ids = [int(i) for i in self.motor_ids]
        n = len(self.ids)
        if self.q_lower.shape != (n,) or self.q_upper.shape != (n,) or len(set(self.ids)) != n:
            raise UserError(f"LEAP hand: {n} distinct motor IDs and limits of shape ({n},) needed")
        self.shutdown = np.zeros(n, np.uint8)
        self.port = None
        self.ph = None
        self._writer = None

    # -- connection -------------------------------------------------------------------------
    def open(self) -> None:
        """Open the serial port at the configured baud (waits for the port to appear)."""
        cfg = self.config
        deadline = time.monotonic() + cfg.connect_timeout
        while True:
            port = _Port(cfg.port, cfg.latency_timer_ms)
            port.baudrate = cfg.baud
            try:
                if not port.openPort():
                    raise UserError(f"{cfg.port}: baud {cfg.baud} is not supported by the SDK")
                break
            except (serial.SerialException, OSError) as exc:
                if time.monotonic() > deadline:
                    raise UserError(f"cannot open {cfg.port}: {exc} (is the hand plugged in? "
                                    "are you in the dialout group?)") from None
                time.sleep(0.05)
        self.port, self.ph = port, dxl.PacketHandler(2.0)
        self._writer = dxl.GroupSyncWrite(port, self.ph, ADDR_GOAL_POSITION, 4)
        for dxl_id in self.ids:
            self._writer.addParam(dxl_id, [0, 0, 0, 0])

    def connect(self) -> Reading:
        """Open, ping, configure and enable torque holding the present pose; returns the state."""
        cfg = self.config
        if self.port is None:
            self.open()
        missing = list(self.ids)
        for _ in range(PING_TRIES):     # a reply lost on the bus is not a missing servo
            missing = [i for i in missing if self._ping(i) is None]
            if not missing:
                break
        if missing:
            self.close_port()
            raise UserError(f"LEAP hand on {cfg.port} at {cfg.baud} bps: servos {missing} do not "
                            "answer (power on? baud rate? IDs?)")
        # torque off first: a servo whose watchdog a dead driver left expired goes back to its
        # stale goal once the watchdog is cleared (which the goal written below needs)
        self._write_each(ADDR_TORQUE, 1, 0)
        self._write_each(ADDR_WATCHDOG, 1, 0)
        self._write_each(ADDR_OPERATING_MODE, 1, CURRENT_BASED_POSITION)
        self._write_each(ADDR_RETURN_DELAY, 1, 0)
        side = {i: cfg.side_scale if i in cfg.side_ids else 1.0 for i in self.ids}
        self._write_each(ADDR_P, 2, {i: round(cfg.kp * s) for i, s in side.items()})
        self._write_each(ADDR_I, 2, cfg.ki)
        self._write_each(ADDR_D, 2, {i: round(cfg.kd * s) for i, s in side.items()})
        self._write_each(ADDR_GOAL_CURRENT, 2, cfg.goal_current)
        self.fast = self._choose_read_mode()
        self.shutdown = self._retried(lambda: self._sync_read(ADDR_SHUTDOWN, 1))[0][:, 0].copy()
        state = self._retried(self.read)
        self.write(state.q)
        self.torque_on = True  # from here on, close() turns it off even if the next write fails
        self._write_each(ADDR_TORQUE, 1, 1)
        return state

    def _ping(self, dxl_id: int) -> int | None:
        try:
            model, result, _ = self.ph.ping(self.port, dxl_id)
        except _IO_ERRORS:
            return None
        finally:
            self.port.is_using = False
        return model if result == dxl.COMM_SUCCESS else None

    def _write_each(self, addr: int, size: int, value: int | dict[int, int]) -> None:
        """Write one item to every servo, one acknowledged write each (used while connecting)."""
        fn = {1: self.ph.write1ByteTxRx, 2: self.ph.write2ByteTxRx}[size]
        for dxl_id in self.ids:
            v = value[dxl_id] if isinstance(value, dict) else value
            for attempt in range(3):
                try:
                    result, error = fn(self.port, dxl_id, addr, v)
                except _IO_ERRORS as exc:
                    raise DxlCommError(f"servo {dxl_id}: writing at {addr}: {exc}") from None
                if result == dxl.COMM_SUCCESS and not error & ~ALERT:
                    break
                if attempt == 2:
                    why = (self.ph.getTxRxResult(result) if result != dxl.COMM_SUCCESS
                           else self.ph.getRxPacketError(error))
                    raise DxlCommError(f"servo {dxl_id}: writing {v} at {addr} failed: {why}")

    @staticmethod
    def _retried(read: Callable[[], T], attempts: int = 3) -> T:
        """``read()`` while connecting, tried up to ``attempts`` times: one reply lost or late
        on the bus (a busy host, a noisy cable) does not fail the start; the last failure is
        raised."""
        for _ in range(attempts - 1):
            with contextlib.suppress(DxlCommError):
                return read()
        return read()

    def _choose_read_mode(self, attempts: int = 3) -> bool:
        """True if the servos answer the fast sync read (one lost reply does not decide)."""
        if self.config.fast_read:
            self.fast = True
            for _ in range(attempts):
                with contextlib.suppress(DxlCommError):
                    self.read()
                    return True
        self.fast = False
        return False

    # -- per cycle --------------------------------------------------------------------------
    def _sync_read(self, addr: int, length: int) -> tuple[np.ndarray, np.ndarray]:
        """One sync read of `length` bytes at `addr` from every servo.

        Returns the data (n, length) uint8 and the status error bytes (n,) uint8.
        """
        ph, port, ids = self.ph, self.port, self.ids
        n = len(ids)
        try:
            result = ph.syncReadTx(port, addr, length, ids, n, self.fast)
            if result != dxl.COMM_SUCCESS:
                raise DxlCommError(f"sync read: {ph.getTxRxResult(result)}")
            if self.fast:
                seg = length + 4  # ERR ID DATA CRC per servo
                raw, result, _ = ph.fastSyncReadRx(port, dxl.BROADCAST_ID, seg * n)
                if result != dxl.COMM_SUCCESS or len(raw) != seg * n:
                    raise DxlCommError(f"fast sync read: {ph.getTxRxResult(result)}")
                block = np.frombuffer(bytes(raw), np.uint8).reshape(n, seg)
                if not np.array_equal(block[:, 1], ids):
                    raise DxlCommError("fast sync read: servo IDs out of order")
                return block[:, 2 : 2 + length], block[:, 0].copy()
            data, errors = [], np.zeros(n, np.uint8)
            for k, dxl_id in enumerate(ids):
                values, result, errors[k] = ph.readRx(port, dxl_id, length)
                if result != dxl.COMM_SUCCESS or len(values) != length:
                    raise DxlCommError(f"servo {dxl_id}: {ph.getTxRxResult(result)}")
                data.append(bytes(values))
            return np.frombuffer(b"".join(data), np.uint8).reshape(n, length), errors
        except _IO_ERRORS as exc:  # serial port gone, garbage
            raise DxlCommError(f"sync read: {exc}") from None
        finally:
            port.is_using = False

    def read(self) -> Reading:
        """Present position, velocity and current of every servo (one sync read)."""
        block, errors = self._sync_read(ADDR_PRESENT, PRESENT_LEN)
        block = np.ascontiguousarray(block)
        current = block[:, 0:2].copy().view("<i2")[:, 0] * 1e-3
        velocity = block[:, 2:6].copy().view("<i4")[:, 0] * VELOCITY_UNIT
        position = block[:, 6:10].copy().view("<i4")[:, 0]
        return Reading(pulses_to_model(position), velocity, current, errors)

    def clip(self, q_d: np.ndarray) -> tuple[np.ndarray, int]:
        """Commanded angles clipped to the joint limits, and how many joints were outside."""
        q = np.clip(q_d, self.q_lower, self.q_upper)
        return q, int(np.count_nonzero(q != q_d))

    def write(self, q_d: np.ndarray) -> int:
        """Send goal positions (model angles (n,), clipped to the limits) by one sync write.

        Returns the number of joints that were clipped. Raises ValueError for NaN/Inf or a
        wrong shape (nothing is sent), DxlCommError when the port fails.
        """
        q_d = np.asarray(q_d, float)
        if q_d.shape != self.q_lower.shape or not np.all(np.isfinite(q_d)):
            raise ValueError(f"command must be {self.q_lower.shape[0]} finite angles")
        q, n_clipped = self.clip(q_d)
        self.clipped_joints += n_clipped
        for dxl_id, p in zip(self.ids, model_to_pulses(q), strict=True):
            self._writer.changeParam(dxl_id, list(int(p).to_bytes(4, "little", signed=True)))
        try:
            result = self._writer.txPacket()
        except _IO_ERRORS as exc:
            raise DxlCommError(f"sync write: {exc}") from None
        finally:
            self.port.is_using = False
        if result != dxl.COMM_SUCCESS:
            raise DxlCommError(f"sync write: {self.ph.getTxRxResult(result)}")
        return n_clipped

    def health(self) -> Health:
        """Temperatures, Hardware Error Status and Bus Watchdog of every servo (three small
        sync reads)."""
        temperature, _ = self._sync_read(ADDR_TEMPERATURE, 1)
        hw_error, _ = self._sync_read(ADDR_HW_ERROR, 1)
        return Health(temperature[:, 0].astype(float), hw_error[:, 0].copy(), self.watchdog())

    # -- bus watchdog -------------------------------------------------------------------------
    def watchdog(self) -> np.ndarray:
        """Bus Watchdog of every servo (n,) int8: 0 off, > 0 armed [20 ms], -1 expired."""
        values, _ = self._sync_read(ADDR_WATCHDOG, 1)
        return values[:, 0].view(np.int8).copy()

    @property
    def watchdog_units(self) -> int:
        """The configured Bus Watchdog value [20 ms] (0: off)."""
        return self.config.watchdog_ms // WATCHDOG_UNIT_MS

    def arm_watchdog(self) -> None:
        """Set every servo's Bus Watchdog to ``watchdog_ms`` (checked; DxlCommError if not)."""
        pending = self._set_each(ADDR_WATCHDOG, self.watchdog_units)
        if pending:
            raise DxlCommError(f"bus watchdog of servos {pending} not set to "
                               f"{self.watchdog_units}")

    def recover_watchdog(self, q_hold: np.ndarray) -> None:
        """After an expiry: clear every watchdog and send the goals `q_hold` (n,) [rad] in one
        write, then arm again. The goals are refused until the watchdog is cleared, and a
        cleared servo follows its goal register: back to back on the wire, the old goal is
        followed for the clear packet's wire time only (tens of us at 4 Mbps)."""
        with self.port.burst():
            self._sync_write(ADDR_WATCHDOG, 0)
            self.write(q_hold)
        self.arm_watchdog()

    # -- torque and shutdown ------------------------------------------------------------------
    def set_torque(self, on: bool, attempts: int = 3) -> list[int]:
        """Torque on/off for every servo by one sync write, checked by reading it back.

        Returns the motor IDs whose torque could not be confirmed (empty: all done).
        """
        pending = self._set_each(ADDR_TORQUE, int(on), attempts)
        self.torque_on = on if not pending else self.torque_on
        return pending

    def _sync_write(self, addr: int, value: int) -> None:
        """One 1-byte item of every servo to `value` by one sync write (no reply, unchecked)."""
        writer = dxl.GroupSyncWrite(self.port, self.ph, addr, 1)
        for dxl_id in self.ids:
            writer.addParam(dxl_id, [value])
        with contextlib.suppress(*_IO_ERRORS):
            writer.txPacket()
        self.port.is_using = False

    def _set_each(self, addr: int, value: int, attempts: int = 3) -> list[int]:
        """A 1-byte item of every servo to `value` (0-255) by sync writes, each checked by
        reading it back; returns the motor IDs not confirmed (empty: all done)."""
        pending = list(self.ids)
        for _ in range(attempts):
            self._sync_write(addr, value)
            try:  # one sync read of the item; if it fails, ask each servo
                values, _ = self._sync_read(addr, 1)
                state = dict(zip(self.ids, values[:, 0].tolist(), strict=True))
            except DxlCommError:
                state = {i: self._read_byte(i, addr) for i in pending}
            pending = [i for i in pending if state[i] != value]
            if not pending:
                break
        return pending

    def _read_byte(self, dxl_id: int, addr: int) -> int | None:
        try:
            value, result, _ = self.ph.read1ByteTxRx(self.port, dxl_id, addr)
        except _IO_ERRORS:
            return None
        finally:
            self.port.is_using = False
        return value if result == dxl.COMM_SUCCESS else None

    def close_port(self) -> None:
        if self.port is not None:
            with contextlib.suppress(OSError, AttributeError):
                self.port.closePort()
            self.port = None

    def close(self) -> list[int]:
        """Torque off (checked) and close the port; returns the motors not confirmed off.
        The watchdogs are cleared only when every torque is confirmed off (a servo whose
        torque may still be on keeps its watchdog)."""
        if self.port is None:
            return []
        try:
            not_off = self.set_torque(False) if self.torque_on else []
            if not not_off:
                self._sync_write(ADDR_WATCHDOG, 0)
            return not_off
        finally:
            self.close_port()


@dataclass(frozen=True)
class HandModel:
    """The hand as the driver needs it, model-file order: names, limits [rad], motor IDs (n,)."""

    joint_names: tuple[str, ...]
    q_lower: np.ndarray
    q_upper: np.ndarray
    motor_ids: tuple[int, ...]


def hand_model(model: str = "leap_right", scene: str = "") -> HandModel:
    """The LEAP hand's joints from the scene (``inhand.models.load_scene``, whose
    ``params.motor_ids`` wins when given) or else from the MJCF `model` (a path, or a name in
    ``inhand/models/mjcf/``); motor IDs by joint name (`motor_of_joint`) otherwise."""
    if scene:
        from inhand.models import load_scene

        s = load_scene(scene)
        if s.wrist:
            raise UserError(f"scene {s.name}: the hand is on a wrist ("
                            f"{', '.join(j['name'] for j in s.wrist)}), an arm's joints; the "
                            "LEAP driver drives the hand's own 16 (no arm driver yet)")
        names = tuple(s.hand_joint_names)
        lower, upper = np.asarray(s.q_lower, float), np.asarray(s.q_upper, float)
        ids = s.params.get("motor_ids")
    else:
        import mujoco

        import inhand.models

        path = Path(model) if model.endswith(".xml") else (
            Path(inhand.models.__file__).parent / "mjcf" / f"{model}.xml")
        if not path.is_file():
            raise UserError(f"hand model {model!r}: no file {path}")
        try:
            m = mujoco.MjModel.from_xml_path(str(path))
        except ValueError as exc:
            raise UserError(f"hand model {path}: {exc}") from None
        hinges = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
        names = tuple(m.joint(j).name for j in hinges)
        lower, upper = m.jnt_range[hinges, 0].copy(), m.jnt_range[hinges, 1].copy()
        ids = None
    motor_ids = tuple(int(i) for i in ids) if ids else tuple(motor_of_joint(n) for n in names)
    if sorted(motor_ids) != list(range(len(names))):
        raise UserError(f"hand model: motor_ids {list(motor_ids)} are not a permutation of "
                        f"0..{len(names) - 1}")
    return HandModel(names, lower, upper, motor_ids)


@dataclass(frozen=True)
class SafetyConfig:
    """The driver's reactions (see the module docstring)."""

    command_period: float = 1 / 30  # s, period of the joint commands (the tracker's)
    stale_periods: float = 3  # a command older than this many command periods is stale
    max_retries: int = 3  # consecutive failed cycles tolerated before the safe stop
    health_period: float = 1.0  # s between temperature / hardware error reads
    temperature_warn: float = 60.0  # C
    max_joint_speed: float = 8.0  # rad/s: the slew limit of the goals sent (the servo's top speed)

    def __post_init__(self) -> None:
        for name in ("command_period", "stale_periods", "health_period", "max_joint_speed"):
            check_number(name, getattr(self, name))
        check_number("max_retries", self.max_retries, inclusive=True, integer=True)
        check_number("temperature_warn", self.temperature_warn, -math.inf)


@dataclass(frozen=True)
class Command:
    """A joint command as received: stamp [ns of the run clock], seq, q_d (n,) [rad]."""

    stamp: int
    seq: int
    q_d: np.ndarray


class LeapLoop:
    """One driver cycle and its safety reactions, around a connected `LeapHand` (no bus).

    ``cycle(now, command)`` reads the state, chooses the target (command, or hold), writes it
    and checks health; it never raises on bus trouble. `period` [s]: the owner's cycle period
    (the slew limit's longest step is two of them). Counts (`counts`) and events
    (`events`, (kind, text) pairs) accumulate until the owner takes them. `fault` (a text, or
    None) is set once the hand cannot go on (the link lost, a servo's hardware error): the
    loop then holds, and its owner stops (the node fails, so its policy applies).
    """

    def __init__(self, hand: LeapHand, safety: SafetyConfig, state: Reading,
                 log: logging.Logger | None = None, period: float = 0.01) -> None:
        self.hand, self.safety = hand, safety
        self.max_dt = 2 * period  # s: the longest time one cycle's slew step covers
        self.counts: Counter[str] = Counter()
        self.events: list[tuple[str, str]] = []
        self.log = log or logging.getLogger(__name__)
        n = len(hand.ids)
        self.stale_ns = round(safety.stale_periods * safety.command_period * 1e9)
        self.health_ns = round(safety.health_period * 1e9)
        self.hw_error = np.zeros(n, np.uint8)
        self.temperature = np.zeros(n)
        self.hot = np.zeros(n, bool)
        self.failures = 0
        self.lost = False  # serial link lost: held, torque off, no more commands
        self.fault: str | None = None  # why the hand cannot go on (see the class docstring)
        self.stale = True  # no fresh command: holding `self.target`
        self.last_seq = 0
        self.command_q: np.ndarray | None = None  # the newest valid command, clipped
        self.command_t = 0  # its age counts from here: min(stamp, arrival) [ns, run clock]
        self.prev_now: int | None = None  # the last cycle's time, for the slew limit
        self.next_health = 0
        self.health_reads = 0
        self.last = state
        self.target, _ = hand.clip(state.q)
        self.watchdog_s = hand.config.watchdog_ms * 1e-3
        self.armed = False  # the watchdogs were armed (on the first cycle)
        self.unsure = bool(self.watchdog_s)  # read the watchdogs on the next cycle (to arm
        # them, or after an arming or a recovery that did not finish)

    def take(self) -> tuple[Counter[str], list[tuple[str, str]]]:
        """The counts and events since the last call (and forget them)."""
        counts, events = self.counts, self.events
        self.counts, self.events = Counter(), []
        return counts, events

    def _event(self, kind: str, text: str, level: int = logging.ERROR) -> None:
        self.log.log(level, "%s", text)
        self.events.append((kind, text))

    def cycle(self, now: int, command: Command | None) -> Reading | None:
        """One tick at run-clock time `now` [ns]; returns the state read (None: no state)."""
        if self.lost:
            return None
        try:
            state = self.hand.read()
            self.last = state
            self._choose_target(now, command)
            self.hand.write(self.target)
            pause = self.hand.port.silence
            # a pause is checked once a cycle went through: right after a failed read its late
            # reply may still come, and would fail a read of another length (the watchdogs')
            long_pause = pause > self.watchdog_s / 2 and not self.failures
            if self.watchdog_s and (self.unsure or long_pause):
                self._check_watchdog(self.hand.watchdog(), f"after a {pause * 1e3:.0f} ms "
                                     "pause in the driver's bus traffic")
            alarm = np.any(((state.error & ALERT) > 0) & (self.hw_error == 0))
            if now >= self.next_health or alarm:  # an alert bit: read the error status now
                self._health(now)
            self.failures = 0
            return state
        except DxlCommError as exc:
            self._comm_failure(exc)
            return None
        finally:
            self.prev_now = now

    def _choose_target(self, now: int, command: Command | None) -> None:
        if self.fault is not None:
            return  # holding since the fault
        if command is not None and command.seq != self.last_seq:
            self.last_seq = command.seq
            self.command_t = min(command.stamp, now)  # a future stamp ages from its arrival
            if command.stamp - now > self.stale_ns:
                self.counts["future_stamp"] += 1
                self.log.warning("joint_command %d stamped %.3f s in the future: its age "
                                 "counts from its arrival", command.seq,
                                 (command.stamp - now) * 1e-9)
            q_d = np.asarray(command.q_d, float)
            if q_d.shape != self.target.shape or not np.all(np.isfinite(q_d)):
                self.counts["rejected"] += 1
                self.log.warning("joint_command %d rejected: not %d finite angles",
                                 command.seq, self.target.shape[0])
                self.command_q = None
            else:
                self.command_q, n_clipped = self.hand.clip(q_d)
                self.counts["clipped"] += bool(n_clipped)
                reach = self.safety.max_joint_speed * self.safety.command_period
                self.counts["slewed"] += bool(np.abs(self.command_q - self.target).max() > reach)
        if self.command_q is not None and now - self.command_t <= self.stale_ns:
            self.target = self._slewed(now)
            self.stale = False
        elif not self.stale:
            self.stale = True
            self.target, _ = self.hand.clip(self.last.q)
            self.counts["stale"] += 1
            self.log.warning("joint_command stale (> %.3f s): holding", self.stale_ns * 1e-9)

    def _slewed(self, now: int) -> np.ndarray:
        """The goal moved toward the command by at most max_joint_speed x the time since the
        last cycle (at most two cycle periods: a stalled loop does not jump)."""
        dt = self.max_dt if self.prev_now is None else \
            min(max(now - self.prev_now, 0) * 1e-9, self.max_dt)
        step = self.safety.max_joint_speed * dt
        return self.target + np.clip(self.command_q - self.target, -step, step)

    def _check_watchdog(self, watchdog: np.ndarray, why: str) -> None:
        """Bring every servo's watchdog (`watchdog` (n,) as read) to the configured timeout:
        recover those that expired (hold the measured position, re-arm, wait for the next new
        command), arm those that read anything else. Until that is done (a bus error on the
        way), the next cycle reads them again."""
        units = self.hand.watchdog_units
        expired = np.flatnonzero(watchdog < 0)
        unarmed = np.flatnonzero((watchdog >= 0) & (watchdog != units))
        self.unsure = True
        if expired.size:
            self.counts["watchdog"] += 1
            motors = [self.hand.ids[j] for j in expired]
            self._event("watchdog", f"bus watchdog expired on motors {motors} {why}: they "
                        "stopped; holding the measured pose, watchdog re-armed", logging.WARNING)
            self.target, _ = self.hand.clip(self.last.q)
            self.command_q, self.stale = None, True
            self.hand.recover_watchdog(self.target)
        elif unarmed.size:
            if self.armed:
                self.counts["watchdog_rearmed"] += 1
                self.log.warning("bus watchdog of motors %s read %s, not %d: armed again",
                                 [self.hand.ids[j] for j in unarmed],
                                 watchdog[unarmed].tolist(), units)
            self.hand.arm_watchdog()
            if not self.armed:
                self.log.info("bus watchdog armed: %.0f ms", self.watchdog_s * 1e3)
        self.armed, self.unsure = True, False
        self.hand.port.silence = 0.0  # read and set: pauses count from here

    def _health(self, now: int) -> None:
        self.next_health = now + self.health_ns
        h = self.hand.health()
        self.health_reads += 1
        new = h.hw_error & ~self.hw_error
        fatal = new & self.hand.shutdown
        for j in np.flatnonzero(fatal):
            self.counts["hw_error"] += 1
            text = (f"motor {self.hand.ids[j]}: hardware error {hw_error_text(int(fatal[j]))} "
                    f"(status 0x{int(h.hw_error[j]):02x}); its torque is off until it is "
                    "rebooted")
            self._event("hw_error", text)
            self._fail(text)
        for j in np.flatnonzero(new & ~self.hand.shutdown):
            self.counts["hw_warning"] += 1
            self._event("hw_warning", f"motor {self.hand.ids[j]}: hardware error "
                        f"{hw_error_text(int(new[j] & ~self.hand.shutdown[j]))} (status "
                        f"0x{int(h.hw_error[j]):02x}), not in its Shutdown mask "
                        f"0x{int(self.hand.shutdown[j]):02x}: it keeps its torque",
                        logging.WARNING)
        self.hw_error, self.temperature = h.hw_error, h.temperature
        hot = h.temperature >= self.safety.temperature_warn
        for j in np.flatnonzero(hot & ~self.hot):
            self.counts["overtemp"] += 1
            self.log.warning("motor %d at %.0f C", self.hand.ids[j], h.temperature[j])
        self.hot = hot
        if self.watchdog_s:
            self._check_watchdog(h.watchdog, "(found by the health read)")

    def _fail(self, why: str) -> None:
        """The hand cannot go on: hold the measured pose from now on (commands ignored)."""
        if self.fault is None:
            self.fault = why
            self.target, _ = self.hand.clip(self.last.q)

    def _comm_failure(self, exc: DxlCommError) -> None:
        self.failures += 1
        self.counts["comm_error"] += 1
        self.log.warning("servo bus: %s (%d/%d)", exc, self.failures, self.safety.max_retries)
        if self.failures <= self.safety.max_retries:
            return
        self.lost = True
        self.counts["comm_lost"] += 1
        with contextlib.suppress(DxlCommError):
            self.hand.write(self.hand.clip(self.last.q)[0])
        not_off = self.hand.set_torque(False)
        text = (f"serial link to the LEAP hand lost after {self.failures} failed cycles "
                f"({exc}): held, torque off"
                + (f" except motors {not_off} (unreachable)" if not_off else ""))
        self._event("safe_stop", text)
        self._fail(text)

    def hold(self) -> None:
        """Hold the measured position (safe stop, first half)."""
        if self.lost:
            return
        with contextlib.suppress(DxlCommError):
            self.last = self.hand.read()
        self.target, _ = self.hand.clip(self.last.q)
        with contextlib.suppress(DxlCommError):
            self.hand.write(self.target)

    def keep_alive(self) -> None:
        """One small read (the watchdogs), so that the servos' bus watchdog stays fed while
        the loop does not cycle (the safe stop's hold); bus errors are ignored."""
        if not self.lost and self.hand.port is not None:
            with contextlib.suppress(DxlCommError):
                self.hand.watchdog()

    def torque_off(self) -> list[int]:
        """Torque off (safe stop, second half); returns the motors not confirmed off."""
        not_off = self.hand.set_torque(False) if self.hand.port is not None else []
        if not_off:
            self.log.error("torque off not confirmed for motors %s", not_off)
        return not_off
