"""The scene as Foxglove's 3D panel sees it: link frames, geometry, goal ghost, forces, paths.

One :class:`SceneViews` per run, built from the MJCF the simulation loads (the scene's
``sim_mjcf``, else its ``mjcf``; :func:`views_for_launch` finds the scene in the launch file),
turns bus records into Foxglove messages. The recorder writes them into every log and the
``foxglove`` node serves them live (both through the entry point ``inhand.views``), so a new
hand or scene shows with no extra work. Every message is JSON under a Foxglove schema
(schema encoding ``jsonschema``, message encoding ``json``; :data:`SCHEMAS` holds the JSON
Schemas); all poses are in the hand frame ``hand`` (docs/conventions.md), every MuJoCo body
is a frame named like the body.

Views (``view channel <- bus topic``):

- ``scene/tf`` <- ``joint_state``: ``foxglove.FrameTransforms``, ``hand -> <body>`` for every
  body that does not move with the object (forward kinematics of the joint state);
- ``scene/object_tf`` <- ``object_pose`` (a ball or free object) or ``object_state`` (a
  hinge, slide or planar one): the same for the object's bodies;
- ``joint_state/joints`` <- ``joint_state``: ``foxglove.JointStates`` (joint names of the MJCF);
- ``scene/geometry`` (once, at the first record): ``foxglove.SceneUpdate``, one entity per
  visible geom, frame-locked to its body: spheres, boxes, cylinders and ellipsoids as
  primitives, a capsule as a cylinder and two spheres, a plane as a thin box, a mesh as a
  triangle list;
- ``scene/goal`` <- ``goal``: the object's geoms at the goal pose, translucent (ball and free
  objects: the goal is a pose);
- ``scene/forces/measured`` <- ``tactile``: arrows of the measured contact forces (on the
  fingertip, at the contact points, FORCE_SCALE m per N), red; ``scene/forces/planned`` <-
  ``plan``: the plan's forces of its first knot at its points, blue;
- ``scene/plan/paths`` <- ``plan``: the fingertips' centres over the plan's knots (forward
  kinematics of its x), one line strip per fingertip;
- ``scene/orientation_error`` <- ``object_pose`` (ball and free objects): ``error_deg``, the
  angle between the object's orientation and the newest goal's (null before a goal), for
  Foxglove's Plot panel (schema ``inhand.OrientationError``).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from inhand.core import so3, topics
from inhand.core.errors import UserError
from inhand.core.messages import MessageType
from inhand.models.loader import (
    EUCLIDEAN_JOINTS,
    Scene,
    load_scene,
    mj_qpos_to_x,
    quat_wxyz_to_xyzw,
    x_to_mj_qpos,
)

FRAME = "hand"            # the root frame: MuJoCo's world body is the hand frame
FORCE_SCALE = 0.02        # m of arrow per N
MIN_FORCE = 1e-3          # N: smaller forces draw no arrow
GHOST_ALPHA = 0.3
MEASURED_RGBA = (0.9, 0.2, 0.1, 1.0)
PLANNED_RGBA = (0.1, 0.4, 0.95, 1.0)
PATH_RGBA = (0.95, 0.75, 0.1, 1.0)
VIEW_OF = "inhand.view_of"   # channel metadata: the bus topic a view derives from
HIDDEN_GROUP = 3             # MuJoCo shows geom groups 0-2 by default

_G = mujoco.mjtGeom


# --- JSON Schemas of the Foxglove types used (field lists of the Foxglove schemas) ------------

def _obj(props: dict[str, Any], title: str | None = None) -> dict:
    out = {"type": "object", "properties": props, "required": list(props),
           "additionalProperties": False}
    return {"title": title, **out} if title else out


_NUM, _INT, _STR, _BOOL = ({"type": "number"}, {"type": "integer"}, {"type": "string"},
                          {"type": "boolean"})
_TIME = _obj({"sec": {"type": "integer", "minimum": 0}, "nsec": {
    "type": "integer", "minimum": 0, "maximum": 999_999_999}})
_VEC3 = _obj({"x": _NUM, "y": _NUM, "z": _NUM})
_QUAT = _obj({"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM})
_COLOR = _obj({c: {"type": "number", "minimum": 0, "maximum": 1} for c in "rgba"})
_POSE = _obj({"position": _VEC3, "orientation": _QUAT})


def _array(items: dict) -> dict:
    return {"type": "array", "items": items}


_TRANSFORM = _obj({"timestamp": _TIME, "parent_frame_id": _STR, "child_frame_id": _STR,
                   "translation": _VEC3, "rotation": _QUAT})
_ENTITY = _obj({
    "timestamp": _TIME, "frame_id": _STR, "id": _STR, "lifetime": _TIME, "frame_locked": _BOOL,
    "metadata": _array(_obj({"key": _STR, "value": _STR})),
    "arrows": _array(_obj({"pose": _POSE, "shaft_length": _NUM, "shaft_diameter": _NUM,
                           "head_length": _NUM, "head_diameter": _NUM, "color": _COLOR})),
    "cubes": _array(_obj({"pose": _POSE, "size": _VEC3, "color": _COLOR})),
    "spheres": _array(_obj({"pose": _POSE, "size": _VEC3, "color": _COLOR})),
    "cylinders": _array(_obj({"pose": _POSE, "size": _VEC3, "bottom_scale": _NUM,
                              "top_scale": _NUM, "color": _COLOR})),
    "lines": _array(_obj({"type": {"enum": [0, 1, 2]}, "pose": _POSE, "thickness": _NUM,
                          "scale_invariant": _BOOL, "points": _array(_VEC3), "color": _COLOR,
                          "colors": _array(_COLOR), "indices": _array(_INT)})),
    "triangles": _array(_obj({"pose": _POSE, "points": _array(_VEC3), "color": _COLOR,
                              "colors": _array(_COLOR), "indices": _array(_INT)})),
    "texts": {"type": "array", "maxItems": 0},
    "models": {"type": "array", "maxItems": 0},
})
SCHEMAS: dict[str, dict] = {
    "foxglove.FrameTransforms": _obj({"transforms": _array(_TRANSFORM)},
                                     "foxglove.FrameTransforms"),
    "foxglove.JointStates": _obj({"timestamp": _TIME, "joints": _array(_obj({
        "name": _STR, "position": _NUM, "velocity": _NUM, "effort": _NUM}))},
        "foxglove.JointStates"),
    "inhand.OrientationError": _obj({"timestamp": _TIME, "error_deg": {
        "type": ["number", "null"], "minimum": 0, "maximum": 180}}, "inhand.OrientationError"),
    "foxglove.SceneUpdate": _obj({"deletions": _array(_obj({
        "timestamp": _TIME, "type": {"enum": [0, 1]}, "id": _STR})),
        "entities": _array(_ENTITY)}, "foxglove.SceneUpdate"),
}


@dataclass(frozen=True)
class View:
    """One view channel: what a writer registers (the fields of the runtime's ChannelSpec)
    and ``encode(record) -> bytes`` (ValueError on a record it cannot draw: non-finite).
    ``keeps_state``: other views read what its encoder keeps (the goal, for the orientation
    error), so a live view encodes it even when nobody subscribes to it."""

    topic: str
    schema_name: str
    encode: Callable[[np.ndarray], bytes]
    view_of: str
    keeps_state: bool = False
    schema_encoding: str = "jsonschema"
    message_encoding: str = "json"
    metadata: dict = field(default_factory=dict)

    @property
    def schema_text(self) -> str:
        return json.dumps(SCHEMAS[self.schema_name], separators=(",", ":"))

    def __post_init__(self) -> None:
        self.metadata.setdefault(VIEW_OF, self.view_of)


def _dumps(message: dict) -> bytes:
    return json.dumps(message, separators=(",", ":"), allow_nan=False).encode()


def _time(stamp: int) -> dict:
    sec, nsec = divmod(max(int(stamp), 0), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def _vec(v: np.ndarray) -> dict:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def _quat(q_xyzw: np.ndarray) -> dict:
    return {"x": float(q_xyzw[0]), "y": float(q_xyzw[1]), "z": float(q_xyzw[2]),
            "w": float(q_xyzw[3])}


def _pose(pos: np.ndarray, q_xyzw: np.ndarray) -> dict:
    return {"position": _vec(pos), "orientation": _quat(q_xyzw)}


def _color(rgba: Any) -> dict:
    return {c: float(min(max(v, 0.0), 1.0)) for c, v in zip("rgba", rgba, strict=True)}


def _entity(stamp: int, frame: str, eid: str, frame_locked: bool = True, **prims: list) -> dict:
    out = {"timestamp": _time(stamp), "frame_id": frame, "id": eid,
           "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": frame_locked, "metadata": []}
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts",
                 "models"):
        out[kind] = prims.get(kind, [])
    return out


def _compose(pos_a: np.ndarray, quat_a_wxyz: np.ndarray, pos_b: np.ndarray,
             quat_b_wxyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pose a * b (positions (3,), quaternions (4,) w, x, y, z)."""
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, quat_a_wxyz)
    quat = np.zeros(4)
    mujoco.mju_mulQuat(quat, quat_a_wxyz, quat_b_wxyz)
    return pos_a + rot.reshape(3, 3) @ pos_b, quat


