"""`inhand bench cqdc`: cost of the CQDC model's forward step, gradients and batches.

States near the scene's initial grasp (object turned at random, fingers perturbed by a few
hundredths of a radian, so some fingertips penetrate and need phase 1), commands within the
planner's bounds. Figures: medians over ``--repeats`` calls, in microseconds.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from inhand.core.errors import UserError
from inhand.core.scene_params import per_joint
from inhand.models import load_scene
from inhand.planners.cqdc import CqdcModel


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scene", default="rotate_sphere", help="scene name or YAML path")
    parser.add_argument("--repeats", type=int, default=300, help="timed calls per figure")
    parser.add_argument("--seed", type=int, default=0)


def _p50_us(fn, args_list) -> float:
    times = []
    for args in args_list:
        t0 = time.perf_counter()
        fn(*args)
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e6)


def run(args: argparse.Namespace) -> dict:
    if args.repeats < 1:
        raise UserError("--repeats must be at least 1")
    scene = load_scene(args.scene)
    model = CqdcModel(scene)
    data = model.make_data()
    rng = np.random.default_rng(args.seed)
    x0 = scene.x_init()
    bound = per_joint(scene.planning.u_bound, model.nu, "u_bound")
    n = args.repeats
    X = np.array([model.integrate(x0, np.r_[rng.normal(size=model.nv_u) * 0.3,
                                            rng.normal(size=model.nu) * 0.02])
                  for _ in range(10 * n)])
    U = rng.uniform(-bound, bound, size=(10 * n, model.nu))
    # warm up (loads the compiled kernels)
    model.step(data, X[0], U[0])
    model.derivatives_batch(data, X[:10], U[:10])
    singles = [(data, X[k], U[k]) for k in range(n)]
    step = _p50_us(model.step, singles)
    grad = _p50_us(model.derivatives, singles)
    batches = [(data, X[10 * k:10 * k + 10], U[10 * k:10 * k + 10]) for k in range(n)]
    batch10 = _p50_us(model.step_batch, batches)
    grad10 = _p50_us(model.derivatives_batch, batches)
    ten_singles = _p50_us(lambda d, Xb, Ub: [model.step(d, x, u) for x, u in
                                             zip(Xb, Ub, strict=True)], batches)
    result = model.step_batch(data, X[:n], U[:n])
    return {
        "scene": scene.name,
        "nv": model.nv,
        "contact_pairs": model.contacts.n_pairs,
        "step_p50_us": step,
        "step_grad_p50_us": grad,
        "batch10_per_step_us": batch10 / 10,
        "batch10_speedup": ten_singles / batch10,
        "grad_batch10_per_knot_us": grad10 / 10,
        "newton_iterations_mean": float(result.iterations.mean()),
        "converged_fraction": float((result.status == 0).mean()),
    }
