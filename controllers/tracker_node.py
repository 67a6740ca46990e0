"""The tracker node: the tactile-feedback MPC at 30 Hz on the bus (a thin wrapper of ``Tracker``).

Reads the latest ``plan``, ``joint_state`` and ``tactile``; publishes ``joint_command`` (with
``state_age``: the age of the joint_state it answers, its sensor-to-command latency) and,
after every MPC solve, ``tracker/reference`` (``messages.tracker_reference``): the eq. (24)
force reference it tracked, which contacts Table III force-tracks, the measured normal forces
and the solver's iterations and status, so logs compare the tracked reference (not the
planner's raw CQDC forces) with the tactile forces. The
degradations (no plan, stale plan, stale or non-finite tactile, non-finite joint state) are
decided by :class:`inhand.controllers.tracker.Tracker`; this node counts each one in its
heartbeat (``nonfinite`` for NaN/Inf input, else ``rejected``, by kind) and logs when the
degradation changes.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from inhand.controllers.tracker import Tracker
from inhand.core import messages
from inhand.core.plan import read_plan
from inhand.core.tactile import Tactile, read_tactile
from inhand.core.topics import JOINT_COMMAND, JOINT_STATE, PLAN, TACTILE, TRACKER_REFERENCE
from inhand.runtime.node import Node, NodeContext

NONFINITE = ("joint_state_nonfinite", "tactile_nonfinite")
SOLVED = ("", "tactile_stale", "tactile_nonfinite")  # events of a tick that ran the MPC
JOINTS_FALLBACK = ("tactile_stale", "tactile_nonfinite")  # ... joints only, forces ignored
MODE_CODE = {"hfmc": 0, "jsc": 1, "joints": 2}
# OSQP status codes of the usable results (controllers.mpc); 0: any other (failed solve)
OSQP_CODE = {"solved": 1, "solved inaccurate": 2, "maximum iterations reached": 7}


class TrackerNode(Node):
    """HFMC/JSC tracker. Params: scene (name or path), mode (hfmc | jsc), plan_max_age [s],
    tactile_max_age [s], scene_params (entries of the scene's ``params`` to replace; its
    ``tracker`` entry is merged into the scene's tracker block, e.g. ``{tracker: {K_e: 2000}}``
    for the contact stiffness of a simulated plant)."""

    period = 1 / 30
    defaults: ClassVar[dict] = {"scene": "rotate_sphere", "mode": "hfmc", "plan_max_age": 1.0,
                                "tactile_max_age": 0.2, "scene_params": {}}
    inputs: ClassVar[dict[str, str]] = {PLAN: "plan(nq, nq_a, n_fingertips, horizon)",
                                        JOINT_STATE: "joint_state(nq_a)",
                                        TACTILE: "tactile(n_fingertips)"}
    outputs: ClassVar[dict[str, str]] = {JOINT_COMMAND: "joint_command(nq_a)",
                                         TRACKER_REFERENCE: "tracker_reference(n_fingertips)"}
    optional: ClassVar[frozenset[str]] = frozenset({TACTILE})   # without it: JSC

    def __init__(self, ctx: NodeContext) -> None:
        super().__init__(ctx)
        from inhand.models import load_scene

        p = ctx.params
        scene = load_scene(str(p["scene"]))
        overrides = dict(p["scene_params"])
        if isinstance(overrides.get("tracker"), dict):
            overrides["tracker"] = {**scene.params.get("tracker", {}), **overrides["tracker"]}
        scene = scene.with_params(**overrides)
        self.tracker = Tracker.from_scene(
            scene, mode=str(p["mode"]), plan_max_age=float(p["plan_max_age"]),
            tactile_max_age=float(p["tactile_max_age"]),
        )  # fmt: skip
        nq, nc = scene.nq_a, len(scene.fingertips)
        horizon = scene.planning.horizon
        self.plan_sub = ctx.bus.subscriber(PLAN, messages.plan(scene.nq, nq, nc, horizon))
        self.joint_state = ctx.bus.subscriber(JOINT_STATE, messages.joint_state(nq))
        self.tactile_sub = ctx.bus.subscriber(TACTILE, messages.tactile(nc))
        self.pub = ctx.bus.publisher(JOINT_COMMAND, messages.joint_command(nq))
        self.ref_pub = ctx.bus.publisher(TRACKER_REFERENCE, messages.tracker_reference(nc))
        Tracker.from_scene(scene).compile_kernels(scene)  # before ready, not on the first tick
        self._plan_seq = 0
        self._shown = ""

    def step(self, now: int) -> None:
        plan = self.plan_sub.latest()
        if plan is not None and int(plan["header"]["seq"]) != self._plan_seq:
            self._plan_seq = int(plan["header"]["seq"])
            self._set_plan(plan, now)
        js = self.joint_state.latest()
        if js is None:
            return
        tac = self.tactile_sub.latest()
        tactile = None if tac is None else read_tactile(tac)
        command = self.tracker.step(now, np.array(js["q"], float), tactile)
        event = self.tracker.last_event
        if event:
            self.count("nonfinite" if event in NONFINITE else event)
        if event != self._shown:
            if event:
                self.log.warning("tracker degraded: %s", event)
            else:
                self.log.info("tracker: back to normal operation")
            self._shown = event
        if command is not None:
            rec = self.pub.loan()
            rec["q_d"] = command
            rec["state_age"] = (self.ctx.clock.now() - int(js["header"]["stamp"])) * 1e-9
            self.pub.publish(stamp=now)
            if event in SOLVED:
                self._publish_reference(now, event, tactile)

    def _publish_reference(self, now: int, event: str, tactile: Tactile | None) -> None:
        """``tracker/reference`` of this tick's solve: the reference forces of the MPC's first
        knot (tick + lead + dt), from which Table III's choice ``active`` is made."""
        tracker, W = self.tracker, self.tracker.last_weights
        rec = self.ref_pub.loan()
        rec["force_ref"] = tracker.last_force_ref
        rec["normal"] = W.normals
        rec["active"] = W.active
        blind = event in JOINTS_FALLBACK
        # the normal force the MPC started from (0 in the joints fallback: no usable reading)
        rec["force_measured"] = 0.0 if blind else np.sum(W.normals * tactile.force, axis=1)
        rec["mode"] = MODE_CODE["joints" if blind else tracker.cfg.mode]
        rec["iterations"] = tracker.mpc.last_iterations
        rec["status"] = OSQP_CODE.get(tracker.mpc.last_status, 0)
        self.ref_pub.publish(stamp=now)

    def _set_plan(self, record: np.ndarray, now: int) -> None:
        plan = read_plan(record)
        fields = (plan.x, plan.forces, plan.normals)
        if not (all(np.all(np.isfinite(f)) for f in fields) and np.isfinite(plan.h)
                and plan.h > 0):
            self.count("rejected_plan")
            self.log.warning("tracker: rejected a plan with non-finite values")
            return
        self.tracker.set_plan(plan.t0, plan.h, *fields, t_recv=now)
