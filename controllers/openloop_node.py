"""The ``openloop`` baseline of Table II (paper App. G.6: the proposed method without the
low-level tracking controller): each new plan goes straight to the hand as servo targets.

``command: commanded`` (default) sends the plan's first commanded position ``x_a + u`` (knot 0),
the input of the CQDC model's joint stiffness and what the open-loop executions of [19] send to
an impedance-controlled hand; ``command: state`` sends the planned joint positions of knot 1 of
X* instead (in MuJoCo the fingertips then stay 2-3 mm off the sphere, where the smoothed
planning model already has contact forces, and nothing moves).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from inhand.core import messages
from inhand.core.errors import UserError
from inhand.core.plan import read_plan
from inhand.core.topics import JOINT_COMMAND, PLAN
from inhand.runtime.node import Node, NodeContext


class OpenLoopNode(Node):
    """Planned joints straight to the hand. Params: scene (name or path), command (commanded |
    state)."""

    period = 0.1
    defaults: ClassVar[dict] = {"scene": "rotate_sphere", "command": "commanded"}
    inputs: ClassVar[dict[str, str]] = {PLAN: "plan(nq, nq_a, n_fingertips, horizon)"}
    outputs: ClassVar[dict[str, str]] = {JOINT_COMMAND: "joint_command(nq_a)"}

    def __init__(self, ctx: NodeContext) -> None:
        super().__init__(ctx)
        from inhand.models import load_scene

        scene = load_scene(str(ctx.params["scene"]))
        self.nq_u = scene.nq_u
        self.commanded = ctx.params["command"] == "commanded"
        if ctx.params["command"] not in ("state", "commanded"):
            raise UserError(f"openloop: command must be state or commanded, got "
                            f"{ctx.params['command']!r}")
        horizon = scene.planning.horizon
        self.plan_sub = ctx.bus.subscriber(
            PLAN, messages.plan(scene.nq, scene.nq_a, len(scene.fingertips), horizon))
        self.pub = ctx.bus.publisher(JOINT_COMMAND, messages.joint_command(scene.nq_a))
        self._seq = 0

    def step(self, now: int) -> None:
        record = self.plan_sub.latest()
        if record is None or int(record["header"]["seq"]) == self._seq:
            return
        self._seq = int(record["header"]["seq"])
        plan = read_plan(record)
        if self.commanded:        # CQDC: the stiffness pulls toward q_a + u
            q_d = plan.x[0, self.nq_u:] + plan.u[0]
        else:
            q_d = plan.x[1, self.nq_u:]
        if not np.all(np.isfinite(q_d)):
            self.count("nonfinite")
            return
        rec = self.pub.loan()
        rec["q_d"] = q_d
        self.pub.publish(stamp=now)


