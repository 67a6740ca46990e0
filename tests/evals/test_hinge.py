"""The hinged-object trials (inhand.evals.hinge): launch-file trials, planner-alone trials."""

from __future__ import annotations

import numpy as np
import pytest

from inhand.evals import hinge
from inhand.models import load_scene


def test_trials_are_the_shipped_launch_files_with_overrides(tmp_path) -> None:
    spec = hinge.TrialSpec(2, "rotate_valve", "ours", 0.25, 5.0, 7, str(tmp_path), "N6",
                           latency=0.0, scene_params={"horizon": 6},
                           wrenches=[{"t": 1.0, "duration": 0.2, "torque": [0, 0, 0.1]}],
                           overrides=["tracker.mode=jsc"])
    launch = hinge.trial_launch(spec, tmp_path / "x.mcap")
    assert launch.source.endswith("sim_rotate_valve.yaml")
    assert launch.name == "rotate_valve_N6_002" and launch.duration == 5.0
    nodes = {n.name: n for n in launch.nodes}
    assert nodes["sim"].params["x_init"][0] == 0.25 and nodes["sim"].params["seed"] == 7
    assert nodes["sim"].params["wrenches"][0]["torque"] == [0, 0, 0.1]
    assert nodes["planner"].params["scene_params"] == {"horizon": 6}
    assert nodes["tracker"].params["scene_params"]["horizon"] == 6    # it reads N-knot plans
    assert nodes["tracker"].params["scene_params"]["tracker"]["K_e"] == hinge.SIM_K_E
    assert nodes["tracker"].params["mode"] == "jsc"                   # the user's --set last
    assert nodes["planner"].latency == 0.0


def test_planner_alone_trial_and_its_record() -> None:
    spec = hinge.TrialSpec(0, "open_door", "planning", 0.1, 1.0, 0, "unused")
    r = hinge.run_trial(spec, lambda spec, rec: {"last": float(rec["angle"][-1]),
                                                 "door": rec["door"]})
    assert "error" not in r, r.get("error")
    assert r["door"] is None and "curve_door" not in r     # the planner alone has no door
    assert r["curve_angle"][0] == pytest.approx(0.1) and len(r["curve_t"]) == 11
    assert r["last"] > 0.1                         # toward the handle's 180 deg target
    assert 0 < r["solve_ms_per_iteration"] <= r["solve_ms_p95"]
    # the optimisation's figures (Fig. 11): every tick's cost and first control, each
    # iteration's step length
    scene = load_scene("leap_open_door")
    assert r["cost_mean"] > 0 and len(r["curve_cost"]) == len(r["curve_t"])
    bound = np.linalg.norm(np.full(scene.nq_a, scene.params["u_bound"]))
    assert 0 < r["action_norm_mean"] <= bound + 1e-9
    assert len(r["curve_action_norm"]) == len(r["curve_t"])
    assert 0 < r["step_length_mean"] <= 1 and 0 <= r["rejected"] < 1


def test_optimisation_figures_are_the_ticks_means_on_the_curve_grid() -> None:
    record = {"plan_t": np.array([0.0, 0.1, 0.2]), "cost": np.array([3.0, 1.0, 2.0]),
              "action_norm": np.array([0.1, 0.3, 0.2]), "step_length": np.array([1.0, 0.0, 0.5,
                                                                                 0.5])}
    f = hinge.optimisation_figures(record, np.array([0.0, 0.05, 0.2]))
    assert f["cost_mean"] == pytest.approx(2.0) and f["action_norm_mean"] == pytest.approx(0.2)
    assert f["curve_cost"] == pytest.approx([3.0, 2.0, 2.0])
    assert f["curve_action_norm"] == pytest.approx([0.1, 0.2, 0.2])
    assert f["step_length_mean"] == pytest.approx(0.5) and f["rejected"] == pytest.approx(0.25)
    del record["step_length"]          # a closed-loop record: the planner's steps are not logged
    assert "step_length_mean" not in hinge.optimisation_figures(record, np.array([0.0]))


def test_the_sphere_door_runs_its_own_launch_file_with_the_kappa(tmp_path) -> None:
    """Fig. 11 in closed loop: the sphere's scene in every node, the kappa in the planner's and
    the tracker's parameters, the continuous-rotation task node."""
    spec = hinge.TrialSpec(0, "open_door_sphere", "ours", 0.05, 3.0, 1, str(tmp_path),
                           "kappa=500", scene_params={"kappa": 500.0})
    launch = hinge.trial_launch(spec, tmp_path / "x.mcap")
    assert launch.source.endswith("sim_open_door_sphere.yaml")
    nodes = {n.name: n for n in launch.nodes}
    assert {nodes[n].params["scene"] for n in ("task", "sim", "planner", "tracker")} == {
        "leap_door_sphere"}
    assert nodes["planner"].params["scene_params"] == {"kappa": 500.0}
    assert nodes["tracker"].params["scene_params"]["kappa"] == 500.0
    assert nodes["task"].target.endswith("RotateValveTask")
    assert nodes["sim"].params["x_init"][0] == 0.05 and not nodes["sim"].params.get("door")


