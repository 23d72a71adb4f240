"""Tests of the series-elastic actuator model and the paper/URDF coordinate maps."""

import itertools
import math

import numpy as np
import pytest

from bertctl.core.actuator import (
    HIP,
    KNEE,
    ActuatorParams,
    motor_step,
    paper_from_urdf,
    paper_torques_from_urdf,
    spring_torque_nm,
    urdf_from_paper,
    urdf_torques_from_paper,
)
from bertctl.errors import ConfigError

PARAMS = ActuatorParams()
DT_S = 1e-3


def test_spring_torque_is_hookes_law() -> None:
    """Eq. torque: tau = k (theta - q), elementwise."""
    rng = np.random.default_rng(0)
    theta, q = rng.normal(size=8), rng.normal(size=8)
    tau = spring_torque_nm(theta, q, 2.75)
    for i in range(8):
        assert tau[i] == pytest.approx(2.75 * (theta[i] - q[i]), rel=1e-15, abs=0)
    np.testing.assert_array_equal(spring_torque_nm(q, q, 2.75), 0.0)


def test_velocity_and_torque_caps_hold_for_any_input() -> None:
    """|theta_dot| <= max velocity and |torque| <= max torque, for huge targets and loads, every step."""
    rng = np.random.default_rng(1)
    for trial in range(20):
        params = ActuatorParams(
            max_motor_velocity_radps=float(rng.uniform(0.5, 10.0)),
            max_motor_torque_nm=float(rng.uniform(0.5, 10.0)),
        )
        theta = rng.normal(size=8)
        theta_dot = rng.uniform(-1, 1, size=8) * params.max_motor_velocity_radps
        scale = 10.0 ** rng.uniform(-2, 9)
        for _ in range(50):
            target = rng.normal(size=8) * scale
            load = rng.normal(size=8) * scale
            dt = float(rng.uniform(1e-5, 1e-2)) if trial % 2 else DT_S
            theta, theta_dot, torque = motor_step(theta, theta_dot, target, load, params, dt)
            assert np.all(np.abs(theta_dot) <= params.max_motor_velocity_radps)
            assert np.all(np.abs(torque) <= params.max_motor_torque_nm)


def test_position_change_per_step_is_bounded_by_velocity_cap() -> None:
    """theta moves by at most max_velocity * dt per step."""
    theta = np.zeros(8)
    new_theta, _, _ = motor_step(theta, np.zeros(8), np.full(8, 1e6), np.full(8, -1e6), PARAMS, DT_S)
    assert np.all(np.abs(new_theta - theta) <= PARAMS.max_motor_velocity_radps * DT_S + 1e-15)


def test_unloaded_motor_converges_to_target() -> None:
    """With no load the servo settles on its target (within 1e-6 rad after 2 s)."""
    rng = np.random.default_rng(2)
    target = rng.uniform(-1.5, 1.5, size=8)
    theta, theta_dot = np.zeros(8), np.zeros(8)
    dt = 1e-4
    for _ in range(round(2.0 / dt)):
        theta, theta_dot, _ = motor_step(theta, theta_dot, target, np.zeros(8), PARAMS, dt)
    np.testing.assert_allclose(theta, target, atol=1e-6)
    np.testing.assert_allclose(theta_dot, 0.0, atol=1e-4)


def test_unsaturated_step_is_semi_implicit_euler_of_the_servo() -> None:
    """Below the caps, one step is v' = v + dt/J (kp e - kd v - load), theta' = theta + dt v'."""
    theta, theta_dot = np.full(8, 0.1), np.full(8, 0.2)
    target, load = np.full(8, 0.105), np.full(8, 0.05)
    new_theta, new_dot, torque = motor_step(theta, theta_dot, target, load, PARAMS, DT_S)
    expected_torque = PARAMS.servo_kp_nm_per_rad * 0.005 - PARAMS.servo_kd_nms_per_rad * 0.2
    expected_dot = 0.2 + DT_S / PARAMS.rotor_inertia_kgm2 * (expected_torque - 0.05)
    assert abs(expected_torque) < PARAMS.max_motor_torque_nm
    assert abs(expected_dot) < PARAMS.max_motor_velocity_radps
    np.testing.assert_allclose(torque, expected_torque, rtol=1e-12)
    np.testing.assert_allclose(new_dot, expected_dot, rtol=1e-12)
    np.testing.assert_allclose(new_theta, 0.1 + DT_S * expected_dot, rtol=1e-12)


