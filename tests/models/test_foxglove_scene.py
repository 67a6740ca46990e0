"""The scene in Foxglove (models/foxglove_scene.py): link frames equal Pinocchio's forward
kinematics, one entity per geom, forces as arrows, plan paths, the goal ghost; every message
validates (tests/foxglove_check.py: jsonschema and foxglove-sdk's classes)."""

from __future__ import annotations

import dataclasses
import json

import mujoco
import numpy as np
import pinocchio as pin
import pytest
import yaml
from foxglove_check import check_json, check_log

from inhand.core import messages
from inhand.models import load_scene
from inhand.models.foxglove_scene import (
    FORCE_SCALE,
    GHOST_ALPHA,
    SceneViews,
    geom_primitives,
    views_for_launch,
)
from inhand.runtime import launchfile
from inhand.runtime.recorder import McapRecorder


def _decode(view, record) -> dict:
    return check_json(view.schema_name, view.schema_text, view.encode(record))


def _views(views: SceneViews, topic: str, mtype) -> dict:
    return {v.topic: v for v in views.channels(topic, mtype)}


def _rotate(q_xyzw: dict, v: np.ndarray) -> np.ndarray:
    x, y, z, w = (q_xyzw[k] for k in "xyzw")
    return pin.Quaternion(w, x, y, z).matrix() @ v


@pytest.fixture(scope="module")
def sphere() -> SceneViews:
    return SceneViews(load_scene("rotate_sphere"))


@pytest.mark.parametrize("scene_name", ["rotate_sphere", "leap_open_door_wrist"])
def test_link_frames_are_the_forward_kinematics_of_the_joint_state(scene_name) -> None:
    scene = load_scene(scene_name)
    views = SceneViews(scene)
    mtype = messages.joint_state(scene.nq_a)
    tf = _views(views, "joint_state", mtype)["scene/tf"]
    rec = mtype.zeros()
    rng = np.random.default_rng(1)
    x = scene.x_init()
    x[scene.nq_u:] = rng.uniform(np.maximum(scene.q_lower, -2), np.minimum(scene.q_upper, 2))
    rec["q"], rec["header"]["stamp"] = x[scene.nq_u:], 1_500_000_000
    msg = _decode(tf, rec)
    model, _ = scene.pin_model()
    data = model.createData()
    pin.framesForwardKinematics(model, data, x)
    by_child = {t["child_frame_id"]: t for t in msg["transforms"]}
    hand = [n for n in scene.hand_joint_names]
    mj = views.model
    expected = {mj.body(b).name for b in range(1, mj.nbody)
                if not any(mj.joint(j).name in scene.object_joint_names for j in range(mj.njnt)
                           if _is_ancestor(mj, int(mj.jnt_bodyid[j]), b))}
    assert set(by_child) == expected and hand
    for name, t in by_child.items():
        assert t["parent_frame_id"] == "hand" and t["timestamp"] == {"sec": 1,
                                                                      "nsec": 500_000_000}
        if not model.existFrame(name):   # a body of the simulation's MJCF only
            continue
        M = data.oMf[model.getFrameId(name)]
        np.testing.assert_allclose([t["translation"][k] for k in "xyz"], M.translation,
                                   atol=1e-9)
        np.testing.assert_allclose(_rotate(t["rotation"], np.eye(3)), M.rotation, atol=1e-9)
    joints = _decode(_views(views, "joint_state", mtype)["joint_state/joints"], rec)
    assert [j["name"] for j in joints["joints"]] == list(scene.hand_joint_names)
    assert [j["position"] for j in joints["joints"]] == rec["q"].tolist()


def _is_ancestor(model: mujoco.MjModel, a: int, b: int) -> bool:
    while b > 0:
        if b == a:
            return True
        b = int(model.body_parentid[b])
    return False


