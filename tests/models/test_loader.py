"""One model, two engines: MuJoCo and the Pinocchio/Coal model built from it agree."""

from __future__ import annotations

import textwrap
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from inhand.core.errors import UserError
from inhand.models import (
    build_pinocchio,
    load_scene,
    mj_qpos_to_x,
    scene_names,
    x_to_mj_qpos,
)
from inhand.models.loader import SCENE_DIR

SCENES = scene_names()


def random_x(scene, rng) -> np.ndarray:
    """A random configuration x = [x_u; x_a] in Pinocchio conventions."""
    if scene.object_joint == "ball":
        q = rng.normal(size=4)
        x_u = q / np.linalg.norm(q)
    else:
        x_u = rng.uniform(-np.pi, np.pi, size=scene.nq_u)
    return np.concatenate([x_u, rng.uniform(scene.q_lower, scene.q_upper)])


def skew(p: np.ndarray) -> np.ndarray:
    return np.array([[0, -p[2], p[1]], [p[2], 0, -p[0]], [-p[1], p[0], 0]])


def point_jacobian_pin(pm, pd, frame_id: int, point: np.ndarray) -> np.ndarray:
    """(3, nv) Jacobian of a world point rigidly attached to a frame's joint."""
    J = pin.getFrameJacobian(pm, pd, frame_id, pin.ReferenceFrame.WORLD)
    return J[:3] - skew(point) @ J[3:]


@pytest.mark.parametrize("name", SCENES)
def test_the_declared_object_joint_is_read_without_compiling(name: str) -> None:
    from inhand.models import object_joint

    assert object_joint(name) == load_scene(name).object_joint


@pytest.mark.parametrize("name", SCENES)
def test_fingertips_and_contact_jacobians_agree(name: str) -> None:
    scene = load_scene(name)
    m = scene.mj_model()
    d = mujoco.MjData(m)
    pm, gm = scene.pin_model()
    pd, gd = pm.createData(), gm.createData()
    assert pm.nq == m.nq == scene.nq and pm.nv == m.nv == scene.nv
    rng = np.random.default_rng(0)
    obj_body = m.geom(scene.object_geoms[0]).bodyid[0]
    obj_frame = pm.getFrameId(m.body(obj_body).name, pin.FrameType.BODY)
    for _ in range(20):
        x = random_x(scene, rng)
        d.qpos[:] = x_to_mj_qpos(m, x)
        mujoco.mj_forward(m, d)
        pin.forwardKinematics(pm, pd, x)
        pin.updateFramePlacements(pm, pd)
        pin.computeJointJacobians(pm, pd, x)
        pin.updateGeometryPlacements(pm, pd, gm, gd)
        centre = m.geom(scene.object_geoms[0]).id
        for tip in scene.fingertip_geoms:
            g = m.geom(tip).id
            fid = pm.getFrameId(tip)
            p_mj = d.geom_xpos[g]
            np.testing.assert_allclose(pd.oMf[fid].translation, p_mj, atol=1e-9)
            np.testing.assert_allclose(pd.oMf[fid].rotation, d.geom_xmat[g].reshape(3, 3),
                                       atol=1e-9)
            # a contact point: on the tip sphere, toward the object centre
            direction = d.geom_xpos[centre] - p_mj
            point = p_mj + m.geom_size[g, 0] * direction / np.linalg.norm(direction)
            jacp = np.zeros((3, m.nv))
            mujoco.mj_jac(m, d, jacp, None, point, m.geom_bodyid[g])
            np.testing.assert_allclose(point_jacobian_pin(pm, pd, fid, point), jacp,
                                       atol=1e-9)
            # the same point as a point of the object
            mujoco.mj_jac(m, d, jacp, None, point, obj_body)
            np.testing.assert_allclose(point_jacobian_pin(pm, pd, obj_frame, point), jacp,
                                       atol=1e-9)
        for k, geom in enumerate(gm.geometryObjects):
            g = m.geom(geom.name).id
            np.testing.assert_allclose(gd.oMg[k].translation, d.geom_xpos[g], atol=1e-9)
            np.testing.assert_allclose(gd.oMg[k].rotation, d.geom_xmat[g].reshape(3, 3),
                                       atol=1e-9)


@pytest.mark.parametrize("name", SCENES)
def test_mass_matrix_and_limits_agree(name: str) -> None:
    scene = load_scene(name)
    m = scene.mj_model()
    d = mujoco.MjData(m)
    pm, _ = scene.pin_model()
    pd = pm.createData()
    x = random_x(scene, np.random.default_rng(1))
    d.qpos[:] = x_to_mj_qpos(m, x)
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    Mp = pin.crba(pm, pd, x)
    Mp = np.triu(Mp) + np.triu(Mp, 1).T
    np.testing.assert_allclose(Mp, M, atol=1e-10)
    hand = slice(scene.nq_u, scene.nq)
    np.testing.assert_array_equal(pm.lowerPositionLimit[hand], scene.q_lower)
    np.testing.assert_array_equal(pm.upperPositionLimit[hand], scene.q_upper)
    for k, jname in enumerate(scene.hand_joint_names):
        np.testing.assert_array_equal(m.joint(jname).range, [scene.q_lower[k], scene.q_upper[k]])
        assert pm.names[pm.getJointId(jname)] == jname
    np.testing.assert_allclose(pm.gravity.linear, m.opt.gravity)


