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
from inhand.core.topics import DOOR_STATE_TRUE
from inhand.runtime.node import NodeContext
from inhand.tasks import metrics
from inhand.tasks.monitor import (
    JOINT_TASK_INPUTS,
    JOINT_TASK_OUTPUTS,
    TargetAngleTask,
    positive,
    reach_line,
)

OPEN_DEG = 30.0    # the door counts as opened past this angle (the criterion)


class OpenDoorTask(TargetAngleTask):
    """Fixed target angle; reach and door summary. Params: scene, target [rad] (null: the
    scene's task.target), threshold_deg, open_deg, door (true: the run has the simulated door,
    so a run without its state fails instead of being judged on the handle alone), nodes,
    report."""

    title = "open door summary:"
    task = "the open-door task"
    part = "handle"
    defaults: ClassVar[dict] = {"scene": "leap_open_door", "target": None,
                                "threshold_deg": metrics.SUCCESS_DEG, "open_deg": OPEN_DEG,
                                "door": False, "nodes": [], "report": ""}
    inputs: ClassVar[dict[str, str]] = {**JOINT_TASK_INPUTS, DOOR_STATE_TRUE: "door_state()"}
    outputs: ClassVar[dict[str, str]] = JOINT_TASK_OUTPUTS
    optional: ClassVar[frozenset[str]] = frozenset({DOOR_STATE_TRUE})   # hardware: no door

    def __init__(self, ctx: NodeContext) -> None:
        super().__init__(ctx)
        self.open_deg = positive(ctx.params, "open_deg")
        if not isinstance(ctx.params["door"], bool):
            raise UserError(f"task: door must be true or false, got {ctx.params['door']!r}")
        self.door_expected = ctx.params["door"]
        self.door_sub = ctx.bus.subscriber(DOOR_STATE_TRUE, messages.door_state(), queue=1000)
        self.door_t: list[float] = []        # s from the first tick
        self.door_angle: list[float] = []    # rad
        self.latched: list[bool] = []

    def step(self, now: int) -> None:
        super().step(now)
        for rec in self.door_sub.take():
            if not np.isfinite(rec["angle"]):
                self.count("nonfinite")       # counted, left out of the summary
                continue
            self.door_t.append((int(rec["header"]["stamp"]) - self.t0) * 1e-9)
            self.door_angle.append(float(rec["angle"]))
            self.latched.append(bool(rec["latched"]))

    def summary(self) -> dict:
        """The reach summary; with the door its max / final angle [rad], latch release and
        open times [s], and success needs the door opened too."""
        out = super().summary()
        if "success" in out and self.door_expected and not self.door_t:
            out.update(handle_success=out["success"], success=False, door_received=False)
        elif "success" in out and self.door_t:
            door = metrics.door_opening(np.array(self.door_t), np.array(self.door_angle),
                                        np.array(self.latched), np.deg2rad(self.open_deg))
            out.update(open_deg=self.open_deg, handle_success=out["success"], **door)
            out["success"] = bool(out["handle_success"] and door["door_opened"])
        return out

    def describe(self, summary: dict) -> list[str]:
        s = summary
        if s.get("door_received") is False:
            return [*super().describe(s), "  no door state received: not judged a success"]
        if "min_error" not in s or "door_opened" not in s:
            return super().describe(s)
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
