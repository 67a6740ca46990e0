"""The smoothed CQDC model (planners/cqdc.py): physics, duals, gradients, manifolds, batches.

Small test scenes (a Cartesian finger: three slide joints carrying a fingertip sphere, and an
object on a ball / free / hinge / planar joint) are written as MJCF + scene YAML into a temp
directory and loaded through the real scene loader; the rotate-sphere scene is the shipped one.
"""

from __future__ import annotations

import itertools
import json
import subprocess

import numpy as np
import pinocchio as pin
import pytest

from inhand.core.errors import UserError
from inhand.models import load_scene
from inhand.planners import cqdc_solver
from inhand.planners.cqdc import CqdcModel
from inhand.planners.cqdc_kinematics import TreeKinematics

TIP_RADIUS = 0.01
BALL_RADIUS = 0.06

OBJECTS = {
    # ball joint at the sphere centre; COM offset gives a gravity torque when asked for
    "ball": """<body name="ball"><joint name="ball" type="ball"/>
      <inertial pos="{com}" mass="1" diaginertia="0.00144 0.00144 0.00144"/>
      <geom name="ball" type="sphere" size="0.06"/></body>""",
    "free": """<body name="ball"><freejoint name="ball"/>
      <inertial pos="0 0 0" mass="1" diaginertia="0.00144 0.00144 0.00144"/>
      <geom name="ball" type="sphere" size="0.06"/></body>""",
    # a door panel along +x from a vertical hinge at the origin (coal: sphere vs box)
    "hinge": """<body name="door"><joint name="hinge" type="hinge" axis="0 0 1"/>
      <geom name="panel" type="box" size="0.1 0.005 0.05" pos="0.1 0 0" mass="0.5"/></body>""",
    # a puck sliding in x, y and turning about z
    "planar": """<body name="puck">
      <joint name="px" type="slide" axis="1 0 0"/><joint name="py" type="slide" axis="0 1 0"/>
      <joint name="pr" type="hinge" axis="0 0 1"/>
      <geom name="puck" type="sphere" size="0.06" mass="0.3"/></body>""",
}
OBJECT_GEOM = {"ball": "ball", "free": "ball", "hinge": "panel", "planar": "puck"}

MJCF = """<mujoco model="{name}">
  <option gravity="0 0 -9.81"/>
  <worldbody>
    {obj}
    <body name="finger">
      <joint name="fx" type="slide" axis="1 0 0" range="-1 1"/>
      <joint name="fy" type="slide" axis="0 1 0" range="-1 1"/>
      <joint name="fz" type="slide" axis="0 0 1" range="-1 1"/>
      <geom name="tip" type="sphere" size="{tip}" mass="0.05"/>
    </body>
  </worldbody>
</mujoco>
"""

SCENE = """name: {name}
mjcf: {name}.xml
hand:
  fingertips: [finger]
  fingertip_geoms: [tip]
object:
  joint: {joint}
  geoms: [{geom}]
env_geoms: []
params:
  h: 0.1
  kappa: 100.0
  K_a: 200.0
  mass_scale: 5.0
  mu: 1.0
  phi_active: 0.1
"""


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("cqdc_scenes")


def finger_scene(scene_dir, joint: str, com: str = "0 0 0"):
    name = f"finger_{joint}_{com.replace(' ', '_')}"
    obj = OBJECTS[joint].format(com=com)
    (scene_dir / f"{name}.xml").write_text(MJCF.format(name=name, obj=obj, tip=TIP_RADIUS))
    path = scene_dir / f"{name}.yaml"
    path.write_text(SCENE.format(name=name, joint=joint, geom=OBJECT_GEOM[joint]))
    return load_scene(str(path))


@pytest.fixture(scope="module")
def ball_model(scene_dir):
    return CqdcModel(finger_scene(scene_dir, "ball"))


@pytest.fixture(scope="module")
def sphere_scene():
    return load_scene("rotate_sphere")


@pytest.fixture(scope="module")
def sphere_model(sphere_scene):
    return CqdcModel(sphere_scene)


def ball_state(model: CqdcModel, tip: np.ndarray) -> np.ndarray:
    """Identity ball orientation, fingertip centre at `tip` (the finger's q = its position)."""
    x = np.zeros(model.nq)
    x[3] = 1.0
    x[model.nq_u:] = tip
    return x


def on_sphere(direction, gap: float) -> np.ndarray:
    """Fingertip centre at `gap` from the ball's surface along `direction`."""
    n = np.asarray(direction, float) / np.linalg.norm(direction)
    return (BALL_RADIUS + TIP_RADIUS + gap) * n


