"""Lateral pushes: a random sideways impulse at a random time of an episode (robustness tests).

Pure data and sampling; the backend applies the force (``PyBulletSim.push``). A push is drawn
from the episode's random generator right after the trial noise, so that a CPG episode and a
CPG+RL episode with the same seed get the same push.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bertctl.errors import ConfigError

__all__ = ["Push", "PushSettings", "sample_push"]


@dataclass(frozen=True)
class PushSettings:
    """How pushes are drawn.

    Attributes:
        impulse_ns: the impulse's size (N·s); the default 1.5 N·s changes bert's 3.1 kg sideways speed
            by 0.48 m/s (chosen before any RL run).
        duration_s: how long the constant force acts (force = impulse / duration).
        window_s: the push starts at a uniform time in this interval of the episode.
    """

    impulse_ns: float = 1.5
    duration_s: float = 0.1
    window_s: tuple[float, float] = (1.0, 4.0)

    def __post_init__(self) -> None:
        if not math.isfinite(self.impulse_ns) or not 0 < self.impulse_ns <= 20:
            raise ConfigError(f"push impulse must be in (0, 20] N·s, got {self.impulse_ns!r}")
        if not 0 < self.duration_s <= 1:
            raise ConfigError(f"push duration must be in (0, 1] s, got {self.duration_s!r}")
        low, high = self.window_s
        if not 0 <= low <= high:
            raise ConfigError(f"push window must be 0 <= start <= end, got {self.window_s!r}")


@dataclass(frozen=True)
class Push:
    """One push: world-frame force (N) from ``start_s`` for ``duration_s``."""

    start_s: float
    duration_s: float
    force_n: tuple[float, float, float]


def sample_push(settings: PushSettings, rng: np.random.Generator) -> Push:
    """A push to the left or right (equally likely) at a uniform time in the window."""
    start = float(rng.uniform(*settings.window_s))
    sign = 1.0 if rng.random() < 0.5 else -1.0
    force = sign * settings.impulse_ns / settings.duration_s
    return Push(start_s=start, duration_s=settings.duration_s, force_n=(0.0, force, 0.0))