def test_geometry_has_an_entity_per_visible_geom_on_its_body(sphere) -> None:
    view = sphere.geometry_view()
    msg = check_json(view.schema_name, view.schema_text, sphere.geometry(7))
    mj = sphere.model
    visible = [g for g in range(mj.ngeom) if mj.geom_group[g] < 3 and mj.geom_rgba[g][3] > 0]
    assert len(msg["entities"]) == len(visible) > 16
    for entity, g in zip(msg["entities"], visible, strict=True):
        assert entity["frame_id"] == mj.body(int(mj.geom_bodyid[g])).name
        assert entity["frame_locked"] is True
        kind = mujoco.mjtGeom(int(mj.geom_type[g]))
        counts = {k: len(entity[k]) for k in ("spheres", "cubes", "cylinders", "triangles")}
        want = {mujoco.mjtGeom.mjGEOM_SPHERE: {"spheres": 1},
                mujoco.mjtGeom.mjGEOM_BOX: {"cubes": 1},
                mujoco.mjtGeom.mjGEOM_CAPSULE: {"cylinders": 1, "spheres": 2}}[kind]
        assert counts == {**dict.fromkeys(counts, 0), **want}, entity["id"]
        if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
            assert entity["spheres"][0]["size"]["x"] == pytest.approx(2 * mj.geom_size[g][0])


def test_a_mesh_is_a_triangle_list_of_its_faces() -> None:
    model = mujoco.MjModel.from_xml_string("""
    <mujoco><asset><mesh name="tet" vertex="0 0 0  0.1 0 0  0 0.1 0  0 0 0.1"/></asset>
    <worldbody><body name="b"><geom name="m" type="mesh" mesh="tet"/></body></worldbody>
    </mujoco>""")
    prims = geom_primitives(model, 0, np.array([1.0, 0.0, 0.0, 1.0]))
    (tri,) = prims["triangles"]
    nf = int(model.mesh_facenum[0])
    assert nf == 4 and len(tri["points"]) == 3 * nf
    verts = {tuple(np.round(v.astype(float), 6)) for v in model.mesh_vert}   # float32
    assert {tuple(np.round([p[k] for k in "xyz"], 6)) for p in tri["points"]} == verts


