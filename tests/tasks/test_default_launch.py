"""The default run (launch/sim_rotate_sphere.yaml): it validates, and a short lockstep run closes
the loop and prints its summary."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import pytest
from foxglove_check import check_log

from inhand.models import load_scene
from inhand.runtime import launchfile

REPO = Path(__file__).resolve().parents[2]


def test_default_launch_is_the_rotate_sphere_run() -> None:
    spec = launchfile.load(launchfile.resolve(None))
    assert spec.name == "sim_rotate_sphere"
    assert [n.name for n in spec.nodes] == ["task", "sim", "planner", "tracker", "recorder"]
    assert spec.node("sim").role == "actuator"
    assert spec.node("planner").period == pytest.approx(0.1)
    assert spec.node("tracker").period == pytest.approx(1 / 30)


@pytest.mark.slow
def test_default_launch_runs_and_summarizes(tmp_path, inhand_cmd) -> None:
    proc = subprocess.run([*inhand_cmd, "launch", "--clock", "lockstep", "--duration", "1"],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "rotate sphere summary" in proc.stderr
    summary = json.loads((tmp_path / "runs" / "sim_rotate_sphere-summary.json").read_text())
    assert 0.8 <= summary["duration"] <= 1.0     # the last poses before its last tick
    assert 0.0 <= summary["min_error"] <= summary["final_error"]
    for node, rate in (("sim", 60.0), ("planner", 10.0), ("tracker", 30.0)):
        assert summary["nodes"][node]["rate"] == pytest.approx(rate, rel=0.05)
        assert summary["nodes"][node]["overruns"] == 0
    (path,) = (tmp_path / "runs").glob("sim_rotate_sphere-*.mcap")
    _check_scene(path)


def _check_scene(path) -> None:
    """The run's log shows the scene in Foxglove: a transform of every hand link per joint
    state, an entity per geom, forces as arrows, the plan's paths; every message validates
    (tests/foxglove_check.py: jsonschema and foxglove-sdk's classes, CDR by mcap-ros2)."""
    log = check_log(path)
    scene = load_scene("rotate_sphere")
    model = scene.sim_mj_model()
    hand = {model.body(b).name for b in range(1, model.nbody)} - {"sphere"}
    assert len(log["scene/tf"]) == len(log["joint_state"]) >= 50
    for msg in log["scene/tf"]:
        assert {t["child_frame_id"] for t in msg["transforms"]} == hand
    (geometry,) = log["scene/geometry"]
    visible = [g for g in range(model.ngeom) if model.geom_group[g] < 3]
    assert len(geometry["entities"]) == len(visible)
    assert len(log["scene/object_tf"]) == len(log["object_pose"])
    for topic in ("scene/forces/measured", "scene/forces/planned"):
        assert any(m["entities"][0]["arrows"] for m in log[topic]), topic
    assert len(log["scene/plan/paths"]) == len(log["plan"]) > 0
    assert all(len(m["entities"][0]["lines"]) == len(scene.fingertip_geoms)
               for m in log["scene/plan/paths"])
    assert log["scene/goal"] and log["joint_state/joints"]
    assert any(m["error_deg"] is not None for m in log["scene/orientation_error"])
    # the layout of docs/foxglove_layout.json shows what this log holds
    layout = json.loads((REPO / "docs" / "foxglove_layout.json").read_text())
    panels = layout["configById"]
    for topic in panels["3D!hand"]["topics"]:
        assert log[topic], topic
    paths = [p["value"] for panel in panels.values() for p in panel.get("paths", [])]
    assert len(paths) >= 10
    for path in paths:
        topic, field, index = re.fullmatch(r'"([^"]+)"\.(\w+)(?:\[(\d+)\])?', path).groups()
        value = log[topic][-1]
        value = value[field] if isinstance(value, dict) else getattr(value, field)
        if index is not None:
            assert int(index) < len(value), path