def x_axis_to(direction: np.ndarray) -> np.ndarray:
    """The quaternion (x, y, z, w) turning +x onto ``direction`` (3,), a nonzero vector."""
    d = direction / np.linalg.norm(direction)
    w = 1.0 + d[0]
    if w < 1e-9:                          # opposite: half a turn about z
        return np.array([0.0, 0.0, 1.0, 0.0])
    q = np.array([0.0, -d[2], d[1], w])   # (x, y, z) = e_x cross d
    return q / np.linalg.norm(q)


def geom_primitives(model: mujoco.MjModel, g: int, rgba: np.ndarray) -> dict[str, list]:
    """The Foxglove primitives of geom ``g`` in its body's frame: ``{kind: [primitive]}``."""
    t = _G(int(model.geom_type[g]))
    size = model.geom_size[g]
    pos, quat = model.geom_pos[g].copy(), model.geom_quat[g].copy()
    color = _color(rgba)

    def posed(offset: np.ndarray | None = None) -> dict:
        p, q = _compose(pos, quat, np.zeros(3) if offset is None else offset,
                        np.array([1.0, 0.0, 0.0, 0.0]))
        return _pose(p, quat_wxyz_to_xyzw(q))

    if t == _G.mjGEOM_SPHERE:
        d = 2.0 * size[0]
        return {"spheres": [{"pose": posed(), "size": _vec([d, d, d]), "color": color}]}
    if t == _G.mjGEOM_ELLIPSOID:
        return {"spheres": [{"pose": posed(), "size": _vec(2.0 * size), "color": color}]}
    if t == _G.mjGEOM_BOX:
        return {"cubes": [{"pose": posed(), "size": _vec(2.0 * size), "color": color}]}
    if t == _G.mjGEOM_PLANE:
        extent = [2.0 * s if s > 0 else 1.0 for s in size[:2]]
        return {"cubes": [{"pose": posed(), "size": _vec([*extent, 1e-3]), "color": color}]}
    if t in (_G.mjGEOM_CYLINDER, _G.mjGEOM_CAPSULE):
        r, half = size[0], size[1]
        out: dict[str, list] = {"cylinders": [{
            "pose": posed(), "size": _vec([2 * r, 2 * r, 2 * half]), "bottom_scale": 1.0,
            "top_scale": 1.0, "color": color}]}
        if t == _G.mjGEOM_CAPSULE:
            out["spheres"] = [{"pose": posed(np.array([0.0, 0.0, z])),
                               "size": _vec([2 * r] * 3), "color": color} for z in (-half, half)]
        return out
    if t == _G.mjGEOM_MESH:
        m = int(model.geom_dataid[g])
        va, nv = int(model.mesh_vertadr[m]), int(model.mesh_vertnum[m])
        fa, nf = int(model.mesh_faceadr[m]), int(model.mesh_facenum[m])
        verts = model.mesh_vert[va:va + nv]
        faces = model.mesh_face[fa:fa + nf]
        return {"triangles": [{"pose": posed(), "points": [_vec(v) for v in verts[faces].reshape(
            -1, 3)], "color": color, "colors": [], "indices": []}]}
    raise UserError(f"geom {model.geom(g).name!r}: type {t.name} has no Foxglove primitive")


