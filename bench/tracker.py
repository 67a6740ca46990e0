"""``inhand bench tracker``: one tracker tick (references, kinematics, model, OSQP solve).

Synthetic (default): the rotate-sphere scene with a plan holding the initial grasp and planned
forces above the threshold (every contact in HFMC), tactile forces varying tick by tick so
that each solve differs from the last.

``--log RUN.mcap``: the tracker's inputs of a recorded run replayed (copper-rs style): at each
tick of the recorded tracker (its ``joint_command`` stamps) the newest ``plan``,
``joint_state`` and ``tactile`` stamped at or before it, so the solves see the real closed loop's
contact switches and new plans (which need more OSQP iterations than the synthetic ticks).

Figures: p50/p99/max of one tick, ``Tracker.set_plan`` (when a plan arrives) and
``Tracker.step`` [us] (wall time, and the thread's CPU time,
which other processes on a shared machine disturb less), OSQP iterations.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Iterator

import numpy as np

from inhand.controllers.tracker import Tracker
from inhand.core.errors import UserError
from inhand.core.plan import read_plan
from inhand.core.tactile import Tactile, read_tactile

S = 1_000_000_000


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--ticks", type=int, default=1000, help="timed ticks (synthetic)")
    parser.add_argument("--scene", default="rotate_sphere",
                        help="scene of the tracker (and of the log's run with --log)")
    parser.add_argument("--log", metavar="RUN.mcap",
                        help="replay the tracker inputs of a recorded run instead")


def run(args: argparse.Namespace) -> dict:
    if args.ticks < 10:
        raise UserError("--ticks must be at least 10")
    from inhand.models import load_scene

    scene = load_scene(args.scene)
    tracker = Tracker.from_scene(scene)
    ticks = _replayed_ticks(tracker, args.log) if args.log else _synthetic_ticks(tracker, scene,
                                                                                   args.ticks)
    times, cpu, iters = [], [], []
    for k, (now, plan, q, tactile) in enumerate(ticks):
        t, c = time.perf_counter_ns(), time.thread_time_ns()
        if plan is not None:  # a new plan arrived: part of this tick, as in the node
            tracker.set_plan(*plan, t_recv=now)
        tracker.step(now, q, tactile)
        if k >= WARMUP:
            cpu.append((time.thread_time_ns() - c) * 1e-3)
            times.append((time.perf_counter_ns() - t) * 1e-3)
            iters.append(tracker.mpc.last_iterations)
    if len(times) < 10:
        raise UserError(f"{args.log}: fewer than {WARMUP + 10} tracker ticks to replay")
    arr = np.asarray(times)
    return {
        "p50_us": float(np.percentile(arr, 50)),
        "p99_us": float(np.percentile(arr, 99)),
        "max_us": float(arr.max()),
        "cpu_p50_us": float(np.percentile(cpu, 50)),  # thread CPU time: less disturbed by load
        "cpu_p99_us": float(np.percentile(cpu, 99)),
        "osqp_iterations_p50": float(np.median(iters)),
        "osqp_iterations_p99": float(np.percentile(iters, 99)),
        "osqp_iterations_max": int(np.max(iters)),
        "capacity_hz": float(1e6 / np.percentile(arr, 99)),
        "ticks": len(arr),
    }


WARMUP = 20  # untimed first ticks (first calls, warm start)
# one tick's inputs: now [ns], the plan that arrived (set_plan's arguments) or None, q, tactile
Tick = tuple[int, tuple | None, np.ndarray, Tactile | None]


def _synthetic_ticks(tracker: Tracker, scene, n: int) -> Iterator[Tick]:
    x0, kin, normals = tracker.initial_grasp(scene)
    q = x0[scene.nq_u :]
    N, h = scene.planning.horizon, scene.planning.h
    rng = np.random.default_rng(0)
    for k in range(n + WARMUP):
        now = k * S // 30
        plan = None
        if k % round(h * 30) == 0:  # a new plan at the planner's rate
            plan = (now, h, np.tile(x0, (N + 1, 1)), np.tile(60.0 * normals, (N, 1, 1)), normals)
        force = normals * (1.0 + 0.5 * np.sin(0.2 * k + np.arange(len(normals))))[:, None]
        yield now, plan, q + 0.002 * rng.standard_normal(q.shape), Tactile(
            force, normals, kin.p_tip, np.ones(len(normals), bool), now)


def _replayed_ticks(tracker: Tracker, path: str) -> Iterator[Tick]:
    """The recorded tracker's ticks with the inputs it had (stamps: the run clock [ns])."""
    from inhand.runtime.logread import LogReader

    reader = LogReader(path)
    topics = reader.topics()
    missing = [t for t in ("joint_command", "plan", "joint_state", "tactile") if t not in topics]
    if missing:
        raise UserError(f"{path}: no {', '.join(missing)} in the log (a tracker run is needed)")
    streams = {t: reader.decode(t)[1] for t in ("joint_command", "plan", "joint_state", "tactile")}
    shapes = (streams["joint_state"]["q"].shape[1:], streams["tactile"]["force"].shape[1:],
              streams["plan"]["x"].shape[2:])  # fmt: skip
    if shapes != ((tracker.nq,), (tracker.nc, 3), (tracker.kin.nq_u + tracker.nq,)):
        raise UserError(f"{path}: the recorded run's joints/contacts do not match the scene's "
                        f"({tracker.nq} joints, {tracker.nc} contacts); pass its --scene")
    stamps = {t: r["header"]["stamp"] for t, r in streams.items()}
    plan_seen = -1
    for now in stamps["joint_command"]:
        i_plan, i_js, i_tac = (np.searchsorted(stamps[t], now, side="right") - 1
                               for t in ("plan", "joint_state", "tactile"))
        if i_js < 0:
            continue
        plan = None
        if i_plan >= 0 and i_plan != plan_seen:
            p, plan_seen = read_plan(streams["plan"][i_plan]), i_plan
            plan = (p.t0, p.h, p.x, p.forces, p.normals)
        tactile = read_tactile(streams["tactile"][i_tac]) if i_tac >= 0 else None
        yield int(now), plan, np.array(streams["joint_state"][i_js]["q"], float), tactile
