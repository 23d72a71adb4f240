"""Trial-to-trial variation, as on the real robot: what differs between two runs of the same gait.

``NoiseSettings`` holds the magnitudes; ``sample_noise`` draws one ``TrialNoise`` from a seeded
generator. ``NoiseSettings.off()`` gives the nominal, noise-free trial (``--deterministic``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bertctl.errors import ConfigError

__all__ = ["NoiseSettings", "TrialNoise", "sample_noise"]


@dataclass(frozen=True)
class NoiseSettings:
    """Magnitudes of the trial noise (uniform half-widths or Gaussian standard deviations).

    The defaults are estimates for a robot placed by hand on a treadmill; see docs/model.md.
    Per-leg variation (the robot's legs are not identical): each spring's stiffness scaled by
    up to ``stiffness_halfwidth``, each foot's friction scaled within ``friction_scale_range``
    (of the model's), each motor's zero off by up to ``motor_offset_rad`` for the whole trial,
    and each leg's command latency drawn from ``latency_range_s`` (added to the model's).
    ``floor_roughness_m``: the standard deviation of the floor's bumps (2 cm apart), redrawn for
    every trial (0: a flat floor).
    """

    start_xy_m: float = 0.01
    start_yaw_rad: float = 0.03
    joint_offset_rad: float = 0.02
    friction_scale_range: tuple[float, float] = (0.8, 1.1)
    mass_scale_halfwidth: float = 0.05
    latency_range_s: tuple[float, float] = (0.0, 0.004)
    stiffness_halfwidth: float = 0.1
    motor_offset_rad: float = 0.02
    floor_roughness_m: float = 0.0
    joint_position_sigma_rad: float = 1e-3
    joint_velocity_sigma_radps: float = 0.02
    imu_acceleration_sigma_mps2: float = 0.05
    imu_gyro_sigma_radps: float = 0.01
    tracking_position_sigma_m: float = 5e-4
    tracking_angle_sigma_rad: float = 2e-3

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            values = value if isinstance(value, tuple) else (value,)
            if any(not math.isfinite(v) or v < 0 for v in values):
                raise ConfigError(f"noise {name} must be >= 0, got {value!r}")
        for name in ("friction_scale_range", "latency_range_s"):
            low, high = getattr(self, name)
            if low > high:
                raise ConfigError(f"noise {name} must be (low, high), got {(low, high)!r}")

    @classmethod
    def off(cls) -> NoiseSettings:
        """No noise at all: every trial of the same parameters is identical."""
        zero = {k: 0.0 for k in cls.__dataclass_fields__}
        zero["friction_scale_range"] = (1.0, 1.0)
        zero["latency_range_s"] = (0.0, 0.0)
        return cls(**zero)


@dataclass(frozen=True)
class TrialNoise:
    """One draw of the trial noise: fixed for a trial, plus the sensor-noise magnitudes.

    Per joint (8,): ``joint_offsets_rad`` (the start pose's placement error), ``motor_offsets_rad``
    (each motor's zero, for the whole trial), ``stiffness_scale``; per leg (4,):
    ``foot_friction_scale``, ``leg_latency_s``.
    """

    start_xy_m: tuple[float, float]
    start_yaw_rad: float
    joint_offsets_rad: np.ndarray
    foot_friction_scale: tuple[float, float, float, float]
    trunk_mass_scale: float
    leg_latency_s: tuple[float, float, float, float]
    sensor_seed: int
    settings: NoiseSettings
    stiffness_scale: np.ndarray
    motor_offsets_rad: np.ndarray
    floor_seed: int = 0

    @property
    def latency_s(self) -> float:
        """The legs' mean command latency (for backends with one latency for all)."""
        return float(np.mean(self.leg_latency_s))


def sample_noise(settings: NoiseSettings, rng: np.random.Generator) -> TrialNoise:
    """Draw the noise of one trial; the same generator state gives the same draw."""
    s = settings
    return TrialNoise(
        start_xy_m=(float(rng.uniform(-1, 1) * s.start_xy_m), float(rng.uniform(-1, 1) * s.start_xy_m)),
        start_yaw_rad=float(rng.uniform(-1, 1) * s.start_yaw_rad),
        joint_offsets_rad=rng.uniform(-1, 1, size=8) * s.joint_offset_rad,
        foot_friction_scale=tuple(float(v) for v in rng.uniform(*s.friction_scale_range, size=4)),  # type: ignore[arg-type]
        trunk_mass_scale=float(1.0 + rng.uniform(-1, 1) * s.mass_scale_halfwidth),
        leg_latency_s=tuple(float(v) for v in rng.uniform(*s.latency_range_s, size=4)),  # type: ignore[arg-type]
        sensor_seed=int(rng.integers(2**31)),
        settings=s,
        stiffness_scale=1.0 + rng.uniform(-1, 1, size=8) * s.stiffness_halfwidth,
        motor_offsets_rad=rng.uniform(-1, 1, size=8) * s.motor_offset_rad,
        floor_seed=int(rng.integers(2**31)),
    )
