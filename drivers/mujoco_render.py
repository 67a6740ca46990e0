"""Snapshots of a MuJoCo simulation (PNG files), where an OpenGL backend is available.

MuJoCo picks its OpenGL backend when it is first imported, from ``MUJOCO_GL`` (``egl`` for a
GPU/EGL without a display, ``osmesa`` for software rendering): set it in the environment of
``inhand launch``. Without a working backend :func:`open_snapshotter` says so once (returns
None with the reason) and the simulation carries on without pictures.
"""

from __future__ import annotations

import os
from pathlib import Path

import mujoco
import numpy as np

from inhand.drivers.mujoco_sim import MujocoSim

BACKENDS = ("egl", "osmesa", "glfw")


class Snapshotter:
    """Renders the sim every ``every`` s of sim time into ``directory/frame_<ms>.png``.

    The camera looks at the object from ``distance`` [m], ``azimuth`` and ``elevation`` [deg].
    """

    def __init__(self, sim: MujocoSim, directory: Path, every: float = 0.5, width: int = 480,
                 height: int = 360, distance: float = 0.35, azimuth: float = 150.0,
                 elevation: float = -35.0) -> None:
        self.sim = sim
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.every = every
        self.next_t = 0.0
        self.renderer = mujoco.Renderer(sim.model, height, width)
        self.camera = mujoco.MjvCamera()
        self.camera.distance, self.camera.azimuth, self.camera.elevation = (
            distance, azimuth, elevation)
        self.written: list[Path] = []

    def render(self) -> np.ndarray:
        """The current frame (height, width, 3) uint8."""
        self.sim.x()                       # positions up to date
        self.camera.lookat[:] = self.sim.data.xpos[self.sim.object_body]
        self.renderer.update_scene(self.sim.data, camera=self.camera)
        return self.renderer.render()

    def maybe_write(self) -> Path | None:
        """Write a frame when one is due at the current sim time."""
        t = self.sim.time
        if t + 1e-9 < self.next_t:
            return None
        self.next_t = t + self.every
        import matplotlib.image

        path = self.directory / f"frame_{round(t * 1000):07d}.png"
        matplotlib.image.imsave(path, self.render())
        self.written.append(path)
        return path

    def close(self) -> None:
        self.renderer.close()


def open_snapshotter(sim: MujocoSim, directory: Path, **options) -> tuple[Snapshotter | None,
                                                                          str]:
    """A Snapshotter, or None and the reason no OpenGL backend works here."""
    backend = os.environ.get("MUJOCO_GL", "").lower()
    if backend not in BACKENDS:
        return None, ("no OpenGL backend selected: set MUJOCO_GL=egl (or osmesa) before the "
                      "run for snapshots")
    try:
        return Snapshotter(sim, directory, **options), ""
    except Exception as exc:
        return None, f"MUJOCO_GL={backend} does not work here ({exc}); no snapshots"
