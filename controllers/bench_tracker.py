"""``inhand bench tracker``: one tracker tick (references, kinematics, model, OSQP solve).

The rotate-sphere scene with a plan holding the initial grasp and planned forces above the
threshold (every contact in HFMC), tactile forces varying tick by tick so that each solve
differs from the last. Figures: p50/p99/max of one ``Tracker.step`` [us] (wall time, and the
thread's CPU time, which other processes on a shared machine disturb less), OSQP iterations.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from inhand.controllers.tracker import Tactile, Tracker
from inhand.runtime.errors import UserError

S = 1_000_000_000


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--ticks", type=int, default=1000, help="timed ticks")
    parser.add_argument("--scene", default="rotate_sphere")


def run(args: argparse.Namespace) -> dict:
    if args.ticks < 10:
        raise UserError("--ticks must be at least 10")
    from inhand.models import load_scene

    scene = load_scene(args.scene)
    tracker = Tracker.from_scene(scene)
    x0 = scene.x_init()
    q = x0[scene.nq_u :]
    kin = tracker.kin.update(q, x0[: scene.nq_u])
    normals = kin.p_tip - kin.center
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-9)
    N = int(scene.params.get("horizon", 10))
    h = float(scene.params.get("h", 0.1))
    tracker.set_plan(0, h, np.tile(x0, (N + 1, 1)), np.tile(60.0 * normals, (N, 1, 1)), normals, 0)
    rng = np.random.default_rng(0)
    times, cpu, iters = [], [], []
    warmup = 20
    for k in range(args.ticks + warmup):
        now = k * S // 30
        if k % round(h * 30) == 0:  # a new plan at the planner's rate
            tracker.set_plan(now, h, np.tile(x0, (N + 1, 1)), np.tile(60.0 * normals, (N, 1, 1)),
                             normals, now)  # fmt: skip
        force = normals * (1.0 + 0.5 * np.sin(0.2 * k + np.arange(len(normals))))[:, None]
        tactile = Tactile(force, normals, kin.p_tip, np.ones(len(normals), bool), now)
        q_meas = q + 0.002 * rng.standard_normal(q.shape)
        t, c = time.perf_counter_ns(), time.thread_time_ns()
        tracker.step(now, q_meas, tactile)
        if k >= warmup:
            cpu.append((time.thread_time_ns() - c) * 1e-3)
            times.append((time.perf_counter_ns() - t) * 1e-3)
            iters.append(tracker.mpc.last_iterations)
    arr = np.asarray(times)
    return {
        "p50_us": float(np.percentile(arr, 50)),
        "p99_us": float(np.percentile(arr, 99)),
        "max_us": float(arr.max()),
        "cpu_p50_us": float(np.percentile(cpu, 50)),  # thread CPU time: less disturbed by load
        "cpu_p99_us": float(np.percentile(cpu, 99)),
        "osqp_iterations_p50": float(np.median(iters)),
        "osqp_iterations_max": int(np.max(iters)),
        "capacity_hz": float(1e6 / np.percentile(arr, 99)),
        "ticks": len(arr),
    }
