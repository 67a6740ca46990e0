"""The rotate-valve task node (paper App. G.1, Fig. 10): :class:`RotateValveTask` asks for a
continuous rotation of the valve about its hinge and judges the run by its rotation speed.

It publishes a constant-velocity ``goal`` (the valve angle's rate ``speed`` [rad/s]; default the
scene's ``task.step`` per planning step h, the authors' reference), watches ``object_state``
(the valve angle) and the nodes' heartbeats, and when the run ends prints and writes its
summary: the rotation [rad] and the average rotation speed [rad/s] over the run (the paper's
figure), the speed over its last ``window`` seconds (a valve that stalls late shows there), and
success = an average speed of at least ``min_speed``.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from inhand.core.errors import UserError
from inhand.core.goal import CONSTANT_VELOCITY, Goal
from inhand.runtime.node import NodeContext
from inhand.tasks import metrics
from inhand.tasks.monitor import JOINT_TASK_INPUTS, JOINT_TASK_OUTPUTS, JointTaskMonitor


class RotateValveTask(JointTaskMonitor):
    """Constant-rate goal and speed summary. Params: scene, speed [rad/s] (null: the scene's
    task.step / h), min_speed [rad/s] (success), window [s], nodes, report, label (the task's
    name in the summary's first line: the smoothing study's sphere door uses this node too)."""

    task = "the rotate-valve task"
    defaults: ClassVar[dict] = {"scene": "allegro_valve", "speed": None, "min_speed": 0.1,
                                "window": 10.0, "nodes": [], "report": "", "label": "rotate valve"}
    inputs: ClassVar[dict[str, str]] = JOINT_TASK_INPUTS
    outputs: ClassVar[dict[str, str]] = JOINT_TASK_OUTPUTS

    def __init__(self, ctx: NodeContext) -> None:
        super().__init__(ctx)
        p, scene = ctx.params, self.scene
        self.title = f"{p['label']} summary:"
        speed = p["speed"]
        if speed is None:
            if scene.task.step is None:
                raise UserError(f"task: scene {scene.name!r} has no params.task.step; "
                                "give the task a speed")
            speed = scene.task.step / scene.planning.h
        self.speed = _positive("speed", speed)
        self.min_speed = _positive("min_speed", p["min_speed"], zero=True)
        self.window = _positive("window", p["window"])

    def goal(self) -> Goal:
        return Goal(CONSTANT_VELOCITY, velocity=np.r_[self.speed, 0.0, 0.0])

    def summary(self) -> dict:
        """Rotation [rad], average and final-window speed [rad/s], success, per-node timing."""
        out: dict = {"speed_goal": self.speed, "min_speed": self.min_speed}
        if len(self.t) > 1:
            s = metrics.rotation_speed(np.array(self.t), np.array(self.angle), self.window)
            out.update(success=s["speed"] >= self.min_speed, **s)
        return {**out, **super().summary()}

    def describe(self, summary: dict) -> list[str]:
        s = summary
        if "speed" not in s:
            return ["  no valve angle received"]
        return [f"  success {'yes' if s['success'] else 'no'} (average speed at least "
                f"{self.min_speed:g} rad/s); turned {s['rotation']:.2f} rad in "
                f"{s['duration']:.1f} s: {s['speed']:.3f} rad/s (goal {self.speed:.3f}), "
                f"{s['speed_final']:.3f} rad/s over the last {self.window:g} s"]


def _positive(name: str, value, zero: bool = False) -> float:
    ok = isinstance(value, int | float) and not isinstance(value, bool) and np.isfinite(value)
    if not ok or value < 0 or (value == 0 and not zero):
        raise UserError(f"task: {name} must be a number {'>=' if zero else '>'} 0, "
                        f"got {value!r}")
    return float(value)
