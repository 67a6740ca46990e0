"""The plain tracker object: references, normal operation and every degradation path."""

from __future__ import annotations

import numpy as np
import pytest

from inhand.controllers.references import (
    HermiteSpline,
    PlanReference,
    catmull_rom_tangents,
    pchip_tangents,
    soft_threshold,
)
from inhand.controllers.tracker import Tracker
from inhand.core.errors import UserError
from inhand.core.tactile import Tactile
from inhand.models import load_scene

S = 1_000_000_000  # ns per s


def test_soft_threshold_eq24():
    np.testing.assert_allclose(soft_threshold(np.array([0.0])), [0.0])
    lam = np.array([10.0, -50.0, 1e4])
    expected = 2.0 * (2.0 / (1.0 + np.exp(-0.04 * np.abs(lam))) - 1.0)
    np.testing.assert_allclose(soft_threshold(lam), expected)
    assert soft_threshold(np.array([1e4]))[0] == pytest.approx(2.0)  # capped at L


def test_plan_reference_splines_and_receiver_shift():
    N, h = 10, 0.1
    t = np.arange(N + 1) * h
    q = np.stack([np.sin(t), np.cos(t)], axis=1)
    forces = np.zeros((N, 1, 3))
    forces[:, 0, 2] = 40.0 + 10 * np.arange(N)
    ref = PlanReference(5 * S, h, q, forces, np.array([[0.0, 0.0, 3.0]]))
    # the joint spline passes through the knots; force i sits at the end of step i
    np.testing.assert_allclose(ref.joints(5 * S, 3, h), q[1:4], atol=1e-12)
    np.testing.assert_allclose(ref.force_magnitudes(5 * S, 2, h),
                               soft_threshold(forces[:2, :, 2]), atol=1e-12)
    np.testing.assert_allclose(ref.normals, [[0.0, 0.0, 1.0]])
    # held after the plan's end
    np.testing.assert_allclose(ref.joints(10 * S, 2, 0.03), [q[-1], q[-1]], atol=1e-12)
    # a new plan 0.5 rad off: at t_recv the jump shrinks to (1 - beta2) of it
    t_recv = int(5.2 * S)
    new = PlanReference.received(int(5.1 * S), h, q + 0.5, forces, ref.normals, ref, t_recv)
    jump = new.joints(t_recv, 1, 1e-9)[0] - ref.joints(t_recv, 1, 1e-9)[0]
    np.testing.assert_allclose(jump, 0.25 * (0.5 + q_at(q, h, 0.1) - q_at(q, h, 0.2)),
                               atol=5e-3)


def test_a_lead_samples_the_plan_ahead_of_the_clock():
    N, h, lead = 10, 0.1, 0.1
    t = np.arange(N + 1) * h
    q = np.stack([t, t**2], axis=1)
    forces = np.zeros((N, 1, 3))
    forces[:, 0, 2] = 40.0 + 10 * np.arange(N)
    normals = np.array([[0.0, 0.0, 1.0]])
    plain = PlanReference(5 * S, h, q, forces, normals)
    ahead = PlanReference(5 * S, h, q, forces, normals, lead=lead)
    at = int(5.23 * S)
    np.testing.assert_allclose(ahead.joints(at, 4, 0.03), plain.joints(at + int(lead * S), 4, 0.03))
    np.testing.assert_allclose(ahead.force_magnitudes(at, 4, 0.03),
                               plain.force_magnitudes(at + int(lead * S), 4, 0.03))
    assert ahead.age(at) == plain.age(at)        # staleness is judged on the clock
    # the receiver's shift closes the jump where the reference is sampled: at t_recv + lead
    t_recv = int(5.12 * S)
    new = PlanReference.received(int(5.1 * S), h, q + 0.5, forces, normals, ahead, t_recv,
                                 lead=lead)
    assert new.lead == lead
    sampled = int(t_recv + lead * S)
    jump = new.joints(t_recv, 1, 1e-9)[0] - ahead.joints(t_recv, 1, 1e-9)[0]
    unshifted = PlanReference(int(5.1 * S), h, q + 0.5, forces, normals).joints(sampled, 1, 1e-9)
    np.testing.assert_allclose(jump, 0.25 * (unshifted[0] - plain.joints(sampled, 1, 1e-9)[0]),
                               atol=1e-6)


