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
    """

    start_xy_m: float = 0.01
    start_yaw_rad: float = 0.03
    joint_offset_rad: float = 0.02
    friction_range: tuple[float, float] = (0.7, 1.0)
    mass_scale_halfwidth: float = 0.05
    latency_range_s: tuple[float, float] = (0.0, 0.004)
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
        for name in ("friction_range", "latency_range_s"):
            low, high = getattr(self, name)
            if low > high:
                raise ConfigError(f"noise {name} must be (low, high), got {(low, high)!r}")

    @classmethod
    def off(cls) -> NoiseSettings:
        """No noise at all: every trial of the same parameters is identical."""
        zero = {k: 0.0 for k in cls.__dataclass_fields__}
        zero["friction_range"] = (0.9, 0.9)
        zero["latency_range_s"] = (0.0, 0.0)
        return cls(**zero)


@dataclass(frozen=True)
class TrialNoise:
    """One draw of the trial noise: fixed for a trial, plus the sensor-noise magnitudes."""

    start_xy_m: tuple[float, float]
    start_yaw_rad: float
    joint_offsets_rad: np.ndarray
    foot_friction: float
    trunk_mass_scale: float
    latency_s: float
    sensor_seed: int
    settings: NoiseSettings


def sample_noise(settings: NoiseSettings, rng: np.random.Generator) -> TrialNoise:
    """Draw the noise of one trial; the same generator state gives the same draw."""
    s = settings
    return TrialNoise(
        start_xy_m=(float(rng.uniform(-1, 1) * s.start_xy_m), float(rng.uniform(-1, 1) * s.start_xy_m)),
        start_yaw_rad=float(rng.uniform(-1, 1) * s.start_yaw_rad),
        joint_offsets_rad=rng.uniform(-1, 1, size=8) * s.joint_offset_rad,
        foot_friction=float(rng.uniform(*s.friction_range)),
        trunk_mass_scale=float(1.0 + rng.uniform(-1, 1) * s.mass_scale_halfwidth),
        latency_s=float(rng.uniform(*s.latency_range_s)),
        sensor_seed=int(rng.integers(2**31)),
        settings=s,
    )
