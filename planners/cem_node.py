"""The CEM baseline as a node: a thin wrapper of :class:`inhand.planners.cem.CemPlanner`.

Reads ``joint_state``, ``object_pose`` and ``goal``; publishes ``joint_command`` at its own
rate beside the ``mujoco`` driver.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from inhand.core import messages, so3
from inhand.core.errors import UserError
from inhand.core.goal import read_goal
from inhand.core.topics import GOAL, JOINT_COMMAND, JOINT_STATE, OBJECT_POSE, PLANNER_INPUTS
from inhand.planners.cem import CemConfig, CemPlanner
from inhand.runtime.node import Node, NodeContext


class CemNode(Node):
    """The CEM baseline on the bus: publishes the plan's servo targets every tick (rate: the
    policy's ``dt``, 100 Hz by default) and re-plans every ``replan_every`` ticks. Params: scene,
    seed, goal (quaternion x,y,z,w; default: the object's first measured orientation), cem
    (CemConfig fields), replan_every. Object velocity: finite differences of successive object
    poses; hand velocity: ``joint_state.dq``."""

    period = 0.01
    defaults: ClassVar[dict] = {"scene": "rotate_sphere", "seed": 0, "goal": [], "cem": {},
                                "replan_every": 1}
    inputs: ClassVar[dict[str, str]] = PLANNER_INPUTS
    outputs: ClassVar[dict[str, str]] = {JOINT_COMMAND: "joint_command(nq_a)"}
    optional: ClassVar[frozenset[str]] = frozenset({GOAL})   # the goal parameter, else hold

    def __init__(self, ctx: NodeContext) -> None:
        super().__init__(ctx)
        from inhand.models import load_scene

        p = {**self.defaults, **ctx.params}
        scene = load_scene(str(p["scene"]))
        self.planner = CemPlanner(scene, CemConfig.from_params(dict(p["cem"])), int(p["seed"]))
        goal = np.asarray(p["goal"], float)
        if goal.size not in (0, 4) or (goal.size and not np.linalg.norm(goal) > 0.5):
            raise UserError(f"cem: goal must be a unit quaternion (x,y,z,w), got {p['goal']!r}")
        self.goal = goal / np.linalg.norm(goal) if goal.size else None
        self.scene = scene
        self.joint_state = ctx.bus.subscriber(JOINT_STATE, messages.joint_state(scene.nq_a))
        self.object_pose = ctx.bus.subscriber(OBJECT_POSE, messages.object_pose())
        self.goal_sub = ctx.bus.subscriber(GOAL, messages.goal())
        self.pub = ctx.bus.publisher(JOINT_COMMAND, messages.joint_command(scene.nq_a))
        self.prev_pose: tuple[int, np.ndarray] | None = None
        self.replan_every = max(1, int(p["replan_every"]))
        self.ticks = 0

    def _object_velocity(self, stamp: int, quat: np.ndarray) -> np.ndarray:
        """Ball angular velocity in the body frame (MuJoCo qvel) from the last two poses."""
        omega = np.zeros(3)
        if self.prev_pose is not None and stamp > self.prev_pose[0]:
            rel = so3.mul(so3.conj(self.prev_pose[1]), quat)   # body frame: prev^-1 quat
            omega = so3.log(rel) / ((stamp - self.prev_pose[0]) * 1e-9)
        if self.prev_pose is None or stamp != self.prev_pose[0]:
            self.prev_pose = (stamp, quat)
        return omega

    def step(self, now: int) -> None:
        js, pose = self.joint_state.latest(), self.object_pose.latest()
        if js is None or pose is None:
            return
        quat = np.array(pose["quaternion"], float)
        q, dq = np.array(js["q"], float), np.array(js["dq"], float)
        if not (np.all(np.isfinite(quat)) and np.all(np.isfinite(q)) and
                np.linalg.norm(quat) > 0.5):
            self.count("rejected")
            return
        quat /= np.linalg.norm(quat)
        g = self.goal_sub.latest()
        target = None if g is None else read_goal(g)
        if target is not None:
            goal = target.quaternion
        else:
            if g is not None:
                self.count("rejected")                  # a bad goal record: keep the fallback
            if self.goal is None:
                self.goal = quat.copy()
            goal = self.goal
        v = np.r_[self._object_velocity(int(pose["header"]["stamp"]), quat), dq]
        if self.ticks % self.replan_every == 0 or self.planner.policy is None:
            command = self.planner.plan(now * 1e-9, np.r_[quat, q], goal, v)
        else:
            command = self.planner.action(now * 1e-9)
        self.ticks += 1
        rec = self.pub.loan()
        rec["q_d"] = command
        self.pub.publish(stamp=now)

    def close(self) -> None:
        self.planner.close()