def test_quaternion_conversion_roundtrip() -> None:
    m = load_scene("rotate_sphere").mj_model()
    qpos = np.zeros(m.nq)
    qpos[:4] = [0.5, 0.1, 0.2, 0.3]
    x = mj_qpos_to_x(m, qpos)
    np.testing.assert_array_equal(x[:4], [0.1, 0.2, 0.3, 0.5])
    np.testing.assert_array_equal(x_to_mj_qpos(m, x), qpos)


def test_free_and_slide_joints_agree(tmp_path: Path) -> None:
    """A free body and a slide-slide-hinge (planar) body next to each other."""
    xml = tmp_path / "free.xml"
    xml.write_text(textwrap.dedent("""
        <mujoco>
          <worldbody>
            <body name="box" pos="0.1 0.2 0.3" quat="0.9 0.1 0.3 0.2">
              <freejoint name="free"/>
              <geom name="box" type="box" size="0.02 0.03 0.04" pos="0.01 0 0" mass="0.3"/>
            </body>
            <body name="card" pos="0 0 0.1" euler="0.1 0.2 0.3">
              <joint name="sx" type="slide" axis="1 0 0"/>
              <joint name="sy" type="slide" axis="0.3 1 0"/>
              <joint name="rz" type="hinge" axis="0 0 1" pos="0.01 0.02 0"/>
              <geom name="card" type="cylinder" size="0.03 0.002" mass="0.05"/>
              <body name="tip" pos="0.05 0 0">
                <joint name="h" type="hinge" axis="0 1 1" pos="0 0 0.01"/>
                <geom name="tip" type="sphere" size="0.01" pos="0.02 0 0" mass="0.01"/>
              </body>
            </body>
          </worldbody>
        </mujoco>"""))
    m = mujoco.MjModel.from_xml_path(str(xml))
    d = mujoco.MjData(m)
    pm, _ = build_pinocchio(m, ("tip",), ("box",))
    pd = pm.createData()
    rng = np.random.default_rng(2)
    for _ in range(10):
        qpos = rng.normal(size=m.nq)
        qpos[3:7] /= np.linalg.norm(qpos[3:7])
        d.qpos[:] = qpos
        mujoco.mj_forward(m, d)
        x = mj_qpos_to_x(m, qpos)
        pin.forwardKinematics(pm, pd, x)
        pin.updateFramePlacements(pm, pd)
        pin.computeJointJacobians(pm, pd, x)
        for body in ("box", "card", "tip"):
            fid = pm.getFrameId(body, pin.FrameType.BODY)
            np.testing.assert_allclose(pd.oMf[fid].translation, d.body(body).xpos, atol=1e-9)
        fid = pm.getFrameId("tip", pin.FrameType.OP_FRAME)
        point = d.geom("tip").xpos
        jacp = np.zeros((3, m.nv))
        mujoco.mj_jac(m, d, jacp, None, point, m.body("tip").id)
        np.testing.assert_allclose(point_jacobian_pin(pm, pd, fid, point)[:, 6:], jacp[:, 6:],
                                   atol=1e-9)
        # free joint: MuJoCo's linear velocity is in the world frame, Pinocchio's local
        fid = pm.getFrameId("box", pin.FrameType.BODY)
        mujoco.mj_jac(m, d, jacp, None, d.body("box").xpos, m.body("box").id)
        R = d.body("box").xmat.reshape(3, 3)
        Jp = point_jacobian_pin(pm, pd, fid, d.body("box").xpos)
        np.testing.assert_allclose(Jp[:, :3] @ R.T, jacp[:, :3], atol=1e-9)


@pytest.mark.parametrize("name", SCENES)
def test_initial_pose_is_a_grasp(name: str) -> None:
    """Every fingertip sphere starts within 3 mm of the object's surface, none deep inside."""
    scene = load_scene(name)
    m = scene.mj_model()
    d = mujoco.MjData(m)
    d.qpos[:] = x_to_mj_qpos(m, scene.x_init())
    mujoco.mj_forward(m, d)
    obj = m.geom(scene.object_geoms[0]).id
    for tip in scene.fingertip_geoms:
        g = m.geom(tip).id
        dist = mujoco.mj_geomDistance(m, d, g, obj, 0.05, None)
        assert -0.002 < dist < 0.003, (tip, dist)
    assert np.all(scene.q_lower <= scene.params["q_init"])
    assert np.all(np.asarray(scene.params["q_init"]) <= scene.q_upper)


def test_rotate_sphere_facts() -> None:
    scene = load_scene("rotate_sphere")
    m = scene.mj_model()
    assert scene.object_joint == "ball" and (scene.nq_u, scene.nv_u, scene.nq_a) == (4, 3, 16)
    np.testing.assert_allclose(m.body("sphere").pos, [-0.06, 0, 0.072])
    assert m.geom("sphere").size[0] == 0.06 and m.body("sphere").mass[0] == 1.0
    assert m.geom("sphere").friction[0] == scene.params["mu"] == 1.0
    assert scene.fingertips == ("index", "middle", "ring", "thumb")
    for key in ("h", "kappa", "K_a", "mass_scale", "mu", "q_init", "x_ref_a", "weights"):
        assert key in scene.params
    assert {"rotate_sphere", "leap_open_door", "allegro_valve"} <= set(SCENES)


