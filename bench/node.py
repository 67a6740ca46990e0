"""``inhand bench node``: period jitter of a 30 Hz node while another process keeps a core busy.

The node is a real one: its own process, its own Bus (heartbeats and all), the NodeRunner
loop under the wall clock. It records the wall time at which each step starts; from those:

- ``late_*_us``: start of step - start of its period (absolute deadline), the lateness;
- ``jitter_*_us``: | interval between consecutive step starts - period |.

Target on this 2-core machine: jitter p99 <= 1 ms. By default the node's loop thread runs
SCHED_FIFO (launch-file ``realtime: true``) when the OS permits; ``--no-realtime`` measures
normal (CFS) scheduling.
"""

from __future__ import annotations

import argparse
import logging
import multiprocessing as mp
import threading
import time
from typing import ClassVar

import numpy as np

from inhand.runtime.launchfile import DEFAULT_RT_PRIORITY
from inhand.runtime.node import Node, NodeContext

RATE_HZ = 30.0


class JitterProbe(Node):
    """Records the wall time of every step start; sets ``done`` after ``n`` steps."""

    inputs: ClassVar[dict[str, str]] = {}      # no topics: only its heartbeat
    outputs: ClassVar[dict[str, str]] = {}

    def __init__(self, ctx: NodeContext) -> None:
        super().__init__(ctx)
        self.n = int(ctx.params["n"])
        self.starts = np.zeros(self.n, dtype=np.int64)
        self.deadlines = np.zeros(self.n, dtype=np.int64)
        self.i = 0
        self.done = threading.Event()

    def step(self, now: int) -> None:
        if self.i < self.n:
            self.starts[self.i] = time.time_ns()
            self.deadlines[self.i] = now
            self.i += 1
        if self.i >= self.n:
            self.done.set()


def _probe_process(run_id: str, n: int, realtime: int, conn: mp.connection.Connection) -> None:
    from inhand.runtime.bus import Bus
    from inhand.runtime.clock import WallClock
    from inhand.runtime.host import apply_realtime
    from inhand.runtime.node import LoopConfig, NodeBus, NodeRunner

    applied = bool(realtime) and apply_realtime(realtime) is None
    clock = WallClock()
    with Bus(run_id) as bus:
        ctx = NodeContext(name="probe", run_id=run_id, params={"n": n},
                          bus=NodeBus(bus, clock, "probe", JitterProbe.topics_for({})),
                          clock=clock,
                          log=logging.getLogger("inhand.bench.probe"), period=1 / RATE_HZ)
        probe = JitterProbe(ctx)
        config = LoopConfig(period=1 / RATE_HZ, budget=1 / RATE_HZ)
        NodeRunner(probe, ctx, config, probe.done).run()
        conn.send((probe.starts[:probe.i].copy(), probe.deadlines[:probe.i].copy(), applied))


def _busy(seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        pass


def run_jitter(seconds: float = 10.0, busy: bool = True, realtime: int = DEFAULT_RT_PRIORITY
               ) -> dict:
    """Jitter figures [us] of a 30 Hz node over ``seconds``, with a busy neighbour process.

    ``realtime``: SCHED_FIFO priority of the node's loop (the launch file's ``realtime:``),
    0 for normal scheduling; ``realtime`` in the result says whether the OS granted it.
    """
    from inhand.runtime.session import make_run_id
    from inhand.runtime.shm import remove_segments

    ctx = mp.get_context("spawn")
    n = max(3, int(seconds * RATE_HZ))
    receive, send = ctx.Pipe(duplex=False)
    neighbour = ctx.Process(target=_busy, args=(seconds + 30,), daemon=True) if busy else None
    run_id = make_run_id("bench_node")
    probe = ctx.Process(target=_probe_process, args=(run_id, n, realtime, send), daemon=True)
    try:
        if neighbour is not None:
            neighbour.start()
        probe.start()
        if not receive.poll(seconds + 30):
            raise RuntimeError("the probe node did not report")
        starts, deadlines, applied = receive.recv()
        probe.join(10)
    finally:
        for proc in (probe, neighbour):
            if proc is not None and proc.is_alive():
                proc.terminate()
            if proc is not None:
                proc.join(5)
        remove_segments(run_id)
    period_ns = 1e9 / RATE_HZ
    late = (starts - deadlines) * 1e-3
    jitter = np.abs(np.diff(starts) - period_ns) * 1e-3
    return {
        "rate_hz": RATE_HZ,
        "ticks": len(starts),
        "jitter_p50_us": float(np.percentile(jitter, 50)),
        "jitter_p99_us": float(np.percentile(jitter, 99)),
        "jitter_max_us": float(jitter.max()),
        "late_p50_us": float(np.percentile(late, 50)),
        "late_p99_us": float(np.percentile(late, 99)),
        "busy_neighbour": int(busy),
        "realtime": int(applied),
    }


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=10.0, help="measurement time (s)")
    parser.add_argument("--idle", action="store_true", help="no busy neighbour process")
    parser.add_argument("--no-realtime", action="store_true",
                        help="normal scheduling instead of SCHED_FIFO for the node's loop")


def run(args: argparse.Namespace) -> dict:
    from inhand.core.errors import UserError

    if not args.seconds > 0:
        raise UserError(f"--seconds must be positive, got {args.seconds}")
    return run_jitter(args.seconds, busy=not args.idle,
                      realtime=0 if args.no_realtime else DEFAULT_RT_PRIORITY)
