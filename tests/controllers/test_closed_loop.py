"""The closed loop in MuJoCo in one process: CIMPC (10 Hz) -> HFMC tracker (30 Hz) -> MuJoCo
(60 Hz sensors), ticked as the lockstep clock does (sim, planner, tracker at each instant).

Guards the tracker's cost weights on the rotate-sphere task: with the force error weighted far
above the tangential fingertip error (the scene's old Qf 2 / Qp 50), the HFMC gives up the
planned finger motion to chase forces and the sphere drifts away (min error 47 deg here).
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from inhand.controllers.tracker import Tracker
from inhand.core.goal import FIXED_TARGET, Goal
from inhand.core.tactile import Tactile
from inhand.drivers.mujoco_sim import MujocoSim
from inhand.models import load_scene
from inhand.planners.cimpc import Cimpc, PlannerState
from inhand.tasks.metrics import orientation_error


def closed_loop(scene, target: np.ndarray, duration: float, mode: str = "hfmc") -> np.ndarray:
    """Orientation errors [rad] at 60 Hz of the loop toward ``target`` (x, y, z, w)."""
    sim, cimpc = MujocoSim(scene), Cimpc(scene)
    tracker = Tracker.from_scene(scene, mode=mode)
    goal = Goal(FIXED_TARGET, position=np.zeros(3), quaternion=target)
    plan, errors = None, []
    for k in range(round(duration * 60) + 1):
        now = round(k * 1e9 / 60)
        sim.advance_to(k / 60)
        x = sim.x()
        errors.append(orientation_error(x[None, : scene.nq_u], target)[0])
        if k % 6 == 0:  # 10 Hz
            plan = cimpc.plan(PlannerState(now, x), goal, plan)
            tracker.set_plan(plan.t0, plan.h, plan.x, plan.forces, plan.normals, t_recv=now)
        if k % 2 == 0:  # 30 Hz
            tac = sim.tactile()
            tactile = Tactile(tac["force"], tac["normal"], tac["point"],
                              tac["in_contact"].astype(bool), now)
            command = tracker.step(now, x[scene.nq_u :], tactile)
            assert tracker.last_event == ""
            assert sim.command(command) is None
    return np.array(errors)


@pytest.mark.slow
def test_hfmc_loop_reaches_a_60_degree_target():
    scene = load_scene("rotate_sphere")
    start = scene.x_init()[: scene.nq_u]
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    target = (Rotation.from_quat(start) * Rotation.from_rotvec(np.deg2rad(60) * axis)).as_quat()
    err = np.rad2deg(closed_loop(scene, target, duration=8.0))
    assert err[0] == pytest.approx(60.0, abs=1e-6)
    assert err.min() < 8.0, f"min error {err.min():.1f} deg"      # the paper's success
    assert err[-60:].max() < 15.0                                   # and it stays there
