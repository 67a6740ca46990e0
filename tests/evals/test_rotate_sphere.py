"""``inhand eval rotate-sphere``: targets, options, launch files, and the pipeline end to end."""

from __future__ import annotations

import argparse
import json
import subprocess

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.spatial.transform import Rotation

from inhand.commands.cli import main
from inhand.evals import rotate_sphere as rs
from inhand.evals.trials import parse_disturbance, pulse_recoveries
from inhand.runtime import launchfile
from inhand.tasks.targets import random_targets

START = np.array([0.0, 0.0, 0.0, 1.0])


def test_random_targets_within_angle_and_seeded() -> None:
    start = Rotation.from_rotvec([0.3, -0.2, 0.1]).as_quat()
    a = random_targets(2000, 5, start, 90.0, "haar")
    angles = (Rotation.from_quat(start).inv() * Rotation.from_quat(a)).magnitude()
    assert angles.max() <= np.pi / 2 + 1e-9
    np.testing.assert_array_equal(a, random_targets(2000, 5, start, 90.0, "haar"))
    assert not np.allclose(a[:10], random_targets(10, 6, start, 90.0, "haar"))
    # Haar measure on SO(3): angle density proportional to 1 - cos(angle)
    num, _ = quad(lambda x: x * (1 - np.cos(x)), 0, np.pi / 2)
    den, _ = quad(lambda x: 1 - np.cos(x), 0, np.pi / 2)
    assert angles.mean() == pytest.approx(num / den, abs=0.03)
    u = random_targets(2000, 5, START, 60.0, "uniform")
    ua = Rotation.from_quat(u).magnitude()
    assert ua.max() <= np.deg2rad(60) + 1e-9
    assert ua.mean() == pytest.approx(np.deg2rad(30), abs=0.03)


def test_noisy_orientation_has_sigma() -> None:
    rng = np.random.default_rng(0)
    q = Rotation.from_rotvec([0.2, 0.1, 0.0]).as_quat()
    angles = [(Rotation.from_quat(q).inv() * Rotation.from_quat(rs.noisy(q, 0.05, rng)))
              .magnitude() for _ in range(3000)]
    # |N(0, s^2)|: mean s sqrt(2/pi)
    assert np.mean(angles) == pytest.approx(0.05 * np.sqrt(2 / np.pi), rel=0.05)
    np.testing.assert_array_equal(rs.noisy(q, 0.0, rng), q)


def test_recovery_after_each_pulse() -> None:
    t = np.linspace(0, 20, 2001)
    err = np.where((t > 4) & (t < 6.5), 0.5, 0.01) + np.where(t > 11.5, 0.4, 0.0)
    pulses = [{"t": 11.0, "duration": 1.0, "torque": [0, 0.1, 0]},     # never comes back
              {"t": 4.0, "duration": 0.5, "torque": [0.1, 0, 0]}]      # out of order
    first, second = pulse_recoveries(t, err, pulses, 0.1)
    assert first["t_end"] == 4.5 and first["peak_error"] == pytest.approx(0.5)
    assert first["recovery_time"] == pytest.approx(6.5 - 4.5, abs=0.011)
    assert second["t_end"] == 12.0 and second["recovery_time"] is None
    assert second["peak_error"] == pytest.approx(0.41)
    assert pulse_recoveries(t, err, [], 0.1) == []


@pytest.mark.parametrize("argv", [
    ["--trials", "0"], ["--duration", "-1"], ["--disturbance", "1,2,3"],
    ["--sim-radius", "0.5"], ["--noise-sigma", "-0.1"], ["--cem-rollouts", "1"],
    ["--noise-sigma", "0,x"], ["--set", "planner.x=1"], ["--clock", "wall"],
    ["--method", "ours", "--set", "nosuch.x=1"], ["--method", "planning", "--sim-radius", "0.05"],
    ["--sim-radius", "0"], ["--sim-radius", "-0.05"], ["--sim-mass-scale", "0"],
    ["--sim-mass-scale", "-1"], ["--sim-friction", "0"], ["--sim-friction", "-0.5"],
    ["--sim-radius", ""], ["--sim-friction", "0.5,"], ["--noise-sigma", ""],
    ["--latency", "-0.1"], ["--latency", "soon"], ["--latency", "nan"],
    ["--method", "planning", "--sim-friction", "0.5"], ["--joint-noise", "-0.01"],
    ["--sensor-latency", "-0.1"], ["--method", "planning", "--sensor-latency", "0.05"],
])
def test_bad_options_exit_2(argv: list[str], capsys: pytest.CaptureFixture, tmp_path) -> None:
    out = tmp_path / "out"
    assert main(["eval", "rotate-sphere", "--method", "cem", "--out", str(out), *argv]) == 2
    assert not out.exists()
    err = capsys.readouterr().err
    assert err.startswith("inhand: error: ") and len(err.strip().splitlines()) == 1


