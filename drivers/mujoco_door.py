"""The door of the simulated open-door task (device logic of the ``mujoco`` driver's ``door``
parameters): its latch and the scripted wrist that pulls it open (paper Sec. C: "The hand then
pulls open the door"; the arm is not planned in the paper either).

The simulation MJCF (``models/mjcf/leap_open_door_sim.xml``) has the door leaf on the hinge
:data:`DOOR_JOINT` of the door frame, which turns about the same line on its own hinge, driven
by a stiff position servo (the actuator of the frame's joint), and the latch: the equality
:data:`LATCH` (``door_hinge = 0`` while active). :class:`Door` runs the rule, once per physics
step:

- **latch**: it releases (``eq_active = 0``) once the handle is within ``latch_deg`` of its
  target (the scene's ``task.target``), and stays released;
- **pull**: from ``pull_delay`` s after the release, the door frame turns about the hinge line
  at ``pull_rate`` rad/s (its servo's target), up to ``pull_to_deg``. The MJCF world is the
  hand frame, so the wrist pulling the door open is the frame turning the other way about the
  hinge line: the door opens (``door_hinge`` grows) only as far as the grasp holds the leaf in
  front of the hand.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import mujoco
import numpy as np

from inhand.core.errors import UserError

DOOR_JOINT = "door_hinge"
LATCH = "latch"


@dataclass(frozen=True)
class DoorConfig:
    """The latch and pull of the simulated door (the driver's ``params.door``)."""

    latch_deg: float = 8.0       # the latch releases with the handle this close to its target
    pull_delay: float = 0.5      # s from the release until the wrist pulls
    pull_rate: float = 0.3       # rad/s of the door frame's turn
    pull_to_deg: float = 60.0    # where the pull stops [deg]

    @classmethod
    def from_params(cls, values: Any) -> DoorConfig:
        if not isinstance(values, dict):
            raise UserError(f"door must be a mapping of {[f.name for f in fields(cls)]}, "
                            f"got {values!r}")
        known = [f.name for f in fields(cls)]
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise UserError(f"door: unknown settings {unknown}; valid: {known}")
        for key, value in values.items():
            ok = isinstance(value, int | float) and not isinstance(value, bool) and \
                bool(np.isfinite(value))
            zero_ok = key == "pull_delay"
            if not ok or value < 0 or (value == 0 and not zero_ok):
                raise UserError(f"door.{key} must be a number {'>=' if zero_ok else '>'} 0, "
                                f"got {value!r}")
        config = cls(**values)
        if config.latch_deg >= 180.0:
            raise UserError(f"door.latch_deg must be below 180, got {config.latch_deg!r}")
        return config


class Door:
    """Latch and scripted pull of the door of a MuJoCo model (plain object).

    ``model``, ``data``: the simulation; ``handle_qadr``: the qpos address of the handle's
    hinge; ``target`` [rad]: the handle's target angle. :meth:`before_step` applies the rule at
    the data's time; :meth:`state` is the door's true state.
    """

    def __init__(self, config: DoorConfig, model: mujoco.MjModel, data: mujoco.MjData,
                 handle_qadr: int, target: float, where: str) -> None:
        self.config, self.model, self.data = config, model, data
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, DOOR_JOINT)
        self.latch = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, LATCH)
        if j < 0 or self.latch < 0 or model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
            raise UserError(f"door: the simulation model of {where} has no hinge "
                            f"{DOOR_JOINT!r} with the equality {LATCH!r} (its sim_mjcf)")
        frame = int(model.body_parentid[model.jnt_bodyid[j]])
        pull = next((k for k in range(model.njnt) if model.jnt_bodyid[k] == frame), -1)
        servo = next((a for a in range(model.nu) if pull >= 0 and
                      model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT and
                      model.actuator_trnid[a, 0] == pull), None)
        if servo is None:
            raise UserError(f"door: the door frame of {where} needs a joint with a position "
                            "servo (the wrist's pull)")
        self.servo, self.pull_qadr = servo, int(model.jnt_qposadr[pull])
        for k, what in ((j, "door's"), (pull, "door frame's")):   # the leaf follows the frame
            if model.jnt_limited[k] and np.deg2rad(config.pull_to_deg) > model.jnt_range[k, 1]:
                raise UserError(f"door.pull_to_deg {config.pull_to_deg:g} is beyond the "
                                f"{what} range ({np.rad2deg(model.jnt_range[k, 1]):.0f} deg)")
        self.qadr, self.dofadr = int(model.jnt_qposadr[j]), int(model.jnt_dofadr[j])
        self.handle_qadr, self.target = int(handle_qadr), float(target)
        self.released_at: float | None = None           # s of sim time

    def reset(self) -> None:
        """Latched, frame at rest (after ``mj_resetData``, which restores both: eq_active,
        ctrl 0)."""
        self.released_at = None

    def pull(self, t: float) -> float:
        """The door frame's commanded turn [rad] at sim time t [s] (0 before the pull)."""
        if self.released_at is None:
            return 0.0
        c = self.config
        return float(np.clip(c.pull_rate * (t - self.released_at - c.pull_delay), 0.0,
                             np.deg2rad(c.pull_to_deg)))

    def turn_frame(self, angle: float) -> None:
        """Command the door frame to ``angle`` [rad] about the hinge line, against the opening
        direction: the wrist's pull as seen from the hand."""
        self.data.ctrl[self.servo] = angle

    def before_step(self) -> None:
        """The latch and pull rule at the data's time (call before each physics step)."""
        d = self.data
        if self.released_at is None:
            err = abs(d.qpos[self.handle_qadr] - self.target)
            if err <= np.deg2rad(self.config.latch_deg):
                d.eq_active[self.latch] = 0
                self.released_at = float(d.time)
        if self.released_at is not None:
            self.turn_frame(self.pull(float(d.time)))

    def state(self) -> dict:
        """angle [rad] (0 closed), velocity [rad/s], pull [rad] (the frame's turn), latched
        (1 while the latch holds): the ``door_state`` fields."""
        d = self.data
        return {"angle": float(d.qpos[self.qadr]), "velocity": float(d.qvel[self.dofadr]),
                "pull": float(d.qpos[self.pull_qadr]), "latched": int(d.eq_active[self.latch])}

    def get_state(self) -> dict:
        """The rule's own state (the MjData state carries eq_active and the servo's ctrl)."""
        return {"released_at": self.released_at}

    def set_state(self, state: dict) -> None:
        self.released_at = state["released_at"]
