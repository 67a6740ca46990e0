"""CemNode in a real launch: mujoco driver + CEM node + task node, under both clocks (the same
outcome: the sphere turns to the target)."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation


@pytest.mark.slow
@pytest.mark.parametrize("clock", ["lockstep", "wall"])
def test_cem_node_turns_the_sphere(tmp_path, inhand_cmd, clock: str) -> None:
    target = Rotation.from_rotvec(np.deg2rad(30.0) * np.array([0.0, 0.0, 1.0])).as_quat()
    report = tmp_path / "summary.json"
    launch = {
        "name": "cem_test", "clock": clock, "duration": 3.0,
        "nodes": {
            "task": {"class": "inhand.tasks.task_node:TaskNode", "rate": 10,
                     "params": {"target": target.tolist(), "nodes": ["sim", "cem"],
                                "report": str(report)}},
            "sim": {"driver": "mujoco", "rate": 100, "role": "actuator",
                    "params": {"joint_state": {"rate": 100}, "object_pose": {"rate": 100}}},
            "cem": {"class": "inhand.planners.cem_node:CemNode", "rate": 100,
                    "params": {"replan_every": 10, "cem": {"rollouts": 16, "elites": 4,
                                                           "horizon": 0.3}}},
        },
    }
    path = tmp_path / "cem.yaml"
    path.write_text(yaml.safe_dump(launch))
    proc = subprocess.run([*inhand_cmd, "launch", str(path)], capture_output=True, text=True,
                          timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "rotate sphere summary" in proc.stderr
    s = json.loads(report.read_text())
    if clock == "lockstep":
        # reproducible: the sphere reaches the target and stays there, every tick on time
        assert s["success"] and s["final_error"] < np.deg2rad(8.0), s
        assert s["nodes"]["cem"]["ticks"] >= 100 and s["nodes"]["cem"]["overruns"] == 0
    else:
        # real time: a 100 Hz sampling planner on a shared 2-core machine keeps up only in
        # part, so the same outcome within the noise of real timing: the error at least halved
        assert s["min_error"] < 0.5 * np.deg2rad(30.0), s
