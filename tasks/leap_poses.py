"""A pose-sequence node: drives the LEAP Hand through a cycle of hand poses.

It stands in for the planner until the LEAP manipulation tasks land: it reads ``joint_state``
once to start from the measured pose (no jump), then moves between the poses with a smooth
(cosine) blend over ``move`` s and holds each for ``hold`` s, forever. With ``output: plan``
(the launch files) it publishes that trajectory as a ``plan`` of the scene's size (knots every
``h`` s from now, no contact forces) for the tracker in JSC mode; with ``output:
joint_command`` it commands the driver directly. Poses are in model order (per finger flex,
side, PIP, DIP for index, middle, ring; thumb CMC, axial, MCP, IP), in radians.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from inhand.core import messages
from inhand.core.errors import UserError
from inhand.core.plan import Plan, write_plan
from inhand.core.topics import JOINT_COMMAND, JOINT_STATE, PLAN
from inhand.runtime.node import Declared, Node, NodeContext

OPEN = [0.0] * 16
CURL = [1.0, 0.0, 1.0, 0.8] * 3 + [1.0, 1.0, 0.5, 0.5]
SPREAD = [0.2, 0.3, 0.2, 0.1, 0.2, 0.0, 0.2, 0.1, 0.2, -0.3, 0.2, 0.1, 0.3, 0.3, 0.0, 0.0]
PINCH = [0.9, 0.0, 0.6, 0.4, 0.2, 0.0, 0.2, 0.1, 0.2, 0.0, 0.2, 0.1, 1.2, 1.1, 0.4, 0.4]


def blend(q_from: np.ndarray, q_to: np.ndarray, s: float) -> np.ndarray:
    """Cosine interpolation between two poses (n,), s in [0, 1] (zero velocity at both ends)."""
    w = 0.5 - 0.5 * np.cos(np.pi * min(max(s, 0.0), 1.0))
    return (1.0 - w) * q_from + w * q_to


class PoseSequence:
    """Poses (k, n) [rad] visited in a cycle from a start pose (n,) taken at time t0 [ns]:
    a cosine blend over `move` s into each pose, then `hold` s on it."""

    def __init__(self, poses: np.ndarray, move: float, hold: float, start: np.ndarray,
                 t0: int) -> None:
        self.poses, self.start, self.t0 = np.asarray(poses, float), np.asarray(start, float), t0
        self.move_ns, self.segment_ns = move * 1e9, (move + hold) * 1e9

    def target(self, now: int) -> np.ndarray:
        """The commanded pose (n,) at run time `now` [ns]."""
        k, into = divmod(max(now - self.t0, 0), self.segment_ns)
        k = int(k)
        q_from = self.start if k == 0 else self.poses[(k - 1) % len(self.poses)]
        return blend(q_from, self.poses[k % len(self.poses)], into / self.move_ns)


class LeapPoseSequence(Node):
    """Publishes the pose sequence as ``plan`` (for the tracker) or ``joint_command``.

    Params: ``poses`` (a list of n_joints angles each), ``move``, ``hold`` [s], ``output``
    (plan | joint_command), ``scene`` (the plan's sizes, h and object state).
    """

    period = 0.1
    defaults: ClassVar[dict] = {"poses": [CURL, SPREAD, PINCH, OPEN], "move": 1.5, "hold": 1.0,
                                "output": "plan", "scene": "leap_open_door"}
    inputs: ClassVar[dict[str, str]] = {JOINT_STATE: "joint_state(nq_a)"}
    outputs: ClassVar[dict[str, str]] = {PLAN: "plan(nq, nq_a, n_fingertips, horizon)",
                                         JOINT_COMMAND: "joint_command(nq_a)"}

    @classmethod
    def topics_for(cls, params: Mapping[str, Any]) -> Declared:
        """One output: the topic ``params["output"]`` names."""
        output = params.get("output", cls.defaults["output"])
        return Declared(dict(cls.inputs), {t: m for t, m in cls.outputs.items() if t == output})

    def __init__(self, ctx: NodeContext) -> None:
        super().__init__(ctx)
        from inhand.models import load_scene

        p = {**self.defaults, **ctx.params}
        if p["output"] not in ("plan", "joint_command"):
            raise UserError(f"poses: output must be plan or joint_command, got {p['output']!r}")
        scene = load_scene(str(p["scene"]))
        n = scene.nq_a
        poses = np.asarray(p["poses"], float)
        if poses.ndim != 2 or poses.shape[1] != n or not np.all(np.isfinite(poses)):
            raise UserError(f"poses: expected a list of poses of {n} finite angles each")
        if p["move"] <= 0 or p["hold"] < 0:
            raise UserError("poses: move must be > 0 s and hold >= 0 s")
        self.poses, self.move, self.hold = poses, p["move"], p["hold"]
        self.h, self.horizon = scene.planning.h, scene.planning.horizon
        self.x_u = np.asarray(scene.params.get("x_u_init", np.zeros(scene.nq - n)), float)
        self.state = ctx.bus.subscriber(JOINT_STATE, messages.joint_state(n))
        if p["output"] == PLAN:
            nc = len(scene.fingertips)
            self.pub = ctx.bus.publisher(PLAN, messages.plan(scene.nq, n, nc, self.horizon))
        else:
            self.pub = ctx.bus.publisher(JOINT_COMMAND, messages.joint_command(n))
        self.output = p["output"]
        self.sequence: PoseSequence | None = None  # starts at the first measured pose

    def step(self, now: int) -> None:
        if self.sequence is None:
            rec = self.state.latest()
            if rec is None:
                return  # nothing measured yet: command nothing
            if not np.all(np.isfinite(rec["q"])):
                self.count("rejected")
                return
            self.sequence = PoseSequence(self.poses, self.move, self.hold, rec["q"], now)
        out = self.pub.loan()
        if self.output == "joint_command":
            out["q_d"] = self.sequence.target(now)
        else:
            knots = np.array([self.sequence.target(now + round(k * self.h * 1e9))
                              for k in range(self.horizon + 1)])
            nc, n = out["normals"].shape[0], self.horizon
            x = np.hstack([np.tile(self.x_u, (n + 1, 1)), knots])
            write_plan(out, Plan(t0=now, h=self.h, x=x, u=np.diff(knots, axis=0),
                                 forces=np.zeros((n, nc, 3)), normals=np.zeros((nc, 3)),
                                 points=np.zeros((n, nc, 3)),
                                 phi=np.ones((n, nc)),  # no contact anywhere
                                 cost=0.0, iterations=0, solve_time=0.0, status=0))
        self.pub.publish()
