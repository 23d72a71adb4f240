"""Rewards of the two tasks, in pure numpy.

The optimization's rewards (paper, Task specification) are episode rewards from the tracking
stream: ``trot_reward``, ``pronk_reward``, and ``trot_step_reward`` for one RL step. The RL
stage's default rewards are the authors' own (their gym package ``custom_envs``,
``CPGBertEnv.compute_reward``; sources in docs/rl.md), one per policy step: the speed task's
``speed_task_reward`` (the trot) and the balance task's ``balance_task_reward`` (the pronk).

Each function returns ``(total, terms)`` with named terms. The optimization's terms are
magnitudes (a cost's term is what is subtracted); the authors' terms are signed contributions
that add up to the total.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bertctl.core.number import is_finite_number
from bertctl.errors import ConfigError

__all__ = [
    "DRIFT_SCALE_M",
    "MAX_ANGULAR_VELOCITY_RADPS",
    "Z_SPEED_SCALE_MPS",
    "PronkWeights",
    "angular_velocity_cost",
    "balance_task_reward",
    "pronk_reward",
    "speed_from_step_reward",
    "speed_task_reward",
    "trot_reward",
    "trot_step_reward",
    "wrap_angle_rad",
]

# The authors' normalisations (custom_envs): the angular velocity's "empirical" maximum,
# 35 deg/s (BaseBertEnv.max_ang_vel); the balance task's drift scale, 2.5 cm per step
# (max_center_deviation), and its vertical speed scale, 10 cm/s (v_speed_norm).
MAX_ANGULAR_VELOCITY_RADPS = math.radians(35.0)
DRIFT_SCALE_M = 0.025
Z_SPEED_SCALE_MPS = 0.1
# The speed task's weights: 20 per metre forward, 0.01 on the angular cost.
_DISTANCE_WEIGHT_PER_M = 20.0
_ANGULAR_WEIGHT = 0.01
_DRIFT_WEIGHT = 5.0
_BALANCE_SURVIVAL = 0.2


@dataclass(frozen=True)
class PronkWeights:
    """w1, w2, w3 of r_t = w1 |z_dot| - w2 (roll_rate^2 + yaw_rate^2) - w3 drift^2."""

    z_velocity: float
    angular_velocity: float
    drift: float

    def __post_init__(self) -> None:
        for name in ("z_velocity", "angular_velocity", "drift"):
            value = getattr(self, name)
            if not is_finite_number(value) or value < 0:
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


def angular_velocity_cost(angular_velocity_radps: np.ndarray, max_radps: float = MAX_ANGULAR_VELOCITY_RADPS) -> float:
    """The authors' angular cost c_ang = (mean(|w_roll|, |w_yaw|) / w_max)^2 of a body angular
    velocity (3,) (roll, pitch, yaw rates; pitch is not penalised)."""
    rates = np.abs(np.asarray(angular_velocity_radps, dtype=float)[[0, 2]])
    return float(np.mean(rates / max_radps) ** 2)


def speed_task_reward(
    dx_m: float, angular_velocity_radps: np.ndarray, terminal: bool
) -> tuple[float, dict[str, float]]:
    """The authors' speed task, one policy step: r = 20 dx - 0.01 c_ang.

    Args:
        dx_m: forward displacement since the last policy step.
        angular_velocity_radps: the body's angular velocity (3,) at the step's end.
        terminal: the step ended the episode (a fall or leaving the area): its distance is not
            rewarded ("to avoid encouraging aggressive behavior").

    Returns:
        The reward and its terms ``distance`` (20 dx, 0 on a terminal step) and
        ``angular_velocity`` (-0.01 c_ang), which add up to it.
    """
    distance = 0.0 if terminal else float(dx_m)
    terms = {
        "distance": _DISTANCE_WEIGHT_PER_M * distance,
        "angular_velocity": -_ANGULAR_WEIGHT * angular_velocity_cost(angular_velocity_radps),
    }
    return terms["distance"] + terms["angular_velocity"], terms


def speed_from_step_reward(mean_step_reward: float, policy_period_s: float) -> float:
    """The forward speed (m/s) a mean speed-task reward per policy step stands for: the
    distance term 20 dx over the policy period, the angular term (-0.01 c_ang, a fraction of a
    percent on a trot that stands up) taken as part of it."""
    return mean_step_reward / (_DISTANCE_WEIGHT_PER_M * policy_period_s)


def balance_task_reward(
    displacement_m: np.ndarray, duration_s: float, angular_velocity_radps: np.ndarray
) -> tuple[float, dict[str, float]]:
    """The authors' balance task (the pronk), one policy step:
    r = (1 - c_ang) + (0.2 - 5 c_drift) + |dz / dt| / 0.1 m/s, c_drift = sqrt(dx^2 + dy^2) / 2.5 cm.

    Args:
        displacement_m: the trunk's displacement (3,) since the last policy step.
        duration_s: the time it took (0: no new tracking sample, no vertical speed).
        angular_velocity_radps: the body's angular velocity (3,) at the step's end.

    Returns:
        The reward and its terms ``angular_velocity`` (1 - c_ang), ``drift`` (0.2 - 5 c_drift)
        and ``z_velocity`` (|dz/dt| / 0.1 m/s), which add up to it.
    """
    dx, dy, dz = (float(v) for v in np.asarray(displacement_m, dtype=float))
    drift = math.hypot(dx, dy) / DRIFT_SCALE_M
    z_speed = abs(dz) / duration_s if duration_s > 0 else 0.0
    terms = {
        "angular_velocity": 1.0 - angular_velocity_cost(angular_velocity_radps),
        "drift": _BALANCE_SURVIVAL - _DRIFT_WEIGHT * drift,
        "z_velocity": z_speed / Z_SPEED_SCALE_MPS,
    }
    return terms["angular_velocity"] + terms["drift"] + terms["z_velocity"], terms