def _sweep_args(method: str, noise_sigma: str = "0", **sweeps: str) -> argparse.Namespace:
    return argparse.Namespace(method=method, noise_sigma=noise_sigma,
                              **{option: sweeps.get(option) for option in rs.SWEEPS})


def test_sweep_groups(tmp_path) -> None:
    groups = rs._groups(_sweep_args("cem", "0,0.05", sim_radius="0.05,0.06"), tmp_path, 1.0)
    assert [(g.noise_sigma, g.sim_variant) for g in groups] == [
        (0.0, {"object_radius": 0.05}), (0.0, {"object_radius": 0.06}),
        (0.05, {"object_radius": 0.05}), (0.05, {"object_radius": 0.06})]
    assert len({g.out for g in groups}) == 4 and all(g.out.parent == tmp_path for g in groups)
    assert groups[3].label == "cem sigma=0.05 radius=0.06"
    (single,) = rs._groups(_sweep_args("ours"), tmp_path, 1.0)
    assert single.label == "ours" and single.out == tmp_path and single.sim_variant == {}
    # the mass scale multiplies the MJCF's mass; friction is the contacts' mu
    mass = rs._groups(_sweep_args("ours", sim_mass_scale="0.5,2", sim_friction="1.5"),
                      tmp_path, 0.8)
    assert [g.sim_variant for g in mass] == [{"object_mass": 0.4, "object_friction": 1.5},
                                             {"object_mass": 1.6, "object_friction": 1.5}]
    assert mass[0].label == "ours mass_scale=0.5 friction=1.5"


def test_nominal_mass_is_the_mjcf_objects() -> None:
    from inhand.models import load_scene

    assert rs.nominal_mass(load_scene("rotate_sphere")) == pytest.approx(1.0)


def test_trials_are_the_shipped_launch_files_with_overrides(tmp_path) -> None:
    target = Rotation.from_rotvec([0.1, -0.2, 0.3]).as_quat()
    spec = rs.TrialSpec(3, "ours", target.tolist(), 5.0, 7, str(tmp_path), noise_sigma=0.02,
                        sim_variant={"object_radius": 0.055},
                        disturbances=[parse_disturbance("1,0.2,0,0,0.05")],
                        overrides=["tracker.mode=jsc"])
    launch = rs.trial_launch(spec, tmp_path / "x.mcap")
    assert launch.source.endswith("sim_rotate_sphere.yaml") and launch.name == \
        "rotate_sphere_ours_003"
    assert launch.clock == "lockstep" and launch.duration == 5.0
    assert launch.startup_timeout == 300          # the shipped file's, for a first compile
    assert [n.name for n in launch.nodes] == ["task", "sim", "planner", "tracker", "recorder"]
    task = launch.node("task").params
    assert task["target"] == target.tolist() and task["report"] == ""   # floats exactly
    sim = launch.node("sim").params
    assert sim["seed"] == 7 and sim["kd"] == 1.0
    assert sim["variant"] == {"object_radius": 0.055}
    assert sim["object_pose"]["orientation_noise"] == 0.02
    assert sim["wrenches"] == [{"t": 1.0, "duration": 0.2, "torque": [0.0, 0.0, 0.05]}]
    assert launch.node("recorder").params["path"] == str(tmp_path / "x.mcap")
    assert launch.node("tracker").params["mode"] == "jsc"     # the user's --set comes last
    budget = {n: launch.node(n).budget for n in ("planner", "tracker")}
    assert {n: launch.node(n).latency for n in budget} == budget   # the default: budget
    assert launch.node("sim").latency == 0.0 and launch.node("planner").delayed == (
        "joint_command", "plan", "tracker/reference")
    again = launchfile.load_text(launch.text)                 # the trial's launch.yaml
    assert again.nodes == launch.nodes
    sensors = rs.TrialSpec(0, "ours", target.tolist(), 5.0, 7, str(tmp_path), joint_noise=0.01,
                           sensor_latency=0.05)
    sim = rs.trial_launch(sensors, tmp_path / "x.mcap").node("sim").params
    assert sim["joint_state"] == {"noise": 0.01, "latency": 0.05}
    assert sim["object_pose"] == {"latency": 0.05} and sim["tactile"] == {"latency": 0.05}
    plain = rs.TrialSpec(0, "ours", target.tolist(), 5.0, 7, str(tmp_path))
    keys = [o.split("=")[0] for o in rs.trial_overrides(plain, tmp_path / "x.mcap")]
    assert keys == ["name", "clock", "duration", "task.target", "task.report", "sim.seed",
                    "recorder.path", "nodes.planner.latency", "nodes.tracker.latency"]
    plain.latency = 0.0                         # --latency zero: nothing in flight
    assert not any(n.delayed for n in rs.trial_launch(plain, tmp_path / "x.mcap").nodes)
    spec.method, spec.overrides = "openloop", ["openloop.command=state"]
    launch = rs.trial_launch(spec, tmp_path / "x.mcap")
    assert launch.source.endswith("sim_rotate_sphere_openloop.yaml")
    assert [n.name for n in launch.nodes] == ["task", "sim", "planner", "openloop", "recorder"]
    openloop = launch.node("openloop")
    assert openloop.latency == openloop.budget
    assert openloop.target == "inhand.controllers.openloop_node:OpenLoopNode"
    assert openloop.period == pytest.approx(0.1) and openloop.params["command"] == "state"
    assert launch.node("task").params["nodes"] == ["sim", "planner", "openloop"]


