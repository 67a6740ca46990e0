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
