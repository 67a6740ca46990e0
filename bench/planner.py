"""``inhand bench planner``: CIMPC ticks of a task (``--scene``), and the Crocoddyl set-up.

A real trajectory first: the planning-only closed loop (the first planned state becomes the
next state) from the scene's initial grasp toward the task's goal: a target rotation for a ball
object (rotate sphere, ``--angle``), the scene's constant rate (``task.step`` per planning step)
for an object on a hinge, slide or planar joint (rotate valve: the valve turned continuously).
Every tick of it is timed
(``Cimpc.plan``: problem, warm start, 2 Box-DDP iterations, plan output). Then, when
``crocoddyl`` is importable (the ``bench`` extra), the same ticks (same state, goal and warm-start
controls) go through Crocoddyl's ``SolverBoxDDP`` with the CQDC model and the same costs
wrapped as Python action models (one per knot: the paper's set-up), and the figures are put
side by side: solve time p50/p95 [ms] (wall; ``cpu_p50_ms``: the process's CPU time, less
disturbed by other load on a shared machine) and the cost reached.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from inhand.core.errors import UserError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scene", default="rotate_sphere", help="scene name or YAML path")
    parser.add_argument("--ticks", type=int, default=40, help="MPC ticks to time (default 40)")
    parser.add_argument("--angle", type=float, default=60.0,
                        help="target rotation [deg] about (0, 1, 1)/sqrt(2) (default 60)")
    parser.add_argument("--no-crocoddyl", action="store_true", help="skip the Crocoddyl side")


def run(args: argparse.Namespace) -> dict:
    from inhand.models import load_scene
    from inhand.planners.cimpc import Cimpc, PlannerState

    if args.ticks < 2:
        raise UserError("--ticks must be at least 2")
    scene = load_scene(args.scene)
    mpc = Cimpc(scene)
    x = scene.x_init()
    goal, progress = _task(scene, x, args.angle, mpc.h)
    mpc.plan(PlannerState(0, x), goal)          # compile / warm caches, not timed
    ticks, times, cpu, costs, warm = [], [], [], [], None
    for k in range(args.ticks):
        state = PlannerState(int(k * mpc.h * 1e9), x)
        ticks.append((state, warm))
        c0 = time.process_time()
        plan = mpc.plan(state, goal, warm)
        cpu.append(time.process_time() - c0)
        times.append(plan.solve_time)
        costs.append(plan.cost)
        x, warm = plan.x[1].copy(), plan
    t = np.array(times) * 1e3
    out: dict[str, Any] = {
        "ticks": len(ticks), "p50_ms": float(np.median(t)), "p95_ms": float(np.percentile(t, 95)),
        "mean_ms": float(t.mean()), "cpu_p50_ms": float(np.median(cpu) * 1e3),
        "cost_mean": float(np.mean(costs)), **progress(x),
    }
    if args.no_crocoddyl:
        return out
    try:
        import crocoddyl  # noqa: F401
    except ImportError:
        print("crocoddyl is not installed (pip install 'inhand[bench]'): Crocoddyl side skipped")
        return out
    ours, theirs, ctimes, ccpu = [], [], [], []
    for (state, warm_plan), cost in zip(ticks, costs, strict=True):
        c0 = time.process_time()
        res = crocoddyl_tick(mpc, state, goal, warm_plan)
        ccpu.append(time.process_time() - c0)
        ctimes.append(res["time"])
        theirs.append(res["cost"])
        ours.append(cost)
    ct = np.array(ctimes) * 1e3
    out.update({
        "croc_p50_ms": float(np.median(ct)), "croc_p95_ms": float(np.percentile(ct, 95)),
        "croc_cpu_p50_ms": float(np.median(ccpu) * 1e3), "croc_cost_mean": float(np.mean(theirs)),
        "speedup_p50": float(np.median(ct) / np.median(t)),
        "cost_ratio_mean": float(np.mean(np.array(ours) / np.array(theirs))),
        "ticks_cost_leq_croc": int(np.sum(np.array(ours) <= np.array(theirs) * (1 + 1e-9))),
    })
    return out


def _task(scene: Any, x: np.ndarray, angle_deg: float, h: float) -> tuple[Any, Any]:
    """The benchmark's goal for a scene and how far the last state got: (goal, x -> dict)."""
    from inhand.core import so3
    from inhand.core.goal import CONSTANT_VELOCITY, FIXED_TARGET, Goal
    from inhand.models import EUCLIDEAN_JOINTS

    if scene.object_joint == "ball":
        axis = np.array([0.0, 1.0, 1.0]) / np.sqrt(2.0)
        target = so3.mul(so3.exp(np.deg2rad(angle_deg) * axis), x[:4])

        def error(xn: np.ndarray) -> dict:
            err = np.linalg.norm(so3.log(so3.mul(so3.conj(target), xn[:4])))
            return {"final_error_deg": float(np.rad2deg(err))}

        return Goal(FIXED_TARGET, quaternion=target), error
    if scene.object_joint in EUCLIDEAN_JOINTS and scene.task.step is not None:
        rate = np.zeros(3)
        rate[0] = scene.task.step / h
        start = x[: scene.nq_u].copy()

        def travel(xn: np.ndarray) -> dict:
            return {"object_travel": float(xn[0] - start[0])}

        return Goal(CONSTANT_VELOCITY, velocity=rate), travel
    raise UserError(f"bench planner: scene {scene.name!r} has a {scene.object_joint} object "
                    "without a task the benchmark knows (a ball object, or a hinge, slide or "
                    "planar one with params.task.step)")


