"""The grasp experiment (App. G.10) with the Allegro hand in MuJoCo, kept small for CI."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from inhand.controllers import force_motion as fm
from inhand.controllers.mpc import MpcParams, force_basis, table3_weights
from inhand.controllers.tracker import contact_jacobians
from inhand.evals import grasp as ge

PARAMS = replace(MpcParams(), k_e=ge.SIM_K_E, k_t=ge.SIM_K_E)


@pytest.fixture(scope="module")
def grasp(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("grasp")
    for obj in ge.make_objects(8, seed=0):
        g = ge.prepare(obj, Path(tmp), 0.2, 1.0, 0.1, PARAMS)
        if not isinstance(g, str):
            return g
    pytest.fail("no generated object gave a four-finger grasp")


def test_desired_forces_eq23_balance_and_regulate():
    # two antipodal pairs on a sphere: eq. (23) gives equal, balanced forces near m
    normals = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0]])
    G = fm.grasp_matrix(0.05 * normals, np.zeros(3))
    f = ge.desired_forces(G, normals, m=1.0, lam=0.1)
    np.testing.assert_allclose(f, 1.0, atol=1e-9)
    # an unbalanced set (all normals on one side): the balance term pulls the forces down
    one_side = np.array([[1.0, 0, 0], [0.8, 0.6, 0], [0.8, -0.6, 0], [0.6, 0, 0.8]])
    f = ge.desired_forces(fm.grasp_matrix(0.05 * one_side, np.zeros(3)), one_side, 1.0, 0.1)
    assert np.all(f < 0.5)


def test_allegro_grasp_stiffness_matches_the_coupled_model(grasp):
    """Push each finger of a grasp into the object (1 mm along -n, through the Jacobian
    pseudo-inverse), measure the steady normal-force changes of all fingers in MuJoCo and hold
    them against eq. (4): the first-principles sign fits, the '+' sign does not."""
    sim, tr = grasp.sim, grasp.tracker

    def settle(q_d: np.ndarray) -> np.ndarray:
        sim.sim.set_state(grasp.state)
        for _ in range(18):
            sim.tick(q_d)
        f, _, _ = sim.contacts()
        return np.einsum("ia,ia->i", f, grasp.normals)

    kin = tr.kin.update(grasp.q_c, sim.x_u())
    points = kin.p_tip - tr.kin.tip_radius[:, None] * grasp.normals
    J_c = contact_jacobians(kin, points)
    measured = np.zeros((4, 4))
    for i in range(4):
        dq = np.linalg.pinv(J_c[i]) @ (-grasp.normals[i] * 1e-3)
        measured[:, i] = (settle(grasp.q_d + dq) - settle(grasp.q_d - dq)) / 2e-3
    W = table3_weights(grasp.normals, np.ones(4), 16, PARAMS)
    Kbar = fm.stacked_stiffness(J_c, np.full(16, PARAMS.K_P), W.K_e)
    G = fm.grasp_matrix(points, sim.x_u()[:3])
    G_r = fm.reduce_grasp_matrix(G, Kbar)
    KGt = Kbar @ G_r.T
    coupling = KGt @ np.linalg.solve(G_r @ KGt, KGt.T)
    N = force_basis(grasp.normals)

    def rel(K: np.ndarray) -> float:
        return float(np.linalg.norm(N.T @ K @ N - measured) / np.linalg.norm(measured))

    K_ours = fm.coupled_stiffness(Kbar, G)
    ours, plus = rel(K_ours), rel(Kbar + coupling)
    assert ours < 0.25, (ours, measured)
    assert plus > 2 * ours, (plus, ours)
    # how pushing one finger changes the others' forces: the signs agree one by one
    off = ~np.eye(4, dtype=bool)
    np.testing.assert_array_equal(np.sign((N.T @ K_ours @ N)[off]), np.sign(measured[off]))


@pytest.mark.slow
def test_tracker_beats_fb_and_ff():
    """Fig. 14 on four grasps: the tracker's median error is below FB's at the default gains
    (its best among them included) and FF's; a too soft contact model (k_e = 500 N/m, the MPC
    over-pushes) loses to FB, so the comparison can tell a worse tracker."""
    names = ge.methods(list(ge.FB_GAINS))
    result = ge.evaluate(4, 0, 1.5, 1.0, 0.1, 0.2, names, PARAMS)
    assert len(result["objects"]) == 4
    med = {m: float(np.median(result["errors"][m])) for m in names}
    for m in names[1:]:
        assert med["ours"] < med[m], med
    assert med["ours"] <= 0.05, med
    soft = replace(PARAMS, k_e=500.0, k_t=500.0)
    detuned = ge.evaluate(4, 0, 1.5, 1.0, 0.1, 0.2, ["ours"], soft)
    assert np.median(detuned["errors"]["ours"]) > max(med[m] for m in names[1:-1]), med


def test_scoring_is_on_the_true_forces_and_the_noise_reaches_the_controllers(grasp):
    """FF ignores the readings: with force noise its true forces are the same; ours reads them
    (through its filter): its forces differ."""
    np.testing.assert_array_equal(ge.track(grasp, "FF", 0.3, noise=0.05, seed=1),
                                  ge.track(grasp, "FF", 0.3))  # fmt: skip
    noisy, clean = ge.track(grasp, "ours", 0.3, 0.05, 1), ge.track(grasp, "ours", 0.3)
    assert np.abs(noisy - clean).max() > 1e-3


def test_the_force_filter_makes_ours_robust_to_force_noise(tmp_path):
    """0.05 N force noise on three seed-0 grasps: ours on the force estimate (the default, the
    readings fused with the servo forces) has a clearly lower error than ours on the raw
    readings, and without noise the estimate costs little."""
    grasps = []
    for obj in ge.make_objects(12, seed=0):
        g = ge.prepare(obj, tmp_path, 0.2, 1.0, 0.1, replace(PARAMS, Q_u=ge.GRASP_Q_U))
        if not isinstance(g, str):
            grasps.append(g)
        if len(grasps) == 3:
            break

    def median(noise: float, force_filter) -> float:
        return float(np.median([ge.relative_error(ge.track(g, "ours", 1.5, noise, i + 1,
                                                           force_filter), g.f_des)
                                for i, g in enumerate(grasps)]))  # fmt: skip

    raw, filtered = median(0.05, None), median(0.05, ge.FORCE_FILTER_TAU)
    assert filtered < 0.7 * raw, (filtered, raw)  # 4.1 % against 7.1 %
    assert median(0.0, ge.FORCE_FILTER_TAU) < median(0.0, None) + 0.003  # 1.35 %, 1.30 %


def test_cli_entry_rejects_bad_input_and_runs(tmp_path, capsys):
    parser = argparse.ArgumentParser()
    ge.add_arguments(parser)
    with pytest.raises(ge.UserError):
        ge.run(parser.parse_args(["--fb-gains", "x"]))
    for bad in (["--grasps", "0"], ["--q-u", "nan"], ["--fb-gains", "20,-5"],
                ["--plot", str(tmp_path / "missing" / "fig.png")], ["--force-filter", "-1"],
                ["--fb-filter", "--force-filter", "0"], ["--filter-joint-tau", "-0.1"],
                ["--joint-noise", "-1"], ["--force-filter", "inf"]):  # fmt: skip
        with pytest.raises(ge.UserError):
            ge.run(parser.parse_args(bad))
    png = tmp_path / "fig.png"
    args = parser.parse_args(["--grasps", "1", "--duration", "0.3", "--plot", str(png),
                              "--fb-gains", "20", "--fb-filter", "--noise", "0.05"])  # fmt: skip
    assert ge.run(args) == 0
    out = capsys.readouterr().out
    assert "ours_median_rel_error" in out and "FB(20)_median_rel_error" in out
    assert "FB(20)+filter_median_rel_error" in out and "force_filter_tau_s" in out
    assert png.stat().st_size > 1000


@pytest.mark.parametrize(("mode", "final_tol"), [("jsc", 0.005), ("hfmc", 0.03)])
def test_tracker_follows_a_finger_motion_in_mujoco(tmp_path, mode, final_tol):
    """No contact (the object far away): the fingers follow a 0.3 rad ramp over 1 s, by joint
    errors (JSC) or by fingertip poses (HFMC, every contact below the force threshold)."""
    from inhand.controllers.tracker import Tracker
    from inhand.models import load_scene

    far = ge.GraspObject("sphere", (0.02,), (0.3, 0.0, 0.3), (1.0, 0.0, 0.0, 0.0), 0.1)
    mjcf = tmp_path / "free.xml"
    mjcf.write_text(ge.scene_mjcf(far, 0.2))
    yaml_path = tmp_path / "free.yaml"
    yaml_path.write_text(ge.scene_yaml(mjcf, far))
    scene = load_scene(str(yaml_path))
    sim = ge.GraspSim(scene)
    q0 = ge.Q_GRASP - 0.5 * ge.CLOSE
    target = q0 + 0.3 * ge.CLOSE
    sim.reset(q0)
    tr = Tracker.from_scene(scene, mode=mode)
    N = tr.mpc.N
    lag = []
    for k in range(60):
        t = k * ge.TICK
        ramp = np.clip(t + tr.cfg.mpc.dt * np.arange(1, N + 1), 0.0, 1.0)
        q_ref = q0 + ramp[:, None] * (target - q0)
        tr.x_u = sim.x_u()
        q_d = tr.control(
            sim.q, np.zeros((4, 3)), q_ref, np.zeros((N, 4)), np.tile([0.0, 0.0, 1.0], (4, 1)), mode
        )
        sim.tick(q_d)
        lag.append(np.abs(sim.q - (q0 + min(t + ge.TICK, 1.0) * (target - q0))).max())
    assert max(lag) < 0.05, lag
    assert np.abs(sim.q - target).max() < final_tol


def test_planned_force_without_contact_brings_the_finger_back(grasp):
    """Force at a distance: the index finger backed off the object (no contact) while its
    planned force stays; HFMC moves it back into contact and near the planned force (not
    exactly: the reference pose, from before, no longer fits the moved object, and the pose
    terms of W_p, orientation included, hold the fingertips back by a few percent)."""
    from dataclasses import replace as dc_replace

    sim = grasp.sim
    sim.sim.set_state(grasp.state)
    q_d = grasp.q_d - 0.15 * ge.CLOSE * (np.arange(16) < 4)
    for _ in range(15):
        sim.tick(q_d)
    f, n, _ = sim.contacts()
    assert np.einsum("ia,ia->i", f, n)[0] < 1e-6  # the index finger no longer touches
    away = dc_replace(grasp, state=sim.sim.get_state(), q_d=q_d)
    f_n = ge.track(away, "ours", 2.0)
    error = np.mean(np.abs(f_n[-15:] - grasp.f_des) / grasp.f_des, axis=0)
    assert np.all(error < 0.15), (error, grasp.f_des)