def test_variant_changes_the_simulated_object_only() -> None:
    base = load_scene("rotate_sphere")
    var = load_scene("rotate_sphere", variant={"object_radius": 0.065, "object_mass": 1.5,
                                               "object_friction": 0.6})
    m0, m1 = base.mj_model(), var.mj_model()
    assert var.mjcf_path != base.mjcf_path
    assert m1.geom("sphere").size[0] == 0.065 and m1.geom("sphere").friction[0] == 0.6
    np.testing.assert_allclose(m1.body("sphere").mass, 1.5)
    np.testing.assert_allclose(m1.body("sphere").inertia, m0.body("sphere").inertia * 1.5)
    np.testing.assert_array_equal(m1.body_pos, m0.body_pos)
    assert var.params == base.params
    again = load_scene("rotate_sphere", variant={"params": {"mu": 0.5}})
    assert again.params["mu"] == 0.5 and again.mjcf_path == base.mjcf_path


@pytest.mark.parametrize("mu", [0.3, 1.5])
def test_a_friction_variant_is_the_friction_of_the_fingertip_contacts(mu: float) -> None:
    """MuJoCo takes the larger of two geoms' frictions unless one has priority: the variant's
    object friction must win also when it is below the fingertips' (1.0)."""
    from inhand.drivers.mujoco_sim import MujocoSim

    scene = load_scene("rotate_sphere", variant={"object_friction": mu})
    sim = MujocoSim(scene)
    closed = np.clip(sim.x()[4:] + 0.3, scene.q_lower, scene.q_upper)   # press on the sphere
    assert sim.command(closed) is None
    sim.advance_to(0.5)
    m, d = sim.model, sim.data
    sphere = m.geom("sphere").id
    frictions = [d.contact[i].friction[0] for i in range(d.ncon)
                 if sphere in (d.contact[i].geom1, d.contact[i].geom2)]
    assert frictions, "no fingertip touches the sphere"
    np.testing.assert_allclose(frictions, mu)


BAD_SCENES = {
    "yaml": "name: x\nmjcf: [unclosed\n",
    "missing": "name: x\nmjcf: ../mjcf/rotate_sphere.xml\n",
    "nofile": "name: x\nmjcf: nowhere.xml\nhand: {fingertips: [a], fingertip_geoms: [a]}\n"
              "object: {joint: ball, geoms: [sphere]}\nparams: {}\n",
    "geom": "name: x\nmjcf: MJCF\nhand: {fingertips: [a], fingertip_geoms: [nope]}\n"
            "object: {joint: ball, geoms: [sphere]}\nparams: {}\n",
    "joint": "name: x\nmjcf: MJCF\nhand: {fingertips: [a], fingertip_geoms: [ff_tip]}\n"
             "object: {joint: hinge, geoms: [sphere]}\nparams: {}\n",
    "qinit": "name: x\nmjcf: MJCF\nhand: {fingertips: [a], fingertip_geoms: [ff_tip]}\n"
             "object: {joint: ball, geoms: [sphere]}\nparams: {q_init: [0, 1]}\n",
    "xml": "name: x\nmjcf: broken.xml\nhand: {fingertips: [a], fingertip_geoms: [ff_tip]}\n"
           "object: {joint: ball, geoms: [sphere]}\nparams: {}\n",
}


@pytest.mark.parametrize("case", sorted(BAD_SCENES))
def test_bad_scene_file_gives_one_line_user_error(tmp_path: Path, case: str) -> None:
    mjcf = (SCENE_DIR.parent / "mjcf" / "rotate_sphere.xml").as_posix()
    (tmp_path / "broken.xml").write_text("<mujoco><worldbody><body></mujoco>")
    path = tmp_path / f"{case}.yaml"
    path.write_text(BAD_SCENES[case].replace("MJCF", mjcf))
    with pytest.raises(UserError) as info:
        load_scene(str(path))
    assert "\n" not in str(info.value) and str(info.value)


def test_unknown_scene_and_variant() -> None:
    with pytest.raises(UserError, match=r"valid: .*rotate_sphere"):
        load_scene("no_such_scene")
    with pytest.raises(UserError, match="variant"):
        load_scene("rotate_sphere", variant={"radius": 1.0})
    with pytest.raises(UserError, match="positive"):
        load_scene("rotate_sphere", variant={"object_mass": float("nan")})


