"""The table tasks' evaluations (``inhand eval rotate-card``, ``slide-board``): pushes, starts,
push effects, the planner alone, bad options."""

from __future__ import annotations

import json

import numpy as np
import pytest

from inhand.commands.cli import main
from inhand.evals import hinge
from inhand.evals import planar as rc
from inhand.evals.rotate_card import EXPERIMENT

CARD = EXPERIMENT.pushes


@pytest.mark.parametrize("argv", [
    ["--trials", "0"], ["--duration", "0.2"], ["--place-spread", "-0.001"],
    ["--place-spread", "0.5"], ["--hand-spread", "nan"], ["--max-drift", "0"],
    ["--start-spread", "0.5"], ["--latency", "fast"], ["--tracker", "pid"],
    ["--tracker", "hfmc,"], ["--push", "1,0.3,0,0"], ["--push", "1,0,0,0,0.01"],
    ["--push", "100,0.3,0,0,0.01"], ["--method", "planning", "--tracker", "jsc"],
    ["--method", "planning", "--push", "1,0.3,0,0,0.01"], ["--set", "nosuch.x=1"],
])
def test_bad_options_exit_2(argv: list[str], capsys: pytest.CaptureFixture, tmp_path) -> None:
    out = tmp_path / "out"
    assert main(["eval", "rotate-card", "--out", str(out), *argv]) == 2
    assert not out.exists()
    err = capsys.readouterr().err
    assert err.startswith("inhand: error: ") and len(err.strip().splitlines()) == 1


def test_pushes_and_starts() -> None:
    """Default pushes: against the turn and sideways, those after the trial dropped; starts
    seeded, offsets of the stated sizes, the card at rest on the table."""
    both = rc.pushes([], "ours", 90.0, CARD)
    assert [p["t"] for p in both] == [10.0, 30.0]
    assert both[0]["torque"][2] < 0 and both[1]["force"][1] > 0
    assert [p["t"] for p in rc.pushes([], "ours", 20.0, CARD)] == [10.0]
    assert rc.pushes(["none"], "ours", 90.0) == [] == rc.pushes([], "planning", 90.0)
    a = rc.object_starts(200, 3, 0.003, 0.05)
    np.testing.assert_array_equal(a, rc.object_starts(200, 3, 0.003, 0.05))
    assert not np.allclose(a, rc.object_starts(200, 4, 0.003, 0.05))
    assert 0.002 < a[:, :2].std() < 0.004 and np.abs(a[:, 2]).max() <= 0.05
    np.testing.assert_array_equal(a[:, 3], 0.0)
    spec = hinge.TrialSpec(0, "rotate_card", "ours", float(a[0, 2]), 5.0, 0, "unused",
                           start_object=a[0].tolist())
    np.testing.assert_array_equal(hinge.start_state(spec)[:4], a[0])


def test_push_effects_measure_deviation_displacement_and_recovery() -> None:
    """A push that turns the card back 10 deg and shifts it 5 mm, then the loop brings the yaw
    error back to its value at the push within 2 s."""
    t = np.arange(0.0, 6.0, 0.1)
    yaw = np.full_like(t, np.pi / 2)
    yaw[(t >= 1.0) & (t < 3.0)] -= np.deg2rad(10.0)
    x = np.where(t >= 1.0, 0.005, 0.0)
    q = np.column_stack([x, np.zeros_like(t), yaw, np.zeros_like(t)])
    push = {"t": 1.0, "duration": 0.3, "force": [0, 0, 0], "torque": [0, 0, -0.02]}
    (e,) = rc.push_effects(t, q, np.array([0.0, 0.0, np.pi]), [push], 0.01)
    assert e["deviation"] == pytest.approx(np.deg2rad(10.0))
    assert e["displacement"] == pytest.approx(0.005)
    assert e["recovery_time"] == pytest.approx(3.0 - 1.3, abs=1e-9)
    (never,) = rc.push_effects(t, q, np.array([0.0, 0.0, np.pi]), [push], 0.001)
    assert never["recovery_time"] is None        # the centre never comes back within 1 mm


def test_the_planner_alone_turns_the_card(tmp_path) -> None:
    """Two short planner-alone trials: the card turns toward the target, its centre stays,
    the table and the plots are written."""
    out = tmp_path / "ev"
    assert main(["eval", "rotate-card", "--method", "planning", "--trials", "2", "--duration",
                 "3", "--out", str(out)]) == 0
    doc = json.loads((out / "results.json").read_text())
    (group,) = doc["groups"]
    assert group["label"] == "planner alone" and group["row"]["failed"] == 0
    for trial in group["trials"]:
        assert trial["min_error"] < np.pi - 0.1          # turned by more than 5.7 deg
        assert trial["max_drift"] < 0.01
    for name in ("table.md", "rotation_vs_time.png", "translation_vs_time.png"):
        assert (out / name).stat().st_size > 0


def test_the_planner_alone_slides_the_board(tmp_path) -> None:
    """One short planner-alone trial of the board: it moves toward its target along y while
    its yaw stays small; the table says what success means for the board."""
    out = tmp_path / "ev"
    assert main(["eval", "slide-board", "--method", "planning", "--trials", "1", "--duration",
                 "3", "--out", str(out)]) == 0
    (group,) = json.loads((out / "results.json").read_text())["groups"]
    (trial,) = group["trials"]
    assert trial["min_drift"] < 0.27 - 0.03                # moved 3 cm or more toward it
    assert trial["min_error"] < np.deg2rad(5.0)
    assert "board within 1 cm" in (out / "table.md").read_text()
