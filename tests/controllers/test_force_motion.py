"""Force-motion model (eqs. 3-5, 15-21): algebra, and the coupling sign held against MuJoCo."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from inhand.controllers import force_motion as fm


def _rank1(k: float, n: np.ndarray) -> np.ndarray:
    n = n / np.linalg.norm(n)
    return k * np.outer(n, n)


def test_contact_stiffness_is_the_series_spring_along_the_normal():
    rng = np.random.default_rng(1)
    J = rng.normal(size=(3, 4)) * 0.05
    K_P = np.array([4.0, 3.0, 5.0, 2.0])
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    K_s = fm.contact_stiffness(J, K_P, _rank1(200.0, n))
    # (I + K_e K_r^-1)^-1 K_e with K_e = k n n^T is k / (1 + k n^T K_r^-1 n) n n^T
    K_r_inv = J @ np.diag(1.0 / K_P) @ J.T
    expected = 200.0 / (1.0 + 200.0 * n @ K_r_inv @ n) * np.outer(n, n)
    np.testing.assert_allclose(K_s, expected, rtol=1e-10, atol=1e-12)
    # the same with a full K_P matrix
    np.testing.assert_allclose(fm.contact_stiffness(J, np.diag(K_P), _rank1(200.0, n)), expected,
                               rtol=1e-10, atol=1e-12)


def test_one_finger_pushing_a_free_object_changes_no_force():
    Kbar = _rank1(150.0, np.array([0.0, 0.0, 1.0]))
    G = fm.grasp_matrix(np.array([[0.0, 0.0, 0.03]]), np.zeros(3))
    np.testing.assert_allclose(fm.coupled_stiffness(Kbar, G), 0.0, atol=1e-9)


def test_fixed_object_has_no_coupling_and_free_object_keeps_equilibrium():
    rng = np.random.default_rng(2)
    pts = rng.normal(size=(4, 3)) * 0.04
    Kbar = np.zeros((12, 12))
    for i in range(4):
        Kbar[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = _rank1(100.0 + 20 * i, -pts[i])
    G = fm.grasp_matrix(pts, np.zeros(3))
    np.testing.assert_allclose(fm.coupled_stiffness(Kbar, G, np.zeros((6, 0))), Kbar)
    K = fm.coupled_stiffness(Kbar, G)
    # finger motions change the forces only by self-balancing (internal) forces: G K = 0
    np.testing.assert_allclose(G @ K, 0.0, atol=1e-8 * np.abs(Kbar).max())
    assert np.linalg.norm(K) > 0.1 * np.linalg.norm(Kbar)


def test_hinge_rows_are_reduced_to_a_full_rank_system():
    pts = np.array([[0.05, 0.01, 0.0], [0.05, -0.01, 0.02]])
    Kbar = np.zeros((6, 6))
    Kbar[:3, :3] = _rank1(100.0, np.array([0.0, 1.0, 0.0]))
    Kbar[3:, 3:] = _rank1(100.0, np.array([0.0, -1.0, 0.0]))
    G = fm.grasp_matrix(pts, np.zeros(3))
    hinge_z = np.array([[0.0, 0, 0, 0, 0, 1]]).T
    G_r = fm.reduce_grasp_matrix(G, Kbar, hinge_z)
    assert G_r.shape == (1, 6)
    assert np.linalg.matrix_rank(G_r @ Kbar @ G_r.T) == 1
    K = fm.coupled_stiffness(Kbar, G, hinge_z)
    # the door turns about z: the net torque about z of the force changes is zero
    np.testing.assert_allclose(G[5] @ K, 0.0, atol=1e-9)
    # a free object: two normal-only contacts hold it along 2 of its 6 directions
    assert fm.reduce_grasp_matrix(G, Kbar).shape[0] == 2


def test_discrete_model_is_eq5():
    rng = np.random.default_rng(3)
    J = rng.normal(size=(6, 4)) * 0.05
    K_coup = np.eye(6) * 50.0
    A, B, c = fm.continuous_dynamics(J, np.full(4, 4.0), np.full(4, 1.0), K_coup, np.eye(6),
                                     np.zeros(6))
    s = rng.normal(size=4 + 4 + 6)
    u = rng.normal(size=4)
    q, q_d, f = s[:4], s[4:8], s[8:]
    ds = A @ s + B @ u + c
    np.testing.assert_allclose(ds[:4], u + (4.0 * (q_d - q) + J.T @ f))
    np.testing.assert_allclose(ds[4:8], u)
    np.testing.assert_allclose(ds[8:], -K_coup @ J @ u)
    A_d, B_d, c_d = fm.discretize(A, B, c, 0.03)
    np.testing.assert_allclose(A_d @ s + B_d @ u + c_d, s + 0.03 * ds)


# ---- the sign of the coupling term, against MuJoCo ---------------------------------------------
# Three fingers (slide joints under position control, stiffness K_P) grasp a sphere in a plane,
# gravity off, frictionless contacts (the model's K_e acts along the normal only). Pushing one
# finger's desired position moves the damped free object; the steady-state normal forces of
# all fingers give dLambda/dP_d, compared with eq. (4) with either sign.

ANGLES = np.deg2rad([0.0, 110.0, 235.0])
KP = np.array([200.0, 300.0, 400.0])
R_OBJ, R_TIP, GAP = 0.03, 0.01, 0.004
K_CONTACT = 2e5  # MuJoCo's contact here (solref 0.002) is far stiffer than the fingers


def _axes() -> np.ndarray:
    return -np.stack([np.cos(ANGLES), np.sin(ANGLES), np.zeros(3)], axis=1)  # toward the centre


def _rig(fixed_at: np.ndarray | None) -> mujoco.MjModel:
    fingers, acts = [], []
    for i, (d, kp) in enumerate(zip(_axes(), KP, strict=True)):
        pos = -d * (R_OBJ + R_TIP + GAP)
        fingers.append(
            f'<body name="f{i}" pos="{pos[0]} {pos[1]} 0"><joint name="s{i}" type="slide" '
            f'axis="{d[0]} {d[1]} 0" damping="3" range="-0.02 0.03"/>'
            f'<geom name="tip{i}" type="sphere" size="{R_TIP}" mass="0.05"/></body>'
        )
        acts.append(f'<position joint="s{i}" kp="{kp}" ctrlrange="-0.02 0.03"/>')
    where = "0 0 0" if fixed_at is None else " ".join(map(str, fixed_at))
    joint = '<freejoint name="obj"/>' if fixed_at is None else ""
    xml = f"""<mujoco><option timestep="0.0005" gravity="0 0 0"/>
      <default><geom solref="0.002 1" condim="1"/></default>
      <worldbody><body name="object" pos="{where}">{joint}
        <geom name="object" type="sphere" size="{R_OBJ}" mass="0.1"/></body>
        {"".join(fingers)}</worldbody>
      <actuator>{"".join(acts)}</actuator></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    if fixed_at is None:
        model.dof_damping[:6] = 2.0  # a damped free-floating object
    return model


