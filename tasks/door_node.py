"""The open-door task node (paper Sec. C, Fig. 3): :class:`OpenDoorTask` asks for the door
handle at its target angle (180 deg: the notch meets the latch) and judges the run: the turn
and, in simulation, the opening.

It publishes a fixed-target ``goal`` (the angle in ``position[0]``; the planner moves its
reference toward it by the scene's ``task.step`` per knot), watches ``object_state`` (the
handle angle), the simulated door on ``door_state_true`` (when the simulation has the door:
its angle, whether the latch holds) and the nodes' heartbeats. When the run ends it prints and
writes its summary: whether the handle reached the target (the error went below
``threshold_deg``), the minimum and final error [rad], the time to it [s], whether the handle
ended within the threshold (``final_within``: a push after success must not leave it off);
with the door, its largest and final angle [rad], when the latch released and when the door
passed ``open_deg`` [s]. ``success``: the handle reached the target and, with the door, the
door opened past ``open_deg`` (``handle_success``: the first part alone).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from inhand.core import messages
from inhand.core.errors import UserError
from inhand.core.goal import FIXED_TARGET, Goal
from inhand.core.topics import DOOR_STATE_TRUE
from inhand.runtime.node import NodeContext
from inhand.tasks import metrics
from inhand.tasks.monitor import JOINT_TASK_INPUTS, JOINT_TASK_OUTPUTS, JointTaskMonitor, reach_line

OPEN_DEG = 30.0    # the door counts as opened past this angle (the criterion)


class OpenDoorTask(JointTaskMonitor):
    """Fixed target angle; reach and door summary. Params: scene, target [rad] (null: the
    scene's task.target), threshold_deg, open_deg, nodes, report."""

    title = "open door summary:"
    task = "the open-door task"
    defaults: ClassVar[dict] = {"scene": "leap_open_door", "target": None,
                                "threshold_deg": metrics.SUCCESS_DEG, "open_deg": OPEN_DEG,
                                "nodes": [], "report": ""}
    inputs: ClassVar[dict[str, str]] = {**JOINT_TASK_INPUTS, DOOR_STATE_TRUE: "door_state()"}
    outputs: ClassVar[dict[str, str]] = JOINT_TASK_OUTPUTS
    optional: ClassVar[frozenset[str]] = frozenset({DOOR_STATE_TRUE})   # hardware: no door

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
        for key in ("threshold_deg", "open_deg"):
            if not _number(p[key]) or p[key] <= 0:
                raise UserError(f"task: {key} must be a number > 0, got {p[key]!r}")
        self.threshold, self.open_deg = float(p["threshold_deg"]), float(p["open_deg"])
        self.door_sub = ctx.bus.subscriber(DOOR_STATE_TRUE, messages.door_state(), queue=1000)
        self.door_t: list[float] = []        # s from the first tick
        self.door_angle: list[float] = []    # rad
        self.latched: list[bool] = []

    def goal(self) -> Goal:
        return Goal(FIXED_TARGET, position=np.r_[self.target, 0.0, 0.0])

    def step(self, now: int) -> None:
        super().step(now)
        for rec in self.door_sub.take():
            self.door_t.append((int(rec["header"]["stamp"]) - self.t0) * 1e-9)
            self.door_angle.append(float(rec["angle"]))
            self.latched.append(bool(rec["latched"]))

    def summary(self) -> dict:
        """Success, min / final error [rad], time to success [s], final within; with the door
        its max / final angle [rad], latch release and open times [s]; node timing."""
        out: dict = {"target": self.target, "threshold_deg": self.threshold}
        if self.t:
            err = np.abs(np.array(self.angle) - self.target)
            out.update(metrics.reach(np.array(self.t), err, np.deg2rad(self.threshold)))
            out["final_within"] = bool(out["final_error"] < np.deg2rad(self.threshold))
            if self.door_t:
                door = metrics.door_opening(np.array(self.door_t), np.array(self.door_angle),
                                            np.array(self.latched), np.deg2rad(self.open_deg))
                out.update(open_deg=self.open_deg, handle_success=out["success"], **door)
                out["success"] = bool(out["handle_success"] and door["door_opened"])
        return {**out, **super().summary()}

    def describe(self, summary: dict) -> list[str]:
        s = summary
        if "min_error" not in s:
            return ["  no handle angle received"]
        if "door_opened" not in s:
            return [reach_line(s, self.threshold)]
        lines = [f"  success {'yes' if s['success'] else 'no'} (handle below "
                 f"{self.threshold:g} deg and door past {self.open_deg:g} deg)",
                 "  handle:" + reach_line(s, self.threshold).removeprefix("  success")]
        lines.append(f"  door: {_at('latch released', s['latch_released_at'])}, "
                     f"{_at(f'past {self.open_deg:g} deg', s['door_open_time'])}; max "
                     f"{np.rad2deg(s['door_max']):.1f} deg, final "
                     f"{np.rad2deg(s['door_final']):.1f} deg")
        return lines


def _at(what: str, t: float | None) -> str:
    return f"{what} at {t:.2f} s" if t is not None else f"not {what}"


def _number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and \
        bool(np.isfinite(value))