def test_hermite_splines_interpolate_and_pchip_does_not_overshoot():
    h = 0.1
    t = np.arange(11) * h
    Y = np.sin(3 * t)[:, None]
    s = np.linspace(0, 1.0, 101)
    cr = HermiteSpline(Y, catmull_rom_tangents(Y, h), h)(s)[:, 0]
    np.testing.assert_allclose(cr[::10], Y[:, 0], atol=1e-12)  # through the knots
    assert np.abs(cr - np.sin(3 * s)).max() < 5e-3  # and close to the smooth curve
    # a force that drops to zero and stays there: no negative values, no overshoot above
    F = np.array([[2.0], [2.0], [1.5], [0.0], [0.0], [0.7]])
    pf = HermiteSpline(F, pchip_tangents(F, h), h)(np.linspace(0, 0.5, 201))[:, 0]
    assert pf.min() >= -1e-12 and pf.max() <= 2.0 + 1e-12
    assert np.all(pf[60:120] <= 1e-12 + pf[60])  # monotone between 1.5 and 0
    # one knot (a one-step plan's forces): held everywhere
    one = HermiteSpline(F[:1], np.zeros((1, 1)), h)(np.array([-1.0, 0.0, 0.05, 3.0]))
    np.testing.assert_array_equal(one, np.full((4, 1), 2.0))


