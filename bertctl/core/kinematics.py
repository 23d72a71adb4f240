"""Closed-form kinematics of bert's planar two-segment leg, in pure numpy.

Angles follow the paper's leg drawing: both are measured against the trunk's vertical axis.
``q1`` is the thigh angle and ``q2`` the shank angle; positive angles swing a segment towards the
rear (a positive rotation about the trunk's +y axis, which points to the robot's left). Because
the knee motor sits in the trunk and drives the knee through a belt, its spring acts on the
shank's angle against the trunk (q2), not on the angle between thigh and shank (see
docs/model.md). The URDF's knee joint is the relative angle ``q2 - q1``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bertctl.errors import ConfigError

__all__ = ["LegGeometry", "forward_kinematics", "inverse_kinematics", "inverse_kinematics_lists"]


@dataclass(frozen=True)
class LegGeometry:
    """Segment lengths and the nominal foot point, relative to the hip, in the trunk frame.

    The default nominal point puts both joints at 30 degrees (the paper's standing pose):
    z = -(l1 + l2) cos(30 deg) = -0.1386 m directly below the hip.

    ``knee_forward``: which way the knee bends. bert's knees point forward (docs/model.md,
    "Knee direction": the paper's leg drawing labels the thigh -q1 and the shank +q2, and the
    authors' reset pose, 0.3 * (-1, +1) per leg, is commented "all legs bended forward"), so
    standing is q1 = -30 deg, q2 = +30 deg. False gives the knee-to-the-rear branch that the
    first, uncalibrated model used (``models/nominal.toml``).
    """

    thigh_length_m: float = 0.08
    shank_length_m: float = 0.08
    nominal_foot_x_m: float = 0.0
    nominal_foot_z_m: float = -0.16 * math.cos(math.radians(30.0))
    min_reach_m: float = 0.03
    knee_forward: bool = True

    def __post_init__(self) -> None:
        values = (
            self.thigh_length_m,
            self.shank_length_m,
            self.nominal_foot_x_m,
            self.nominal_foot_z_m,
            self.min_reach_m,
        )
        if not all(math.isfinite(v) for v in values):
            raise ConfigError("leg geometry values must be finite numbers")
        if self.thigh_length_m <= 0 or self.shank_length_m <= 0:
            raise ConfigError("leg segment lengths must be positive")
        if not 0 < self.min_reach_m < self.max_reach_m:
            raise ConfigError("min_reach_m must lie between 0 and the leg's full length")
        if not self.min_reach_m <= math.hypot(self.nominal_foot_x_m, self.nominal_foot_z_m) < self.max_reach_m:
            raise ConfigError("the nominal foot point is out of the leg's reach")

    @property
    def max_reach_m(self) -> float:
        """Hip-to-foot distance with the leg 1 mm short of straight (a singular pose)."""
        return self.thigh_length_m + self.shank_length_m - 1e-3


def forward_kinematics(q1_rad: np.ndarray, q2_rad: np.ndarray, geometry: LegGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Foot position (x forward, z up) relative to the hip from the two absolute angles."""
    l1, l2 = geometry.thigh_length_m, geometry.shank_length_m
    x = -l1 * np.sin(q1_rad) - l2 * np.sin(q2_rad)
    z = -l1 * np.cos(q1_rad) - l2 * np.cos(q2_rad)
    return x, z


def inverse_kinematics(x_m: np.ndarray, z_m: np.ndarray, geometry: LegGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Absolute angles (q1, q2) that put the foot at (x, z), the knee on ``geometry.knee_forward``'s side.

    Targets out of reach are pulled radially back into [min_reach_m, max_reach_m]; this keeps
    a CPG or residual that overshoots the workspace from producing NaN motor targets.
    """
    l1, l2 = geometry.thigh_length_m, geometry.shank_length_m
    x = np.asarray(x_m, dtype=float)
    z = np.asarray(z_m, dtype=float)
    # np.minimum/np.maximum: np.clip's wrapper costs microseconds, and this runs every control step
    distance = np.minimum(np.maximum(np.hypot(x, z), geometry.min_reach_m), geometry.max_reach_m)
    # Direction of the hip-to-foot line, measured like q (0 = straight down, + = to the rear).
    line_rad = np.arctan2(-x, -z)
    d2 = distance * distance
    thigh_to_line = np.arccos((l1 * l1 - l2 * l2 + d2) / (2 * l1 * distance))
    shank_to_line = np.arccos((l2 * l2 - l1 * l1 + d2) / (2 * l2 * distance))
    if geometry.knee_forward:
        return line_rad - thigh_to_line, line_rad + shank_to_line
    return line_rad + thigh_to_line, line_rad - shank_to_line


def inverse_kinematics_lists(
    x_m: list[float], z_m: list[float], geometry: LegGeometry
) -> tuple[list[float], list[float]]:
    """``inverse_kinematics`` on Python floats, one leg after another (it runs at every control
    step, and numpy's per-call cost is most of the arithmetic on four legs): the same float
    operations in the same order, so the same bits where numpy's ``arctan2``, ``arccos`` and
    ``hypot`` are libm's, as ``math.atan2``, ``math.acos`` and complex ``abs`` are (this build's:
    x86-64-v3, no AVX-512; tests/test_scalar_math.py checks it). ``math.hypot`` is not libm's
    (it rounds differently); ``abs(complex(x, z))`` is libm's ``hypot``.
    """
    l1, l2 = geometry.thigh_length_m, geometry.shank_length_m
    low, high, forward = geometry.min_reach_m, geometry.max_reach_m, geometry.knee_forward
    thigh_term, shank_term, thigh_twice, shank_twice = l1 * l1 - l2 * l2, l2 * l2 - l1 * l1, 2 * l1, 2 * l2
    atan2, acos, q1, q2 = math.atan2, math.acos, [], []
    for x, z in zip(x_m, z_m, strict=True):
        distance = abs(complex(x, z))
        distance = low if distance < low else distance  # np.maximum's result, NaN included
        distance = high if distance > high else distance
        line_rad = atan2(-x, -z)
        d2 = distance * distance
        thigh_cos = (thigh_term + d2) / (thigh_twice * distance)
        shank_cos = (shank_term + d2) / (shank_twice * distance)
        thigh_to_line = acos(thigh_cos) if -1.0 <= thigh_cos <= 1.0 else _numpy_acos(thigh_cos)
        shank_to_line = acos(shank_cos) if -1.0 <= shank_cos <= 1.0 else _numpy_acos(shank_cos)
        if forward:
            q1.append(line_rad - thigh_to_line)
            q2.append(line_rad + shank_to_line)
        else:
            q1.append(line_rad + thigh_to_line)
            q2.append(line_rad - shank_to_line)
    return q1, q2


def _numpy_acos(value: float) -> float:
    """numpy's NaN (and warning) outside [-1, 1], where ``math.acos`` raises."""
    return float(np.arccos(value))
