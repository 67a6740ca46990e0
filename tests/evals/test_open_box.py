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
    ["--method", "planning", "--lid-mass", "0.1"], ["--set", "nosuch.x=1"], ["--box", "E"],
    ["--box", "A,,B"], ["--box", "a"],
])
def test_bad_options_exit_2(argv: list[str], capsys: pytest.CaptureFixture, tmp_path) -> None:
    out = tmp_path / "out"
    assert main(["eval", "open-box", "--out", str(out), *argv]) == 2
    assert not out.exists()
    err = capsys.readouterr().err
    assert err.startswith("inhand: error: ") and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("box", ["A", "B"])
def test_no_hand_start_sinks_into_the_box(box: str) -> None:
    """Plain draws of S.D. 0.02 rad put fingertips millimetres into the box's front wall (and
    box B's rib); the starts are redrawn until none is deeper than START_PENETRATION."""
    import mujoco

    scene = load_scene(ob.BOXES[box])
    m = scene.sim_mj_model()
    d = mujoco.MjData(m)
    tips = {m.geom(g).id for g in scene.fingertip_geoms}

    def depth(q: np.ndarray) -> float:
        d.qpos[:] = scene.x_to_sim(m, np.r_[scene.x_init()[:scene.nq_u], q], d.qpos)
        mujoco.mj_forward(m, d)
        return max([-c.dist for c in d.contact[:d.ncon] if {c.geom1, c.geom2} & tips],
                   default=0.0)

    rng = np.random.default_rng(1000)
    q0 = scene.x_init()[scene.nq_u:]
    plain = [np.clip(q0 + np.r_[rng.normal(0, 0.02, 12), np.zeros(4)], scene.q_lower,
                     scene.q_upper) for _ in range(20)]
    assert max(depth(q) for q in plain) > 2e-3
    starts = hinge.hand_starts(20, 1000, 0.02, ob.BOXES[box])
    assert max(depth(q) for q in starts) <= hinge.START_PENETRATION
    assert len({tuple(q) for q in starts}) == 20


def test_a_trial_starts_where_its_spec_says() -> None:
    hand = hinge.hand_starts(1, 4, 0.02, "leap_open_box")[0].tolist()
    spec = hinge.TrialSpec(0, "open_box", "ours", 0.0, 5.0, 0, "unused", start_hand=hand)
    x = hinge.start_state(spec)
    assert x[0] == 0.0 and x[1:].tolist() == hand


def test_the_four_boxes_differ_as_described() -> None:
    """B: a rib under the free edge that the planner's object geometry leaves out; C: the
    simulated lid's friction 0.5 (it wins the contact), the planner's mu 1; D: a deeper,
    heavier lid; each its own target angle; the hand starts as box A's."""
    import mujoco

    scenes = {b: load_scene(name) for b, name in ob.BOXES.items()}
    models = {b: s.mj_model() for b, s in scenes.items()}
    assert all(s.object_geoms == ("lid",) for s in scenes.values())
    assert mujoco.mj_name2id(models["B"], mujoco.mjtObj.mjOBJ_GEOM, "lid_rib") >= 0
    assert mujoco.mj_name2id(models["A"], mujoco.mjtObj.mjOBJ_GEOM, "lid_rib") < 0
    lid_c = models["C"].geom("lid")
    assert lid_c.friction[0] == 0.5 and lid_c.priority[0] > 0 and scenes["C"].planning.mu == 1.0
    mass = {b: m.body("lid").mass[0] for b, m in models.items()}
    assert mass == pytest.approx({"A": 0.05, "B": 0.08, "C": 0.05, "D": 0.15})
    assert models["D"].body("lid").pos[0] - models["A"].body("lid").pos[0] == pytest.approx(0.06)
    targets = {b: np.rad2deg(s.task.target) for b, s in scenes.items()}
    assert targets == pytest.approx({"A": 30.0, "B": 35.0, "C": 25.0, "D": 25.0}, abs=0.01)
    assert all(np.array_equal(s.x_init(), scenes["A"].x_init()) for s in scenes.values())


def test_a_trial_is_scored_against_its_box_target() -> None:
    t = np.linspace(0.0, 10.0, 101)
    angle = np.deg2rad(np.minimum(t * 5.0, 31.0))          # the lid to 31 deg
    scores = {b: ob.score(hinge.TrialSpec(0, "open_box", "ours", 0.0, 10.0, 0, "unused",
                                          scene=ob.BOXES[b]), {"t": t, "angle": angle,
                                                               "door": None})
              for b in "ABC"}
    assert scores["A"]["min_error"] < np.deg2rad(0.05) and scores["A"]["success"]
    assert scores["B"]["min_error"] == pytest.approx(np.deg2rad(4.0), abs=1e-3)
    assert scores["C"]["final_error"] == pytest.approx(np.deg2rad(6.0), abs=1e-3)


def test_the_planner_alone_lifts_the_lid(tmp_path) -> None:
    """``--method planning``: two trials of 6 s from two hand starts; the table and JSON;
    box D beside box A, each its group and target."""
    out = tmp_path / "eval"
    assert main(["eval", "open-box", "--method", "planning", "--trials", "2", "--duration",
                 "6", "--seed", "3", "--box", "A,D", "--out", str(out)]) == 0
    doc = json.loads((out / "results.json").read_text())
    group, deep = doc["groups"]
    assert deep["label"] == "box D" and max(deep["trials"][0]["curve_angle"]) > np.deg2rad(5.0)
    assert group["label"] == "box A" and group["row"]["trials"] == 2
    for trial in group["trials"]:
        assert "error" not in trial
        assert max(trial["curve_angle"]) > np.deg2rad(5.0)      # the lid goes up
    assert trial["curve_angle"] != group["trials"][0]["curve_angle"]   # two starts
    assert "| box A | " in (out / "table.md").read_text()
    assert (out / "angle_vs_time.png").stat().st_size > 0