def crocoddyl_tick(mpc: Any, state: Any, goal: Any, warm: Any) -> dict:
    """One tick through Crocoddyl's SolverBoxDDP: same problem, warm start and iterations.

    Returns {"time": s (problem build + warm-start rollout + solve), "cost": the cost reached,
    "X": (N+1, nq), "U": (N, nu)}.
    """
    import crocoddyl

    from inhand.planners.warmstart import shift_controls

    start = time.perf_counter()
    model, N = mpc.model, mpc.N
    x0 = np.asarray(state.x, float)
    costs = mpc.problem(x0, goal).costs
    cstate = _croc_state(model)
    running = []
    for t in range(N):
        am = _croc_action(cstate, model, mpc.data, costs.window(t), 0)
        am.u_lb = -mpc.u_bound
        am.u_ub = mpc.u_bound.copy()
        running.append(am)
    terminal = _croc_action(cstate, model, mpc.data, costs.window(N - 1), 1)
    problem = crocoddyl.ShootingProblem(x0, running, terminal)
    if warm is None:
        U0 = np.zeros((N, model.nu))
    else:
        tau = max(0.0, (state.t - warm.t0) * 1e-9)
        U0 = np.clip(shift_controls(warm.u, tau, mpc.h, mpc.beta1), -mpc.u_bound, mpc.u_bound)
    us = list(U0)
    xs = problem.rollout(us)
    solver = crocoddyl.SolverBoxDDP(problem)
    solver.solve(xs, us, mpc.iterations, True)   # xs is a rollout: feasible
    elapsed = time.perf_counter() - start
    X, U = np.array(solver.xs), np.array(solver.us)
    return {"time": elapsed, "cost": float(costs.calc(X, U).sum()), "X": X, "U": U}


def _croc_state(model: Any) -> Any:
    """The configuration manifold of the CQDC model as a Crocoddyl state (nx = nq, ndx = nv)."""
    import crocoddyl
    import pinocchio as pin

    pm = model.model
    both, first = crocoddyl.Jcomponent.both, crocoddyl.Jcomponent.first

    class CqdcState(crocoddyl.StateAbstract):
        def __init__(self) -> None:
            crocoddyl.StateAbstract.__init__(self, model.nq, model.nv)

        def zero(self):
            return pin.neutral(pm)

        def rand(self):
            return pin.randomConfiguration(pm)

        def diff(self, x0, x1):
            return model.difference(x0, x1)

        def integrate(self, x, dx):
            return model.integrate(x, dx)

        def Jdiff(self, x0, x1, firstsecond=both):
            J0 = pin.dDifference(pm, x0, x1, pin.ARG0)
            J1 = pin.dDifference(pm, x0, x1, pin.ARG1)
            return [J0, J1] if firstsecond == both else [J0] if firstsecond == first else [J1]

        def Jintegrate(self, x, dx, firstsecond=both):
            J0 = pin.dIntegrate(pm, x, dx, pin.ARG0)
            J1 = pin.dIntegrate(pm, x, dx, pin.ARG1)
            return [J0, J1] if firstsecond == both else [J0] if firstsecond == first else [J1]

        def JintegrateTransport(self, x, dx, Jin, firstsecond):
            arg = pin.ARG0 if firstsecond == first else pin.ARG1
            return pin.dIntegrateTransport(pm, x, dx, Jin, arg)

    return CqdcState()


def _croc_action(state: Any, model: Any, data: Any, costs: Any, index: int) -> Any:
    """One knot as a Crocoddyl action model: the CQDC step and the knot's costs.

    costs: a one-step ``CostSum.window``; index 0: running knot, 1: terminal knot.
    """
    import crocoddyl

    nu = model.nu

    class CqdcAction(crocoddyl.ActionModelAbstract):
        def __init__(self) -> None:
            crocoddyl.ActionModelAbstract.__init__(self, state, nu, 0)

        def _xu(self, x, u):
            u = np.zeros(nu) if u is None or index == 1 else np.asarray(u)
            return np.stack([x, x]), u[None]

        def calc(self, d, x, u=None):
            X, U = self._xu(x, u)
            if index == 0:
                d.xnext[:] = model.step(data, x, U[0]).x_next
            else:
                d.xnext[:] = x
            d.cost = float(costs.calc(X, U)[index])

        def calcDiff(self, d, x, u=None):
            X, U = self._xu(x, u)
            cd = costs.calc_diff(X, U)
            d.Lx[:] = cd.lx[index]
            d.Lxx[:] = cd.lxx[index]
            if index == 0:
                d.Fx[:], d.Fu[:] = model.derivatives(data, x, U[0])
                d.Lu[:] = cd.lu[0]
                d.Luu[:] = cd.luu[0]
                d.Lxu[:] = cd.lux[0].T

    return CqdcAction()