def q_at(q: np.ndarray, h: float, t: float) -> np.ndarray:
    """Linear interpolation of q at t (plan time)."""
    i = int(t // h)
    a = t / h - i
    return (1 - a) * q[i] + a * q[min(i + 1, len(q) - 1)]


@pytest.fixture(scope="module")
def scene():
    return load_scene("rotate_sphere")


@pytest.fixture
def tracker(scene):
    return Tracker.from_scene(scene)


def _plan(tracker: Tracker, scene, t0: int, offset: float = 0.0, force: float = 60.0):
    x0 = scene.x_init()
    kin = tracker.kin.update(x0[scene.nq_u :], x0[: scene.nq_u])
    normals = kin.p_tip - kin.center
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    X = np.tile(x0, (11, 1))
    X[:, scene.nq_u :] += offset
    tracker.set_plan(t0, 0.1, X, np.tile(normals * force, (10, 1, 1)), normals, t0)
    return x0[scene.nq_u :], normals, kin


def _tactile(normals, kin, stamp, force=0.5):
    return Tactile(normals * force, normals, kin.p_tip, np.ones(len(normals), bool), stamp)


def test_normal_tick_uses_hfmc_weights(tracker, scene):
    q, normals, kin = _plan(tracker, scene, 0)
    cmd = tracker.step(S // 30, q, _tactile(normals, kin, S // 30))
    assert cmd.shape == (16,) and np.all(np.isfinite(cmd))
    assert tracker.last_event == "" and not tracker.events
    assert tracker.last_weights.active.all()  # 2 (2/(1+e^-2.4) - 1) = 1.66 N >= 0.5 N
    assert not tracker.last_weights.W_q.any()
    assert np.all(cmd >= scene.q_lower) and np.all(cmd <= scene.q_upper)
    # measured 0.5 N below the 1.66 N reference: the fingertips advance into the object
    dp = np.einsum("iaq,q->ia", kin.J_tip[:, :3], cmd - q)
    assert np.all(np.einsum("ia,ia->i", dp, normals) < 0)


def test_no_plan_holds_the_current_pose(tracker, scene):
    q = scene.x_init()[scene.nq_u :]
    cmd = tracker.step(0, q, None)
    np.testing.assert_array_equal(cmd, q)
    cmd2 = tracker.step(S // 30, q + 0.1, None)  # the pose held is the one at the hold start
    np.testing.assert_array_equal(cmd2, q)
    assert tracker.events["no_plan"] == 2 and tracker.last_event == "no_plan"


def test_stale_plan_holds(tracker, scene):
    q, normals, kin = _plan(tracker, scene, 0)
    first = tracker.step(S // 30, q, _tactile(normals, kin, S // 30))
    now = int(1.5 * S)  # the plan started 1.5 s ago > plan_max_age
    held = tracker.step(now, q + 0.05, _tactile(normals, kin, now))
    np.testing.assert_array_equal(held, first)
    assert tracker.events["plan_stale"] == 1
    # a fresh plan ends the hold
    _plan(tracker, scene, now)
    tracker.step(now + S // 30, q, _tactile(normals, kin, now + S // 30))
    assert tracker.last_event == ""


@pytest.mark.parametrize("kind", ["missing", "stale", "nan"])
def test_bad_tactile_falls_back_to_joint_motion_alone(tracker, scene, kind):
    q, normals, kin = _plan(tracker, scene, 0, offset=0.1)
    now = S // 2
    tactile = {"missing": None,
               "stale": _tactile(normals, kin, now - S),
               "nan": _tactile(normals * np.nan, kin, now)}[kind]  # fmt: skip
    cmd = tracker.step(now, q, tactile)
    expected = "tactile_nonfinite" if kind == "nan" else "tactile_stale"
    assert tracker.events[expected] == 1 and tracker.last_event == expected
    W = tracker.last_weights
    assert W.W_q.any() and not W.W_p.any() and not W.W_f.any() and not W.K_e.any()
    # joint-space control moves toward the planned joints (0.1 rad above q)
    assert np.mean(cmd - q) > 0
    assert np.all(np.isfinite(cmd))


def test_nonfinite_joint_state_holds_the_last_command(tracker, scene):
    q, normals, kin = _plan(tracker, scene, 0)
    assert tracker.step(0, np.full(16, np.nan), None) is None  # nothing commanded yet
    cmd = tracker.step(S // 30, q, _tactile(normals, kin, S // 30))
    bad = q.copy()
    bad[3] = np.inf
    held = tracker.step(2 * S // 30, bad, _tactile(normals, kin, 2 * S // 30))
    np.testing.assert_array_equal(held, cmd)
    assert tracker.events["joint_state_nonfinite"] == 2
    assert tracker.step(3 * S // 30, q[:5], None) is not None  # wrong size counts the same
    assert tracker.events["joint_state_nonfinite"] == 3


def test_control_weight_damps_the_force_step(scene):
    # the same force error (0.5 N measured against a 1.66 N reference): a larger eq. (6)
    # control weight Q_u (the scene's tracker.Qu) moves the fingers less in one tick
    steps = []
    for Qu in (0.02, 0.1):
        tracker = Tracker.from_scene(scene.with_params(tracker={**scene.params["tracker"],
                                                                "Qu": Qu}))
        assert tracker.cfg.mpc.Q_u == Qu
        q, normals, kin = _plan(tracker, scene, 0)
        steps.append(np.abs(tracker.step(S // 30, q, _tactile(normals, kin, S // 30)) - q).max())
    assert 0 < steps[1] < steps[0]


def test_config_from_scene_params(scene):
    from inhand.controllers.mpc import MpcParams
    from inhand.controllers.tracker import TrackerConfig

    cfg = TrackerConfig.from_scene_params(scene.params, plan_max_age=0.5)
    t = scene.params["tracker"]
    assert cfg.mpc.K_P == t["K_P"] and cfg.mpc.k_e == t["K_e"] == cfg.mpc.k_t
    assert cfg.mpc.Q_f == t["Qf"] and cfg.mpc.Q_p_ori == t["Qp_orientation"]
    assert cfg.mpc.n_knots == round(t["T"] / t["dt"]) == 10
    assert cfg.force_soft_cap == min(t.get("force_soft_L", 2.0), t.get("force_ref_cap", np.inf))
    assert cfg.plan_max_age == 0.5
    cfg = TrackerConfig.from_scene_params({"tracker": {"K_e": 500.0, "K_t": 50.0}})
    assert (cfg.mpc.k_e, cfg.mpc.k_t) == (500.0, 50.0)
    with pytest.raises(UserError):
        Tracker.from_scene(scene, mode="force")
    with pytest.raises(UserError, match=r"unknown K_x; valid: K_P, .*force_ref_cap, lead$"):
        TrackerConfig.from_scene_params({"tracker": {"K_x": 1.0}})
    assert TrackerConfig.from_scene_params({"tracker": {"lead": 0.1}}).lead == 0.1
    cfg = TrackerConfig.from_scene_params({"tracker": {"Qu": 0.1, "du_max": 0.5, "Qq": 20.0}})
    assert (cfg.mpc.Q_u, cfg.mpc.du_max) == (0.1, 0.5)   # eq. (6) control weight, rate limit
    assert cfg.mpc.Q_q == 20.0                           # JSC's joint weight
    assert cfg.mpc.Q_q_normal is None                    # unset: W_q = Q_q I (Table III)
    cfg = TrackerConfig.from_scene_params({"tracker": {"Qq_normal": 0.0}})
    assert cfg.mpc.Q_q_normal == 0.0                     # JSC's weight along normal motion
    for bad in (-1.0, float("nan")):
        with pytest.raises(UserError, match="Qq_normal must be >= 0"):
            Tracker.from_scene(scene.with_params(tracker={"Qq_normal": bad}))
    assert TrackerConfig.from_scene_params({}).mpc.Q_u == MpcParams().Q_u
    for bad in (-0.1, float("nan"), "abc", None, True):
        with pytest.raises(UserError, match=r"lead|numbers expected"):
            TrackerConfig.from_scene_params({"tracker": {"lead": bad}})
    with pytest.raises(UserError, match="within a plan"):   # 1 s: knots taken for seconds
        Tracker.from_scene(scene, lead=1.0)
    with pytest.raises(UserError, match="a mapping"):
        TrackerConfig.from_scene_params({"tracker": 5})


def test_held_joints_leave_the_force_model_and_pressing_builds_force():
    """The card's height is held by the table (scene object.held_joints): the tracker's object
    motion basis has x, y and yaw only, so a fingertip pressing down on the card builds normal
    force in the coupled stiffness (eq. 5); with the height free the card would give way."""
    import dataclasses

    from inhand.controllers import force_motion
    from inhand.controllers.tracker import HandKinematics

    card = load_scene("leap_rotate_card")
    free = dataclasses.replace(card, held_joints=())
    x0 = card.x_init()
    q, xu = x0[card.nq_u:], x0[:card.nq_u]
    held_kin = HandKinematics(card).update(q, xu)
    free_kin = HandKinematics(free).update(q, xu)
    assert held_kin.motion_basis.shape == (6, 3) and free_kin.motion_basis.shape == (6, 4)
    np.testing.assert_allclose(held_kin.motion_basis[2], 0.0)      # no vertical translation
    assert np.abs(free_kin.motion_basis[2]).max() == pytest.approx(1.0)
    points = held_kin.p_tip - [0.0, 0.0, 0.012]                    # the fingertips' bottoms
    G = force_motion.grasp_matrix(points, held_kin.center)
    Kbar = np.eye(9) * 2000.0                                      # 3 contacts x 3
    down = np.zeros(9)
    down[2::3] = -1.0                                              # every fingertip pushes down
    for kin, builds in ((held_kin, True), (free_kin, False)):
        K = force_motion.coupled_stiffness(Kbar, G, kin.motion_basis)
        pressed = (K @ down)[2::3]
        assert (np.abs(pressed) > 100.0).all() if builds else np.abs(pressed).max() < 1e-6


def test_a_wrist_is_modelled_with_its_own_servo_gains():
    """The tracker's eq. (5) PD: the fingers' K_P, K_D from the tracker settings, the wrist's
    from the scene's servos (N/m and N s/m for its slides)."""
    wrist = load_scene("leap_open_door_wrist")
    tr = Tracker.from_scene(wrist)
    K_P, K_D = np.asarray(tr.cfg.mpc.K_P), np.asarray(tr.cfg.mpc.K_D)
    np.testing.assert_allclose(K_P[:4], [j["kp"] for j in wrist.wrist])
    np.testing.assert_allclose(K_D[:4], [j["kv"] for j in wrist.wrist])
    np.testing.assert_allclose(K_P[4:], 4.0)
    np.testing.assert_allclose(K_D[4:], 1.0)
    door = load_scene("leap_open_door")
    assert Tracker.from_scene(door).cfg.mpc.K_P == 4.0
    per_joint = door.with_params(tracker={**door.params["tracker"], "K_P": [5.0] * 16})
    assert Tracker.from_scene(per_joint).cfg.mpc.K_P == (5.0,) * 16
    for bad in ([5.0] * 3, [5.0, "x"], [5.0] * 15 + [0.0]):
        wrong = door.with_params(tracker={**door.params["tracker"], "K_P": bad})
        with pytest.raises(UserError, match="K_P"):
            Tracker.from_scene(wrong)

