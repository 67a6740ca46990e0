"""Typed scene parameters: defaults, a scene file's values, bad values as one-line UserErrors."""

from __future__ import annotations

from pathlib import Path

import pytest

from inhand import models
from inhand.core.errors import UserError
from inhand.core.scene_params import BETA1, SUCCESS_DEG, PlanningParams, TaskParams


def test_defaults_of_an_empty_mapping() -> None:
    p = PlanningParams.from_params({})
    assert p == PlanningParams()
    assert (p.h, p.horizon, p.ddp_iterations, p.u_bound, p.beta1) == (0.1, 10, 2, 0.05, BETA1)
    assert (p.phi_active, p.kappa, p.K_a, p.mu, p.mass_scale) == (0.1, 100.0, 200.0, 1.0, 5.0)
    assert p.gravity is None and p.x_ref_a is None and p.self_collision_pairs == "auto"
    assert TaskParams.from_params({}) == TaskParams(SUCCESS_DEG, None)
    assert p.line_search == "inhand"
    assert PlanningParams.from_params({"line_search": "crocoddyl"}).line_search == "crocoddyl"
    # x_ref_a falls back to q_init
    assert PlanningParams.from_params({"q_init": [1, 2]}).x_ref_a == (1.0, 2.0)


def test_a_scene_files_values() -> None:
    sphere = models.load_scene("rotate_sphere")
    p = sphere.planning
    assert isinstance(p.horizon, int) and isinstance(p.h, float)
    assert (p.horizon, p.h, p.u_bound, p.ddp_iterations) == (10, 0.1, 0.05, 2)
    assert p.x_ref_a == tuple(sphere.params["x_ref_a"]) and p.gravity == (0.0, 0.0, -9.81)
    assert sphere.task.success_error_deg == 8.0 and sphere.task.step is None
    door = models.load_scene("leap_open_door")
    assert door.planning.u_bound == 0.08 and door.task.step == 0.0785
    # a variant's params and with_params go through the same parser
    var = models.load_scene("rotate_sphere", variant={"params": {"horizon": 6}})
    assert var.planning.horizon == 6
    tuned = sphere.with_params(h=0.05, task={"step": 0.1})
    assert tuned.planning.h == 0.05 and tuned.task.step == 0.1
    assert sphere.planning.h == 0.1 and sphere.with_params() is sphere
    assert PlanningParams.from_params({"K_a": [100, 200.5], "mu": 0.5}).K_a == (100.0, 200.5)


@pytest.mark.parametrize(("params", "message"), [
    ({"horizon": 0}, "params.horizon must be an integer >= 1, got 0"),
    ({"horizon": 2.5}, "params.horizon must be an integer >= 1, got 2.5"),
    ({"horizon": "10"}, "params.horizon must be an integer >= 1"),
    ({"ddp_iterations": True}, "params.ddp_iterations must be an integer >= 1"),
    ({"h": -0.1}, "params.h must be a number > 0, got -0.1"),
    ({"u_bound": float("nan")}, "params.u_bound must be a number or a list of numbers > 0"),
    ({"u_bound": [0.05, -0.01]}, "params.u_bound must be a number or a list of numbers > 0"),
    ({"beta1": -1}, "params.beta1 must be a number >= 0"),
    ({"K_a": [200, 0]}, "params.K_a must be a number or a list of numbers > 0"),
    ({"mu": []}, "params.mu must be a number or a list of numbers >= 0"),
    ({"gravity": [0, 0]}, "params.gravity must be a list of 3 numbers"),
    ({"x_ref_a": "zero"}, "params.x_ref_a must be a list of finite numbers"),
    ({"self_collision_pairs": [["a"]]}, "params.self_collision_pairs must be \"auto\" or a list"),
    ({"hold_deg": [5, 2]}, "params.hold_deg must be [enter, leave] with 0 < enter <= leave"),
    ({"hold_deg": [0, 2]}, "params.hold_deg must be [enter, leave]"),
    ({"hold_deg": 2}, "params.hold_deg must be a list of 2 numbers"),
    ({"hold_gap": 0}, "params.hold_gap must be a number > 0, got 0"),
    ({"line_search": "armijo"}, "params.line_search must be one of inhand, crocoddyl, got "),
    ({"line_search": ["inhand"]}, "params.line_search must be one of inhand, crocoddyl"),
    ({"hold_gap": -0.01}, "params.hold_gap must be a number > 0"),
    ({"hold_finger_reg": 0}, "params.hold_finger_reg must be a number > 0, got 0"),
    ({"hold_ddp_iterations": 0}, "params.hold_ddp_iterations must be an integer >= 1"),
    ({"hold_ddp_iterations": 2.5}, "params.hold_ddp_iterations must be an integer >= 1"),
    ({"compensate_penetration": 1}, "params.compensate_penetration must be true or false"),
])
def test_bad_planning_values_are_user_errors(params: dict, message: str) -> None:
    with pytest.raises(UserError, match=r"^here: ") as err:
        PlanningParams.from_params(params, "here")
    assert message in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize(("task", "message"), [
    ([1], "params.task must be a mapping"),
    ({"success_error_deg": 0}, "params.task.success_error_deg must be a number > 0, got 0"),
    ({"step": "fast"}, "params.task.step must be a number > 0, got 'fast'"),
])
def test_bad_task_values_are_user_errors(task, message: str) -> None:
    with pytest.raises(UserError, match=message):
        TaskParams.from_params({"task": task}, "here")


def test_a_bad_scene_file_fails_at_load(tmp_path: Path) -> None:
    text = (models.loader.SCENE_DIR / "rotate_sphere.yaml").read_text()
    mjcf = (models.loader.SCENE_DIR / "../mjcf/rotate_sphere.xml").resolve()
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("horizon: 10", "horizon: ten").replace(
        "../mjcf/rotate_sphere.xml", str(mjcf)))
    with pytest.raises(UserError, match=r"bad\.yaml: params\.horizon must be an integer >= 1"):
        models.load_scene(str(bad))
    with pytest.raises(UserError, match=r"params\.h must be a number > 0"):
        models.load_scene("rotate_sphere").with_params(h=0)
