"""The in-grasp object movement experiment (App. G.10, Fig. 15) with the LEAP Hand in MuJoCo."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from inhand.commands.cli import main
from inhand.core import so3
from inhand.evals import in_grasp as ig


@pytest.fixture(scope="module")
def held(tmp_path_factory) -> ig.InGrasp:
    return ig.prepare(Path(tmp_path_factory.mktemp("in_grasp")), 1.0, 0.1)


def _pose(position, rotvec) -> np.ndarray:
    return np.concatenate([position, so3.exp(np.asarray(rotvec, float))])


def test_rigid_points_move_with_the_object():
    rng = np.random.default_rng(0)
    points = rng.normal(scale=0.03, size=(3, 3))
    x_u0 = _pose([0.01, -0.02, -0.1], [0.1, -0.2, 0.3])
    x_u = _pose([0.03, 0.0, -0.08], [-0.4, 0.2, 0.1])
    moved = ig.rigid_points(points, x_u0, x_u)
    # the same coordinates in the object's frame before and after
    R0, R = so3.to_matrix(x_u0[3:]), so3.to_matrix(x_u[3:])
    np.testing.assert_allclose((moved - x_u[:3]) @ R, (points - x_u0[:3]) @ R0, atol=1e-12)
    np.testing.assert_allclose(ig.rigid_points(points, x_u0, x_u0), points, atol=1e-12)
    step = np.array([0.01, 0.02, -0.03])
    shifted = x_u0.copy()
    shifted[:3] += step
    np.testing.assert_allclose(ig.rigid_points(points, x_u0, shifted), points + step)
    # a batch of poses (T, 7) gives (T, nc, 3)
    assert ig.rigid_points(points, x_u0, np.stack([x_u0, x_u])).shape == (2, 3, 3)


def test_object_twist_is_the_displacement_of_eq3():
    a = _pose([0.0, 0.0, 0.0], [0.0, 0.0, 0.2])
    b = _pose([0.01, 0.0, -0.02], [0.0, 0.0, 0.25])
    twist = ig.object_twist(a, b)
    np.testing.assert_allclose(twist, [0.01, 0.0, -0.02, 0.0, 0.0, 0.05], atol=1e-12)


def _slip(
    kin, q_ref: np.ndarray, normals: np.ndarray, x_u0: np.ndarray, poses: np.ndarray
) -> np.ndarray:
    """Tangential slip (nc,) [m] summed along a path: how far each fingertip's material point
    at the contact (forward kinematics of its distal link) moves from the object's point there,
    per step, tangentially. normals (nc, 3) at x_u0 (7,); q_ref (T, nq) at poses (T, 7)."""
    R0 = so3.to_matrix(x_u0[3:])
    slip = np.zeros(kin.nc)
    for j in range(1, len(poses)):
        k = kin.update(q_ref[j - 1])
        n = normals @ R0 @ so3.to_matrix(poses[j - 1, 3:]).T
        contact = k.p_tip - kin.tip_radius[:, None] * n
        local = [kin.data.oMf[f].rotation.T @ (c - p)
                 for f, c, p in zip(kin.tip_frames, contact, k.p_tip, strict=True)]  # fmt: skip
        k = kin.update(q_ref[j])
        frames = zip(k.p_tip, kin.tip_frames, local, strict=True)
        material = np.array([p + kin.data.oMf[f].rotation @ v for p, f, v in frames])
        d = material - ig.rigid_points(contact, poses[j - 1], poses[j])
        slip += np.linalg.norm(d - n * np.einsum("ia,ia->i", n, d)[:, None], axis=1)
    return slip


def test_joint_references_carry_the_fingertips_with_the_object(held):
    """Along a 2 cm translation with a 0.1 rad turn, every fingertip keeps its distance to the
    object along the normal and its contact sticks (no slip: the fingertip rolls). Moving
    the fingertip centres rigidly instead (plain IK per pose) makes the fingertips slide."""
    kin, lo, hi = held.kin, held.scene.q_lower, held.scene.q_upper
    s = np.linspace(0.0, 1.0, 61)[:, None]
    end = _pose(held.x_u[:3] + np.array([0.012, -0.01, 0.012]), [0.0, 0.0, 0.1])
    poses = np.concatenate([held.x_u[:3] + s * (end[:3] - held.x_u[:3]),
                            so3.slerp(held.x_u[3:], end[3:], s[:, 0])], axis=1)  # fmt: skip
    q_ref, residual = ig.joint_references(kin, held.q_c, held.normals, held.x_u, poses, lo, hi)
    assert q_ref.shape == (61, 16) and residual < 2e-4
    np.testing.assert_array_equal(q_ref[0], held.q_c)
    np.testing.assert_allclose(q_ref[:, 4:8], np.tile(held.q_c[4:8], (61, 1)))  # middle stays
    centres = ig.rigid_points(kin.update(held.q_c).p_tip, held.x_u, poses)
    normals = np.einsum("tab,ib->tia", so3.to_matrix(poses[:, 3:]),
                        held.normals @ so3.to_matrix(held.x_u[3:]))  # fmt: skip
    p_tip = np.array([kin.update(q).p_tip for q in q_ref])
    gap = np.einsum("tia,tia->ti", normals, centres - p_tip)
    assert np.abs(gap).max() < 2e-4, gap
    travel = np.linalg.norm(end[:3] - held.x_u[:3])
    sticking = _slip(kin, q_ref, held.normals, held.x_u, poses)
    assert np.all(sticking < 0.02 * travel), sticking
    q_rigid = [held.q_c]
    for c in centres[1:]:
        q_rigid.append(ig.ik(kin, q_rigid[-1], c, lo, hi)[0])
    sliding = _slip(kin, np.array(q_rigid), held.normals, held.x_u, poses)
    assert sliding.max() > 5 * sticking.max(), (sliding, sticking)


def test_cube_vertices_and_legs():
    m0 = np.array([0.0, 0.1, -0.2])
    v = ig.cube_vertices(m0, 0.03)
    assert v.shape == (8, 3)
    np.testing.assert_allclose(np.abs(v - m0), 0.015)
    np.testing.assert_allclose(v.mean(axis=0), m0, atol=1e-15)
    legs = ig.legs(m0, v[:2])
    np.testing.assert_allclose(legs[:, 0], [m0, v[0], m0, v[1]])
    np.testing.assert_allclose(legs[:, 1], [v[0], m0, v[1], m0])
    ref = ig.marker_reference(legs, 10)
    assert ref.shape == (41, 3)
    np.testing.assert_allclose(ref[[0, 10, 20, 30, 40]], [m0, v[0], m0, v[1], m0], atol=1e-15)
    np.testing.assert_allclose(ref[8], v[0], atol=1e-15)  # moved within MOVE_FRACTION


def test_smoke_ours_tracks_force_baseline_only_motion(tmp_path, capsys):
    """Two waypoints, 1 s legs, through the command line: both methods hold the cylinder and
    bring the marker within 5 mm of every waypoint (the vertices are 26 mm away); ours keeps
    the normal forces within a few percent of eq. (23), far closer than the motion-only
    baseline (which only follows the joints)."""
    out = tmp_path / "run"
    code = main(["eval", "in-grasp", "--waypoints", "2", "--duration-per-leg", "1",
                 "--out", str(out), "--json"])  # fmt: skip
    assert code == 0
    flat = json.loads(capsys.readouterr().out)
    results = json.loads((out / "results.json").read_text())
    assert (out / "in_grasp.png").stat().st_size > 10_000
    for method in ig.METHODS:
        fig = results["methods"][method]["figures"]
        assert fig["held"] and fig["legs_done"] == 4, fig
        arrivals = [w["arrival_error_m"] for w in results["methods"][method]["waypoints"]]
        assert len(arrivals) == 4 and max(arrivals) < 0.005, (method, arrivals)
        assert flat[f"{method}_force_error_mean_pct"] == fig["force_error_mean_pct"]
    ours, base = flat["ours_force_error_mean_pct"], flat["baseline_force_error_mean_pct"]
    assert ours < 5.0 and ours < 0.3 * base, (ours, base)
    assert flat["ours_force_abs_error_max_N"] < flat["baseline_force_abs_error_max_N"]
    series = results["methods"]["ours"]["series"]
    assert np.shape(series["normal_force_N"]) == (120, 3) and len(series["t_s"]) == 120


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--cube", "0"], "--cube"),
        (["--cube", "-0.01"], "--cube"),
        (["--duration-per-leg", "0"], "--duration-per-leg"),
        (["--duration-per-leg", "-2"], "--duration-per-leg"),
        (["--noise", "-0.1"], "--noise"),
        (["--force", "nan"], "finite"),
        (["--waypoints", "9"], "--waypoints"),
    ],
)
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, argv, words):
    out = tmp_path / "never"
    assert main(["eval", "in-grasp", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("inhand: error:") and words in err and err.count("\n") == 1, err
    assert not out.exists()  # nothing started


@pytest.mark.slow
def test_full_experiment_ours_beats_the_baseline_on_force(tmp_path, capsys):
    """The default run (8 vertices, 2 s legs): both hold; ours' mean normal-force error is
    below a fifth of the baseline's, and the baseline is the more precise one on position
    (Fig. 15: ours trades some position accuracy for force tracking)."""
    assert main(["eval", "in-grasp", "--out", str(tmp_path / "run"), "--json"]) == 0
    flat = json.loads(capsys.readouterr().out)
    assert flat["ours_held"] and flat["baseline_held"]
    assert flat["ours_legs_done"] == flat["baseline_legs_done"] == 16
    assert flat["ours_force_error_mean_pct"] < 0.2 * flat["baseline_force_error_mean_pct"]
    assert flat["baseline_arrival_error_mean_mm"] < flat["ours_arrival_error_mean_mm"] < 5.0


def test_dls_step_stops_a_joint_at_its_limit_and_solves_with_the_others():
    J = np.array([[1.0, 1.0, 0.0]])
    lo, hi = np.full(3, -1.0), np.array([0.2, 1.0, 1.0])
    q = ig._dls_step(J, np.array([1.0]), np.zeros(3), np.zeros(3), lo, hi)
    np.testing.assert_allclose(q, [0.2, 0.8, 0.0], atol=1e-5)  # plain DLS: [0.5, 0.5] clipped
