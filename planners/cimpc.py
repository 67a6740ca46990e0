"""The contact-implicit MPC (paper Sec. II-B, App. C, D): ``Cimpc.plan(state, goal, warm) -> Plan``.

Each tick builds the OCP of eq. (1) with the soft constraints of eq. (2) over the CQDC model
from the current state, warm-starts it from the last plan (App. D.1), runs a few Box-DDP
iterations (2 by default) within an optional deadline, and returns the motion-contact plan:
states, controls, the CQDC contact forces along the plan, contact points and normals.
A plain object: no process or bus knowledge (the planner node wraps it).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from inhand.core import so3
from inhand.core.goal import CONSTANT_VELOCITY, FIXED_TARGET, Goal, joint_target
from inhand.core.plan import Plan
from inhand.core.scene_params import per_joint
from inhand.planners import costs
from inhand.planners.ddp import LINE_SEARCHES, BoxDDP, IterationInfo, ShootingProblem
from inhand.planners.warmstart import warm_start

# Plan.status (the plan message's status field)
STATUS = {"max_iter": 0, "converged": 1, "deadline": 2, "reg_max": 3}


@dataclass
class PlannerState:
    """t: int ns of the run clock; x (nq,) = [x_u; x_a] (object pose, hand joints);
    in_contact (n_fingertips,) bool: the fingertips the tactile sensors report touching
    (None: no fresh tactile reading)."""

    t: int
    x: np.ndarray
    in_contact: np.ndarray | None = None


class Cimpc:
    """CIMPC over a CQDC model of a scene.

    scene: ``inhand.models.Scene``; model: a ``CqdcModel`` (None: built from the scene with the
    overrides; a given model keeps its own kappa, mu, K_a and h whatever the overrides say);
    overrides: entries of ``scene.params`` to replace (``Scene.with_params``: horizon, h,
    ddp_iterations, line_search, u_bound, beta1, weights, x_ref_a, self_collision_pairs,
    task.step: the largest move of the object reference per knot toward a fixed target, ...).

    Self-collision monitoring (App. C.3): ``params["self_collision_pairs"]`` lists the monitored
    fingertip pairs; "auto" (the default when the weight is non-zero) starts with none and adds
    every pair that comes closer than gamma in a returned plan.
    """

    def __init__(self, scene: Any, model: Any = None, **overrides: Any) -> None:
        tuned = scene.with_params(**overrides)
        if model is None:   # the contact model of the tuned parameters (kappa, mu, K_a, h)
            from inhand.planners.cqdc import CqdcModel

            model = CqdcModel(tuned)
        self.scene, self.model = scene, model
        self.data = model.make_data()
        self.layout = costs.StateLayout.from_scene(scene)
        planning = tuned.planning
        self.N = planning.horizon
        self.h = planning.h
        self.iterations = planning.ddp_iterations
        self.line_search = LINE_SEARCHES[planning.line_search]   # BoxDDP's rules
        self.beta1 = planning.beta1
        # (nq_a,) |u| per planning step of each hand joint [rad or m]
        self.u_bound = per_joint(planning.u_bound, self.layout.nq_a, "u_bound")
        self.ref_step = tuned.task.step   # max reference move per knot
        self.weights = costs.CostWeights.from_params(tuned.params)
        self.weights.object_profile(self.layout, self.N)   # one-line errors now, not per plan
        self.weights.joint_scales(self.layout.nq_a)
        self.x_ref_a = np.asarray(planning.x_ref_a, float)
        self.hold_deg = planning.hold_deg
        self.hold_gap = planning.hold_gap
        self.hold_finger_reg = planning.hold_finger_reg
        self.hold_iterations = planning.hold_ddp_iterations or self.iterations
        self.compensate_penetration = planning.compensate_penetration
        self.compensate_gap = planning.compensate_gap
        self.hold_ref: np.ndarray | None = None   # the fingers' reference while holding
        # (nq_a,) bool: the joints of the fingers the hold sends back to x_ref_a (hold_gap)
        self.returning = np.zeros(self.layout.nq_a, bool)
        # (nc, nq_a) bool: each fingertip's own finger joints (the hold puts lifted fingers
        # back); a wrist's joints move every fingertip and are no finger's
        self.finger_joints = model.contacts.slot_dofs()[:, self.layout.nv_u:].copy()
        self.finger_joints[:, scene.wrist_indices] = False
        self.q_lower, self.q_upper = np.asarray(scene.q_lower), np.asarray(scene.q_upper)
        self.kinematics: costs.LinkKinematics | None = None
        pairs = planning.self_collision_pairs
        self.auto_pairs = pairs == "auto"
        self.monitored: list[tuple[str, str]] = [] if self.auto_pairs else list(pairs)
        if self.weights.self_collision > 0:
            pm, gm = scene.pin_model()
            self.kinematics = costs.LinkKinematics.from_geometries(pm, gm,
                                                                   list(scene.fingertip_geoms))
        self.solver_reg = 1e-6

    # -- problem -------------------------------------------------------------------------------

    def references(self, x0: np.ndarray, goal: Goal) -> np.ndarray:
        """x_ref_u at the N+1 knots (N+1, nq_u) for the current object state x0[:nq_u]."""
        lay = self.layout
        xu = x0[: lay.nq_u]
        if goal.mode == CONSTANT_VELOCITY:
            return costs.object_reference(lay, xu, self.N, self.h,
                                          angular_velocity=goal.angular_velocity,
                                          velocity=goal.velocity)
        if lay.object_joint == "ball":
            target = goal.quaternion
        elif lay.object_joint == "free":
            target = np.r_[goal.position, goal.quaternion]
        else:
            target = joint_target(goal.position, lay.nq_u)
        return costs.object_reference(lay, xu, self.N, self.h, target=target,
                                      max_step=self.ref_step)

    def finger_reference(self, x0: np.ndarray, goal: Goal) -> np.ndarray:
        """x_ref_a (nq_a,) of the finger regulation (eq. 11). Goal hold (``hold_deg`` =
        (enter, leave)): once the object (its orientation, or a hinge's angle) is within
        ``enter`` degrees of a fixed target the
        fingers regulate to where they are then (nothing needs to move: no regrasp), until the
        error exceeds ``leave``. With ``hold_gap``, a finger whose tip is farther than that from
        the object (a finger lifted when the hold began, or since) regulates to its x_ref_a
        posture instead, so that the grasp that holds has every finger on the object."""
        lay = self.layout
        if self.hold_deg is None or goal.mode != FIXED_TARGET or lay.object_joint not in (
                "ball", "free", "hinge"):
            return self.x_ref_a
        if lay.object_joint == "hinge":      # the angle to the target angle
            error = np.rad2deg(abs(float(goal.position[0]) - float(x0[0])))
        else:                                # the orientation error
            error = np.rad2deg(float(np.squeeze(so3.angle(goal.quaternion,
                                                           x0[lay.nq_u - 4: lay.nq_u]))))
        if self.hold_ref is None and error < self.hold_deg[0]:
            self.hold_ref = np.array(x0[lay.nq_u:], float)
        elif self.hold_ref is not None and error > self.hold_deg[1]:
            self.hold_ref = None
        if self.hold_ref is None:
            return self.x_ref_a
        if self.hold_gap is not None:   # on the distances as compensated (phi_offset)
            lifted = self.model.contacts.object_distances(x0, self.data.phi_offset) \
                > self.hold_gap
            joints = self.finger_joints[lifted].any(axis=0)
            self.hold_ref[joints] = self.x_ref_a[joints]
            self.returning = joints
        return self.hold_ref

    def finger_weights(self, hold: bool) -> np.ndarray:
        """Finger regulation weights (N+1, nq_a): the scene's profile; in the hold, with
        ``hold_finger_reg``, the joints of the fingers ``hold_gap`` sends back (their tips off
        the object) weigh at least that on every running knot, so that a plan brings them back
        within its horizon instead of only at its end."""
        w = self.weights.finger_profile(self.N, self.layout.nq_a)
        if hold and self.hold_finger_reg is not None and self.returning.any():
            floor = self.hold_finger_reg / self.weights.joint_scales(self.layout.nq_a) ** 2
            cols = np.flatnonzero(self.returning)
            w[:self.N, cols] = np.maximum(w[:self.N, cols], floor[cols])
        return w

    def problem(self, x0: np.ndarray, goal: Goal, x_ref_a: np.ndarray | None = None,
                hold: bool = False) -> ShootingProblem:
        """The OCP (1)-(2) from x0 (nq,) toward the goal (x_ref_a: default the scene's; hold:
        in the goal hold: the lifted fingers' weights of :meth:`finger_weights`)."""
        lay, N, w = self.layout, self.N, self.weights
        running = np.r_[np.ones(N), 0.0]   # eq. (2): the terminal cost is regulation only
        terms = [
            costs.ObjectRegulation(lay, self.references(x0, goal), w.object_profile(lay, N)),
            costs.FingerRegulation(lay, self.x_ref_a if x_ref_a is None else x_ref_a,
                                   self.finger_weights(hold), N),
            costs.ControlRegulation(w.control_weight(lay.nq_a), N, self.model.nu),
        ]
        if w.joint_limits > 0:
            terms.append(costs.JointLimits(lay, self.q_lower, self.q_upper,
                                           w.joint_limits * running, N))
        if w.self_collision > 0 and self.monitored:
            terms.append(costs.SelfCollision(lay, self.kinematics, self.monitored,
                                             w.self_collision_gamma, w.self_collision * running,
                                             N))
        cost_sum = costs.CostSum(self.model.nv, self.model.nu, N, terms)
        diff = lay.difference if lay.batch_difference else None
        return ShootingProblem(x0, self.model, cost_sum, N, -self.u_bound, self.u_bound,
                               self.data, difference=diff)

    def phi_offset(self, x0: np.ndarray, in_contact: np.ndarray | None) -> np.ndarray | None:
        """(P,) [m] what each pair's signed distance loses over the horizon (None: nothing):
        a fingertip inside the model object (``compensate_penetration``) and one the tactile
        sensors report touching within ``compensate_gap`` of it are taken as touching it
        (in_contact (n_fingertips,) bool or None). For an object of several geometries the gap
        closed is the one to the fingertip's nearest."""
        contacts = self.model.contacts
        if in_contact is not None and np.shape(in_contact) != (contacts.n_slots,):
            raise ValueError(f"in_contact: {contacts.n_slots} flags expected, got shape "
                             f"{np.shape(in_contact)}")
        if not self.compensate_penetration and (self.compensate_gap is None or in_contact is None):
            return None
        phi = contacts.pair_distances(x0)
        offset = np.zeros_like(phi)
        tips = contacts.tip_object
        if self.compensate_penetration:
            offset = np.where(tips, np.minimum(phi, 0.0), 0.0)
        if self.compensate_gap is not None and in_contact is not None:
            # the touched fingertip's nearest object geometry, if the model gap is small
            nearest = np.full(contacts.n_slots, -1)
            for i in np.flatnonzero(tips):
                s = contacts.slot[i]
                if nearest[s] < 0 or phi[i] < phi[nearest[s]]:
                    nearest[s] = i
            for s in np.flatnonzero(np.asarray(in_contact, bool)):
                i = nearest[s]
                if i >= 0 and 0.0 < phi[i] < self.compensate_gap:
                    offset[i] = phi[i]
        return offset

    # -- one tick ------------------------------------------------------------------------------

    def plan(self, state: PlannerState, goal: Goal, warm: Plan | None = None,
             deadline: float | None = None, callbacks=()) -> Plan:
        """One MPC tick. deadline: time.perf_counter() seconds; past it the best plan so far.

        warm: the last plan (its U* is shifted by beta1 * (state.t - warm.t0), App. D.1).
        """
        start = time.perf_counter()
        x0 = np.asarray(state.x, float)
        self.data.phi_offset = self.phi_offset(x0, state.in_contact)
        x_ref_a = self.finger_reference(x0, goal)
        pb = self.problem(x0, goal, x_ref_a, hold=self.hold_ref is not None)
        tau = 0.0 if warm is None else max(0.0, (state.t - warm.t0) * 1e-9)
        init = warm_start(pb, None if warm is None else warm.u, tau, self.h, self.beta1)
        solver = BoxDDP(pb, reg_init=self.solver_reg, **self.line_search)
        res = solver.solve(init, max_iter=self.iterations if self.hold_ref is None
                           else self.hold_iterations, deadline=deadline,
                           callbacks=list(callbacks))
        self.solver_reg = float(np.clip(solver.reg, 1e-9, 1e3))   # carried to the next tick
        ro = res.rollout
        normals = ro.field("normals")
        mean_n = normals.mean(axis=0)
        norm = np.linalg.norm(mean_n, axis=-1, keepdims=True)
        mean_n = np.divide(mean_n, norm, out=np.zeros_like(mean_n), where=norm > 1e-12)
        plan = Plan(t0=int(state.t), h=self.h, x=ro.X.copy(), u=ro.U.copy(),
                    forces=ro.field("forces"), normals=mean_n, points=ro.field("points"),
                    phi=ro.field("phi"), cost=ro.cost, iterations=res.iterations,
                    solve_time=time.perf_counter() - start, status=STATUS[res.stop],
                    stop=res.stop, terms=pb.costs.calc_terms(ro.X, ro.U))
        if self.auto_pairs and self.kinematics is not None:
            gamma = self.weights.self_collision_gamma
            for pair in costs.colliding_pairs(self.kinematics, ro.X, gamma):
                if pair not in self.monitored:
                    self.monitored.append(pair)
        return plan


def log_iterations(log) -> Any:
    """A solver callback that logs each DDP iteration at debug level (for ``plan(callbacks=)``)."""

    def callback(info: IterationInfo) -> None:
        log.debug("ddp it %d cost %.6g accepted %s alpha %.3g reg %.1e expected %.3g",
                  info.iteration, info.cost, info.accepted, info.alpha, info.reg, info.expected)

    return callback
