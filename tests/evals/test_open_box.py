"""``inhand eval open-box``: the trials' hand starts, the planner alone on two trials, bad
options."""

from __future__ import annotations

import json

import numpy as np
import pytest

from inhand.commands.cli import main
from inhand.evals import hinge
from inhand.evals import open_box as ob
from inhand.models import load_scene


@pytest.mark.parametrize("argv", [
    ["--trials", "0"], ["--duration", "0.2"], ["--hand-spread", "-0.01"],
    ["--hand-spread", "nan"], ["--hand-spread", "0.5"], ["--lid-mass", "0"],
    ["--lid-mass", "0.1,x"], ["--start-spread", "0.1"], ["--latency", "fast"],
    ["--method", "planning", "--lid-mass", "0.1"], ["--set", "nosuch.x=1"],
])
def test_bad_options_exit_2(argv: list[str], capsys: pytest.CaptureFixture, tmp_path) -> None:
    out = tmp_path / "out"
    assert main(["eval", "open-box", "--out", str(out), *argv]) == 2
    assert not out.exists()
    err = capsys.readouterr().err
    assert err.startswith("inhand: error: ") and len(err.strip().splitlines()) == 1


def test_hand_starts_vary_the_three_fingers_by_seed() -> None:
    scene = load_scene("leap_open_box")
    q0 = scene.x_init()[scene.nq_u:]
    a, b = ob.hand_starts(5, 1, 0.02), ob.hand_starts(5, 1, 0.02)
    np.testing.assert_array_equal(a, b)                        # seeded
    assert not np.allclose(a, ob.hand_starts(5, 2, 0.02))      # another seed, other starts
    np.testing.assert_array_equal(a[:, 12:], np.tile(q0[12:], (5, 1)))    # the thumb stays
    offsets = a[:, :12] - q0[:12]
    assert 0.005 < offsets.std() < 0.04 and np.all(a >= scene.q_lower) and \
        np.all(a <= scene.q_upper)
    np.testing.assert_array_equal(ob.hand_starts(3, 1, 0.0), np.tile(q0, (3, 1)))


def test_a_trial_starts_where_its_spec_says() -> None:
    hand = ob.hand_starts(1, 4, 0.02)[0].tolist()
    spec = hinge.TrialSpec(0, "open_box", "ours", 0.0, 5.0, 0, "unused", start_hand=hand)
    x = hinge.start_state(spec)
    assert x[0] == 0.0 and x[1:].tolist() == hand


def test_the_planner_alone_lifts_the_lid(tmp_path) -> None:
    """``--method planning``: two trials of 6 s from two hand starts; the table and JSON."""
    out = tmp_path / "eval"
    assert main(["eval", "open-box", "--method", "planning", "--trials", "2", "--duration",
                 "6", "--seed", "3", "--out", str(out)]) == 0
    doc = json.loads((out / "results.json").read_text())
    (group,) = doc["groups"]
    assert group["label"] == "box A" and group["row"]["trials"] == 2
    for trial in group["trials"]:
        assert "error" not in trial
        assert max(trial["curve_angle"]) > np.deg2rad(5.0)      # the lid goes up
    assert trial["curve_angle"] != group["trials"][0]["curve_angle"]   # two starts
    assert "| box A | " in (out / "table.md").read_text()
    assert (out / "angle_vs_time.png").stat().st_size > 0
