"""Hand and scene models: one MJCF file per scene, loaded by MuJoCo and Pinocchio/Coal."""

from inhand.models.loader import (
    EUCLIDEAN_JOINTS,
    Scene,
    StateSpace,
    build_pinocchio,
    load_scene,
    mj_qpos_to_x,
    object_joint,
    quat_wxyz_to_xyzw,
    scene_names,
    x_to_mj_qpos,
)

__all__ = [
    "EUCLIDEAN_JOINTS",
    "Scene",
    "StateSpace",
    "build_pinocchio",
    "load_scene",
    "mj_qpos_to_x",
    "object_joint",
    "quat_wxyz_to_xyzw",
    "scene_names",
    "x_to_mj_qpos",
]
