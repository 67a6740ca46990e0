"""The open-box task node (paper App. G.1, Fig. 19): :class:`OpenBoxTask` asks for the box's
lid at its target angle and judges the run by the reach summary of
:class:`~inhand.tasks.monitor.TargetAngleTask`: whether the lid got within ``threshold_deg``
of the target, when, its minimum and final error, and whether it ended there
(``final_within``: a lid that falls back is not open).
"""

from __future__ import annotations

from typing import ClassVar

from inhand.tasks import metrics
from inhand.tasks.monitor import JOINT_TASK_INPUTS, JOINT_TASK_OUTPUTS, TargetAngleTask


class OpenBoxTask(TargetAngleTask):
    """Fixed target lid angle and reach summary. Params: scene, target [rad] (null: the
    scene's task.target), threshold_deg, nodes, report."""

    title = "open box summary:"
    task = "the open-box task"
    part = "lid"
    defaults: ClassVar[dict] = {"scene": "leap_open_box", "target": None,
                                "threshold_deg": metrics.SUCCESS_DEG, "nodes": [],
                                "report": ""}
    inputs: ClassVar[dict[str, str]] = JOINT_TASK_INPUTS
    outputs: ClassVar[dict[str, str]] = JOINT_TASK_OUTPUTS
