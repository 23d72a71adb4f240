"""The servo's velocity limit (``velocity_limit``): the default clamp, and the opt-in reference slewed
at the cap, in the pure actuator model and in the robot model's files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bertctl.core.actuator import ActuatorParams, motor_step, motor_step_lists
from bertctl.core.model import RobotModel, load_model, model_from_dict, write_model
from bertctl.errors import ConfigError

DT_S = 1e-3
# the calibrated model's servo (models/calibrated.toml), against which the chatter was found
SERVO = {"servo_kp_nm_per_rad": 235.0, "servo_kd_nms_per_rad": 1.57, "servo_ki_nm_per_rad_s": 1273.0}


def _staircase_velocities(velocity_limit: str, load_nm: float) -> np.ndarray:
    """Motor velocity (1 kHz, 1 s) tracking a ramp of 3.6 rad/s held in 60 Hz steps (the robot's
    command path), under a constant load."""
    params = ActuatorParams(**SERVO, velocity_limit=velocity_limit)
    theta, theta_dot, state = [0.0] * 8, [0.0] * 8, [0.0] * 8
    velocities = []
    for k in range(1000):
        target = 3.6 * int(k * 60 / 1000) / 60
        theta, theta_dot, _ = motor_step_lists(theta, theta_dot, [target] * 8, [load_nm] * 8, params, DT_S, state)
        velocities.append(theta_dot[0])
    return np.array(velocities[200:])  # after the start-up


@pytest.mark.parametrize("load_nm", [0.0, 1.0, 2.0])
def test_the_reference_holds_a_plateau_where_the_clamp_chatters(load_nm: float) -> None:
    """60 Hz steps of a target moving at 90% of the cap: the clamped servo drops towards half the cap
    at every step, the profiled one stays near the mean speed, never above the cap."""
    clamped = _staircase_velocities("clamp", load_nm)
    profiled = _staircase_velocities("reference", load_nm)
    assert clamped.min() < 2.5
    assert profiled.min() > 3.0 and profiled.max() <= 4.0
    assert profiled.mean() == pytest.approx(3.6, abs=0.05)


def test_the_reference_moves_at_most_the_cap_a_step_and_reaches_the_target() -> None:
    params = ActuatorParams(**SERVO, velocity_limit="reference")
    theta, theta_dot, state = [0.1] * 8, [0.0] * 8, [0.0] * 8
    target = [1.0, -1.0, 0.5, -0.5, 0.1, 2.0, -2.0, 0.0]
    references = [theta[:]]
    for _ in range(3000):
        theta, theta_dot, _ = motor_step_lists(theta, theta_dot, target, [0.0] * 8, params, DT_S, state)
        references.append(state[8:])
    steps = np.abs(np.diff(np.array(references), axis=0))
    assert len(state) == 16 and steps.max() <= 4.0 * DT_S + 1e-12
    np.testing.assert_allclose(references[-1], target, atol=1e-12)
    np.testing.assert_allclose(theta, target, atol=1e-3)


def test_a_fresh_state_restarts_the_reference_at_the_motor() -> None:
    """The backend resets the servo with ``[0.0] * 8``: the reference starts where the motor stands,
    so the first step asks for no more than the cap."""
    params = ActuatorParams(velocity_limit="reference")
    state = [0.0] * 8
    motor_step_lists([0.3] * 8, [0.0] * 8, [5.0] * 8, [0.0] * 8, params, DT_S, state)
    np.testing.assert_allclose(state[8:], 0.3 + 4.0 * DT_S, rtol=0, atol=1e-15)


def test_the_clamp_keeps_the_integral_state_only() -> None:
    params = ActuatorParams(**SERVO)
    state = [0.0] * 8
    motor_step(np.zeros(8), np.zeros(8), np.ones(8), np.zeros(8), params, DT_S, state)
    assert len(state) == 8 and state[0] == pytest.approx(1273.0 * DT_S)


def test_the_reference_needs_a_state_list() -> None:
    with pytest.raises(ValueError, match="state"):
        motor_step(np.zeros(8), np.zeros(8), np.ones(8), np.zeros(8), ActuatorParams(velocity_limit="reference"), DT_S)


def test_an_unknown_velocity_limit_is_refused() -> None:
    with pytest.raises(ConfigError, match="velocity_limit"):
        ActuatorParams(velocity_limit="soft")
    with pytest.raises(ConfigError, match="velocity_limit"):
        RobotModel(velocity_limit="soft")


def test_a_model_file_sets_the_velocity_limit_and_refuses_an_unknown_one(tmp_path: Path) -> None:
    path = tmp_path / "profiled.toml"
    path.write_text('[actuator]\nvelocity_limit = "reference"\nservo_kp_nm_per_rad = 90.0\n')
    model = load_model(str(path))
    assert model.velocity_limit == "reference" and model.servo_kp_nm_per_rad == 90.0
    assert ActuatorParams.from_model(model).velocity_limit == "reference"
    path.write_text('[actuator]\nvelocity_limit = "soft"\n')
    with pytest.raises(ConfigError, match="velocity_limit"):
        load_model(str(path))
    path.write_text('[geometry]\nvelocity_limit = "reference"\n')
    with pytest.raises(ConfigError, match=r"belongs in \[actuator\]"):
        load_model(str(path))


def test_the_velocity_limit_survives_the_file_and_the_stored_form(tmp_path: Path) -> None:
    model = RobotModel(velocity_limit="reference", servo_ki_nm_per_rad_s=400.0)
    loaded = load_model(str(write_model(model, tmp_path / "v3.toml")))
    assert loaded == model and loaded.velocity_limit == "reference"
    assert model_from_dict(model.as_dict()) == model


def test_a_default_model_stores_what_it_stored_before_the_choice_existed() -> None:
    """Studies compare their stored base model with the model's ``as_dict``: the default clamp is
    left out of it, and a stored form without it is the clamp."""
    stored = RobotModel().as_dict()
    assert "velocity_limit" not in stored
    assert model_from_dict(stored).velocity_limit == "clamp"
    assert ActuatorParams.from_model(load_model("calibrated-tables")).velocity_limit == "clamp"  # the old default
    assert ActuatorParams.from_model(load_model("calibrated")).velocity_limit == "torque_speed"  # the trace fit