@pytest.mark.parametrize("name", SCENES)
def test_coal_signed_distances_equal_mujoco(name: str) -> None:
    """Fingertip-object/environment distances (the CQDC's phi) agree between the engines."""
    scene = load_scene(name)
    m = scene.mj_model()
    d = mujoco.MjData(m)
    pm, gm = scene.pin_model()
    pd, gd = pm.createData(), gm.createData()
    assert len(gm.collisionPairs) == len(scene.fingertip_geoms) * len(
        scene.object_geoms + scene.env_geoms)
    rng = np.random.default_rng(3)
    for _ in range(10):
        x = random_x(scene, rng)
        # 0.05 rad a finger joint, less a joint of a small range (a wrist's slides: 2.5 mm),
        # so that no fingertip sinks deep into the object
        spread = 0.05 * np.minimum(1.0, (scene.q_upper - scene.q_lower) / 2)
        x[scene.nq_u:] = np.clip(scene.x_init()[scene.nq_u:] + rng.normal(0, spread),
                                 scene.q_lower, scene.q_upper)
        d.qpos[:] = x_to_mj_qpos(m, x)
        mujoco.mj_forward(m, d)
        pin.computeDistances(pm, pd, gm, gd, x)
        for k, pair in enumerate(gm.collisionPairs):
            a = gm.geometryObjects[pair.first].name
            b = gm.geometryObjects[pair.second].name
            phi = mujoco.mj_geomDistance(m, d, m.geom(a).id, m.geom(b).id, 10.0, None)
            assert gd.distanceResults[k].min_distance == pytest.approx(phi, abs=1e-9)


@pytest.mark.parametrize(("hand", "joints", "limits"), [
    ("allegro_right", ["ffj0", "ffj1", "ffj2", "ffj3", "mfj0", "mfj1", "mfj2", "mfj3", "rfj0",
                       "rfj1", "rfj2", "rfj3", "thj0", "thj1", "thj2", "thj3"],
     {"ffj0": (-0.47, 0.47), "mfj1": (-0.196, 1.61), "rfj3": (-0.227, 1.618),
      "thj0": (0.263, 1.396), "thj1": (-0.105, 2.0)}),
    ("leap_right", [f"{f}_{j}" for f in ("if", "mf", "rf") for j in ("flex", "side", "pip", "dip")]
     + ["th_cmc", "th_axl", "th_mcp", "th_ipl"],
     {"if_side": (-1.047, 1.047), "mf_flex": (-0.314, 2.23), "rf_pip": (-0.506, 1.885),
      "if_dip": (-0.366, 2.042), "th_cmc": (-0.349, 2.094), "th_axl": (-0.47, 2.443),
      "th_mcp": (-1.2, 1.9), "th_ipl": (-1.34, 1.88)}),
])
def test_hand_files_load_alone_with_the_published_limits(hand, joints, limits) -> None:
    m = mujoco.MjModel.from_xml_path(str(SCENE_DIR.parent / "mjcf" / f"{hand}.xml"))
    assert [m.joint(j).name for j in range(m.njnt)] == joints
    assert m.nu == 16 and all(m.actuator(a).trnid[0] == a for a in range(16))
    for name, (lo, hi) in limits.items():
        np.testing.assert_array_equal(m.joint(name).range, [lo, hi])
    tips = [g for g in range(m.ngeom) if m.geom(g).name.endswith("_tip")]
    assert len(tips) == 4 and all(m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE for g in tips)


def test_a_sim_mjcf_is_mapped_to_x_by_joint_name() -> None:
    """The door scene simulates leap_open_door_sim.xml (the door on its hinge, first in qpos):
    x = [handle; hand] lands on those joints of the sim model, the rest keeps its value."""
    scene = load_scene("leap_open_door")
    assert scene.sim_mjcf_path.name == "leap_open_door_sim.xml"
    assert scene.mjcf_path.name == "leap_open_door.xml"
    plan, sim = scene.mj_model(), scene.sim_mj_model()
    assert sim.nq == plan.nq + 2
    names = [plan.joint(j).name for j in range(plan.njnt)]
    assert [sim.joint(int(np.flatnonzero(sim.jnt_qposadr == a)[0])).name
            for a in scene.sim_qpos_index] == names
    np.testing.assert_array_equal(scene.sim_qvel_index, scene.sim_qpos_index)
    x = random_x(scene, np.random.default_rng(3))
    qpos = np.full(sim.nq, 0.25)
    qpos = scene.x_to_sim(sim, x, qpos)
    np.testing.assert_array_equal(scene.x_from_sim(sim, qpos), x)
    others = np.setdiff1d(np.arange(sim.nq), scene.sim_qpos_index)
    assert [sim.joint(int(np.flatnonzero(sim.jnt_qposadr == a)[0])).name
            for a in others] == ["door_pull", "door_hinge"]
    np.testing.assert_array_equal(qpos[others], 0.25)
    # at the closed door, the geoms the planner knows are where its model has them
    dp, ds = mujoco.MjData(plan), mujoco.MjData(sim)
    dp.qpos[:] = x_to_mj_qpos(plan, x)
    ds.qpos[:] = scene.x_to_sim(sim, x, ds.qpos)
    mujoco.mj_kinematics(plan, dp)
    mujoco.mj_kinematics(sim, ds)
    for g in scene.fingertip_geoms + scene.object_geoms + scene.env_geoms:
        np.testing.assert_allclose(ds.geom(g).xpos, dp.geom(g).xpos, atol=1e-12)
        np.testing.assert_allclose(ds.geom(g).xmat, dp.geom(g).xmat, atol=1e-12)