class SceneViews:
    """Bus records -> Foxglove messages of one scene (see the module docstring)."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self.model = model = scene.sim_mj_model()
        self._data = mujoco.MjData(model)
        self._plan_data = mujoco.MjData(model)
        self._goal_data = mujoco.MjData(model)
        self._x = scene.x_init()
        # qpos of the simulation's model from x: the x form of its qpos0 with x's coordinates
        # put in (sim_qpos_index), reordered by _to_qpos (its quaternions w first)
        self._x_form = mj_qpos_to_x(model, model.qpos0)
        self._to_qpos = x_to_mj_qpos(model, np.arange(model.nq, dtype=float)).astype(int)
        self._goal_quat: np.ndarray | None = None
        self.frames = [self._frame_name(b) for b in range(model.nbody)]
        self._json_frames = [json.dumps(f) for f in self.frames]
        object_joints = {model.joint(j).id for j in scene.object_joint_names}
        moves_object = np.zeros(model.nbody, bool)
        for b in range(1, model.nbody):
            own = set(range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]))
            moves_object[b] = bool(own & object_joints) or moves_object[model.body_parentid[b]]
        self.object_bodies = [b for b in range(1, model.nbody) if moves_object[b]]
        self.hand_bodies = [b for b in range(1, model.nbody) if not moves_object[b]]
        self.geoms = [g for g in range(model.ngeom) if model.geom_group[g] < HIDDEN_GROUP
                      and self._rgba(g)[3] > 0]
        self.object_geoms = [g for g in self.geoms if moves_object[model.geom_bodyid[g]]]
        self.tip_geoms = [model.geom(name).id for name in scene.fingertip_geoms]
        self._prims = {g: geom_primitives(model, g, self._rgba(g)) for g in self.geoms}
        self.joint_names = list(scene.hand_joint_names)
        self._json_joints = [json.dumps(n) for n in self.joint_names]
        self._ghost: tuple[bytes, dict] | None = None   # the goal pose drawn last, its prims

    def _frame_name(self, b: int) -> str:
        if b == 0:
            return FRAME
        name = self.model.body(b).name or f"body{b}"
        return f"body_{name}" if name == FRAME else name

    def _rgba(self, g: int) -> np.ndarray:
        mat = int(self.model.geom_matid[g])
        return self.model.mat_rgba[mat] if mat >= 0 else self.model.geom_rgba[g]

    # --- kinematics ---------------------------------------------------------------------------

    def _kinematics(self, data: mujoco.MjData, x: np.ndarray) -> None:
        """``data``'s kinematics at x (nq,) (``Scene.x_to_sim`` of qpos0, without its copies)."""
        form = self._x_form.copy()
        form[self.scene.sim_qpos_index] = x
        data.qpos[:] = form[self._to_qpos]
        mujoco.mj_kinematics(self.model, data)

    def _transforms(self, stamp: int, bodies: list[int]) -> bytes:
        """FrameTransforms of ``bodies`` at ``self._x``, written from a per-body template
        (the hot path: every joint state)."""
        self._kinematics(self._data, self._x)
        pos, quat = self._data.xpos[bodies], self._data.xquat[bodies]
        if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(quat))):
            raise ValueError("scene/tf: non-finite kinematics")
        sec, nsec = divmod(max(int(stamp), 0), 1_000_000_000)
        head = f'{{"timestamp":{{"sec":{sec},"nsec":{nsec}}},"parent_frame_id":"{FRAME}",'
        items = [f'{head}"child_frame_id":{self._json_frames[b]},"translation":{{"x":{p[0]!r},'
                 f'"y":{p[1]!r},"z":{p[2]!r}}},"rotation":{{"x":{q[1]!r},"y":{q[2]!r},'
                 f'"z":{q[3]!r},"w":{q[0]!r}}}}}'
                 for b, p, q in zip(bodies, pos.tolist(), quat.tolist(), strict=True)]
        return ('{"transforms":[' + ",".join(items) + "]}").encode()

    def _object_x(self, rec: np.ndarray) -> np.ndarray:
        """x_u (nq_u,) of an object_pose or goal record (a ball or free object)."""
        if self.scene.object_joint == "ball":
            return np.array(rec["quaternion"], float)
        return np.concatenate([rec["position"], rec["quaternion"]]).astype(float)

    # --- views --------------------------------------------------------------------------------

    def channels(self, topic: str, mtype: MessageType) -> list[View]:
        """The view channels derived from bus topic ``topic`` of type ``mtype`` (empty when
        it is not one of the scene's or its sizes do not match the scene)."""
        names = mtype.dtype.names or ()
        scene, dt = self.scene, mtype.dtype
        if topic == topics.JOINT_STATE and "q" in names and dt["q"].shape == (scene.nq_a,):
            return [View("scene/tf", "foxglove.FrameTransforms", self._joint_tf, topic),
                    View(f"{topic}/joints", "foxglove.JointStates", self._joints, topic)]
        pose_object = scene.object_joint in ("ball", "free")
        if topic == topics.OBJECT_POSE and pose_object and "quaternion" in names:
            return [View("scene/object_tf", "foxglove.FrameTransforms", self._object_tf, topic),
                    View("scene/orientation_error", "inhand.OrientationError", self._error,
                         topic)]
        if (topic == topics.OBJECT_STATE and scene.object_joint in EUCLIDEAN_JOINTS
                and "q" in names and dt["q"].shape == (scene.nq_u,)):
            return [View("scene/object_tf", "foxglove.FrameTransforms", self._object_tf, topic)]
        if topic == topics.GOAL and pose_object and "quaternion" in names:
            return [View("scene/goal", "foxglove.SceneUpdate", self._goal, topic,
                         keeps_state=True)]
        nc = len(scene.fingertip_geoms)
        if topic == topics.TACTILE and "force" in names and dt["force"].shape == (nc, 3):
            return [View("scene/forces/measured", "foxglove.SceneUpdate", self._measured,
                         topic)]
        if (topic == topics.PLAN and {"x", "forces", "points"} <= set(names)
                and dt["x"].shape[1:] == (scene.nq,) and dt["forces"].shape[1:] == (nc, 3)
                and dt["points"].shape == dt["forces"].shape):
            return [View("scene/forces/planned", "foxglove.SceneUpdate", self._planned, topic),
                    View("scene/plan/paths", "foxglove.SceneUpdate", self._paths, topic)]
        return []

    def geometry_view(self) -> View:
        """The channel of the scene's geometry (its message: :meth:`geometry`)."""
        return View("scene/geometry", "foxglove.SceneUpdate", lambda _rec: self.geometry(0),
                    "scene")

    def geometry(self, stamp: int) -> bytes:
        """The ``SceneUpdate`` of every visible geom, frame-locked to its body's frame."""
        model = self.model
        entities = [_entity(stamp, self.frames[int(model.geom_bodyid[g])],
                            f"geom/{model.geom(g).name or g}",
                            **self._prims[g]) for g in self.geoms]
        return _dumps({"deletions": [], "entities": entities})

    def _joint_tf(self, rec: np.ndarray) -> bytes:
        self._x[self.scene.nq_u:] = rec["q"]
        return self._transforms(int(rec["header"]["stamp"]), self.hand_bodies)

    def _object_tf(self, rec: np.ndarray) -> bytes:
        if "q" in (rec.dtype.names or ()):
            self._x[:self.scene.nq_u] = rec["q"]
        else:
            self._x[:self.scene.nq_u] = self._object_x(rec)
        return self._transforms(int(rec["header"]["stamp"]), self.object_bodies)

    def _joints(self, rec: np.ndarray) -> bytes:
        values = np.stack([np.asarray(rec[k], float) for k in ("q", "dq", "effort")], axis=1)
        if not np.all(np.isfinite(values)):
            raise ValueError("joint_state/joints: non-finite joint state")
        sec, nsec = divmod(max(int(rec["header"]["stamp"]), 0), 1_000_000_000)
        joints = ",".join(f'{{"name":{n},"position":{v[0]!r},"velocity":{v[1]!r},'
                          f'"effort":{v[2]!r}}}'
                          for n, v in zip(self._json_joints, values.tolist(), strict=True))
        return f'{{"timestamp":{{"sec":{sec},"nsec":{nsec}}},"joints":[{joints}]}}'.encode()

    def _error(self, rec: np.ndarray) -> bytes:
        error = None if self._goal_quat is None else float(
            np.degrees(so3.angle(rec["quaternion"], self._goal_quat)))
        return _dumps({"timestamp": _time(int(rec["header"]["stamp"])), "error_deg": error})

    def _goal(self, rec: np.ndarray) -> bytes:
        self._goal_quat = np.array(rec["quaternion"], float)
        stamp = int(rec["header"]["stamp"])
        key = self._object_x(rec).tobytes()
        if self._ghost is None or self._ghost[0] != key:   # a new goal pose: draw it again
            self._ghost = key, self._ghost_prims(rec)
        return _dumps({"deletions": [], "entities": [
            _entity(stamp, FRAME, "goal", frame_locked=False, **self._ghost[1])]})

    def _ghost_prims(self, rec: np.ndarray) -> dict[str, list]:
        """The object's primitives, translucent, at the goal pose of ``rec`` (hand frame)."""
        x = self._x.copy()
        x[:self.scene.nq_u] = self._object_x(rec)
        self._kinematics(self._goal_data, x)
        prims: dict[str, list] = {}
        for g in self.object_geoms:
            rgba = self._rgba(g).copy()
            rgba[3] = GHOST_ALPHA
            b = int(self.model.geom_bodyid[g])
            for kind, items in geom_primitives(self.model, g, rgba).items():
                for item in items:
                    item["pose"] = self._in_hand(self._goal_data, b, item["pose"])
                prims.setdefault(kind, []).extend(items)
        return prims

    @staticmethod
    def _in_hand(data: mujoco.MjData, b: int, pose: dict) -> dict:
        """A pose in body ``b``'s frame -> in the hand frame, under ``data``'s kinematics."""
        p = np.array([pose["position"][k] for k in "xyz"])
        o = pose["orientation"]
        pos, quat = _compose(data.xpos[b], data.xquat[b], p,
                             np.array([o["w"], o["x"], o["y"], o["z"]]))
        return _pose(pos, quat_wxyz_to_xyzw(quat))

    def _arrows(self, stamp: int, eid: str, points: np.ndarray, forces: np.ndarray,
                rgba: tuple[float, ...]) -> bytes:
        arrows = []
        for p, f in zip(points, forces, strict=True):
            norm = float(np.linalg.norm(f))
            if not np.isfinite(norm) or not np.all(np.isfinite(p)):
                raise ValueError(f"{eid}: a non-finite force or point")
            if norm < MIN_FORCE:
                continue
            length = norm * FORCE_SCALE
            head = min(0.3 * length, 0.01)
            arrows.append({"pose": _pose(p, x_axis_to(f)), "shaft_length": length - head,
                           "shaft_diameter": 0.003, "head_length": head,
                           "head_diameter": 0.008, "color": _color(rgba)})
        return _dumps({"deletions": [], "entities": [
            _entity(stamp, FRAME, eid, frame_locked=False, arrows=arrows)]})

    def _measured(self, rec: np.ndarray) -> bytes:
        touching = np.asarray(rec["in_contact"], bool)[:, None]
        return self._arrows(int(rec["header"]["stamp"]), "forces/measured",
                            np.asarray(rec["point"], float),
                            np.where(touching, np.asarray(rec["force"], float), 0.0),
                            MEASURED_RGBA)

    def _planned(self, rec: np.ndarray) -> bytes:
        return self._arrows(int(rec["header"]["stamp"]), "forces/planned",
                            np.asarray(rec["points"][0], float),
                            np.asarray(rec["forces"][0], float), PLANNED_RGBA)

    def _paths(self, rec: np.ndarray) -> bytes:
        xs = np.asarray(rec["x"], float)
        if not np.all(np.isfinite(xs)):
            raise ValueError("plan/paths: a non-finite plan")
        path = np.zeros((len(xs), len(self.tip_geoms), 3))
        for k, x in enumerate(xs):
            self._kinematics(self._plan_data, x)
            path[k] = self._plan_data.geom_xpos[self.tip_geoms]
        lines = [{"type": 0, "pose": _pose(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0])),
                  "thickness": 0.002, "scale_invariant": False,
                  "points": [_vec(p) for p in path[:, i]], "color": _color(PATH_RGBA),
                  "colors": [], "indices": []} for i in range(len(self.tip_geoms))]
        return _dumps({"deletions": [], "entities": [
            _entity(int(rec["header"]["stamp"]), FRAME, "plan/paths", frame_locked=False,
                    lines=lines)]})


def scene_of_launch(nodes: Mapping[str, Any]) -> tuple[str, dict | None] | None:
    """The scene a launch file's nodes simulate: ``(scene, variant)`` of the first driver node
    with a ``scene`` parameter, else of the first node with one; None if no node names one."""
    found = [(name, spec) for name, spec in nodes.items() if isinstance(spec, Mapping)
             and isinstance(spec.get("params"), Mapping) and spec["params"].get("scene")]
    found.sort(key=lambda item: "driver" not in item[1])
    if not found:
        return None
    params = found[0][1]["params"]
    variant = params.get("variant")
    return str(params["scene"]), dict(variant) if isinstance(variant, Mapping) else None


def views_for_launch(nodes: Mapping[str, Any]) -> SceneViews | None:
    """The entry point ``inhand.views``: the scene views of a launch file's ``nodes`` (its
    ``nodes`` mapping as written), or None when no node names a scene; UserError when the
    scene cannot be loaded."""
    found = scene_of_launch(nodes)
    if found is None:
        return None
    return SceneViews(load_scene(found[0], variant=found[1]))
