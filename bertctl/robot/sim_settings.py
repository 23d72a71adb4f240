"""How a PyBullet simulation of bert runs: its rates, start, treadmill and window (``SimSettings``).

Plain data, no PyBullet: the CLI, the factory and the replay read and build it without loading
the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from bertctl.core.paths import default_urdf_path
from bertctl.errors import ConfigError

__all__ = ["SimSettings"]


@dataclass(frozen=True)
class SimSettings:
    """How the simulation runs.

    Attributes:
        urdf_path: the robot's URDF; the model's ``hip_half_width_m`` places its ``*_hip`` joints
            sideways (0.09 m, this project's URDF's own, unless the model says otherwise).
        physics_hz: physics rate; checked against the springs' stability limit at start-up.
        tracking_hz: rate of the simulated tracking system (the paper's: 60 Hz).
        start_x_m: start of the trunk along the treadmill, from its centre (the robot faces +x
            and starts 0.2 m from the rear end of the 3 m treadmill).
        settle_s: time the robot stands on its springs before the trial clock starts.
        ground_friction: the treadmill belt's friction coefficient (PyBullet multiplies it
            with the feet's).
        gui: show the trial in PyBullet's window (one per process; needs a display), in real time.
    """

    urdf_path: Path = field(default_factory=default_urdf_path)
    physics_hz: float = 1000.0
    tracking_hz: float = 60.0
    start_x_m: float = -1.3
    settle_s: float = 0.5
    ground_friction: float = 1.0
    gui: bool = False

    def __post_init__(self) -> None:
        if not self.physics_hz > 0 or not self.tracking_hz > 0:
            raise ConfigError("physics_hz and tracking_hz must be positive")
        if self.tracking_hz > self.physics_hz:
            raise ConfigError("tracking_hz cannot exceed physics_hz")
        if self.settle_s < 0:
            raise ConfigError("settle_s must be >= 0")
