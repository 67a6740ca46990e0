"""The open-door task node (paper Sec. C, Fig. 3): :class:`OpenDoorTask` asks for the door
handle at its target angle (180 deg: the notch meets the latch) and judges the run.

It publishes a fixed-target ``goal`` (the angle in ``position[0]``; the planner moves its
reference toward it by the scene's ``task.step`` per knot), watches ``object_state`` (the
handle angle) and the nodes' heartbeats, and when the run ends prints and writes its summary:
success (the error went below ``threshold_deg``), the minimum and final error [rad], the time
to success [s], and whether the handle ended within the threshold (``final_within``): a push
after success must not leave it off.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from inhand.core.errors import UserError
from inhand.core.goal import FIXED_TARGET, Goal
from inhand.runtime.node import NodeContext
from inhand.tasks import metrics
from inhand.tasks.monitor import JOINT_TASK_INPUTS, JOINT_TASK_OUTPUTS, JointTaskMonitor, reach_line


class OpenDoorTask(JointTaskMonitor):
    """Fixed target angle and reach summary. Params: scene, target [rad] (null: the scene's
    task.target), threshold_deg, nodes, report."""

    title = "open door summary:"
    task = "the open-door task"
    defaults: ClassVar[dict] = {"scene": "leap_open_door", "target": None,
                                "threshold_deg": metrics.SUCCESS_DEG, "nodes": [],
                                "report": ""}
    inputs: ClassVar[dict[str, str]] = JOINT_TASK_INPUTS
    outputs: ClassVar[dict[str, str]] = JOINT_TASK_OUTPUTS

    def __init__(self, ctx: NodeContext) -> None:
        super().__init__(ctx)
        p, scene = ctx.params, self.scene
        target = scene.task.target if p["target"] is None else p["target"]
        if isinstance(target, tuple) and len(target) == 1:
            target = target[0]
        if not _number(target):
            raise UserError(f"task: target must be an angle [rad] (or the scene's "
                            f"params.task.target), got {target!r}")
        lower, upper = (float(v[0]) for v in scene.object_range())
        if not lower <= target <= upper:
            raise UserError(f"task: target {target:g} rad is outside the handle's range "
                            f"[{lower:g}, {upper:g}] (scene {scene.name})")
        self.target = float(target)
        threshold = p["threshold_deg"]
        if not _number(threshold) or threshold <= 0:
            raise UserError(f"task: threshold_deg must be a number > 0, got {threshold!r}")
        self.threshold = float(threshold)

    def goal(self) -> Goal:
        return Goal(FIXED_TARGET, position=np.r_[self.target, 0.0, 0.0])

    def summary(self) -> dict:
        """Success, min / final error [rad], time to success [s], final within, node timing."""
        out: dict = {"target": self.target, "threshold_deg": self.threshold}
        if self.t:
            err = np.abs(np.array(self.angle) - self.target)
            out.update(metrics.reach(np.array(self.t), err, np.deg2rad(self.threshold)))
            out["final_within"] = bool(out["final_error"] < np.deg2rad(self.threshold))
        return {**out, **super().summary()}

    def describe(self, summary: dict) -> list[str]:
        if "min_error" not in summary:
            return ["  no handle angle received"]
        return [reach_line(summary, self.threshold)]


def _number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and \
        bool(np.isfinite(value))
