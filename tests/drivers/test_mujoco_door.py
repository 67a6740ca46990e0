"""The simulated door of the open-door task: the latch holds until the handle is at its target,
the scripted wrist then pulls, and the door opens only as far as the grasp holds the handle
(plain objects, no processes)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from inhand.core.errors import UserError
from inhand.drivers.mujoco_door import DoorConfig
from inhand.drivers.mujoco_sim import MujocoSim
from inhand.models import load_scene

CONFIG = DoorConfig(latch_deg=8.0, pull_delay=0.5, pull_rate=0.3, pull_to_deg=60.0)


@pytest.fixture(scope="module")
def scene():
    return load_scene("leap_open_door")


def door_sim(scene, handle: float, squeeze: float = 0.0) -> MujocoSim:
    """The door scene, the handle at ``handle`` [rad], the fingers in the initial grasp and,
    with ``squeeze`` [m], commanded that far into the handle toward its axis (the grip the
    tracker's force references give)."""
    sim = MujocoSim(scene, kd=1.0, door=CONFIG)
    x = scene.x_init()
    x[0] = handle
    sim.reset(x)
    m, d = sim.model, sim.data
    axis = d.xpos[sim.object_body]
    q_d = sim.q_d.copy()
    for g in sim.tip_geoms:
        jac = np.zeros((3, m.nv))
        mujoco.mj_jacGeom(m, d, jac, None, int(g))
        inward = axis - d.geom_xpos[g]
        inward[2] = 0.0
        q_d += np.linalg.pinv(jac[:, sim.hand_vadr]) @ (squeeze * inward / np.linalg.norm(inward))
    assert sim.command(np.clip(q_d, scene.q_lower, scene.q_upper)) is None
    return sim


def test_the_latched_door_does_not_open_when_the_frame_turns(scene) -> None:
    """Handle far from its target: the latch holds, so the wrist's turn drags the leaf and the
    handle away from the hand (in the hand frame) instead of opening the door."""
    sim = door_sim(scene, handle=0.0, squeeze=0.01)
    start = sim.object_pose()["position"]
    sim.advance_to(0.3)
    sim.door.turn_frame(0.5)
    sim.advance_to(2.0)
    state = sim.door.state()
    assert state["latched"] == 1 and sim.door.released_at is None
    assert state["pull"] == pytest.approx(0.5, abs=0.02)
    assert abs(state["angle"]) < np.deg2rad(1.0)
    assert np.linalg.norm(sim.object_pose()["position"] - start) > 0.05


def test_the_latch_releases_at_the_target_and_the_pull_follows(scene) -> None:
    target = scene.task.target
    far = door_sim(scene, handle=target - np.deg2rad(10.0))
    far.advance_to(1.0)
    assert far.door.state()["latched"] == 1
    assert far.door.state()["pull"] == pytest.approx(0.0, abs=1e-3)    # the wrist holds still
    near = door_sim(scene, handle=target - np.deg2rad(7.0))
    near.advance_to(0.1)
    assert near.door.state()["latched"] == 0 and near.door.released_at == pytest.approx(0.0)
    assert near.door.pull(0.49) == 0.0
    assert near.door.pull(1.5) == pytest.approx(0.3)
    assert near.door.pull(10.0) == pytest.approx(np.deg2rad(60.0))
    near.advance_to(1.5)
    assert near.door.state()["pull"] == pytest.approx(0.3, abs=0.03)   # the servo follows


def test_the_door_opens_as_far_as_the_grasp_holds_the_handle(scene) -> None:
    """Handle at 180 deg in a firm initial grasp: the leaf stays in front of the hand and the
    door opens with the pull; with the fingers 2 cm off the handle, nothing holds the leaf and
    the door stays closed, its leaf turning with the frame."""
    held = door_sim(scene, handle=scene.task.target, squeeze=0.01)
    start = held.object_pose()["position"]
    held.advance_to(4.5)
    state = held.door.state()
    assert state["pull"] > np.deg2rad(55.0)
    assert state["angle"] > np.deg2rad(55.0)
    assert np.linalg.norm(held.object_pose()["position"] - start) < 0.01
    loose = door_sim(scene, handle=scene.task.target, squeeze=-0.02)
    loose.advance_to(4.5)
    assert loose.door.state()["pull"] > np.deg2rad(55.0)
    assert loose.door.state()["angle"] < np.deg2rad(5.0)


def test_saved_state_continues_bit_for_bit_across_the_release(scene) -> None:
    sim = door_sim(scene, handle=scene.task.target - np.deg2rad(12.0), squeeze=0.01)
    saved = sim.get_state()                  # latched; the grip turns the handle on
    sim.advance_to(0.2)
    sim.data.qpos[scene.sim_qpos_index[0]] = scene.task.target   # the handle turned to it
    mid = sim.get_state()
    sim.advance_to(1.2)
    first = (sim.x(), sim.door.state(), sim.door.released_at)
    assert first[1]["latched"] == 0 and first[1]["pull"] > 0.05
    sim.set_state(mid)
    sim.advance_to(1.2)
    assert (sim.door.state(), sim.door.released_at) == first[1:]
    np.testing.assert_array_equal(sim.x(), first[0])
    sim.set_state(saved)
    assert sim.door.state()["latched"] == 1 and sim.door.released_at is None
    assert sim.door.state()["pull"] == 0.0


@pytest.mark.parametrize(("values", "field"), [
    ({"latch_deg": 0}, "door.latch_deg"), ({"latch_deg": 200}, "door.latch_deg"),
    ({"pull_delay": -1}, "door.pull_delay"), ({"pull_rate": "fast"}, "door.pull_rate"),
    ({"pull_to_deg": float("nan")}, "door.pull_to_deg"), ({"pull": 1}, "door: unknown"),
    ([1, 2], "door must be a mapping"),
])
def test_bad_door_settings_are_one_line_errors(values, field: str) -> None:
    with pytest.raises(UserError, match=field) as info:
        DoorConfig.from_params(values)
    assert "\n" not in str(info.value)


def test_a_door_needs_the_door_model(scene) -> None:
    assert DoorConfig.from_params({}) == CONFIG
    DoorConfig.from_params({"pull_delay": 0})
    with pytest.raises(UserError, match="door: scene rotate_sphere"):
        MujocoSim(load_scene("rotate_sphere"), door=CONFIG)
    with pytest.raises(UserError, match=r"door\.pull_to_deg 120 is beyond"):
        MujocoSim(scene, door=DoorConfig(pull_to_deg=120.0))