def test_without_a_sim_mjcf_the_simulation_runs_the_planning_model() -> None:
    scene = load_scene("rotate_sphere")
    assert scene.sim_mjcf_path == scene.mjcf_path
    np.testing.assert_array_equal(scene.sim_qpos_index, np.arange(scene.nq))
    np.testing.assert_array_equal(scene.sim_qvel_index, np.arange(scene.nv))
    m = scene.sim_mj_model()
    qpos = x_to_mj_qpos(m, random_x(scene, np.random.default_rng(4)))
    np.testing.assert_array_equal(scene.x_from_sim(m, qpos), mj_qpos_to_x(m, qpos))


def test_a_variant_changes_both_models_of_a_sim_mjcf_scene() -> None:
    var = load_scene("leap_open_door", variant={"object_radius": 0.032})
    assert var.sim_mjcf_path != load_scene("leap_open_door").sim_mjcf_path
    for m in (var.mj_model(), var.sim_mj_model()):
        assert m.geom("handle").size[0] == 0.032
    assert var.sim_mj_model().nq == var.nq + 2


def _door_scene(tmp_path: Path, sim_mjcf: str) -> Path:
    text = (SCENE_DIR / "leap_open_door.yaml").read_text()
    for name in ("leap_open_door.xml", "leap_open_door_sim.xml", "leap_right.xml"):
        (tmp_path / name).write_text((SCENE_DIR.parent / "mjcf" / name).read_text())
    (tmp_path / "sim.xml").write_text(sim_mjcf)
    path = tmp_path / "door.yaml"
    path.write_text(text.replace("../mjcf/leap_open_door_sim.xml", "sim.xml")
                    .replace("../mjcf/", ""))
    return path


def test_a_sim_mjcf_without_a_planning_joint_is_a_one_line_error(tmp_path: Path) -> None:
    sim = (SCENE_DIR.parent / "mjcf" / "leap_open_door_sim.xml").read_text()
    renamed = sim.replace('name="handle_hinge"', 'name="knob"')
    path = _door_scene(tmp_path, renamed)
    with pytest.raises(UserError) as info:
        load_scene(str(path))
    text = str(info.value)
    assert "\n" not in text and str(path) in text and "sim_mjcf" in text
    assert "['handle_hinge']" in text
    retyped = sim.replace('<joint name="handle_hinge" type="hinge"',
                          '<joint name="handle_hinge" type="slide"')
    with pytest.raises(UserError, match=r"sim_mjcf .*\['handle_hinge'\]"):
        load_scene(str(_door_scene(tmp_path, retyped)))
    (tmp_path / "sim.xml").unlink()
    with pytest.raises(UserError, match="sim_mjcf file"):
        load_scene(str(path))


def test_a_sim_mjcf_that_places_a_geom_elsewhere_is_a_one_line_error(tmp_path: Path) -> None:
    """Same joint names and types, but the handle's hinge has a ref (the same x would put the
    handle at another angle) or another axis: the geoms are compared at the initial state."""
    sim = (SCENE_DIR.parent / "mjcf" / "leap_open_door_sim.xml").read_text()
    assert 'name="handle_hinge" type="hinge" axis="0 0 1"' in sim
    for change in ('axis="0 0 1" ref="0.5"', 'axis="1 0 0"'):
        moved = sim.replace('name="handle_hinge" type="hinge" axis="0 0 1"',
                            f'name="handle_hinge" type="hinge" {change}')
        with pytest.raises(UserError, match=r"sim_mjcf sim.xml: geom 'handle' is not where"):
            load_scene(str(_door_scene(tmp_path, moved)))


def _extending(tmp_path: Path, body: str, name: str = "child.yaml") -> Path:
    path = tmp_path / name
    path.write_text(f"extends: {(SCENE_DIR / 'leap_open_door.yaml').as_posix()}\n{body}")
    return path


def test_a_scene_extends_another_key_by_key(tmp_path: Path) -> None:
    """Mappings merge, lists and values replace, the base's MJCF paths stay the base's."""
    base = load_scene("leap_open_door")
    child = load_scene(str(_extending(tmp_path, "name: three\nhand: {fingertips: [index, thumb],"
                                      " fingertip_geoms: [if_tip, th_tip]}\n"
                                      "params: {kappa: 50.0}\n")))
    assert child.name == "three" and child.fingertips == ("index", "thumb")
    assert child.mjcf_path == base.mjcf_path and child.sim_mjcf_path == base.sim_mjcf_path
    assert child.params["kappa"] == 50.0 and child.planning.kappa == 50.0
    assert child.params["q_init"] == base.params["q_init"]       # the rest of params kept
    assert child.params["tracker"] == base.params["tracker"]
    (tmp_path / "loop.yaml").write_text("extends: loop.yaml\nname: loop\n")
    with pytest.raises(UserError, match="extends itself"):
        load_scene(str(tmp_path / "loop.yaml"))
    (tmp_path / "orphan.yaml").write_text("extends: nowhere.yaml\nname: orphan\n")
    with pytest.raises(UserError, match=r"orphan\.yaml: extends 'nowhere\.yaml'"):
        load_scene(str(tmp_path / "orphan.yaml"))