def _settle(model: mujoco.MjModel, q_d: np.ndarray, seconds: float = 1.5):
    """Steady-state normal forces (3,), contact points (3, 3) and object position (3,)."""
    data = mujoco.MjData(model)
    off = model.nq - 3
    data.qpos[off:] = q_d
    data.ctrl[:] = q_d
    for _ in range(int(seconds / model.opt.timestep)):
        mujoco.mj_step(model, data)
    mujoco.mj_forward(model, data)
    obj = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "object")
    forces, points, f6 = np.zeros(3), np.zeros((3, 3)), np.zeros(6)
    for c in range(data.ncon):
        con = data.contact[c]
        for i in range(3):
            tip = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"tip{i}")
            if {con.geom1, con.geom2} == {tip, obj}:
                mujoco.mj_contactForce(model, data, c, f6)
                forces[i] += f6[0]
                points[i] = con.pos
    center = data.qpos[:3].copy() if off else np.array(model.body("object").pos)
    return forces, points, center


def _measured_stiffness(model: mujoco.MjModel, q_d: np.ndarray, delta: float = 2e-4):
    """M[j, i] = d(normal force j) / d(desired position of finger i), central differences."""
    M = np.zeros((3, 3))
    for i in range(3):
        e = np.zeros(3)
        e[i] = delta
        M[:, i] = (_settle(model, q_d + e)[0] - _settle(model, q_d - e)[0]) / (2 * delta)
    return M


def _normal_stiffness(K: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """[n_j^T K_ji n_i]: normal-force change of contact j per push of finger i into the object
    (desired point moved by -n_i; force on the fingertip f = -Lambda, so df = K n_i)."""
    return np.array([[normals[j] @ K[3 * j : 3 * j + 3, 3 * i : 3 * i + 3] @ normals[i]
                      for i in range(3)] for j in range(3)])  # fmt: skip


@pytest.fixture(scope="module")
def grasp():
    q_d = GAP + 0.1 / KP  # preload ~0.1 N per finger
    free = _rig(None)
    forces, points, center = _settle(free, q_d)
    assert np.all(forces > 0.05), f"the rig does not grasp: {forces}"
    normals = (points - center) / np.linalg.norm(points - center, axis=1, keepdims=True)
    fixed = _rig(center)
    return q_d, free, fixed, points, center, normals


def test_decoupled_stiffness_eq15_matches_mujoco_with_a_fixed_object(grasp):
    q_d, _, fixed, _, _, normals = grasp
    M = _measured_stiffness(fixed, q_d)
    J = _axes()[:, :, None]  # each finger's contact point moves along its slide axis
    predicted = [fm.contact_stiffness(J[i], KP[i : i + 1], _rank1(K_CONTACT, normals[i]))
                 for i in range(3)]  # fmt: skip
    np.testing.assert_allclose(np.diag(M), [normals[i] @ predicted[i] @ normals[i]
                                            for i in range(3)], rtol=0.03)  # fmt: skip
    assert np.abs(M - np.diag(np.diag(M))).max() < 1e-6 * np.abs(M).max()


def test_coupling_sign_matches_mujoco(grasp):
    q_d, free, _, points, center, normals = grasp
    measured = _measured_stiffness(free, q_d)
    J = _axes()[:, :, None]
    K_e = np.array([_rank1(K_CONTACT, n) for n in normals])
    Kbar = np.zeros((9, 9))
    for i in range(3):
        Kbar[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = fm.contact_stiffness(J[i], KP[i : i + 1],
                                                                          K_e[i])
    G = fm.grasp_matrix(points, center)
    ours = _normal_stiffness(fm.coupled_stiffness(Kbar, G), normals)
    G_r = fm.reduce_grasp_matrix(G, Kbar)
    KGt = Kbar @ G_r.T
    plus = _normal_stiffness(Kbar + KGt @ np.linalg.solve(G_r @ KGt, KGt.T), normals)

    def rel(model: np.ndarray) -> float:
        return float(np.linalg.norm(model - measured) / np.linalg.norm(measured))

    # pushing one finger raises every finger's force (the object is squeezed, not pushed away)
    assert np.all(measured > 0)
    assert rel(ours) < 0.1, f"model {ours} vs MuJoCo {measured}"
    assert rel(plus) > 1.0, f"the '+' sign of eq. (4) unexpectedly fits: {plus}"
