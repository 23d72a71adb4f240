"""Rewards of the two tasks (paper, Task specification), from the tracking stream, in pure numpy.

Each function returns ``(total, terms)``; the terms are named and summed over the episode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bertctl.errors import ConfigError

__all__ = ["PronkWeights", "pronk_reward", "trot_reward", "trot_step_reward", "wrap_angle_rad"]


@dataclass(frozen=True)
class PronkWeights:
    """w1, w2, w3 of r_t = w1 |z_dot| - w2 (roll_rate^2 + yaw_rate^2) - w3 drift^2."""

    z_velocity: float
    angular_velocity: float
    drift: float

    def __post_init__(self) -> None:
        for name in ("z_velocity", "angular_velocity", "drift"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ConfigError(f"pronk weight {name} must be >= 0, got {value!r}")


def wrap_angle_rad(angle: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(angle) + math.pi) % (2 * math.pi) - math.pi


def pronk_reward(
    time_s: np.ndarray,
    position_m: np.ndarray,
    rpy_rad: np.ndarray,
    weights: PronkWeights,
    origin_xy_m: np.ndarray | None = None,
) -> tuple[float, dict[str, float]]:
    """Episode reward of the pronk from tracking samples (N,), (N, 3), (N, 3).

    Velocities are finite differences between consecutive samples; drift is the horizontal
    distance from ``origin_xy_m`` (default: the first sample; an RL step passes the episode's
    start). Terms: ``z_velocity`` (w1 sum |z_dot|), ``angular_velocity_cost``
    (w2 sum of squared roll and yaw rates), ``drift_cost`` (w3 sum of squared drift).
    """
    if len(time_s) < 2:
        return 0.0, {"z_velocity": 0.0, "angular_velocity_cost": 0.0, "drift_cost": 0.0}
    dt = np.diff(time_s)
    z_dot = np.diff(position_m[:, 2]) / dt
    roll_rate = wrap_angle_rad(np.diff(rpy_rad[:, 0])) / dt
    yaw_rate = wrap_angle_rad(np.diff(rpy_rad[:, 2])) / dt
    origin = position_m[0, :2] if origin_xy_m is None else np.asarray(origin_xy_m)
    drift = np.hypot(*(position_m[1:, :2] - origin).T)
    terms = {
        "z_velocity": float(weights.z_velocity * np.abs(z_dot).sum()),
        "angular_velocity_cost": float(weights.angular_velocity * (roll_rate**2 + yaw_rate**2).sum()),
        "drift_cost": float(weights.drift * (drift**2).sum()),
    }
    return terms["z_velocity"] - terms["angular_velocity_cost"] - terms["drift_cost"], terms


def trot_reward(time_s: np.ndarray, position_m: np.ndarray) -> tuple[float, dict[str, float]]:
    """Episode reward of the trot: r_t = x_dot, summed over tracking samples (its mean is the
    objective, the mean forward speed)."""
    if len(time_s) < 2:
        return 0.0, {"forward_velocity": 0.0}
    x_dot = np.diff(position_m[:, 0]) / np.diff(time_s)
    total = float(x_dot.sum())
    return total, {"forward_velocity": total}


def trot_step_reward(time_s: np.ndarray, position_m: np.ndarray) -> tuple[float, dict[str, float]]:
    """Reward of one RL step of the trot: the mean forward velocity x_dot over the step, from
    the last tracking sample before it (first row) to the step's last sample.

    Term: ``forward_velocity``; 0 when the step holds no new sample.
    """
    if len(time_s) < 2 or time_s[-1] <= time_s[0]:
        return 0.0, {"forward_velocity": 0.0}
    velocity = float((position_m[-1, 0] - position_m[0, 0]) / (time_s[-1] - time_s[0]))
    return velocity, {"forward_velocity": velocity}