def test_a_failing_trial_is_reported_not_raised() -> None:
    spec = hinge.TrialSpec(3, "open_door", "planning", 0.0, 0.5, 0, "unused")

    def broken(spec, record):
        raise ValueError("no figures")

    r = hinge.run_trial(spec, broken)
    assert r["index"] == 3 and r["error"] == "ValueError: no figures"


def test_start_angles_are_seeded_within_the_spread_of_the_scene() -> None:
    a = hinge.start_angles("open_door", 50, 4, 0.3)
    centre = load_scene("leap_open_door").x_init()[0]
    assert np.all(np.abs(a - centre) <= 0.3) and a.std() > 0.05
    assert np.array_equal(a, hinge.start_angles("open_door", 50, 4, 0.3))


def test_a_run_without_figures_is_a_failed_trial() -> None:
    """Too short to plan: reported as failed, not raised (the pool would stop every trial)."""
    spec = hinge.TrialSpec(0, "rotate_valve", "planning", 0.0, 0.04, 0, "unused")
    r = hinge.run_trial(spec, lambda spec, record: {})
    assert "fewer than two angles" in r["error"]


def test_the_door_target_is_the_scenes() -> None:
    assert hinge.TASKS["open_door"].target() == load_scene("leap_open_door").task.target
    assert hinge.TASKS["rotate_valve"].target() is None


def test_a_variant_scene_turns_the_door_and_grasps_with_three_fingers(tmp_path) -> None:
    """--tilt 30 --fingers index+ring+thumb: the written scene extends the task's, turns the
    hinge axis 30 deg about the hand's x, keeps three fingertips, straightens the middle
    finger; every node of the trial runs it; pushes turn onto the tilted axis."""
    path = hinge.variant_scene("open_door", tmp_path / "g", 30.0, ("index", "ring", "thumb"))
    scene, base = load_scene(path), load_scene("leap_open_door")
    assert scene.fingertips == ("index", "ring", "thumb")
    assert scene.fingertip_geoms == ("if_tip", "rf_tip", "th_tip")
    x = scene.x_init()[scene.nq_u:]
    assert np.all(x[base.finger_joints("middle")] == 0.0)
    np.testing.assert_array_equal(x[base.finger_joints("ring")],
                                  base.x_init()[base.nq_u:][base.finger_joints("ring")])
    axis = hinge.hinge_axis(path)
    assert np.degrees(np.arccos(axis @ hinge.hinge_axis("leap_open_door"))) == pytest.approx(
        30.0, abs=1e-4)
    assert abs(axis[0]) < 1e-9                   # turned about x
    spec = hinge.TrialSpec(0, "open_door", "ours", 0.0, 5.0, 0, str(tmp_path), scene=path)
    nodes = {n.name: n for n in hinge.trial_launch(spec, tmp_path / "x.mcap").nodes}
    assert all(nodes[n].params["scene"] == path for n in ("task", "sim", "planner", "tracker"))
    assert np.all(hinge.start_state(spec)[scene.nq_u:][base.finger_joints("middle")] == 0.0)
    assert hinge.variant_scene("open_door", tmp_path / "none", None, None) is None
    assert not (tmp_path / "none").exists()


@pytest.mark.parametrize(("text", "parse"), [
    ("index+pinky", "finger_sets"), ("index+index", "finger_sets"), ("index,", "finger_sets"),
    ("60", "tilts"), ("x", "tilts"), ("30,nan", "tilts"),
])
def test_bad_tilts_and_finger_sets_are_one_line_errors(text: str, parse: str) -> None:
    from inhand.core.errors import UserError

    with pytest.raises(UserError) as info:
        hinge.finger_sets(text, "open_door") if parse == "finger_sets" else hinge.tilts(text)
    assert "\n" not in str(info.value)


def test_tilts_and_finger_sets_parse() -> None:
    assert hinge.tilts(None) == [None] and hinge.tilts("-30,30,30") == [-30.0, 30.0]
    assert hinge.finger_sets(None, "open_door") == [None]
    assert hinge.finger_sets("index+middle+thumb,thumb+ring+middle,middle+ring+thumb",
                             "open_door") == [("index", "middle", "thumb"),
                                              ("middle", "ring", "thumb")]   # hand order


def test_hand_starts_vary_the_three_fingers_by_seed() -> None:
    scene = load_scene("leap_open_box")
    q0 = scene.x_init()[scene.nq_u:]
    a, b = (hinge.hand_starts(5, 1, 0.02, "leap_open_box") for _ in range(2))
    np.testing.assert_array_equal(a, b)                                # seeded
    assert not np.allclose(a, hinge.hand_starts(5, 2, 0.02, "leap_open_box"))   # other starts
    np.testing.assert_array_equal(a[:, 12:], np.tile(q0[12:], (5, 1)))    # the thumb stays
    offsets = a[:, :12] - q0[:12]
    assert 0.005 < offsets.std() < 0.04 and np.all(a >= scene.q_lower) and \
        np.all(a <= scene.q_upper)
    np.testing.assert_array_equal(hinge.hand_starts(3, 1, 0.0, "leap_open_box"),
                                  np.tile(q0, (3, 1)))
