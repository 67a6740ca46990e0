"""``inhand bench leap``: the LEAP driver's cycle against the servo emulator in another process.

The driver (`LeapHand`, real dynamixel-sdk) runs read + write cycles back to back for
``--seconds``, with a new joint command (a slow sine within the joint limits) every 1/30 s;
the emulator serves the 16 servos from its own process, as the real servos would.

Figures: ``rate_hz`` joint states per second (the target is >= 100 Hz), the cycle time and its
read / write parts (p50, p99), and where a mean cycle's time goes: ``sdk_us`` the driver
process's CPU time (dynamixel-sdk packet code, the driver's conversions; waiting for bytes
blocks in select and is not counted), ``emulator_us`` the emulator's handling (parsing, motor
model, replies), ``wire_us`` the time it waits to mimic the bytes on a 4 Mbps wire plus the
Return Delay, ``wait_us`` the rest (pty, process wake-ups, other load on the machine).
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing
import sys
import time
from collections import Counter

import numpy as np

from inhand.drivers.dxl_emulator import DxlEmulator
from inhand.drivers.leap import DxlCommError, LeapConfig, LeapHand, hand_model


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=5.0, help="measuring time (s)")
    parser.add_argument("--command-rate", type=float, default=30.0, help="commands per second")
    parser.add_argument("--plain", action="store_true", help="plain sync read, not the fast one")
    parser.add_argument("--no-wire", action="store_true",
                        help="the emulator answers at once (no emulated wire time)")


def _serve(conn, wire: bool) -> None:
    """Emulator process: serve until told to stop, then send back the stats."""
    with DxlEmulator(ids=range(16), wire=wire) as emu:
        conn.send(emu.port)
        while conn.recv() == "stats":
            conn.send(dataclasses.asdict(emu.stats))


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) * 1e6 if values else 0.0


def run(args: argparse.Namespace) -> dict:
    model = hand_model("leap_right")
    ctx = multiprocessing.get_context("spawn")
    here, there = ctx.Pipe()
    proc = ctx.Process(target=_serve, args=(there, not args.no_wire), daemon=True)
    proc.start()
    try:
        if not here.poll(30):
            raise RuntimeError("the emulator process did not start")
        port = here.recv()
        hand = LeapHand(LeapConfig(port=port, fast_read=not args.plain), model.q_lower,
                        model.q_upper, model.motor_ids)
        hand.connect()
        try:
            figures = _measure(hand, args, here)
        finally:
            hand.close()
        here.send("stop")
    finally:
        proc.join(timeout=5)
        if proc.is_alive():
            proc.kill()
            proc.join()
    return figures


def _measure(hand: LeapHand, args: argparse.Namespace, conn) -> dict:
    mid, amp = (hand.q_upper + hand.q_lower) / 2, (hand.q_upper - hand.q_lower) / 4
    conn.send("stats")
    before = conn.recv()
    reads, writes, cycles = [], [], []
    failures, commands, reasons = 0, 0, Counter()
    command = np.clip(hand.read().q, hand.q_lower, hand.q_upper)
    t0, cpu0 = time.perf_counter(), time.process_time()
    next_command = t0
    while (t_start := time.perf_counter()) - t0 < args.seconds:
        if t_start >= next_command:  # the tracker's 30 Hz
            command = mid + amp * np.sin(2 * np.pi * 0.25 * (t_start - t0))
            next_command += 1.0 / args.command_rate
            commands += 1
        try:
            hand.read()
            t_read = time.perf_counter()
            hand.write(command)
        except DxlCommError as exc:
            failures += 1
            reasons[str(exc)] += 1
            continue
        t_end = time.perf_counter()
        reads.append(t_read - t_start)
        writes.append(t_end - t_read)
        cycles.append(t_end - t_start)
    elapsed, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    for reason, count in reasons.items():
        print(f"bench leap: {count} failed cycles: {reason}", file=sys.stderr)
    conn.send("stats")
    after = conn.recv()
    n = max(len(cycles), 1)
    emulator = (after["busy_s"] - before["busy_s"]) / n * 1e6
    wire = (after["delay_s"] - before["delay_s"]) / n * 1e6
    mean = float(np.mean(cycles)) * 1e6 if cycles else 0.0
    sdk = cpu / n * 1e6
    return {
        "rate_hz": len(cycles) / elapsed,
        "commands": commands,
        "failures": failures,
        "fast_sync_read": int(hand.fast),
        "cycle_p50_us": _pct(cycles, 50),
        "cycle_p99_us": _pct(cycles, 99),
        "read_p50_us": _pct(reads, 50),
        "read_p99_us": _pct(reads, 99),
        "write_p50_us": _pct(writes, 50),
        "cycle_mean_us": mean,
        "sdk_us": sdk,
        "emulator_us": emulator,
        "wire_us": wire,
        "wait_us": mean - sdk - emulator - wire,
    }