@pytest.mark.slow
def test_eval_cem_end_to_end(tmp_path, inhand_cmd) -> None:
    out = tmp_path / "cem"
    proc = subprocess.run([*inhand_cmd, "eval", "rotate-sphere", "--method", "cem", "--trials",
                           "2", "--duration", "3", "--cem-rollouts", "16", "--jobs", "2",
                           "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "Success rate" in proc.stdout and "cem" in proc.stdout
    (res,) = json.loads((out / "results.json").read_text())["groups"]
    assert res["row"]["trials"] == 2 and res["failed_trials"] == 0
    assert len(res["trials"]) == 2 and all(len(t["curve_t"]) == 31 for t in res["trials"])
    start_err = [t["curve_error"][0] for t in res["trials"]]
    assert all(t["min_error"] <= e for t, e in zip(res["trials"], start_err, strict=True))
    assert res["row"]["high_rate"] == pytest.approx(10.0, rel=0.05)
    table = (out / "table.md").read_text().splitlines()
    assert len(table) == 3 and table[2].startswith("| cem | ")
    assert (out / "error_vs_time.png").stat().st_size > 1000


@pytest.mark.slow
def test_eval_ours_lockstep_and_wall_agree(tmp_path, inhand_cmd) -> None:
    """One short trial through the supervisor (mujoco + planner + tracker + recorder) under
    both clocks: the same outcome (lockstep reaches the target; under the wall clock, on a
    shared machine, the planner's deadlines cut its iterations: the sphere turns most of the
    way), the nominal rates under lockstep."""
    trials = {}
    for clock in ("lockstep", "wall"):
        out = tmp_path / clock
        proc = subprocess.run([*inhand_cmd, "eval", "rotate-sphere", "--method", "ours",
                               "--trials", "1", "--duration", "8", "--jobs", "1", "--clock",
                               clock, "--out", str(out)], capture_output=True, text=True,
                              timeout=300)
        assert proc.returncode == 0, proc.stderr
        (res,) = json.loads((out / "results.json").read_text())["groups"]
        trials[clock] = res["trials"][0]
        assert "error" not in trials[clock], trials[clock].get("error")
        assert (out / "trial_000" / "run.mcap").stat().st_size > 0
    lock = trials["lockstep"]
    assert lock["high_rate"] == pytest.approx(10.0, rel=0.05)
    assert lock["low_rate"] == pytest.approx(30.0, rel=0.05)
    assert lock["nodes"]["planner"]["overruns"] == 0
    wall = trials["wall"]
    assert lock["success"], lock
    assert wall["min_error"] < 0.5 * wall["curve_error"][0], wall


def test_box_plot_per_group(tmp_path) -> None:
    summaries = [{"label": f"ours radius={r}", "trials": [
        {"min_error": 0.01 * k, "final_error": 0.02 * k} for k in range(1, 6)] + [{"error": "x"}]}
        for r in (0.05, 0.06)]
    rs.plot_boxes(summaries, tmp_path / "boxes.png")
    assert (tmp_path / "boxes.png").stat().st_size > 1000