def test_forces_are_arrows_measured_and_planned_in_two_colours(sphere) -> None:
    scene = sphere.scene
    nc = len(scene.fingertip_geoms)
    tac_type = messages.tactile(nc)
    tac = tac_type.zeros()
    tac["force"][0], tac["point"][0], tac["in_contact"][0] = [0.0, -1.0, 2.0], [0.1, 0, 0], 1
    tac["force"][1] = [5.0, 0, 0]      # not in contact: no arrow
    measured = _decode(_views(sphere, "tactile", tac_type)["scene/forces/measured"], tac)
    (arrow,) = measured["entities"][0]["arrows"]
    f = np.array([0.0, -1.0, 2.0])
    np.testing.assert_allclose(_rotate(arrow["pose"]["orientation"], np.eye(3)[0]),
                               f / np.linalg.norm(f), atol=1e-12)
    assert arrow["pose"]["position"] == {"x": 0.1, "y": 0.0, "z": 0.0}
    assert arrow["shaft_length"] + arrow["head_length"] == pytest.approx(
        FORCE_SCALE * np.linalg.norm(f))
    plan_type = messages.plan(scene.nq, scene.nq_a, nc, 4)
    plan = plan_type.zeros()
    plan["x"][:] = scene.x_init()
    plan["forces"][0, 2], plan["points"][0, 2] = [0.0, 0.0, -3.0], [0, 0, 0.05]
    planned = _decode(_views(sphere, "plan", plan_type)["scene/forces/planned"], plan)
    (arrow2,) = planned["entities"][0]["arrows"]
    assert arrow2["color"] != arrow["color"]
    tac["force"][0, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        _views(sphere, "tactile", tac_type)["scene/forces/measured"].encode(tac)


def test_plan_paths_are_the_fingertips_over_the_knots(sphere) -> None:
    scene = sphere.scene
    nc = len(scene.fingertip_geoms)
    plan_type = messages.plan(scene.nq, scene.nq_a, nc, 5)
    plan = plan_type.zeros()
    xs = np.repeat(scene.x_init()[None], 6, axis=0)
    xs[:, scene.nq_u:] += np.linspace(0, 0.3, 6)[:, None]
    plan["x"] = xs
    msg = _decode(_views(sphere, "plan", plan_type)["scene/plan/paths"], plan)
    lines = msg["entities"][0]["lines"]
    assert len(lines) == nc and all(len(line["points"]) == 6 for line in lines)
    model, _ = scene.pin_model()
    data = model.createData()
    for k in (0, 5):
        pin.framesForwardKinematics(model, data, xs[k])
        for line, tip in zip(lines, scene.fingertip_geoms, strict=True):
            got = [line["points"][k][c] for c in "xyz"]
            np.testing.assert_allclose(got, data.oMf[model.getFrameId(tip)].translation,
                                       atol=1e-9)


def test_goal_is_a_translucent_ghost_of_the_object(sphere) -> None:
    goal = messages.goal().zeros()
    goal["quaternion"] = [0.0, 0.0, np.sin(0.5), np.cos(0.5)]
    msg = _decode(_views(sphere, "goal", messages.goal())["scene/goal"], goal)
    entity = msg["entities"][0]
    assert entity["frame_id"] == "hand"
    ball = entity["spheres"][0]
    assert ball["color"]["a"] == pytest.approx(GHOST_ALPHA)
    centre = sphere.model.body("sphere").pos
    assert [ball["pose"]["position"][k] for k in "xyz"] == pytest.approx(centre.tolist())
    pose_type = messages.object_pose()
    pose = pose_type.zeros()
    pose["quaternion"] = [0.0, 0.0, 0.0, 1.0]
    error = _decode(_views(sphere, "object_pose", pose_type)["scene/orientation_error"], pose)
    assert error["error_deg"] == pytest.approx(np.degrees(1.0))   # the goal: 1 rad about z


def test_the_scene_comes_from_the_launch_file() -> None:
    spec = launchfile.load(launchfile.resolve(None))
    doc = yaml.safe_load(spec.text)
    views = views_for_launch(doc["nodes"])
    assert views is not None and views.scene.name == "rotate_sphere"
    assert views_for_launch({"a": {"class": "x:Y", "params": {}}}) is None


def test_the_recorder_writes_the_scene_views(sphere, tmp_path) -> None:
    scene = sphere.scene
    path = tmp_path / "scene.mcap"
    rec = McapRecorder(path, providers=[SceneViews(scene)])
    js_type = messages.joint_state(scene.nq_a)
    for k in range(5):
        js = js_type.zeros()
        js["header"]["stamp"], js["header"]["seq"] = 1_000 + k, k + 1
        js["q"] = scene.x_init()[scene.nq_u:] + 0.01 * k
        rec.feed("joint_state", js_type, js)
    rec.close()
    assert rec.stats()["encode_errors"] == 0
    log = check_log(path)
    assert len(log["scene/geometry"]) == 1
    assert len(log["scene/tf"]) == len(log["joint_state"]) == len(log["joint_state/joints"]) == 5
    first = json.dumps(log["scene/tf"][0])
    assert first != json.dumps(log["scene/tf"][4])     # the fingers moved



class _FaultyViews:
    """A view provider with a bug (a plug-in's): every view raises on every record."""

    def __init__(self, views: SceneViews) -> None:
        self.views = views

    def channels(self, topic, mtype):
        def broken(_rec):
            raise IndexError("a plug-in's bug")
        return [dataclasses.replace(v, encode=broken) for v in self.views.channels(topic, mtype)]

    def geometry_view(self):
        return self.views.geometry_view()

    def geometry(self, stamp):
        raise KeyError("no geometry")


def test_a_view_failing_on_bad_data_is_counted_and_skipped(sphere, tmp_path) -> None:
    """A plan the scene cannot draw (no forces field) gets no view, and a provider whose views
    raise is counted and skipped: the recorder writes every record."""
    scene = sphere.scene
    path = tmp_path / "bad.mcap"
    rec = McapRecorder(path, providers=[SceneViews(scene), _FaultyViews(SceneViews(scene))])
    no_forces = messages.define("plan", [("x", "<f8", (2, scene.nq))])
    js_type = messages.joint_state(scene.nq_a)
    for k in range(3):
        bad = no_forces.zeros()
        bad["header"]["stamp"], bad["header"]["seq"] = 1_000 + k, k + 1
        rec.feed("plan", no_forces, bad)
        js = js_type.zeros()
        js["header"]["stamp"], js["header"]["seq"] = 1_000 + k, k + 1
        js["q"] = scene.x_init()[scene.nq_u:]
        rec.feed("joint_state", js_type, js)
    rec.close()
    assert rec.error is None
    # the faulty provider: its geometry once, its 2 views of each of the 3 joint states
    assert rec.stats()["view_errors"] == 1 + 2 * 3
    assert rec.stats()["encode_errors"] == 0
    log = check_log(path)
    assert len(log["scene/tf"]) == len(log["joint_state"]) == 3
    assert len(log["plan"]) == 3 and len(log["scene/geometry"]) == 1
    assert "scene/forces/planned" not in log