def in_cone(force, normal, mu=1.0, tol=1e-9) -> bool:
    fn = force @ normal
    ft = np.linalg.norm(force - fn * normal)
    return fn > 0 and ft <= mu * fn * (1 + tol)


def random_sphere_states(model, scene, rng, k):
    """States near the rotate-sphere grasp (some fingertips penetrate) with commands in bounds."""
    x0 = scene.x_init()
    for _ in range(k):
        x = model.integrate(x0, np.r_[rng.normal(size=3) * 0.5, rng.normal(size=16) * 0.02])
        yield x, rng.uniform(-0.05, 0.05, size=model.nu)


# ------------------------------------------------------------------------------------ solver


def synthetic(rng, B=6, P=4, m=9, penetrate=True):
    """Random smoothed SOCPs: SPD Q, sparse J (each pair moves a few dofs), unit normals."""
    A = rng.normal(size=(B, m, m))
    Q = A @ A.transpose(0, 2, 1) + m * np.eye(m)
    c = rng.normal(size=(B, m))
    moved = rng.random((P, m)) < 0.5
    moved[:, 0] = True
    J = rng.normal(size=(B, P, 3, m)) * moved[None, :, None, :]
    n = rng.normal(size=(B, P, 3))
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    g = rng.uniform(-0.05 if penetrate else 0.01, 0.2, size=(B, P))
    mu = rng.uniform(0.3, 1.5, size=P)
    ncol = moved.sum(axis=1).astype(np.int64)
    cols = np.zeros((P, m), dtype=np.int64)
    for i in range(P):
        cols[i, :ncol[i]] = np.flatnonzero(moved[i])
    perm, first = np.empty(m, np.int64), np.empty(m, np.int64)
    cqdc_solver.profile(np.ones((m, m)), cols, ncol, perm, first)
    return Q, c, J, cols, ncol, perm, first, n, g, mu


def solve(Q, c, J, cols, ncol, perm, first, n, g, mu, active, kappa=100.0):
    B, m = c.shape
    P = g.shape[1]
    out = (np.empty((B, m)), np.empty((B, P, 3)), np.empty((B, m, m)), np.empty(B, np.int64),
           np.empty(B, np.int64))
    cqdc_solver.solve_batch(Q, c, J, cols, ncol, perm, first, n, g, mu, np.ones(len(mu)), active,
                            kappa, 1e-6, *out)
    return out


def test_solver_optimality_on_synthetic_problems():
    rng = np.random.default_rng(7)
    Q, c, J, cols, ncol, perm, first, n, g, mu = synthetic(rng)
    active = np.ones(g.shape, bool)
    V, LAM, _H, status, iters = solve(Q, c, J, cols, ncol, perm, first, n, g, mu, active)
    assert (status == 0).all() and (iters > 0).all()
    assert (g <= 0).any()  # some starts needed phase 1
    for b in range(len(V)):
        w = np.einsum("pkm,m->pk", J[b], V[b]) + g[b, :, None] * n[b]
        wn = np.einsum("pk,pk->p", w, n[b])
        wt = np.linalg.norm(w - wn[:, None] * n[b], axis=1)
        assert (wn > mu * wt).all()  # strictly inside the cones
        # stationarity Q v + c = sum_i J_i^T lambda_i (the problem is strictly convex)
        residual = Q[b] @ V[b] + c[b] - np.einsum("pkm,pk->m", J[b], LAM[b])
        assert np.linalg.norm(residual) <= 1e-5 * np.linalg.norm(c[b])
        for lam, nn, mui in zip(LAM[b], n[b], mu, strict=True):
            assert in_cone(lam, nn, mui)


