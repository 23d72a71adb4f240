"""What is seen of the simulation: the tracking camera's frames, and PyBullet's window.

Nothing here runs unless asked. ``PyBulletSim.render_rgb`` renders one frame with PyBullet's CPU
renderer (``ER_TINY_RENDERER``: no display needed); ``SimSettings(gui=True)`` connects to
PyBullet's window instead of ``DIRECT``, its camera following the trunk in real time. Neither
changes the simulation: a camera reads the scene, and the floor's texture is no physics.
"""

from __future__ import annotations

import os
import struct
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from bertctl.errors import ConfigError
from bertctl.robot._quiet import quiet_stdout

__all__ = ["FLOOR_RGB", "CameraSettings", "follow_in_window", "open_physics_client", "render_frame", "texture_floor"]

# PyBullet's renderers repeat a floor texture every 2 m: 8 x 8 checkers make them 0.25 m, against
# which a trot of 0.1 m/s reads.
_FLOOR_CHECKERS = 8
FLOOR_RGB: tuple[tuple[int, int, int], ...] = ((232, 232, 232), (150, 172, 218))
_NEAR_M, _FAR_M = 0.02, 20.0


@dataclass(frozen=True)
class CameraSettings:
    """The tracking camera.

    It looks at the trunk from a fixed direction and follows it over the floor, but not up and
    down: a hop shows as a hop. At the defaults the whole robot and the floor's checkers around it
    are in view, from its front right (yaw 0 looks along +y at its right side; the robot walks
    towards +x, to the right of the frame).

    Attributes:
        width_px, height_px: frame size (even, for the H.264 encoder's chroma planes).
        distance_m: from the camera to the point it looks at.
        yaw_deg, pitch_deg: PyBullet's camera angles (pitch < 0 looks down).
        fov_deg: vertical field of view.
        target_height_m: height of the point looked at (about the standing trunk's).
    """

    width_px: int = 480
    height_px: int = 360
    distance_m: float = 0.9
    yaw_deg: float = 30.0
    pitch_deg: float = -20.0
    fov_deg: float = 50.0
    target_height_m: float = 0.1

    def __post_init__(self) -> None:
        for size in (self.width_px, self.height_px):
            if not 16 <= size <= 4096 or size % 2:
                raise ConfigError(f"frame sizes must be even numbers of pixels in [16, 4096], got {size!r}")
        if not 0 < self.distance_m <= 20 or not 1 <= self.fov_deg <= 170 or not -89 <= self.pitch_deg <= 89:
            raise ConfigError("camera: distance_m must be in (0, 20], fov_deg in [1, 170], pitch_deg in [-89, 89]")

    def target_m(self, trunk_position_m: tuple[float, float, float]) -> list[float]:
        """The point looked at: above the trunk's ground track, at a fixed height."""
        return [trunk_position_m[0], trunk_position_m[1], self.target_height_m]


def open_physics_client(*, gui: bool) -> tuple[Any, ModuleType]:
    """A ``BulletClient`` (headless ``DIRECT``, or PyBullet's window with ``gui``) and the
    ``pybullet`` module.

    Raises:
        ConfigError: ``gui`` with no display ($DISPLAY unset), or a second window in this process.
    """
    if gui and sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        raise ConfigError("no display for PyBullet's window ($DISPLAY is unset): run without the GUI")
    with quiet_stdout():
        import pybullet
        from pybullet_utils import bullet_client

        client = bullet_client.BulletClient(connection_mode=pybullet.GUI if gui else pybullet.DIRECT)
    if not client.isConnected():
        raise ConfigError("cannot open PyBullet's window: one process can show only one")
    if gui:
        client.configureDebugVisualizer(pybullet.COV_ENABLE_GUI, 0)  # the view alone, no side panels
    return client, pybullet


def texture_floor(client: Any, floor_id: int) -> None:
    """Checker the floor (``_FLOOR_CHECKERS``), for the renderers only."""
    tile_px = 16
    index = np.indices((_FLOOR_CHECKERS * tile_px,) * 2) // tile_px
    light, dark = (np.array(rgb, np.uint8) for rgb in FLOOR_RGB)
    rgb = np.where((index.sum(axis=0) % 2 == 0)[..., None], light, dark)
    # An uncompressed true-colour TGA (BGR rows): PyBullet loads textures from files only.
    header = struct.pack("<BBB5xHHHHBB", 0, 0, 2, 0, 0, rgb.shape[1], rgb.shape[0], 24, 0x20)
    with tempfile.TemporaryDirectory() as folder, quiet_stdout():
        path = Path(folder) / "floor.tga"
        path.write_bytes(header + np.ascontiguousarray(rgb[..., ::-1]).tobytes())
        texture = client.loadTexture(str(path))
    client.changeVisualShape(floor_id, -1, textureUniqueId=texture)


def render_frame(client: Any, body_id: int, camera: CameraSettings) -> np.ndarray:
    """What ``camera`` sees of the scene around ``body_id``: a ``(height_px, width_px, 3)``
    uint8 RGB array, from PyBullet's CPU renderer."""
    import pybullet

    position_m = client.getBasePositionAndOrientation(body_id)[0]
    view = client.computeViewMatrixFromYawPitchRoll(
        camera.target_m(position_m), camera.distance_m, camera.yaw_deg, camera.pitch_deg, 0.0, 2
    )
    projection = client.computeProjectionMatrixFOV(camera.fov_deg, camera.width_px / camera.height_px, _NEAR_M, _FAR_M)
    _, _, rgba, _, _ = client.getCameraImage(
        camera.width_px,
        camera.height_px,
        view,
        projection,
        renderer=pybullet.ER_TINY_RENDERER,
        flags=pybullet.ER_NO_SEGMENTATION_MASK,
    )
    return np.asarray(rgba, dtype=np.uint8).reshape(camera.height_px, camera.width_px, 4)[..., :3].copy()


def follow_in_window(client: Any, body_id: int, sim_time_s: float, wall_start: float) -> None:
    """Point the window's camera at ``body_id``, then wait until the wall clock, started at
    ``time.perf_counter() == wall_start``, catches up with the simulated one (real time)."""
    camera = CameraSettings()
    position_m = client.getBasePositionAndOrientation(body_id)[0]
    client.resetDebugVisualizerCamera(camera.distance_m, camera.yaw_deg, camera.pitch_deg, camera.target_m(position_m))
    ahead_s = sim_time_s - (time.perf_counter() - wall_start)
    if ahead_s > 0:
        time.sleep(ahead_s)
