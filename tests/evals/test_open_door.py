"""``inhand eval open-door``: pushes, the kappa study on the planner alone and in closed loop,
one closed-loop trial with pushes through the supervisor, bad options."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from inhand.commands.cli import main
from inhand.core.errors import UserError
from inhand.evals import hinge
from inhand.evals import open_door as od


@pytest.mark.parametrize("argv", [
    ["--trials", "0"], ["--duration", "0"], ["--push", "1,2"], ["--push=-1,0.3,0.1"],
    ["--push", "1,0,0.1"], ["--push", "1,0.3,inf"], ["--kappa", "0"], ["--kappa", "100,x"],
    ["--kappa", ""], ["--start-spread", "1"], ["--latency", "-2"],
    ["--handle", "sphere", "--push", "3,0.3,0.1"], ["--handle", "sphere", "--kappa=-100"],
    ["--method", "planning", "--handle", "sphere", "--kappa", "10,0"],
    ["--line-search", "armijo"], ["--line-search", "inhand,crocoddyl"],
    ["--method", "planning", "--push", "1,0.3,0.1"], ["--method", "planning", "--set", "a.b=1"],
    ["--set", "nosuch.x=1"], ["--set", "task.open_deg=-5"], ["--set", "task.open_deg=x"],
    ["--set", "sim.door.pull_to_deg=20"], ["--duration", "0.2"],
    ["--duration", "10", "--push", "12,0.3,0.1"], ["--tilt", "50"], ["--tilt", "30,"],
    ["--fingers", "index+pinky"], ["--fingers", "thumb+thumb"],
    ["--method", "planning", "--handle", "sphere", "--tilt", "30"],
    ["--method", "planning", "--handle", "sphere", "--wrist"],
])
def test_bad_options_exit_2(argv: list[str], capsys: pytest.CaptureFixture, tmp_path) -> None:
    out = tmp_path / "out"
    assert main(["eval", "open-door", "--out", str(out), *argv]) == 2
    assert not out.exists()
    err = capsys.readouterr().err
    assert err.startswith("inhand: error: ") and len(err.strip().splitlines()) == 1


def test_a_group_scene_that_does_not_load_creates_nothing(monkeypatch, capsys,
                                                         tmp_path) -> None:
    """Every group's scene is checked before the first is written: a bad second group leaves
    no folder of the first behind."""
    real = hinge.variant_text

    def variant_text(task, label, tilt, fingers):
        if tilt == 30.0:
            raise UserError("scene does not load")
        return real(task, label, tilt, fingers)

    monkeypatch.setattr(hinge, "variant_text", variant_text)
    out = tmp_path / "out"
    assert main(["eval", "open-door", "--tilt=-30,30", "--out", str(out)]) == 2
    assert not out.exists()
    assert "scene does not load" in capsys.readouterr().err


def test_pushes_default_and_none() -> None:
    default = od.pushes([], "ours", 30.0)
    assert [p["t"] for p in default] == [3.0, 15.0] and default[0]["torque"][:2] == [0.0, 0.0]
    assert [p["t"] for p in od.pushes([], "ours", 10.0)] == [3.0]   # the run ends before 15 s
    assert od.pushes(["none"], "ours", 30.0) == [] and od.pushes([], "planning", 30.0) == []
    assert od.pushes(["2,0.5,-0.1"], "ours", 30.0) == [{"t": 2.0, "duration": 0.5,
                                                        "torque": [0.0, 0.0, -0.1]}]


def test_pushes_turn_onto_the_hinge_axis_and_groups_are_labelled() -> None:
    axis = np.array([0.0, -0.5, np.sqrt(3) / 2])
    (p,) = od.about_hinge([{"t": 3.0, "duration": 0.3, "torque": [0.0, 0.0, -0.1]}], axis)
    np.testing.assert_allclose(p["torque"], -0.1 * axis)
    assert p["t"] == 3.0 and p["duration"] == 0.3
    assert od.group_label(None, None, None) == "default"
    assert od.group_label(100.0, -30.0, ("index", "thumb")) == "kappa=100 tilt=-30 index+thumb"


def test_a_push_is_scored_by_how_far_it_moved_the_handle_its_way() -> None:
    t = np.linspace(0.0, 10.0, 101)
    turning = np.minimum(t * 0.5, np.pi)              # arrives at 2 pi s
    pushed = turning.copy()
    pushed[(t > 5.01) & (t < 6)] -= 0.5               # a push at 5 s knocks it 0.5 rad back
    push = {"t": 5.0, "duration": 0.2, "torque": [0, 0, -0.1]}
    spec = hinge.TrialSpec(0, "open_door", "ours", 0.0, 10.0, 0, "unused", wrenches=[push])
    s = od.score(spec, {"t": t, "angle": pushed, "door": None})
    assert s["success"] and s["final_within"]
    (p,) = s["pushes"]
    assert p["deviation"] == pytest.approx(0.5 - 0.05, abs=1e-9)    # 2.5 -> 2.55 - 0.5
    assert p["recovery_time"] == pytest.approx(0.9)     # below 8 deg again at 6.1 s
    # without the push the handle only moved forward: no deviation against the turn
    (p,) = od.score(spec, {"t": t, "angle": turning, "door": None})["pushes"]
    assert p["deviation"] == 0.0
    assert "door_opened" not in s


def test_with_the_door_a_trial_succeeds_when_it_opened_past_30_deg(tmp_path) -> None:
    """The handle arrives at 2 pi s; the door, released then, opens to 40 deg, or only to 20:
    the trial's figures, the table's door columns and the plot's door panel."""
    t = np.linspace(0.0, 10.0, 101)
    angle = np.minimum(t * 0.5, np.pi)
    spec = hinge.TrialSpec(0, "open_door", "ours", 0.0, 10.0, 0, "unused")
    latched = t < 2 * np.pi
    results = []
    for top in (40.0, 20.0):
        door = {"t": t, "angle": np.deg2rad(np.clip((t - 7.0) * 20.0, 0.0, top)),
                "latched": latched}
        s = od.score(spec, {"t": t, "angle": angle, "door": door})
        assert s["handle_success"] and s["latch_released_at"] == pytest.approx(6.3)
        results.append({**s, "curve_t": t.tolist(), "curve_angle": angle.tolist(),
                        "curve_door": door["angle"].tolist(), "start_angle": 0.0,
                        "solve_ms_per_iteration": 1.0})
    opened, closed = results
    assert opened["success"] and opened["door_open_time"] == pytest.approx(8.5)
    assert opened["door_final"] == pytest.approx(np.deg2rad(40.0))
    assert not closed["success"] and not closed["door_opened"]
    row = od.group_row(results)
    assert row["successes"] == 1 and row["door_opened"] == 1 and row["doors"] == 2
    assert row["door_max_mean"] == pytest.approx(np.deg2rad(30.0))
    table = od.markdown_table({"default": row})
    assert "| mean error after success |" in table and row["mean_error_after_mean"] > 0
    assert "door past 30 deg" in table and "| 1/2 | 30.0 / 30.0 (min 20.0) deg | 8.50 s |" \
        in table
    path = tmp_path / "angles.png"
    hinge.plot_angles({"default": results}, path, "t", relative=False, target=np.pi,
                      door_open=np.deg2rad(od.OPEN_DEG))
    assert path.stat().st_size > 1000
    # judged past 45 deg (task.open_deg), the door that reached 40 did not open
    s = od.score(spec, {"t": t, "angle": angle, "door": {**door, "angle": np.deg2rad(
        np.clip((t - 7.0) * 20.0, 0.0, 40.0))}}, door_open=np.deg2rad(45.0))
    assert s["handle_success"] and not s["door_opened"] and not s["success"]
    assert "door past 45 deg" in od.markdown_table({"default": row}, 45.0)


