"""``inhand eval rotate-valve``: the horizon study on the planner alone, one closed-loop trial
through the supervisor, the trial launch files, bad options."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from inhand.commands.cli import main


@pytest.mark.parametrize("argv", [
    ["--trials", "0"], ["--jobs", "0"], ["--duration", "-1"], ["--duration", "nan"],
    ["--horizon", "0"], ["--horizon", "10,x"], ["--horizon", ""], ["--start-spread", "2"],
    ["--start-spread", "-0.1"], ["--latency", "-1"], ["--latency", "soon"],
    ["--method", "planning", "--set", "planner.margin=0.01"],
    ["--method", "planning", "--clock", "wall"], ["--set", "nosuch.x=1"],
])
def test_bad_options_exit_2(argv: list[str], capsys: pytest.CaptureFixture, tmp_path) -> None:
    out = tmp_path / "out"
    assert main(["eval", "rotate-valve", "--out", str(out), *argv]) == 2
    assert not out.exists()
    err = capsys.readouterr().err
    assert err.startswith("inhand: error: ") and len(err.strip().splitlines()) == 1


def test_horizon_study_on_the_planner_alone(tmp_path, inhand_cmd) -> None:
    """Fig. 10's trend on 3 s runs: N = 2 hardly turns the valve, N = 10 does."""
    out = tmp_path / "study"
    proc = subprocess.run([*inhand_cmd, "eval", "rotate-valve", "--method", "planning",
                           "--trials", "2", "--duration", "3", "--horizon", "2,10", "--jobs",
                           "2", "--out", str(out)], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    res = json.loads((out / "results.json").read_text())
    rows = {g["horizon"]: g["row"] for g in res["groups"]}
    assert rows[2]["failed"] == rows[10]["failed"] == 0
    assert rows[10]["speed_mean"] > 0.3 and rows[2]["speed_mean"] < 0.5 * rows[10]["speed_mean"]
    # solve times are reported, not compared: a shared machine's load decides them (the
    # trend is the benchmark's, README)
    assert all(rows[n]["solve_ms_per_iteration"] > 0 for n in (2, 10))
    trial = res["groups"][1]["trials"][0]
    assert len(trial["curve_t"]) == 31 and trial["curve_angle"][0] == pytest.approx(
        trial["start_angle"], abs=1e-5)
    assert [g["trials"][0]["start_angle"] for g in res["groups"]] == [
        trial["start_angle"]] * 2                       # the same starts in every group
    assert (out / "horizon_study.png").stat().st_size > 1000
    assert (out / "angle_vs_time.png").stat().st_size > 1000
    assert "| 10 | 2/2 |" in (out / "table.md").read_text()


@pytest.mark.slow
def test_one_closed_loop_trial_turns_the_valve(tmp_path, inhand_cmd) -> None:
    """MuJoCo + planner + tracker + recorder under lockstep with budget latency, 5 s: the valve
    turns (the task's CI run); scored on the true angle."""
    out = tmp_path / "ours"
    proc = subprocess.run([*inhand_cmd, "eval", "rotate-valve", "--trials", "1", "--duration",
                           "5", "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    (group,) = json.loads((out / "results.json").read_text())["groups"]
    (trial,) = group["trials"]
    assert trial["horizon"] == 10
    assert "error" not in trial, trial.get("error")
    assert trial["rotation"] > 0.8, trial                # ~0.4 rad/s measured
    assert np.all(np.diff(trial["curve_angle"]) > -0.2)  # no large turn backwards
    assert trial["nodes"]["planner"]["overruns"] == 0
    assert (out / "N10" / "trial_000" / "run.mcap").stat().st_size > 0