def test_motor_step_leaves_inputs_unchanged() -> None:
    """motor_step returns new arrays; the caller's state is not modified in place."""
    theta, theta_dot = np.full(8, 0.1), np.full(8, 3.9)
    target, load = np.full(8, 5.0), np.full(8, -2.0)
    copies = [a.copy() for a in (theta, theta_dot, target, load)]
    motor_step(theta, theta_dot, target, load, PARAMS, DT_S)
    for original, copy in zip((theta, theta_dot, target, load), copies, strict=True):
        np.testing.assert_array_equal(original, copy)


POSITIVE = (
    "stiffness_nm_per_rad",
    "max_motor_velocity_radps",
    "max_motor_torque_nm",
    "rotor_inertia_kgm2",
    "servo_kp_nm_per_rad",
)


@pytest.mark.parametrize("name", POSITIVE)
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf])
def test_params_must_be_positive(name: str, value: float) -> None:
    """Non-positive or non-finite values raise ConfigError."""
    with pytest.raises(ConfigError):
        ActuatorParams(**{name: value})


@pytest.mark.parametrize("name", POSITIVE)
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan])
def test_rigid_params_must_be_positive(name: str, value: float) -> None:
    """The rigid ablation's parameters are validated the same way."""
    with pytest.raises(ConfigError):
        ActuatorParams(rigid=True, **{name: value})


def test_defaults_are_the_papers_elastic_actuator() -> None:
    """Defaults: springs (not rigid) of about 2.75 Nm/rad, 4 rad/s and 4 Nm motor caps; rigid is opt-in."""
    assert not PARAMS.rigid
    assert PARAMS.stiffness_nm_per_rad == pytest.approx(2.75)
    assert PARAMS.max_motor_velocity_radps == pytest.approx(4.0)
    assert PARAMS.max_motor_torque_nm == pytest.approx(4.0)
    assert ActuatorParams(rigid=True).rigid


@pytest.mark.parametrize("name", ["servo_kd_nms_per_rad", "joint_damping_nms_per_rad"])
def test_damping_must_be_non_negative(name: str) -> None:
    """Damping may be zero but not negative or NaN."""
    assert getattr(ActuatorParams(**{name: 0.0}), name) == 0.0
    for value in (-0.1, math.nan):
        with pytest.raises(ConfigError):
            ActuatorParams(**{name: value})


def test_paper_urdf_maps_are_inverse() -> None:
    """urdf_from_paper(paper_from_urdf(q)) = q and the other way round."""
    rng = np.random.default_rng(3)
    for _ in range(10):
        q = rng.normal(size=8)
        np.testing.assert_allclose(urdf_from_paper(paper_from_urdf(q)), q, atol=1e-15)
        np.testing.assert_allclose(paper_from_urdf(urdf_from_paper(q)), q, atol=1e-15)
        np.testing.assert_allclose(paper_torques_from_urdf(urdf_torques_from_paper(q)), q, atol=1e-15)
        np.testing.assert_allclose(urdf_torques_from_paper(paper_torques_from_urdf(q)), q, atol=1e-15)


def test_paper_knee_is_absolute_shank_angle() -> None:
    """The paper's knee coordinate is hip + relative knee (the shank against the trunk)."""
    q_urdf = np.arange(8, dtype=float) * 0.1
    q_paper = paper_from_urdf(q_urdf)
    np.testing.assert_allclose(q_paper[HIP], q_urdf[HIP])
    np.testing.assert_allclose(q_paper[KNEE], q_urdf[HIP] + q_urdf[KNEE])
    np.testing.assert_array_equal(q_urdf, np.arange(8) * 0.1)  # input not modified