def test_the_open_angle_is_the_launch_files_after_the_overrides(tmp_path) -> None:
    """The eval judges by the task node's open_deg as --set leaves it; the planner alone by
    the default; a pull that stops short of it is refused."""
    def spec(method: str, *sets: str) -> hinge.TrialSpec:
        return hinge.TrialSpec(0, "open_door", method, 0.0, 10.0, 0, str(tmp_path),
                               overrides=list(sets))

    assert od.open_angle(spec("ours")) == od.OPEN_DEG
    assert od.open_angle(spec("ours", "task.open_deg=45")) == 45.0
    assert od.open_angle(spec("planning")) == od.OPEN_DEG
    with pytest.raises(UserError, match="pull_to_deg"):
        od.open_angle(spec("ours", "task.open_deg=50", "sim.door.pull_to_deg=40"))
    with pytest.raises(UserError, match="pull_to_deg"):     # the driver's default, 60 deg
        od.open_angle(spec("ours", "task.open_deg=70", "sim.door={latch_deg: 8}"))
    assert not any(tmp_path.iterdir())      # nothing written


def test_kappa_study_on_the_planner_alone(tmp_path, inhand_cmd) -> None:
    """Fig. 11 on 3 s runs of the sphere handle: every kappa turns it; the table and plots."""
    out = tmp_path / "kappa"
    proc = subprocess.run([*inhand_cmd, "eval", "open-door", "--method", "planning",
                           "--handle", "sphere", "--kappa", "10,100", "--trials", "1",
                           "--duration", "3", "--jobs", "2", "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    res = json.loads((out / "results.json").read_text())
    trials = {g["label"]: g["trials"][0] for g in res["groups"]}
    assert set(trials) == {"kappa=10", "kappa=100"}
    assert all(t["rotation"] > 0.5 and t["kappa"] in (10, 100) for t in trials.values())
    assert trials["kappa=10"]["rotation"] != trials["kappa=100"]["rotation"]   # kappa applied
    assert (out / "kappa_study.png").stat().st_size > 1000
    table = (out / "table.md").read_text()
    assert "| kappa=100 | 1/1 |" in table and "DDP cost" in table and "action norm" in table
    for t in trials.values():     # Fig. 11's other two panels, and the solver's step lengths
        assert t["cost_mean"] > 0 and t["action_norm_mean"] > 0
        assert len(t["curve_cost"]) == len(t["curve_action_norm"]) == len(t["curve_t"])
        assert 0 < t["step_length_mean"] <= 1


def test_the_study_table_gives_means_and_sds_per_kappa() -> None:
    def trial(rotation: float, cost: float) -> dict:
        return {"rotation": rotation, "speed": rotation / 20, "cost_mean": cost,
                "action_norm_mean": 0.1, "solve_ms_per_iteration": 5.0}

    table = od.study_table({"kappa=10": [trial(1.0, 10.0), trial(3.0, 30.0)],
                            "kappa=500": [trial(2.0, 5.0), {"error": "lost"}],
                            "kappa=1000": [{"error": "lost"}]})
    rows = table.splitlines()
    assert rows[2].startswith("| kappa=10 | 2/2 | 114.6 +- 57.3 deg |")   # 2 +- 1 rad
    assert "| 20.0 +- 10.0 | 0.1000 +- 0.0000 rad | - |" in rows[2]    # no step lengths
    assert rows[3].startswith("| kappa=500 | 1/2 | 114.6 +- 0.0 deg |")
    assert rows[4] == "| kappa=1000 | 0/1 |" + " - |" * 6


@pytest.mark.slow
def test_the_sphere_turns_in_closed_loop(tmp_path, inhand_cmd) -> None:
    """Fig. 11's sphere in MuJoCo with the tracker in the loop (lockstep, budget latency): the
    hand turns it, scored on the simulation's angle, with the DDP cost and action norm read
    from the logged plans."""
    out = tmp_path / "sphere"
    proc = subprocess.run([*inhand_cmd, "eval", "open-door", "--handle", "sphere", "--kappa",
                           "100", "--trials", "1", "--duration", "3", "--out", str(out)],
                          capture_output=True, text=True, timeout=400)
    assert proc.returncode == 0, proc.stderr
    (group,) = json.loads((out / "results.json").read_text())["groups"]
    (trial,) = group["trials"]
    assert "error" not in trial, trial.get("error")
    assert trial["kappa"] == 100 and trial["rotation"] > np.deg2rad(20)
    assert trial["cost_mean"] > 0 and trial["action_norm_mean"] > 0
    assert "step_length_mean" not in trial and "curve_door" not in trial
    assert group["pushes"] == []
    assert "| kappa=100 | 1/1 |" in (out / "table.md").read_text()


@pytest.mark.slow
def test_one_closed_loop_trial_reaches_the_latch_despite_a_push(tmp_path, inhand_cmd) -> None:
    """MuJoCo + planner + tracker + recorder under lockstep with budget latency: a push against
    the turn at 3 s, and the handle still reaches 180 deg, and the door is pulled open past
    30 deg (the task's CI run)."""
    out = tmp_path / "ours"
    proc = subprocess.run([*inhand_cmd, "eval", "open-door", "--trials", "1", "--duration",
                           "16", "--push", "3,0.3,-0.15", "--out", str(out)],
                          capture_output=True, text=True, timeout=400)
    assert proc.returncode == 0, proc.stderr
    (group,) = json.loads((out / "results.json").read_text())["groups"]
    (trial,) = group["trials"]
    assert "error" not in trial, trial.get("error")
    assert trial["handle_success"] and trial["final_within"], trial
    assert trial["latch_released_at"] is not None      # at the latch: the door was released
    assert trial["door_opened"] and trial["success"]   # and the grasp pulled it open
    assert len(trial["curve_door"]) == len(trial["curve_t"])
    assert trial["pushes"][0]["deviation"] > np.deg2rad(10)      # the push did push
    assert (out / "angle_vs_time.png").stat().st_size > 1000
    # planned and measured normal forces per finger (Fig. 3c-e): the grasp pressed the handle
    assert trial["force_fingers"] == ["index", "middle", "ring", "thumb"]
    measured = np.array(trial["curve_force_measured"])
    assert measured.shape == (len(trial["curve_force_t"]), 4)
    assert np.array(trial["curve_force_ref"]).shape == measured.shape
    assert measured.max() > 0.5
    assert (out / "forces.png").stat().st_size > 1000


@pytest.mark.slow
def test_the_door_turned_30_deg_opens_with_three_fingers(tmp_path, inhand_cmd) -> None:
    """Fig. 16's extension, CI-sized: the door turned -30 deg about the hand's x, the middle
    finger straightened; the handle reaches the latch and the door opens."""
    out = tmp_path / "tilt"
    proc = subprocess.run([*inhand_cmd, "eval", "open-door", "--trials", "1", "--duration",
                           "14", "--push", "none", "--tilt=-30", "--fingers",
                           "index+ring+thumb", "--out", str(out)],
                          capture_output=True, text=True, timeout=400)
    assert proc.returncode == 0, proc.stderr
    (group,) = json.loads((out / "results.json").read_text())["groups"]
    assert group["label"] == "tilt=-30 index+ring+thumb"
    (trial,) = group["trials"]
    assert "error" not in trial, trial.get("error")
    assert trial["handle_success"] and trial["door_opened"] and trial["success"], trial
    assert (out / "tilt=-30_index+ring+thumb" / "scene.yaml").is_file()
    assert group["pushes"] == []
    assert trial["force_fingers"] == ["index", "ring", "thumb"]       # the group's own fingers
    assert np.array(trial["curve_force_measured"]).shape[1] == 3