def test_a_fixture_rotation_turns_object_and_environment_not_the_hand(tmp_path: Path) -> None:
    """30 deg about x through the handle: the handle's axis and the door plate turn, every
    fingertip stays, in the planning and the simulation model alike."""
    base = load_scene("leap_open_door")
    point = [-0.027, -0.036, -0.1]
    turned = load_scene(str(_extending(tmp_path, "name: tilted\nfixture_rotation: {axis: "
                                       f"[1, 0, 0], angle_deg: 30, point: {point}}}\n")))

    def poses(scene, model):
        d = mujoco.MjData(model)
        d.qpos[:] = scene.x_to_sim(model, scene.x_init(), d.qpos) if model.nq != scene.nq \
            else x_to_mj_qpos(model, scene.x_init())
        mujoco.mj_kinematics(model, d)
        return {g: (d.geom(g).xpos.copy(), d.geom(g).xmat.reshape(3, 3).copy())
                for g in ("handle", "door", *scene.fingertip_geoms)}

    c, s = np.cos(np.pi / 6), np.sin(np.pi / 6)
    R = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    for model_of in ("mj_model", "sim_mj_model"):
        before = poses(base, getattr(base, model_of)())
        after = poses(turned, getattr(turned, model_of)())
        for g in base.fingertip_geoms:
            np.testing.assert_allclose(after[g][0], before[g][0], atol=1e-12)
        for g in ("handle", "door"):
            # (the rewritten MJCF keeps 7-8 digits)
            np.testing.assert_allclose(after[g][0], point + R @ (before[g][0] - point), atol=1e-6)
            np.testing.assert_allclose(after[g][1], R @ before[g][1], atol=1e-6)
    for bad in ("{axis: [0, 0, 0], angle_deg: 30, point: [0, 0, 0]}", "{axis: [1, 0]}",
                "{axis: [1, 0, 0], angle_deg: x, point: [0, 0, 0]}", "30"):
        with pytest.raises(UserError, match="fixture_rotation") as info:
            load_scene(str(_extending(tmp_path, f"name: bad\nfixture_rotation: {bad}\n")))
        assert "\n" not in str(info.value)


def test_finger_joints_follow_the_body_tree() -> None:
    door, box = load_scene("leap_open_door"), load_scene("leap_open_box")
    assert door.finger_joints("index").tolist() == [0, 1, 2, 3]
    assert door.finger_joints("thumb").tolist() == [12, 13, 14, 15]
    assert box.finger_joints("ring").tolist() == [8, 9, 10, 11]
    with pytest.raises(UserError, match=r"valid: index, middle, ring$"):
        box.finger_joints("thumb")       # the box scene's thumb does not grasp


def test_a_fixture_rotation_refuses_a_free_object(tmp_path: Path) -> None:
    """A free joint's qpos is its pose in the world: turning its body would not turn it."""
    from inhand.models.loader import _write_fixture, fixture_rotation

    mjcf_dir = SCENE_DIR.parent / "mjcf"
    (tmp_path / "allegro_right.xml").write_text((mjcf_dir / "allegro_right.xml").read_text())
    xml = (mjcf_dir / "rotate_sphere.xml").read_text()
    free = tmp_path / "free.xml"
    free.write_text(xml.replace('name="sphere_ball" type="ball"', 'name="sphere_free" type="free"'))
    tip = load_scene("rotate_sphere").fingertip_geoms
    rotation = fixture_rotation({"axis": [1, 0, 0], "angle_deg": 30, "point": [0, 0, 0]}, "t")
    with pytest.raises(UserError, match=r"sphere_free.*free joint"):
        _write_fixture(free, "free", rotation, tip)
    ball = tmp_path / "ball.xml"
    ball.write_text(xml)
    assert _write_fixture(ball, "ball", rotation, tip).is_file()     # a ball joint turns


@pytest.mark.parametrize(("element", "message"), [
    ('<geom name="bar" type="capsule" size="0.01" fromto="0 0 -0.2 0.1 0 -0.2"/>', "fromto"),
    ('<frame pos="0 0 -0.3"><geom name="plate" type="box" size="0.1 0.1 0.01"/></frame>',
     "<frame>"),
])
def test_a_fixture_rotation_refuses_what_it_cannot_turn(tmp_path: Path, element: str,
                                                        message: str) -> None:
    from inhand.models.loader import _write_fixture, fixture_rotation

    mjcf_dir = SCENE_DIR.parent / "mjcf"
    (tmp_path / "leap_right.xml").write_text((mjcf_dir / "leap_right.xml").read_text())
    xml = (mjcf_dir / "leap_open_door.xml").read_text()
    path = tmp_path / "door.xml"
    path.write_text(xml.replace("<worldbody>", f"<worldbody>\n    {element}", 1))
    rotation = fixture_rotation({"axis": [1, 0, 0], "angle_deg": 30, "point": [0, 0, 0]}, "t")
    with pytest.raises(UserError, match=message) as info:
        _write_fixture(path, "door", rotation, load_scene("leap_open_door").fingertip_geoms)
    assert "\n" not in str(info.value)


