"""The task nodes of an object free on a table (paper App. G.1): :class:`RotateCardTask`
(Fig. 17: the card turned to 180 deg with its centre at the target's x, y, where the scene
puts it) and
:class:`SlideBoardTask` (Fig. 18: the board slid 27 cm along y with its yaw kept), both a
:class:`PlanarTargetTask`.

It publishes a fixed-target ``goal`` (``position`` = the object's x, y [m] and yaw [rad] in the
hand frame; the planner moves its reference toward it by the scene's ``task.step`` per knot,
and the object's height targets 0, its rest on the table), watches ``object_state`` (x, y,
yaw, z) and the nodes' heartbeats, and when the run ends prints and writes its summary
(``tasks.metrics.planar_reach``): success (the yaw within ``threshold_deg`` of the target
while the position is within ``max_drift`` of it), the time to success, the minimum and final
yaw error, the final, smallest and largest position error, whether it ended within both.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from inhand.core import messages
from inhand.core.errors import UserError
from inhand.core.goal import FIXED_TARGET, Goal, write_goal
from inhand.core.topics import GOAL, OBJECT_STATE
from inhand.runtime.node import NodeContext
from inhand.tasks import metrics
from inhand.tasks.monitor import TaskMonitor, is_number, positive

MAX_DRIFT = 0.01   # m: the bound on the position error (the card's drift, the board's)
# the topics of a table task node (each declares them, as every node does)
TABLE_TASK_INPUTS = {OBJECT_STATE: "object_state(nq_u, nv_u)", "status/*": "status()"}
TABLE_TASK_OUTPUTS = {GOAL: "goal()"}


class PlanarTargetTask(TaskMonitor):
    """Fixed target (x, y, yaw) of a planar object; reach and position summary. Params: scene
    (a planar object), target ([x, y, yaw]; null: the scene's task.target), threshold_deg,
    max_drift [m], nodes, report."""

    abstract: ClassVar[bool] = True     # a base: not a node of its own (inhand graph)
    task: ClassVar[str] = "this task"
    inputs: ClassVar[dict[str, str]] = TABLE_TASK_INPUTS
    outputs: ClassVar[dict[str, str]] = TABLE_TASK_OUTPUTS

    def __init__(self, ctx: NodeContext) -> None:
        super().__init__(ctx)
        from inhand.models import load_scene

        p = ctx.params
        self.scene = scene = load_scene(str(p["scene"]))
        if scene.object_joint != "planar" or scene.nq_u < 3:
            raise UserError(f"task: scene {scene.name!r} has a {scene.object_joint} object; "
                            f"{self.task} moves a planar one (x, y, yaw)")
        target = scene.task.target if p["target"] is None else p["target"]
        if not (isinstance(target, list | tuple) and len(target) == 3
                and all(is_number(v) for v in target)):
            raise UserError(f"task: target must be [x, y, yaw] (m, m, rad) or the scene's "
                            f"params.task.target, got {target!r}")
        self.target = np.array(target, float)
        self.threshold = positive(p, "threshold_deg")
        self.max_drift = positive(p, "max_drift")
        self.goal_pub = ctx.bus.publisher(GOAL, messages.goal())
        self.state_sub = ctx.bus.subscriber(
            OBJECT_STATE, messages.object_state(scene.nq_u, scene.nv_u), queue=1000)
        self.t: list[float] = []
        self.q: list[np.ndarray] = []
        self.t0: int | None = None

    def step(self, now: int) -> None:
        if self.t0 is None:
            self.t0 = now
        write_goal(self.goal_pub.loan(), Goal(FIXED_TARGET, position=self.target))
        self.goal_pub.publish(stamp=now)
        for rec in self.state_sub.take():
            self.t.append((int(rec["header"]["stamp"]) - self.t0) * 1e-9)
            self.q.append(np.array(rec["q"], float))
        self.watch()

    def summary(self) -> dict:
        out: dict = {"target": self.target.tolist(), "threshold_deg": self.threshold,
                     "max_drift": self.max_drift}
        if self.t:
            out.update(metrics.planar_reach(np.array(self.t), np.array(self.q), self.target,
                                            np.deg2rad(self.threshold), self.max_drift))
        return {**out, **super().summary()}

    def describe(self, summary: dict) -> list[str]:
        if "min_error" not in summary:
            return ["  no object state received"]
        s, hit = summary, summary["time_to_success"]
        at = f" at {hit:.2f} s" if hit is not None else ""
        return [f"  success {'yes' if s['success'] else 'no'} (yaw within {self.threshold:g} "
                f"deg with the position within {self.max_drift * 100:g} cm){at}; min yaw error "
                f"{np.rad2deg(s['min_error']):.2f} deg, final {np.rad2deg(s['final_error']):.2f}"
                f" deg over {s['duration']:.1f} s",
                f"  position error final {summary['final_drift'] * 100:.2f} cm, smallest "
                f"{summary['min_drift'] * 100:.2f} cm, largest {summary['max_drift'] * 100:.2f}"
                f" cm (bound {self.max_drift * 100:g} cm)"]


class RotateCardTask(PlanarTargetTask):
    """The card turned 180 deg, its centre within 1 cm of where it started (8 deg)."""

    title = "rotate card summary:"
    task = "the rotate-card task"
    defaults: ClassVar[dict] = {"scene": "leap_rotate_card", "target": None,
                                "threshold_deg": metrics.SUCCESS_DEG, "max_drift": MAX_DRIFT,
                                "nodes": [], "report": ""}
    inputs: ClassVar[dict[str, str]] = TABLE_TASK_INPUTS
    outputs: ClassVar[dict[str, str]] = TABLE_TASK_OUTPUTS


class SlideBoardTask(PlanarTargetTask):
    """The board slid to its target, within 1 cm of it with its yaw within 5 deg."""

    title = "slide board summary:"
    task = "the slide-board task"
    defaults: ClassVar[dict] = {"scene": "leap_slide_board", "target": None,
                                "threshold_deg": 5.0, "max_drift": MAX_DRIFT,
                                "nodes": [], "report": ""}
    inputs: ClassVar[dict[str, str]] = TABLE_TASK_INPUTS
    outputs: ClassVar[dict[str, str]] = TABLE_TASK_OUTPUTS
