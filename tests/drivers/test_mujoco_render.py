"""Snapshots of a simulation where an OpenGL backend works (else a skip with the reason)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = """
import json, sys
import numpy as np
from inhand.drivers.mujoco_render import open_snapshotter
from inhand.drivers.mujoco_sim import MujocoSim
from inhand.models import load_scene
sim = MujocoSim(load_scene("rotate_sphere"))
snap, reason = open_snapshotter(sim, sys.argv[1], every=0.1, width=160, height=120)
out = {"reason": reason, "frames": []}
if snap is not None:
    for k in range(3):
        sim.advance_to(0.1 * k)
        path = snap.maybe_write()
        out["frames"].append(str(path))
    out["std"] = float(np.std(snap.render()))
    snap.close()
print(json.dumps(out))
"""


def run(tmp_path: Path, gl: str | None) -> dict:
    env = dict(os.environ)
    env.pop("MUJOCO_GL", None)
    if gl:
        env["MUJOCO_GL"] = gl
    proc = subprocess.run([sys.executable, "-c", SCRIPT, str(tmp_path / "frames")], env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_snapshots_with_egl_or_osmesa(tmp_path: Path) -> None:
    reasons = []
    for gl in ("egl", "osmesa"):
        out = run(tmp_path, gl)
        if out["frames"]:
            assert len(out["frames"]) == 3
            for frame in out["frames"]:
                assert Path(frame).stat().st_size > 1000
            assert out["std"] > 5.0            # a picture, not a blank frame
            return
        reasons.append(out["reason"])
    print("no OpenGL backend:", "; ".join(reasons))
    pytest.skip("no OpenGL backend works here: " + "; ".join(reasons))


def test_without_a_backend_the_reason_is_given(tmp_path: Path) -> None:
    out = run(tmp_path, None)
    assert out["frames"] == [] and "MUJOCO_GL" in out["reason"]