def _card(tmp_path: Path, body: str, mjcf: str | None = None) -> Path:
    """A scene extending the rotate-card scene by ``body`` (YAML), with ``mjcf`` (its MJCF's
    text) when given."""
    path = tmp_path / "card.yaml"
    head = f"extends: {(SCENE_DIR / 'leap_rotate_card.yaml').as_posix()}\n"
    if mjcf is not None:
        (tmp_path / "card.xml").write_text(mjcf.replace(
            'file="leap_right.xml"', f'file="{(SCENE_DIR.parent / "mjcf").as_posix()}/'
            'leap_right.xml"'))
        head += "mjcf: card.xml\n"
    path.write_text(head + body)
    return path


def test_support_points_carry_the_object_on_the_table() -> None:
    """The card's support spheres are in the contact model (each against the table), apart
    from its fingertip geometry; the table holds its height joint."""
    scene = load_scene("leap_rotate_card")
    assert scene.support_geoms == ("card_s0", "card_s1", "card_s2", "card_s3")
    assert scene.object_joint_names == ("card_x", "card_y", "card_yaw", "card_z")
    assert scene.held_joints == ("card_z",)
    _, gm = scene.pin_model()
    names = {o.name for o in gm.geometryObjects}
    assert set(scene.support_geoms) | {"card", "table"} <= names
    plain = load_scene("leap_open_box")
    assert plain.support_geoms == plain.object_geoms and plain.held_joints == ()


@pytest.mark.parametrize("body, match", [
    ("object: {support_geoms: [card]}\n", r"object.support_geoms: 'card' must be a sphere"),
    ("object: {support_geoms: [if_tip]}\n", r"'if_tip' is not on the object's bodies"),
    ("object: {support_geoms: [nowhere]}\n", r"geom 'nowhere' not found"),
    ("object: {support_geoms: []}\n", r"object.support_geoms: name at least one sphere"),
    ("object: {support_geoms: [card_s0, card_s0]}\n", r"card_s0 listed more than once"),
    ("env_geoms: []\n", r"object.support_geoms: the scene has no env_geoms"),
    ("object: {held_joints: [card_w]}\n",
     r"object.held_joints: card_w not among the object's joints \(card_x, card_y"),
    ("params: {mu_env: -0.1}\n", r"params.mu_env"),
    ("params: {kappa_env: 0}\n", r"params.kappa_env"),
])
def test_bad_table_contacts_are_one_line_errors(tmp_path: Path, body: str, match: str) -> None:
    with pytest.raises(UserError, match=match) as info:
        load_scene(str(_card(tmp_path, body)))
    assert "card.yaml" in str(info.value) and "\n" not in str(info.value)


def test_support_points_need_a_table_the_kernel_evaluates(tmp_path: Path) -> None:
    mjcf = (SCENE_DIR.parent / "mjcf" / "leap_rotate_card.xml").read_text()
    assert '<geom name="table" type="box"' in mjcf
    bumpy = mjcf.replace('<geom name="table" type="box"', '<geom name="table" type="ellipsoid"')
    with pytest.raises(UserError, match=r"env_geoms: 'table' cannot carry support points"):
        load_scene(str(_card(tmp_path, "", bumpy)))


def test_a_wrist_puts_the_hand_on_servoed_joints_that_lead_x_a() -> None:
    """leap_open_door_wrist: three slides and a roll about the handle's x axis before the 16
    hand joints, each with the scene's servo, in the planning and the simulation model; the
    fingers' own joints exclude the wrist's (they move every fingertip)."""
    door, wrist = load_scene("leap_open_door"), load_scene("leap_open_door_wrist")
    names = ("wrist_x", "wrist_y", "wrist_z", "wrist_roll")
    assert wrist.hand_joint_names == names + door.hand_joint_names
    assert wrist.finger_joint_names == door.hand_joint_names
    assert [j["name"] for j in wrist.wrist] == list(names) and door.wrist == ()
    assert wrist.nq_a == 20 and wrist.nq == 21
    assert wrist.finger_joints("index").tolist() == [4, 5, 6, 7]
    np.testing.assert_allclose(wrist.q_upper[:4], [0.05, 0.05, 0.05, 0.5236])
    for model in (wrist.mj_model(), wrist.sim_mj_model()):
        for joint in wrist.wrist:
            j = model.joint(joint["name"])
            servo = next(a for a in range(model.nu) if model.actuator_trnid[a, 0] == j.id)
            assert model.actuator_gainprm[servo, 0] == joint["kp"]
            assert -model.actuator_biasprm[servo, 2] == joint["kv"]
            assert model.jnt_bodyid[j.id] == model.body("palm").id
    # the roll turns the hand about the handle's x axis: the handle's centre does not move
    m = wrist.mj_model()
    d = mujoco.MjData(m)
    x = wrist.x_init()
    centre = np.array([-0.027, -0.036, -0.1])
    for roll in (0.0, 0.4):
        x[4] = roll
        d.qpos[:] = x_to_mj_qpos(m, x)
        mujoco.mj_kinematics(m, d)
        tip = d.geom("if_tip").xpos.copy()
        if roll == 0.0:
            before = tip
    c, s = np.cos(0.4), np.sin(0.4)
    R = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    np.testing.assert_allclose(tip, centre + R @ (before - centre), atol=1e-9)


