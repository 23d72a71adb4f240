"""Tests of bert's planar two-segment leg kinematics."""

import math

import numpy as np
import pytest

from bertctl.core.kinematics import LegGeometry, forward_kinematics, inverse_kinematics
from bertctl.errors import ConfigError

GEOMETRY = LegGeometry()


def workspace_grid(geometry: LegGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Foot points on a grid over x in [-0.07, 0.07], z in [-0.155, -0.06], inside the leg's reach."""
    x, z = np.meshgrid(np.linspace(-0.07, 0.07, 29), np.linspace(-0.155, -0.06, 20))
    x, z = x.ravel(), z.ravel()
    distance = np.hypot(x, z)
    inside = (distance >= geometry.min_reach_m) & (distance <= geometry.max_reach_m)
    return x[inside], z[inside]


def test_grid_covers_a_real_workspace() -> None:
    """The round-trip grid keeps most of its points (the test is not vacuous)."""
    x, _ = workspace_grid(GEOMETRY)
    assert x.size > 400


def test_ik_fk_round_trip() -> None:
    """FK(IK(x, z)) = (x, z) to 1e-9 everywhere in reach."""
    x, z = workspace_grid(GEOMETRY)
    x_back, z_back = forward_kinematics(*inverse_kinematics(x, z, GEOMETRY), GEOMETRY)
    np.testing.assert_allclose(x_back, x, atol=1e-9)
    np.testing.assert_allclose(z_back, z, atol=1e-9)


def test_ik_fk_round_trip_unequal_segments() -> None:
    """The round trip also holds when thigh and shank differ in length."""
    geometry = LegGeometry(thigh_length_m=0.09, shank_length_m=0.07, nominal_foot_z_m=-0.13)
    x, z = workspace_grid(geometry)
    x_back, z_back = forward_kinematics(*inverse_kinematics(x, z, geometry), geometry)
    np.testing.assert_allclose(x_back, x, atol=1e-9)
    np.testing.assert_allclose(z_back, z, atol=1e-9)


@pytest.mark.parametrize("knee_forward", [True, False])
def test_standing_pose_is_thirty_degrees(knee_forward: bool) -> None:
    """The nominal foot point gives both joints at 30 deg (the paper's standing pose): q1 = -30 deg,
    q2 = +30 deg with the knees forward (the authors' reset pose: hip -, knee +), mirrored with
    them to the rear."""
    geometry = LegGeometry(knee_forward=knee_forward)
    q1, q2 = inverse_kinematics(np.array([geometry.nominal_foot_x_m]), np.array([geometry.nominal_foot_z_m]), geometry)
    sign = -1.0 if knee_forward else 1.0
    assert q1[0] == pytest.approx(sign * math.radians(30.0), abs=1e-9)
    assert q2[0] == pytest.approx(-sign * math.radians(30.0), abs=1e-9)


def test_nominal_point_is_below_hip_at_leg_height() -> None:
    """The default nominal point is z = -(l1 + l2) cos 30 deg straight below the hip."""
    assert GEOMETRY.nominal_foot_x_m == 0.0
    expected = -(GEOMETRY.thigh_length_m + GEOMETRY.shank_length_m) * math.cos(math.radians(30.0))
    assert GEOMETRY.nominal_foot_z_m == pytest.approx(expected)


def test_positive_angles_swing_segments_to_the_rear() -> None:
    """FK with positive q puts the foot behind the hip (x < 0), negative in front."""
    x, _ = forward_kinematics(np.array([0.3, -0.3]), np.array([0.3, -0.3]), GEOMETRY)
    assert x[0] < 0 < x[1]


@pytest.mark.parametrize("knee_forward", [True, False])
def test_knee_points_to_its_side(knee_forward: bool) -> None:
    """The knee lies in front of the hip-foot line (larger x than the line at the knee's height)
    with ``knee_forward``, behind it otherwise; FK of the IK still reaches the target."""
    geometry = LegGeometry(knee_forward=knee_forward)
    x, z = workspace_grid(geometry)
    q1, q2 = inverse_kinematics(x, z, geometry)
    knee_x = -geometry.thigh_length_m * np.sin(q1)
    knee_z = -geometry.thigh_length_m * np.cos(q1)
    line_x_at_knee = x * knee_z / z
    assert np.all(knee_x > line_x_at_knee) if knee_forward else np.all(knee_x < line_x_at_knee)
    fx, fz = forward_kinematics(q1, q2, geometry)
    np.testing.assert_allclose(fx, x, atol=1e-9)
    np.testing.assert_allclose(fz, z, atol=1e-9)


def test_knee_is_one_thigh_length_from_hip_and_one_shank_length_from_foot() -> None:
    """The IK angles put the knee where both segments fit."""
    x, z = workspace_grid(GEOMETRY)
    q1, _ = inverse_kinematics(x, z, GEOMETRY)
    knee_x = -GEOMETRY.thigh_length_m * np.sin(q1)
    knee_z = -GEOMETRY.thigh_length_m * np.cos(q1)
    np.testing.assert_allclose(np.hypot(x - knee_x, z - knee_z), GEOMETRY.shank_length_m, atol=1e-9)


@pytest.mark.parametrize(
    ("x", "z", "reach"),
    [
        (0.0, -0.5, "max"),
        (0.2, -0.2, "max"),
        (-0.15, -0.1, "max"),
        (0.3, 0.1, "max"),
        (0.0, -0.01, "min"),
        (0.005, -0.005, "min"),
    ],
)
def test_out_of_reach_targets_are_pulled_onto_the_same_ray(x: float, z: float, reach: str) -> None:
    """Targets beyond reach give finite angles whose foot lies on the target's ray at the reach limit."""
    q1, q2 = inverse_kinematics(np.array([x]), np.array([z]), GEOMETRY)
    assert np.all(np.isfinite(q1)) and np.all(np.isfinite(q2))
    fx, fz = forward_kinematics(q1, q2, GEOMETRY)
    limit = GEOMETRY.max_reach_m if reach == "max" else GEOMETRY.min_reach_m
    assert math.hypot(fx[0], fz[0]) == pytest.approx(limit, abs=1e-9)
    assert math.atan2(fx[0], fz[0]) == pytest.approx(math.atan2(x, z), abs=1e-9)


def test_max_reach_is_one_millimetre_short_of_straight() -> None:
    """max_reach_m = l1 + l2 - 1 mm."""
    assert GEOMETRY.max_reach_m == pytest.approx(GEOMETRY.thigh_length_m + GEOMETRY.shank_length_m - 1e-3)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"thigh_length_m": 0.0},
        {"shank_length_m": -0.08},
        {"min_reach_m": 0.0},
        {"min_reach_m": -0.01},
        {"min_reach_m": 0.2},
        {"nominal_foot_z_m": -0.16},
        {"nominal_foot_x_m": 0.12, "nominal_foot_z_m": -0.12},
    ],
)
def test_geometry_validation(kwargs: dict[str, float]) -> None:
    """Non-positive segments, a bad min reach or an unreachable nominal point raise ConfigError."""
    with pytest.raises(ConfigError):
        LegGeometry(**kwargs)


def test_geometry_rejects_nan_nominal_point() -> None:
    """A NaN nominal point is invalid."""
    with pytest.raises(ConfigError):
        LegGeometry(nominal_foot_x_m=math.nan)


def test_geometry_rejects_nominal_point_inside_min_reach() -> None:
    """A nominal point the IK cannot reach (closer than min_reach_m) is invalid."""
    with pytest.raises(ConfigError):
        LegGeometry(nominal_foot_z_m=-0.01)
