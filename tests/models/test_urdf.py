"""The hands' URDF (inhand urdf): Pinocchio loads it and its forward kinematics equal MuJoCo's."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from inhand.commands.cli import main
from inhand.models import load_scene, x_to_mj_qpos
from inhand.models.urdf import hand_bodies, hand_urdf

HANDS = ("rotate_sphere", "leap_rotate_card", "leap_open_door_wrist")   # Allegro, LEAP, on a wrist


@pytest.mark.parametrize("scene_name", HANDS)
def test_urdf_kinematics_equal_mujoco(scene_name: str) -> None:
    scene = load_scene(scene_name)
    model = pin.buildModelFromXML(hand_urdf(scene))
    data = model.createData()
    mj = scene.mj_model()
    mjd = mujoco.MjData(mj)
    assert set(scene.hand_joint_names) <= {str(n) for n in model.names}
    rng = np.random.default_rng(0)
    for _ in range(5):
        x = scene.x_init()
        lo, hi = scene.q_lower, scene.q_upper
        x[scene.nq_u:] = rng.uniform(np.maximum(lo, -3), np.minimum(hi, 3))
        mjd.qpos[:] = x_to_mj_qpos(mj, x)
        mujoco.mj_kinematics(mj, mjd)
        q = pin.neutral(model)
        for i, name in enumerate(scene.hand_joint_names):
            q[model.joints[model.getJointId(name)].idx_q] = x[scene.nq_u + i]
        pin.framesForwardKinematics(model, data, q)
        for b in hand_bodies(mj, scene.hand_joint_names[0]):
            link = data.oMf[model.getFrameId(mj.body(b).name)]
            # a link's origin is at the anchor of its body's last joint (the body's origin
            # without joints), its axes the body's
            nj = mj.body_jntnum[b]
            anchor = mj.jnt_pos[mj.body_jntadr[b] + nj - 1] if nj else np.zeros(3)
            R = mjd.xmat[b].reshape(3, 3)
            np.testing.assert_allclose(link.rotation, R, atol=1e-9)
            np.testing.assert_allclose(link.translation, mjd.xpos[b] + R @ anchor, atol=1e-9)


def test_urdf_command_writes_the_file(tmp_path, capsys) -> None:
    out = tmp_path / "allegro.urdf"
    assert main(["urdf", "rotate_sphere", "--out", str(out)]) == 0
    text = out.read_text()
    assert text == hand_urdf(load_scene("rotate_sphere"))
    assert text.count("<joint ") == text.count("</joint>") > 16
    assert main(["urdf", "no_such_scene"]) == 2
    assert "unknown scene" in capsys.readouterr().err
