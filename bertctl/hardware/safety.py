"""Command limits, enforced on both sides of the wire: in the client before sending, and again
in the driver before anything reaches a motor. Pure numpy."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from bertctl.errors import BertctlError

__all__ = ["BERT_LIMITS", "SafetyLimits", "UnsafeCommandError", "clamp_targets", "commanded_velocity", "tightest"]


class UnsafeCommandError(BertctlError):
    """A command with NaN, infinite or missing targets, or a hold that is not a positive finite
    time: refused, never clamped into something else."""

    exit_code = 1


@dataclass(frozen=True)
class SafetyLimits:
    """What a motor target may be.

    Attributes:
        max_motor_velocity_radps: the motors' velocity cap; a target may move at most
            ``cap * dt`` from the previous one.
        position_low_rad, position_high_rad: per joint (8,), paper coordinates.
        max_step_change_rad: the most a target may jump in one command, whatever its duration.
    """

    max_motor_velocity_radps: float
    position_low_rad: tuple[float, ...]
    position_high_rad: tuple[float, ...]
    max_step_change_rad: float

    def as_dict(self) -> dict[str, Any]:
        """For the handshake."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SafetyLimits:
        """From a handshake."""
        return cls(
            max_motor_velocity_radps=float(data["max_motor_velocity_radps"]),
            position_low_rad=tuple(float(v) for v in data["position_low_rad"]),
            position_high_rad=tuple(float(v) for v in data["position_high_rad"]),
            max_step_change_rad=float(data["max_step_change_rad"]),
        )


BERT_LIMITS = SafetyLimits(
    max_motor_velocity_radps=4.0,  # the paper's safety cap on bert's motors
    position_low_rad=(-1.0, -2.8) * 4,  # hip and absolute-knee ranges, paper coordinates
    position_high_rad=(1.6, 1.6) * 4,
    max_step_change_rad=0.2,
)
"""bert's own limits: the client never commands beyond them, whatever a driver announces."""


def tightest(announced: SafetyLimits, own: SafetyLimits = BERT_LIMITS) -> SafetyLimits:
    """The limits a client enforces: the tighter of a driver's announced ones and its own.

    Raises:
        ValueError: a joint range ends up empty (a low limit at or above its high one).
    """
    low = tuple(max(a, b) for a, b in zip(announced.position_low_rad, own.position_low_rad, strict=True))
    high = tuple(min(a, b) for a, b in zip(announced.position_high_rad, own.position_high_rad, strict=True))
    if any(lo >= hi for lo, hi in zip(low, high, strict=True)):
        raise ValueError(f"empty joint range: low {low}, high {high}")
    return SafetyLimits(
        max_motor_velocity_radps=min(announced.max_motor_velocity_radps, own.max_motor_velocity_radps),
        position_low_rad=low,
        position_high_rad=high,
        max_step_change_rad=min(announced.max_step_change_rad, own.max_step_change_rad),
    )


def clamp_targets(targets: Any, previous: np.ndarray, limits: SafetyLimits, dt_s: float) -> np.ndarray:
    """The targets made safe: within the joint limits, and within ``cap * dt`` (and the step
    limit) of the previous targets. ``dt_s`` is the time the targets are held for: on a driver,
    the time it actually runs, not the time it was asked for. The joint limits apply to the
    target and the rate limit last, so a previous target outside the range (a measured start)
    moves back into it at the capped rate, never in one jump.

    Raises:
        UnsafeCommandError: a target is not a finite number, there are not 8, or ``dt_s`` is not
            a positive finite time.
    """
    try:
        values = np.asarray(targets, dtype=float)
    except (TypeError, ValueError, OverflowError):  # a string, a ragged list, an integer past float
        values = np.full(1, np.nan)
    if values.shape != (8,) or not np.all(np.isfinite(values)):
        raise UnsafeCommandError("refused a motor command with non-finite or missing targets")
    try:
        held_s = float(dt_s)
    except (TypeError, ValueError, OverflowError):
        held_s = math.nan
    if not (math.isfinite(held_s) and held_s > 0):
        raise UnsafeCommandError(f"refused a motor command held for {dt_s!r} s (must be positive and finite)")
    step = min(limits.max_motor_velocity_radps * held_s, limits.max_step_change_rad)
    values = np.clip(values, limits.position_low_rad, limits.position_high_rad)
    return np.clip(values, previous - step, previous + step)


def commanded_velocity(targets: np.ndarray, previous: np.ndarray, dt_s: float) -> float:
    """The largest target velocity a command asks of a motor, held for ``dt_s`` > 0.

    Raises:
        UnsafeCommandError: ``dt_s`` is not positive (no velocity to speak of).
    """
    if not dt_s > 0:
        raise UnsafeCommandError(f"a command held for {dt_s!r} s has no velocity")
    return float(np.max(np.abs(targets - previous)) / dt_s)
