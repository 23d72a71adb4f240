"""How a simulation of bert runs: its rates, start, treadmill and window (``SimSettings``), and
the bound the springs put on its physics step (``spring_rates``, ``check_physics_step``), for
either engine.

Plain data and numpy, no simulator: the CLI, the factory and the replay read and build it
without loading one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bertctl.core.actuator import ActuatorParams
from bertctl.core.joint_coordinates import paper_from_urdf
from bertctl.core.paths import default_urdf_path
from bertctl.errors import ConfigError

__all__ = ["SimSettings", "check_physics_step", "spring_rates"]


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
        gui: show the trial in real time, in PyBullet's window (one per process) or MuJoCo's
            passive viewer; needs a display.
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


def spring_rates(joint_mass_matrix: np.ndarray, actuator: ActuatorParams) -> tuple[float, float]:
    """The legs' fastest spring frequency and fastest damping rate, from the joints' mass matrix
    M (8, 8, URDF coordinates) at a pose.

    The frequency is the square root of the largest eigenvalue of M^-1 K (K = T^T k T the springs'
    stiffness in URDF coordinates, T the map to the paper's); the rate the largest eigenvalue of
    M^-1 C (C = T^T c T for the spring dampers plus the joints' friction).
    """
    to_paper = paper_from_urdf(np.eye(8))
    coupling = to_paper.T @ to_paper
    stiffness = actuator.stiffness_nm_per_rad * coupling
    damping = actuator.spring_damping_nms_per_rad * coupling + actuator.joint_damping_nms_per_rad * np.eye(8)
    omega = float(math.sqrt(max(np.linalg.eigvals(np.linalg.solve(joint_mass_matrix, stiffness)).real)))
    return omega, float(max(np.linalg.eigvals(np.linalg.solve(joint_mass_matrix, damping)).real))


def check_physics_step(
    dt_s: float, actuator: ActuatorParams, spring_frequency_radps: float, damping_rate_per_s: float
) -> None:
    """Refuse a physics step the explicit springs, dampers and servo cannot stand (the actuators
    are integrated outside the engine, explicitly, on either engine; the rigid ablation has no
    spring and passes).

    Raises:
        ConfigError: ``dt_s`` is above the stable step.
    """
    if actuator.rigid:
        return
    limit_s = actuator.stable_physics_step_s(spring_frequency_radps)
    if damping_rate_per_s > 0:  # explicit damping is stable while dt * rate < 2: keep < 1
        limit_s = min(limit_s, 1.0 / damping_rate_per_s)
    if dt_s > limit_s:
        raise ConfigError(
            f"physics step {dt_s * 1e3:.3g} ms is too coarse for k={actuator.stiffness_nm_per_rad:g} Nm/rad, "
            f"spring damping {actuator.spring_damping_nms_per_rad:g} Nm s/rad and the servo's gains "
            f"(stable below {limit_s * 1e3:.3g} ms)"
        )
