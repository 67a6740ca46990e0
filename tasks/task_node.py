"""The task node: :class:`TaskNode` is the rotate-sphere task of a launch file. It publishes the
``goal`` (a target orientation from its parameters, or a seeded random one within
``max_angle_deg`` of the start), watches ``object_pose`` and the nodes' heartbeats, and when the
run ends prints a summary (success = minimum orientation error below the threshold, minimum and
final error, time to success, per-node rates and overruns) and writes it as JSON (``report``).
"""

from __future__ import annotations

import json
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from inhand.core import messages
from inhand.core.errors import UserError
from inhand.core.goal import FIXED_TARGET, Goal, write_goal
from inhand.core.topics import GOAL, OBJECT_POSE
from inhand.runtime.node import Declared, Node, NodeContext
from inhand.tasks import metrics

HEARTBEAT_FIELDS = ("rate", "ticks", "overruns", "skipped", "exec_p99")


class TaskNode(Node):
    """Goal publisher and run summary. Params: target (quaternion x,y,z,w; [] = a random one
    from ``seed`` within ``max_angle_deg`` of the object's start), seed, max_angle_deg,
    threshold_deg, nodes (names whose heartbeats go into the summary), report (JSON path,
    "" = none)."""

    period = 0.1
    defaults: ClassVar[dict] = {"target": [], "seed": 0, "max_angle_deg": 90.0,
                                "threshold_deg": metrics.SUCCESS_DEG, "nodes": [],
                                "report": "", "scene": "rotate_sphere"}
    inputs: ClassVar[dict[str, str]] = {OBJECT_POSE: "object_pose()",
                                        "status/*": "status()"}   # status/<n> of params.nodes
    outputs: ClassVar[dict[str, str]] = {GOAL: "goal()"}

    @classmethod
    def topics_for(cls, params: Mapping[str, Any]) -> Declared:
        """The heartbeats read: ``status/<n>`` of each node ``n`` of ``params["nodes"]``."""
        nodes = params.get("nodes", cls.defaults["nodes"])
        return Declared({OBJECT_POSE: cls.inputs[OBJECT_POSE],
                         **{f"status/{n}": cls.inputs["status/*"] for n in nodes}},
                        dict(cls.outputs))

    def __init__(self, ctx: NodeContext) -> None:
        super().__init__(ctx)
        from inhand.models import load_scene
        from inhand.tasks.targets import random_targets

        p = ctx.params
        target = np.asarray(p["target"], float)
        if target.size == 0:
            start = load_scene(str(p["scene"])).x_init()[:4]
            target = random_targets(1, int(p["seed"]), start, float(p["max_angle_deg"]))[0]
        if target.shape != (4,) or not np.linalg.norm(target) > 0.5:
            raise UserError(f"task: target must be a quaternion (x,y,z,w), got {p['target']!r}")
        # the goal carries the target as given: the planner normalises it (once, so a target
        # given as a parameter and one sent as a goal reach the planner bit for bit alike)
        self.goal_quaternion = target
        self.target = target / np.linalg.norm(target)
        self.threshold = float(p["threshold_deg"])
        self.report = str(p["report"])
        self.goal_pub = ctx.bus.publisher(GOAL, messages.goal())
        self.pose_sub = ctx.bus.subscriber(OBJECT_POSE, messages.object_pose(), queue=1000)
        status = messages.status()
        self.status_subs = {n: ctx.bus.subscriber(f"status/{n}", status) for n in p["nodes"]}
        self.t: list[float] = []
        self.quats: list[np.ndarray] = []
        self.t0: int | None = None
        self.heartbeats: dict[str, dict] = {}

    def step(self, now: int) -> None:
        if self.t0 is None:
            self.t0 = now
        write_goal(self.goal_pub.loan(), Goal(FIXED_TARGET, quaternion=self.goal_quaternion))
        self.goal_pub.publish(stamp=now)
        for pose in self.pose_sub.take():
            self.t.append((int(pose["header"]["stamp"]) - self.t0) * 1e-9)
            self.quats.append(np.array(pose["quaternion"], float))
        for name, sub in self.status_subs.items():   # copied now: at close() the nodes and
            rec = sub.latest()                         # their records may be gone already
            if rec is not None:
                self.heartbeats[name] = {k: rec[k].item() for k in HEARTBEAT_FIELDS}

    def summary(self) -> dict:
        """Success, min/final error [rad], time to success [s], per-node timing."""
        out: dict = {"target": self.target.tolist(), "threshold_deg": self.threshold}
        if self.quats:
            t, err = np.array(self.t), metrics.orientation_error(np.array(self.quats),
                                                                 self.target)
            hit = metrics.first_below(t, err, np.deg2rad(self.threshold))
            out.update(success=hit is not None, min_error=float(err.min()),
                       final_error=float(err[-1]), time_to_success=hit, duration=float(t[-1]))
        out["nodes"] = dict(self.heartbeats)
        return out

    def close(self) -> None:
        s = self.summary()
        lines = ["rotate sphere summary:"]
        if "min_error" in s:
            hit = s["time_to_success"]
            lines.append(f"  success {'yes' if s['success'] else 'no'} (min error below "
                         f"{self.threshold:g} deg){f' at {hit:.2f} s' if hit is not None else ''}"
                         f"; min error {np.rad2deg(s['min_error']):.2f} deg, final "
                         f"{np.rad2deg(s['final_error']):.2f} deg over {s['duration']:.1f} s")
        else:
            lines.append("  no object pose received")
        for name, n in s["nodes"].items():
            lines.append(f"  {name}: {n['rate']:.1f} Hz, {n['ticks']} ticks, {n['overruns']} "
                         f"overruns, exec p99 {n['exec_p99'] * 1e3:.1f} ms")
        if self.report:
            Path(self.report).parent.mkdir(parents=True, exist_ok=True)
            Path(self.report).write_text(json.dumps(s, indent=1))
            lines.append(f"  report: {self.report}")
        print("\n".join(lines), file=sys.stderr, flush=True)
