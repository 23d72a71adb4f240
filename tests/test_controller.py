"""Tests of the open-loop chain CPG -> foot targets (+ residual) -> IK -> motor targets."""

import math

import numpy as np
import pytest

from bertctl.core import cpg
from bertctl.core.actuator import HIP, KNEE
from bertctl.core.controller import CpgController, FootTargets, motor_targets_rad
from bertctl.core.gaits import phase_bias_matrix_rad, phase_offsets_rad
from bertctl.core.kinematics import LegGeometry, inverse_kinematics
from bertctl.errors import UnknownNameError

GEOMETRY = LegGeometry()
TROT = cpg.CpgParams(
    ground_clearance_m=0.034,
    ground_penetration_m=0.014,
    step_length_m=0.025,
    omega_swing_radps=math.pi / 0.14,
    omega_stance_radps=math.pi / 0.14,
)


def running_controller(steps: int = 40) -> CpgController:
    """A trot controller advanced by ``steps`` periods."""
    controller = CpgController("trot", TROT, GEOMETRY)
    for _ in range(steps):
        controller.step()
    return controller


def ik_layout(x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """IK of four feet, laid out as [hip, knee] per leg."""
    q1, q2 = inverse_kinematics(x, z, GEOMETRY)
    out = np.empty(8)
    out[HIP], out[KNEE] = q1, q2
    return out


def test_motor_targets_without_residual_are_ik_of_cpg_feet() -> None:
    """Motor targets are IK(q1, q2) of each leg in [FR_hip, FR_knee, FL_hip, ...] order."""
    feet = running_controller().foot_targets()
    targets = motor_targets_rad(feet, GEOMETRY)
    assert targets.shape == (8,)
    for leg in range(4):
        q1, q2 = inverse_kinematics(feet.x_m[leg], feet.z_m[leg], GEOMETRY)
        assert targets[2 * leg] == pytest.approx(float(q1), abs=1e-12)
        assert targets[2 * leg + 1] == pytest.approx(float(q2), abs=1e-12)


def test_residual_changes_targets_by_ik_difference() -> None:
    """targets(cpg, residual) - targets(cpg) = IK(cpg + residual) - IK(cpg) (eq. cpg_rl)."""
    feet = running_controller().foot_targets()
    rng = np.random.default_rng(0)
    residual = FootTargets(x_m=rng.uniform(-0.01, 0.01, 4), z_m=rng.uniform(-0.01, 0.01, 4))
    without = motor_targets_rad(feet, GEOMETRY)
    with_residual = motor_targets_rad(feet, GEOMETRY, residual)
    assert np.all(np.abs(with_residual - without).reshape(4, 2).max(axis=1) > 1e-4)
    expected = ik_layout(feet.x_m + residual.x_m, feet.z_m + residual.z_m) - ik_layout(feet.x_m, feet.z_m)
    np.testing.assert_allclose(with_residual - without, expected, atol=1e-12)


def test_residual_on_one_leg_moves_only_that_leg() -> None:
    """A residual on FL changes FL's two motors and no other."""
    feet = running_controller().foot_targets()
    residual = FootTargets(x_m=np.array([0.0, 0.01, 0.0, 0.0]), z_m=np.zeros(4))
    change = motor_targets_rad(feet, GEOMETRY, residual) - motor_targets_rad(feet, GEOMETRY)
    assert np.all(np.abs(change[2:4]) > 1e-4)
    np.testing.assert_array_equal(np.delete(change, [2, 3]), 0.0)


def test_zero_residual_changes_nothing() -> None:
    """A residual of zeros gives exactly the residual-free targets."""
    feet = running_controller().foot_targets()
    zeros = FootTargets(x_m=np.zeros(4), z_m=np.zeros(4))
    np.testing.assert_array_equal(motor_targets_rad(feet, GEOMETRY, zeros), motor_targets_rad(feet, GEOMETRY))


def test_motor_targets_do_not_modify_inputs() -> None:
    """The CPG's foot targets are not changed by adding a residual."""
    feet = running_controller().foot_targets()
    x, z = feet.x_m.copy(), feet.z_m.copy()
    motor_targets_rad(feet, GEOMETRY, FootTargets(x_m=np.full(4, 0.01), z_m=np.full(4, 0.01)))
    np.testing.assert_array_equal(feet.x_m, x)
    np.testing.assert_array_equal(feet.z_m, z)


@pytest.mark.parametrize("pattern", ["trot", "pronk"])
def test_standing_targets_are_ik_of_nominal_point(pattern: str) -> None:
    """Every leg stands at IK(nominal point), which is q1 = -30 deg, q2 = +30 deg by default (knees forward)."""
    controller = CpgController(pattern, TROT, GEOMETRY)
    targets = controller.standing_targets_rad()
    q1, q2 = inverse_kinematics(GEOMETRY.nominal_foot_x_m, GEOMETRY.nominal_foot_z_m, GEOMETRY)
    np.testing.assert_allclose(targets[HIP], float(q1), atol=1e-12)
    np.testing.assert_allclose(targets[KNEE], float(q2), atol=1e-12)
    np.testing.assert_allclose(targets[HIP], math.radians(-30.0), atol=1e-9)
    np.testing.assert_allclose(targets[KNEE], math.radians(30.0), atol=1e-9)


def test_standing_targets_follow_a_custom_nominal_point() -> None:
    """A geometry with another nominal point gives that point's IK."""
    geometry = LegGeometry(nominal_foot_x_m=0.01, nominal_foot_z_m=-0.12)
    targets = CpgController("trot", TROT, geometry).standing_targets_rad()
    q1, q2 = inverse_kinematics(0.01, -0.12, geometry)
    np.testing.assert_allclose(targets[HIP], float(q1), atol=1e-12)
    np.testing.assert_allclose(targets[KNEE], float(q2), atol=1e-12)


def test_step_advances_state_by_one_rk4_step() -> None:
    """step() replaces the state with rk4_step(state) at dt = 1 / rate and returns its foot targets."""
    settings = cpg.CpgSettings(rate_hz=100.0)
    controller = CpgController("trot", TROT, GEOMETRY, settings)
    assert controller.dt_s == pytest.approx(0.01)
    before = controller.state
    feet = controller.step()
    expected = cpg.rk4_step(before, TROT, settings, phase_bias_matrix_rad("trot"), 0.01)
    np.testing.assert_allclose(controller.state.rho, expected.rho, atol=1e-15)
    np.testing.assert_allclose(controller.state.phi_rad, expected.phi_rad, atol=1e-15)
    assert np.all(controller.state.rho > before.rho)
    assert not np.allclose(controller.state.phi_rad, before.phi_rad)
    now = controller.foot_targets()
    np.testing.assert_array_equal(feet.x_m, now.x_m)
    np.testing.assert_array_equal(feet.z_m, now.z_m)


def test_foot_targets_are_nominal_plus_cpg_offsets() -> None:
    """foot_targets() = nominal point + eq. cpg_traj of the current state."""
    controller = running_controller(25)
    dx, dz = cpg.foot_offsets_m(controller.state, TROT)
    feet = controller.foot_targets()
    np.testing.assert_allclose(feet.x_m, GEOMETRY.nominal_foot_x_m + dx, atol=1e-15)
    np.testing.assert_allclose(feet.z_m, GEOMETRY.nominal_foot_z_m + dz, atol=1e-15)


def test_reset_returns_to_initial_state() -> None:
    """reset() puts the oscillators back at small amplitude and the gait's offsets."""
    controller = running_controller(30)
    controller.reset()
    start = cpg.initial_state(phase_offsets_rad("trot"), controller.settings)
    np.testing.assert_array_equal(controller.state.rho, start.rho)
    np.testing.assert_array_equal(controller.state.phi_rad, start.phi_rad)


def test_unknown_pattern_raises() -> None:
    """A controller for an unknown pattern is an UnknownNameError."""
    with pytest.raises(UnknownNameError):
        CpgController("gallop", TROT, GEOMETRY)


def test_the_clock_scale_slows_the_cpg_like_the_authors_loop() -> None:
    """clock_scale 0.9 (3 CPG steps of 5 ms per 16.7 ms control step) runs 0.9x as many cycles
    in the same number of steps."""
    from bertctl.core.cpg import CpgSettings

    real = CpgController("trot", TROT, GEOMETRY)
    slow = CpgController("trot", TROT, GEOMETRY, CpgSettings(clock_scale=0.9))
    assert _cycles(slow) / _cycles(real) == pytest.approx(0.9, abs=0.01)


def _cycles(controller: CpgController) -> float:
    """Full cycles of leg 0 in 2,000 steps (10 s) from the controller's reset."""
    controller.reset()
    previous = controller.state.phi_rad[0]
    total = 0.0
    for _ in range(2000):
        controller.step()
        now = controller.state.phi_rad[0]
        total += (now - previous) % (2 * math.pi)
        previous = now
    return total / (2 * math.pi)