def test_torque_map_conserves_virtual_work() -> None:
    """tau_paper . qdot_paper = Q_urdf . qdot_urdf for random torques and velocities."""
    rng = np.random.default_rng(4)
    for _ in range(20):
        tau_paper = rng.normal(size=8)
        qdot_urdf = rng.normal(size=8)
        qdot_paper = paper_from_urdf(qdot_urdf)
        q_urdf = urdf_torques_from_paper(tau_paper)
        assert float(tau_paper @ qdot_paper) == pytest.approx(float(q_urdf @ qdot_urdf), rel=1e-12, abs=1e-12)


def test_torque_map_is_transpose_of_coordinate_map() -> None:
    """The matrix of urdf_torques_from_paper is the transpose of that of paper_from_urdf."""
    eye = np.eye(8)
    coordinate_map = np.column_stack([paper_from_urdf(e) for e in eye])
    torque_map = np.column_stack([urdf_torques_from_paper(e) for e in eye])
    np.testing.assert_array_equal(torque_map, coordinate_map.T)


def spring_frequency_radps(params: ActuatorParams, inertia_kgm2: float) -> float:
    """sqrt(k / I): the natural frequency of a spring on a link of inertia I."""
    return math.sqrt(params.stiffness_nm_per_rad / inertia_kgm2)


def servo_frequency_radps(params: ActuatorParams) -> float:
    """sqrt((kp + k) / J): the natural frequency of the motor servo against its spring."""
    return math.sqrt((params.servo_kp_nm_per_rad + params.stiffness_nm_per_rad) / params.rotor_inertia_kgm2)


def test_stable_physics_step_decreases_with_stiffness() -> None:
    """A stiffer spring needs a shorter physics step."""
    inertia = 1e-4
    stiffnesses = [0.5, 1.0, 2.75, 10.0, 100.0, 1000.0]
    params = [ActuatorParams(stiffness_nm_per_rad=k) for k in stiffnesses]
    steps = [p.stable_physics_step_s(spring_frequency_radps(p, inertia)) for p in params]
    assert all(a > b for a, b in itertools.pairwise(steps))


@pytest.mark.parametrize("inertia_kgm2", [2e-4, 1.0])
def test_stable_physics_step_keeps_dt_omega_at_half(inertia_kgm2: float) -> None:
    """dt * omega <= 0.5 for spring and servo, with equality for the faster one."""
    params = ActuatorParams(stiffness_nm_per_rad=50.0)
    spring = spring_frequency_radps(params, inertia_kgm2)
    servo = servo_frequency_radps(params)
    dt = params.stable_physics_step_s(spring)
    assert dt * max(spring, servo) == pytest.approx(0.5)
    assert dt * spring <= 0.5 + 1e-12 and dt * servo <= 0.5 + 1e-12


def test_stable_physics_step_follows_a_fast_spring() -> None:
    """A spring frequency above the servo's sets the step: doubling it halves the step."""
    params = ActuatorParams()
    fast = 10 * servo_frequency_radps(params)
    assert params.stable_physics_step_s(2 * fast) == pytest.approx(0.5 * params.stable_physics_step_s(fast))
    assert params.stable_physics_step_s(fast) == pytest.approx(0.5 / fast)


def test_stable_physics_step_keeps_the_servo_stable() -> None:
    """At the returned step, the unloaded servo settles instead of diverging."""
    params = ActuatorParams()
    dt = params.stable_physics_step_s(spring_frequency_radps(params, 1e-2))
    theta, theta_dot = np.zeros(8), np.zeros(8)
    target = np.full(8, 0.05)
    for _ in range(round(0.5 / dt)):
        theta, theta_dot, _ = motor_step(theta, theta_dot, target, np.zeros(8), params, dt)
    np.testing.assert_allclose(theta, target, atol=1e-6)