def test_duals_are_the_barrier_gradient():
    """At the solution, sum_i J_i^T lambda_i = grad_v (1/kappa) sum_i wt_i log alpha_i(v) =
    Q v + c (stationarity), lambda_i = 2 wt_i W w/(kappa a), with per-pair barrier weights wt_i
    (a table's own kappa)."""
    rng = np.random.default_rng(8)
    Q, c, J, cols, ncol, perm, first, n, g, mu = synthetic(rng, B=1, penetrate=False)
    kappa = 30.0
    wt = rng.uniform(0.01, 3.0, len(mu))
    active = np.ones(g.shape, bool)
    P, m = g.shape[1], c.shape[1]
    V, LAM, H = np.empty((1, m)), np.empty((1, P, 3)), np.empty((1, m, m))
    status, iters = np.empty(1, np.int64), np.empty(1, np.int64)
    cqdc_solver.solve_batch(Q, c, J, cols, ncol, perm, first, n, g, mu, wt, active, kappa,
                            1e-14, V, LAM, H, status, iters)
    v = V[0]
    assert status[0] == 0

    def barrier(v):
        w = np.einsum("pkm,m->pk", J[0], v) + g[0, :, None] * n[0]
        wn = np.einsum("pk,pk->p", w, n[0])
        alpha = (1 + mu**2) * wn**2 - mu**2 * np.einsum("pk,pk->p", w, w)
        assert (alpha > 0).all()
        return (wt * np.log(alpha)).sum() / kappa

    eps = 1e-7
    grad = np.array([(barrier(v + eps * e) - barrier(v - eps * e)) / (2 * eps)
                     for e in np.eye(len(v))])
    generalised = np.einsum("pkm,pk->m", J[0], LAM[0])
    np.testing.assert_allclose(generalised, grad, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(generalised, Q[0] @ v + c[0], rtol=1e-6, atol=1e-9)


def test_a_barrier_weight_is_a_pair_of_its_own_kappa():
    """Weights wt on every pair solve the problem of kappa / wt: the same velocities, the same
    duals (the weight is kappa / kappa_i)."""
    rng = np.random.default_rng(9)
    Q, c, J, cols, ncol, perm, first, n, g, mu = synthetic(rng, B=3)
    active = np.ones(g.shape, bool)
    P = g.shape[1]

    def weighted(wt, kappa):
        out = (np.empty(c.shape), np.empty((3, P, 3)), np.empty((3, *Q.shape[1:])),
               np.empty(3, np.int64), np.empty(3, np.int64))
        cqdc_solver.solve_batch(Q, c, J, cols, ncol, perm, first, n, g, mu, wt, active, kappa,
                                1e-12, *out)
        return out

    V1, L1, _, s1, _ = weighted(np.full(P, 0.1), 50.0)
    V2, L2, _, s2, _ = weighted(np.ones(P), 500.0)
    assert (s1 == 0).all() and (s2 == 0).all()
    np.testing.assert_allclose(V1, V2, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(L1, L2, rtol=1e-5, atol=1e-9)
    V3, *_ = weighted(np.ones(P), 50.0)
    assert np.abs(V3 - V1).max() > 1e-4      # and the weight matters


def test_infeasible_problem_reports_and_stays_put():
    rng = np.random.default_rng(9)
    Q, c, J, cols, ncol, perm, first, n, g, mu = synthetic(rng, B=1)
    J[0, 0] = 0.0  # pair 0 cannot move, and it penetrates: no strictly feasible point
    g[0, 0] = -0.01
    V, LAM, _, status, _ = solve(Q, c, J, cols, ncol, perm, first, n, g, mu,
                                 np.ones(g.shape, bool))
    assert status[0] == cqdc_solver.INFEASIBLE
    np.testing.assert_array_equal(V[0], 0.0)
    np.testing.assert_array_equal(LAM[0], 0.0)


# ------------------------------------------------------------------------------------ physics


def test_no_contact_object_stays_and_hand_moves_by_u(ball_model):
    m = ball_model
    data = m.make_data()
    x = ball_state(m, on_sphere([1, 0.3, 0.2], 0.3))  # 0.3 m away: no active contact
    q = np.array([0.3, -0.5, 0.2, 0.8])
    x[:4] = q / np.linalg.norm(q)
    u = np.array([0.02, -0.01, 0.03])
    r = m.step(data, x, u)
    assert r.status == 0
    np.testing.assert_allclose(r.x_next[m.nq_u:], x[m.nq_u:] + u, atol=1e-12)
    np.testing.assert_allclose(r.x_next[:m.nq_u], x[:m.nq_u], atol=1e-12)
    np.testing.assert_array_equal(r.forces, 0.0)
    assert r.phi[0] == pytest.approx(0.3, abs=1e-12)


def test_off_centre_push_turns_the_sphere_the_right_way(ball_model):
    m = ball_model
    data = m.make_data()
    th = np.deg2rad(30)
    n = np.array([np.cos(th), 0.0, np.sin(th)])  # contact above the equator on the +x side
    x = ball_state(m, on_sphere(n, 1e-4))
    u = np.array([-0.01, 0.0, 0.0])  # push toward -x: the tip slides up over the sphere
    r = m.step(data, x, u)
    assert r.status == 0
    np.testing.assert_allclose(r.normals[0], n, atol=1e-12)
    f = r.forces[0]
    assert f @ n > 1.0  # pressing: positive along the outward normal (force on the fingertip)
    assert in_cone(f, n)
    # friction drags the surface up along t = (-sin, 0, cos): rotation about -y
    omega = m.difference(x, r.x_next)[:3] / m.h
    assert omega[1] < 0
    assert abs(omega[0]) < 1e-9 and abs(omega[2]) < 1e-9
    # and the torque of the force on the ball has the same sense
    p_ball = r.points[0] - r.phi[0] * r.normals[0]
    assert np.cross(p_ball, -f)[1] < 0


def test_quasi_dynamic_balance_of_the_object(scene_dir):
    scene = finger_scene(scene_dir, "ball", com="0.02 0.01 0")  # gravity torque about x and y
    m = CqdcModel(scene)
    data = m.make_data()
    x = ball_state(m, on_sphere([0.6, -0.3, 0.7], 5e-4))
    u = np.array([-0.012, 0.004, -0.01])
    r = m.step(data, x, u)
    assert r.status == 0
    pm, _ = scene.pin_model()
    pd = pm.createData()
    nv_u, h = m.nv_u, m.h
    # Q_u: the object's mass matrix scaled to max diagonal min(K_a) h^2 / mass_scale
    M_u = pin.crba(pm, pd, x)[:nv_u, :nv_u]
    Q_u = M_u * (200.0 * h**2 / M_u.diagonal().max() / 5.0)
    v_u = m.difference(x, r.x_next)[:nv_u] / h
    tau_gravity = -pin.computeGeneralizedGravity(pm, pd, x)[:nv_u]
    assert np.abs(tau_gravity).max() > 0.05
    # the object's generalised force from the fingertip's dual at its witness point
    pin.computeJointJacobians(pm, pd, x)
    jid = pm.getJointId("ball")
    J6 = pin.getJointJacobian(pm, pd, jid, pin.LOCAL_WORLD_ALIGNED)
    p_obj = r.points[0] - r.phi[0] * r.normals[0]
    arm = p_obj - pd.oMi[jid].translation
    J_point = J6[:3] - pin.skew(arm) @ J6[3:]
    tau_contact = J_point[:, :nv_u].T @ (-r.forces[0])
    lhs = Q_u @ v_u
    rhs = h * (tau_gravity + tau_contact)
    assert np.linalg.norm(rhs) > 1e-3
    assert np.linalg.norm(lhs - rhs) <= 1e-6 * np.linalg.norm(rhs)  # solver tolerance


def test_force_at_a_distance_shrinks_with_kappa_and_approaches_the_rigid_solution(scene_dir):
    scene = finger_scene(scene_dir, "ball")
    n = np.array([1.0, 0.0, 0.0])
    gap = 0.005
    kappas = [1e2, 1e3, 1e4, 1e5]
    at_rest, pushed_err, pushed_force = [], [], []
    for kappa in kappas:
        m = CqdcModel(scene, kappa=kappa)
        data = m.make_data()
        x = ball_state(m, on_sphere(n, gap))
        # a gap and no command: a force at a distance, along the normal
        r = m.step(data, x, np.zeros(3))
        assert r.status == 0
        f = r.forces[0]
        assert f @ n > 0
        np.testing.assert_allclose(f, (f @ n) * n, atol=1e-9 * abs(f @ n))
        at_rest.append(f @ n)
        # pushed 10 mm toward the centre: the rigid solution stops the tip at the surface
        # (it moves by the gap) with the stiffness force K_a (u - gap) along the normal
        r = m.step(data, x, -0.01 * n)
        tip_rigid = x[m.nq_u:] - gap * n
        pushed_err.append(np.linalg.norm(r.x_next[m.nq_u:] - tip_rigid))
        pushed_force.append(np.linalg.norm(r.forces[0] - 200.0 * (0.01 - gap) * n))
    assert at_rest[0] > 0.01  # kappa = 100: a non-negligible force across 5 mm
    assert all(a > b for a, b in itertools.pairwise(at_rest))
    assert at_rest[-1] < 1e-3 * at_rest[0] * 10
    assert all(a > b for a, b in itertools.pairwise(pushed_err))
    assert all(a > b for a, b in itertools.pairwise(pushed_force))
    assert pushed_err[-1] < 1e-4 and pushed_force[-1] < 0.05


def test_penetrating_start_goes_through_phase_one(ball_model):
    m = ball_model
    data = m.make_data()
    n = np.array([0.0, 0.6, 0.8])
    x = ball_state(m, on_sphere(n, -0.003))  # 3 mm inside: v = 0 is infeasible
    r = m.step(data, x, np.zeros(3))
    assert r.status == 0 and r.iterations > 0
    assert r.phi[0] == pytest.approx(-0.003)
    assert in_cone(r.forces[0], n)
    # the linearised gap phi + n^T J dx is pushed back to (nearly) zero or above
    tip_move = r.x_next[m.nq_u:] - x[m.nq_u:]
    assert -0.003 + tip_move @ n > -1e-4


# ------------------------------------------------------------------------------------ scenes


def test_hinge_door_turns_the_way_it_is_pushed(scene_dir):
    m = CqdcModel(finger_scene(scene_dir, "hinge"))
    data = m.make_data()
    x = np.zeros(m.nq)
    x[1:] = [0.15, 0.005 + TIP_RADIUS + 1e-4, 0.0]  # at the panel's +y face, 0.15 m out
    r = m.step(data, x, np.array([0.0, -0.01, 0.0]))  # push toward -y
    assert r.status == 0
    np.testing.assert_allclose(r.normals[0], [0, 1, 0], atol=1e-9)
    assert in_cone(r.forces[0], r.normals[0])
    assert r.x_next[0] < -1e-3  # the door turns about -z


def test_planar_puck_slides_away_from_the_push(scene_dir):
    m = CqdcModel(finger_scene(scene_dir, "planar"))
    data = m.make_data()
    x = np.zeros(m.nq)
    x[3:] = [BALL_RADIUS + TIP_RADIUS + 1e-4, 0.0, 0.0]
    r = m.step(data, x, np.array([-0.01, 0.0, 0.0]))
    assert r.status == 0
    dx = m.difference(x, r.x_next)
    assert dx[0] < -1e-3  # pushed along -x
    assert abs(dx[1]) < 1e-9 and abs(dx[2]) < 1e-9
    assert r.forces[0][0] > 0


def test_quaternions_stay_unit(sphere_model, sphere_scene, scene_dir):
    rng = np.random.default_rng(3)
    for m, x in ((sphere_model, sphere_scene.x_init()),
                 (CqdcModel(finger_scene(scene_dir, "free")), None)):
        data = m.make_data()
        if x is None:
            x = np.zeros(m.nq)
            x[6] = 1.0
            x[m.nq_u:] = on_sphere([0, 0, -1], 0.001)  # the free ball rests on the fingertip
        for _ in range(40):
            u = rng.uniform(-0.05, 0.05, size=m.nu)
            x = m.step(data, x, u).x_next
            quat = x[3:7] if m.nq_u == 7 else x[:4]
            assert abs(np.linalg.norm(quat) - 1.0) < 1e-12


def test_rotate_sphere_grasp_forces_are_in_the_cones(sphere_model, sphere_scene):
    m = sphere_model
    r = m.step(m.make_data(), sphere_scene.x_init(), np.zeros(m.nu))
    assert r.status == 0
    assert r.forces.shape == (4, 3) and r.normals.shape == (4, 3)
    for f, n in zip(r.forces, r.normals, strict=True):
        assert in_cone(f, n)
    np.testing.assert_allclose(np.linalg.norm(r.normals, axis=1), 1.0)


# ------------------------------------------------------------------------------------ gradients


def fd_jacobians(m, data, x, u, eps=1e-6):
    """Central differences of the forward step in the tangent spaces."""
    fx = m.step(data, x, u).x_next
    A = np.empty((m.nv, m.nv))
    B = np.empty((m.nv, m.nu))
    for j in range(m.nv):
        e = np.zeros(m.nv)
        e[j] = eps
        xp = m.step(data, m.integrate(x, e), u).x_next
        xm = m.step(data, m.integrate(x, -e), u).x_next
        A[:, j] = (m.difference(fx, xp) - m.difference(fx, xm)) / (2 * eps)
    for j in range(m.nu):
        e = np.zeros(m.nu)
        e[j] = eps
        xp = m.step(data, x, u + e).x_next
        xm = m.step(data, x, u - e).x_next
        B[:, j] = (m.difference(fx, xp) - m.difference(fx, xm)) / (2 * eps)
    return A, B


def rel_err(a, b) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def test_gradients_match_central_differences_rotate_sphere(sphere_model, sphere_scene):
    m = sphere_model
    data = m.make_data()
    for x, u in random_sphere_states(m, sphere_scene, np.random.default_rng(1), 3):
        A, B = m.derivatives(data, x, u)
        A_fd, B_fd = fd_jacobians(m, data, x, u)
        assert rel_err(A, A_fd) <= 1e-4
        assert rel_err(B, B_fd) <= 1e-4
        # contacts matter: A is not the identity, B not the free-motion map
        assert np.abs(A - np.eye(m.nv)).max() > 1e-3


def test_gradients_match_central_differences_door_and_gravity(scene_dir):
    rng = np.random.default_rng(2)
    door = CqdcModel(finger_scene(scene_dir, "hinge"))
    ball = CqdcModel(finger_scene(scene_dir, "ball", com="0.02 0.01 0"))
    cases = [(door, np.array([0.1, 0.15, 0.005 + TIP_RADIUS + 2e-3, 0.01])),
             (ball, None)]
    for m, x in cases:
        data = m.make_data()
        if x is None:
            x = ball_state(m, on_sphere([0.6, -0.3, 0.7], 1e-3))
            x[:4] = pin.Quaternion(pin.exp3(rng.normal(size=3) * 0.3)).coeffs()
        u = rng.uniform(-0.01, 0.01, size=m.nu)
        A, B = m.derivatives(data, x, u)
        A_fd, B_fd = fd_jacobians(m, data, x, u)
        assert rel_err(A, A_fd) <= 1e-4
        assert rel_err(B, B_fd) <= 1e-4


def test_leap_open_door_scene_hinge_with_environment():
    """The shipped door scene: cylinder handle on a hinge, the door plate as environment;
    fingertip pairs (the handle-door pair is left out: turning the handle about its axis
    never changes its distance to the plate); gradients as well."""
    scene = load_scene("leap_open_door")
    m = CqdcModel(scene)
    data = m.make_data()
    assert m.nv_u == 1 and (m.contacts.slot == -1).sum() == 0
    rng = np.random.default_rng(4)
    x = m.integrate(scene.x_init(), np.r_[0.3, rng.normal(size=m.nu) * 0.01])
    u = rng.uniform(-0.03, 0.03, size=m.nu)
    r = m.step(data, x, u)
    assert r.status == 0
    touching = r.phi < 0.005  # grasping fingertips press on the handle (plus a small door force)
    assert touching.sum() >= 2
    assert (np.einsum("ki,ki->k", r.forces, r.normals)[touching] > 0.1).all()
    A, B = m.derivatives(data, x, u)
    A_fd, B_fd = fd_jacobians(m, data, x, u)
    assert rel_err(A, A_fd) <= 1e-4
    assert rel_err(B, B_fd) <= 1e-4
    assert np.abs(B[0]).max() > 1e-3  # the fingers can turn the handle


def test_pairs_the_joints_constrain_stay_inactive(tmp_path):
    """The card on its table without its height joint (x, y, yaw only): its support pairs
    (phi = 0) cannot change their distance on the table, so they must not enter the problem
    (they would be infeasible); the contact set keeps them (off the table's edge a support
    meets its side, which x and y do move); the fingertips still push the card."""
    from inhand.models.loader import SCENE_DIR

    mjcf = (SCENE_DIR.parent / "mjcf" / "leap_rotate_card.xml").read_text()
    height = '<joint name="card_z" type="slide" axis="0 0 1" damping="0.001"/>'
    assert height in mjcf
    (tmp_path / "flat.xml").write_text(mjcf.replace(height, "").replace(
        'file="leap_right.xml"', f'file="{(SCENE_DIR.parent / "mjcf").as_posix()}/leap_right.xml"'))
    (tmp_path / "flat.yaml").write_text(
        f"extends: {(SCENE_DIR / 'leap_rotate_card.yaml').as_posix()}\nmjcf: flat.xml\n"
        "object: {held_joints: []}\nparams: {x_u_init: [0.0, 0.0, 0.0]}\n")
    scene = load_scene(str(tmp_path / "flat.yaml"))
    assert scene.nq_u == 3
    m = CqdcModel(scene)
    data = m.make_data()
    x = scene.x_init()
    prob = m.problem(data, x[None], np.zeros((1, m.nu)))
    env = np.flatnonzero(m.contacts.slot == -1)
    assert env.size and (prob.contacts.phi[0, env] < m.phi_active).all()
    assert not prob.active[0, env].any()
    r = m.step(data, x, np.random.default_rng(0).uniform(-0.03, 0.03, size=m.nu))
    assert r.status == 0
    assert np.abs(m.difference(x, r.x_next)[:m.nv_u]).max() > 1e-4


def card_on_table(kappa_env: float | None = 1e7, gravity=(0.0, 0.0, -9.81)):
    """The rotate-card model with the fingers straight out (far from the card and the table),
    its table smoothed by ``kappa_env``, under ``gravity``; its resting state."""
    scene = load_scene("leap_rotate_card").with_params(kappa_env=kappa_env,
                                                       gravity=list(gravity))
    m = CqdcModel(scene)
    x = scene.x_init()
    x[m.nq_u:] = 0.0
    return m, x


def settle(m, x, steps=60):
    data, u = m.make_data(), np.zeros(m.nu)
    for _ in range(steps):
        r = m.step(data, x, u)
        x = r.x_next
    return r


@pytest.mark.parametrize("load", [1.0, 10.0])
def test_a_card_rests_on_its_supports_with_the_load_it_carries(load: float) -> None:
    """Quasi-static balance on the table: the four support points carry the card's weight
    (times ``load``: the card pressed on the table), shared evenly, no friction, no motion;
    the fingertips are far away. The table's own kappa keeps the card within 0.1 mm of it."""
    m, x = card_on_table(gravity=(0.0, 0.0, -9.81 * load))
    r = settle(m, x)
    weight = 0.01 * 9.81 * load                        # the card's 10 g
    assert r.status == 0 and np.abs(r.v[:m.nv_u]).max() < 1e-6
    assert r.env_forces.shape == (4, 3)
    np.testing.assert_allclose(r.env_forces[:, 2].sum(), weight, rtol=1e-3)
    np.testing.assert_allclose(r.env_forces[:, 2], weight / 4, rtol=1e-2)
    assert np.abs(r.env_forces[:, :2]).max() < 1e-6 * weight
    assert np.abs(r.forces).max() < 1e-3 * weight      # no fingertip touches
    assert 0 < r.x_next[3] < 1e-4                      # z: resting on the table


def test_a_card_on_a_slope_sticks_inside_the_friction_cone_and_slides_past_it() -> None:
    """Gravity tilted by theta about y: below the table's mu (tan theta = mu / 2) the card
    stays (the smoothing lets it creep), past it (tan theta = 2 mu) it slides down the slope
    with the friction at the cone's edge, mu times the normal force."""
    mu = load_scene("leap_rotate_card").planning.mu_env
    speed, friction = {}, {}
    for ratio in (0.5, 2.0):
        theta = np.arctan(ratio * mu)
        m, x = card_on_table(gravity=(9.81 * np.sin(theta), 0.0, -9.81 * np.cos(theta)))
        r = settle(m, x)
        assert r.status == 0
        total = r.env_forces.sum(axis=0)
        speed[ratio], friction[ratio] = r.v[0], -total[0] / total[2]
        for f in r.env_forces:                          # every support force in its cone
            assert np.hypot(f[0], f[1]) <= mu * f[2] * (1 + 1e-9)
    assert speed[2.0] > 1e-3 and 0 <= speed[0.5] < 0.05 * speed[2.0]
    assert friction[0.5] == pytest.approx(0.5 * mu, rel=0.05)   # holds what the slope asks
    assert friction[2.0] == pytest.approx(mu, rel=0.15)         # slides at the cone's edge


@pytest.mark.parametrize("kappa_env", [None, 1e5])
def test_gradients_match_central_differences_card_on_table(kappa_env) -> None:
    """The card scene: fingertips on the card, its supports on the table, the gradients of
    eq. (9) through both (the shipped smoothing and a stiffer table)."""
    scene = load_scene("leap_rotate_card").with_params(kappa_env=kappa_env)
    m = CqdcModel(scene)
    data = m.make_data()
    rng = np.random.default_rng(6)
    x = m.integrate(scene.x_init(), np.r_[np.zeros(m.nv_u), rng.normal(size=m.nu) * 0.01])
    x[3] = 1e-3                                          # the card 1 mm above the table
    u = rng.uniform(-0.02, 0.02, size=m.nu)
    u[:12] += 0.03 * np.tile([1.0, 0.0, 0.0, 0.0], 3)   # the fingers press down on the card
    r = m.step(data, x, u)
    assert r.status == 0 and (r.env_forces[:, 2] > 0).all()
    A, B = m.derivatives(data, x, u)
    A_fd, B_fd = fd_jacobians(m, data, x, u)
    assert rel_err(A, A_fd) <= 1e-4
    assert rel_err(B, B_fd) <= 1e-4
    assert np.abs(B[2]).max() > 1e-4                     # the fingers can turn the card


# ------------------------------------------------------------------------------------ batches


def test_batch_equals_single_calls(sphere_model, sphere_scene):
    m = sphere_model
    data = m.make_data()
    states = list(random_sphere_states(m, sphere_scene, np.random.default_rng(5), 6))
    X = np.array([s[0] for s in states])
    U = np.array([s[1] for s in states])
    batch = m.step_batch(data, X, U)
    A_b, B_b = m.derivatives_batch(data, X, U)
    for k, (x, u) in enumerate(states):
        r = m.step(data, x, u)
        np.testing.assert_allclose(batch.x_next[k], r.x_next, atol=1e-14)
        np.testing.assert_allclose(batch.forces[k], r.forces, atol=1e-10)
        np.testing.assert_allclose(batch.points[k], r.points, atol=1e-14)
        A, B = m.derivatives(data, x, u)
        np.testing.assert_allclose(A_b[k], A, atol=1e-12)
        np.testing.assert_allclose(B_b[k], B, atol=1e-12)


def test_compiled_kinematics_and_integrate_equal_pinocchio(sphere_scene, scene_dir):
    for scene in (sphere_scene, finger_scene(scene_dir, "free"), finger_scene(scene_dir, "planar")):
        pm, _ = scene.pin_model()
        pd = pm.createData()
        tree = TreeKinematics(pm)
        X = np.array([pin.randomConfiguration(pm, -np.ones(pm.nq), np.ones(pm.nq))
                      for _ in range(4)])
        R, p, J = tree.forward(X)
        DX = np.random.default_rng(1).normal(size=(len(X), pm.nv))
        DX[0] *= 1e-9  # the small-angle series
        Xn = tree.integrate(X, DX)
        for b in range(len(X)):
            np.testing.assert_allclose(J[b], pin.computeJointJacobians(pm, pd, X[b]), atol=1e-12)
            for j in range(pm.njoints):
                np.testing.assert_allclose(R[b, j], pd.oMi[j].rotation, atol=1e-12)
                np.testing.assert_allclose(p[b, j], pd.oMi[j].translation, atol=1e-12)
            np.testing.assert_allclose(Xn[b], pin.integrate(pm, X[b], DX[b]), atol=1e-12)


# ------------------------------------------------------------------------------------ errors


def test_bad_input_is_a_user_error(ball_model, sphere_scene):
    data = ball_model.make_data()
    with pytest.raises(UserError, match="expects X"):
        ball_model.step(data, np.zeros(3), np.zeros(3))
    x = ball_state(ball_model, on_sphere([1, 0, 0], 0.2))
    with pytest.raises(UserError, match="non-finite"):
        ball_model.step(data, x, np.array([np.nan, 0, 0]))
    with pytest.raises(UserError, match="unknown CQDC parameter"):
        CqdcModel(sphere_scene, kapa=10)


def test_bench_cli_reports_figures(inhand_cmd):
    out = subprocess.run([*inhand_cmd, "bench", "cqdc", "--json", "--repeats", "20"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    figures = json.loads(out.stdout)
    for key in ("step_p50_us", "step_grad_p50_us", "batch10_per_step_us", "batch10_speedup"):
        assert figures[key] > 0


@pytest.mark.parametrize("name", ["leap_rotate_card", "leap_open_box", "rotate_sphere"])
def test_the_object_terms_are_those_of_each_state(name: str) -> None:
    """Q's object block (the scaled mass matrix) and c's gravity, computed once when the
    configuration does not change them (the card on its slides and vertical hinge), equal
    the per-state CRBA and gravity (the box's lid: its gravity turns with it)."""
    scene = load_scene(name)
    model = CqdcModel(scene)
    data = model.make_data()
    rng = np.random.default_rng(5)
    X = np.array([model.integrate(scene.x_init(), rng.normal(0, 0.3, model.nv))
                  for _ in range(4)])
    problem = model.problem(data, X, np.zeros((4, model.nu)))
    pd = model.model.createData()
    nv_u = model.nv_u
    for b, x in enumerate(X):
        M = pin.crba(model.model, pd, x)[:nv_u, :nv_u]
        M = np.triu(M) + np.triu(M, 1).T
        scale = model.K_a.min() * model.h ** 2 / M.diagonal().max() / scene.planning.mass_scale
        np.testing.assert_allclose(problem.Q[b, :nv_u, :nv_u], M * scale, rtol=1e-9, atol=1e-15)
        g = model.h * pin.computeGeneralizedGravity(model.model, pd, x)[:nv_u]
        np.testing.assert_allclose(problem.c[b, :nv_u], g, rtol=1e-9, atol=1e-12)