def test_a_tilted_door_turns_the_wrist_axes_with_it(tmp_path: Path) -> None:
    path = tmp_path / "tilted.yaml"
    path.write_text(f"extends: {(SCENE_DIR / 'leap_open_door_wrist.yaml').as_posix()}\n"
                    "name: tilted\nfixture_rotation: {axis: [0, 1, 0], angle_deg: 30, "
                    "point: [-0.027, -0.036, -0.1]}\n")
    m = load_scene(str(path)).mj_model()
    c, s = np.cos(np.pi / 6), np.sin(np.pi / 6)
    np.testing.assert_allclose(m.jnt_axis[m.joint("wrist_roll").id], [c, 0, -s], atol=1e-6)
    np.testing.assert_allclose(m.jnt_axis[m.joint("wrist_x").id], [c, 0, -s], atol=1e-6)
    np.testing.assert_allclose(m.jnt_pos[m.joint("wrist_roll").id], [-0.027, -0.036, -0.1],
                               atol=1e-6)


GOOD_WRIST = "{name: w, type: slide, axis: [1, 0, 0], range: [-0.05, 0.05], kp: 1, kv: 1}"


@pytest.mark.parametrize(("wrist", "match"), [
    ("[]", "non-empty list"),
    ("{name: w}", "non-empty list"),
    ("[3]", r"wrist\[0\] must be a mapping"),
    ("[{name: w, type: slide}]", "missing"),
    (f"[{GOOD_WRIST[:-1]}, colour: red}}]", r"unknown keys \['colour'\]"),
    (f"[{GOOD_WRIST}, {GOOD_WRIST}]", "must be a new non-empty string"),
    (f"[{GOOD_WRIST.replace('slide', 'ball')}]", "type must be slide or hinge"),
    (f"[{GOOD_WRIST.replace('[1, 0, 0]', '[0, 0, 0]')}]", "axis must be finite and non-zero"),
    (f"[{GOOD_WRIST.replace('[1, 0, 0]', '[1, 0]')}]", "axis and pos must be 3 numbers"),
    (f"[{GOOD_WRIST.replace('-0.05', '0.01')}]", "lo < 0 < hi"),
    (f"[{GOOD_WRIST.replace('kv: 1', 'kv: 0')}]", "kp and kv must be > 0"),
    (f"[{GOOD_WRIST[:-1]}, pos: [0, 0, 0]}}]", "a slide has no pos"),
    (f"[{GOOD_WRIST.replace('name: w', 'name: if_flex')}]", "has a joint 'if_flex' already"),
    (f"[{GOOD_WRIST.replace('slide', 'hinge')[:-1]}, pos: [0, .nan, 0]}}]", "pos must be finite"),
    (f"[{GOOD_WRIST.replace('kp: 1', 'kp: true')}]", "kp and kv numbers"),
])
def test_a_bad_wrist_is_a_one_line_error(tmp_path: Path, wrist: str, match: str) -> None:
    with pytest.raises(UserError, match=match) as info:
        load_scene(str(_extending(tmp_path, f"name: bad\nwrist: {wrist}\n")))
    assert "\n" not in str(info.value)


def test_per_joint_planning_values_need_one_per_hand_joint(tmp_path: Path) -> None:
    for key in ("K_a", "u_bound"):
        with pytest.raises(UserError, match=rf"params\.{key} must be a number or a list of 16 "
                           r"\(one per hand joint: if_flex"):
            load_scene(str(_extending(tmp_path, f"name: bad\nparams: {{{key}: [1.0, 2.0]}}\n")))


def test_a_wrist_is_given_in_the_hand_frame_whatever_the_root_bodys_pose(tmp_path: Path) -> None:
    """The Allegro palm sits rotated in its MJCF: a wrist slide along the hand frame's x moves
    every fingertip along x, and a single grasping finger does not own the wrist."""
    base = load_scene("allegro_valve")
    q = [0.0, *base.params["q_init"]]
    path = tmp_path / "valve_wrist.yaml"
    path.write_text(f"extends: {(SCENE_DIR / 'allegro_valve.yaml').as_posix()}\nname: vw\n"
                    f"wrist: [{GOOD_WRIST}]\nhand: {{fingertips: [index], "
                    f"fingertip_geoms: [ff_tip]}}\nparams: {{q_init: {q}, x_ref_a: {q}}}\n")
    scene = load_scene(str(path))
    m = scene.mj_model()
    d = mujoco.MjData(m)
    tips = []
    for shift in (0.0, 0.02):
        x = np.r_[base.x_init()[:base.nq_u], shift, base.x_init()[base.nq_u:]]
        d.qpos[:] = x_to_mj_qpos(m, x)
        mujoco.mj_kinematics(m, d)
        tips.append(d.geom("ff_tip").xpos.copy())
    np.testing.assert_allclose(tips[1] - tips[0], [0.02, 0.0, 0.0], atol=1e-9)
    assert 0 not in scene.finger_joints("index")
