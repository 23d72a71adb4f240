"""The actuator options of issue 27: a motor with a torque-speed envelope (``velocity_limit =
"torque_speed"``), targets ramped between 60 Hz commands (``command_interpolation = "linear"``),
spring end-stops; the default model's trials unchanged; the choices in a model file and a study."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import optuna
import pytest

from bertctl.core.actuator import ActuatorParams, endstop_torque_nm, motor_step_lists, sea_step
from bertctl.core.command_path import CommandPath
from bertctl.core.config import load_gait
from bertctl.core.model import RobotModel, load_model, model_from_dict, write_model
from bertctl.optimize.optimizer import OptimizeRequest, optimize
from bertctl.study.metadata import study_config, study_model
from tests.conftest import run_cli

DT_S = 1e-3
STALL_NM, NO_LOAD_RADPS = 3.0, 8.0
OLD_DEFAULT = "calibrated-tables"  # models/calibrated-tables.toml: the default before the trace fit
EXAMPLE = "torque-speed-example"  # models/torque-speed-example.toml: the options on, not fitted


def _torque_at(velocity_radps: float, error_rad: float, **params: float) -> float:
    """The torque motor 0 gives in one step at this speed, with its reference ``error_rad`` ahead
    (far enough that the servo asks for more than the envelope gives)."""
    actuator = ActuatorParams(
        velocity_limit="torque_speed", stall_torque_nm=STALL_NM, no_load_velocity_radps=NO_LOAD_RADPS, **params
    )
    state = [0.0] * 8 + [error_rad] * 8  # the integral terms, then the references, already set
    theta_dot = [velocity_radps] * 8
    _, _, torques = motor_step_lists([0.0] * 8, theta_dot, [error_rad] * 8, [0.0] * 8, actuator, DT_S, state)
    return torques[0]


# -- the envelope -------------------------------------------------------------------------------
def test_the_envelope_gives_the_stall_torque_at_rest_half_at_half_the_no_load_speed_none_at_it() -> None:
    assert _torque_at(0.0, 1.0) == pytest.approx(STALL_NM)
    assert _torque_at(NO_LOAD_RADPS / 2, 1.0) == pytest.approx(STALL_NM / 2)
    assert _torque_at(NO_LOAD_RADPS, 1.0) == pytest.approx(0.0, abs=1e-12)
    assert _torque_at(-NO_LOAD_RADPS / 2, -1.0) == pytest.approx(-STALL_NM / 2)  # either direction


def test_braking_against_the_motion_gets_the_driver_s_full_torque() -> None:
    """Against the motion the back-EMF helps: the torque limit (4 Nm), above the stall torque,
    bounds the braking, at any speed; beyond the no-load speed even a forward target brakes."""
    assert _torque_at(NO_LOAD_RADPS / 2, -1.0) == pytest.approx(-4.0)
    assert _torque_at(-NO_LOAD_RADPS / 2, 1.0) == pytest.approx(4.0)
    assert _torque_at(3 * NO_LOAD_RADPS, -1.0) == pytest.approx(-4.0)
    assert _torque_at(1.5 * NO_LOAD_RADPS, 1.0) == pytest.approx(-STALL_NM / 2)


def test_the_driver_s_torque_limit_caps_a_stall_torque_above_it() -> None:
    assert _torque_at(0.0, 1.0, max_motor_torque_nm=2.0) == pytest.approx(2.0)


def test_the_motor_runs_at_the_commanded_cap_and_a_load_beyond_its_torque_backdrives_it_past() -> None:
    """The cap moves the reference and the motor follows it at the cap; nothing clamps the motor's
    own velocity, so a spring pulling harder than the 4 Nm limit drives it past the cap (the
    clamped motor stays at it)."""

    def speeds(velocity_limit: str, load_nm: float) -> list[float]:
        actuator = ActuatorParams(velocity_limit=velocity_limit)
        theta, theta_dot, state, seen = [0.0] * 8, [0.0] * 8, [0.0] * 8, []
        for _ in range(1000):
            theta, theta_dot, _ = motor_step_lists(theta, theta_dot, [5.0] * 8, [load_nm] * 8, actuator, DT_S, state)
            seen.append(theta_dot[0])
        return seen

    assert np.median(speeds("torque_speed", 0.0)[200:]) == pytest.approx(4.0, abs=1e-3)
    assert max(speeds("torque_speed", -5.0)) > 6.0 and max(speeds("clamp", -5.0)) == 4.0
    with pytest.raises(ValueError, match="state list"):
        motor_step_lists(
            [0.0] * 8, [0.0] * 8, [5.0] * 8, [0.0] * 8, ActuatorParams(velocity_limit="torque_speed"), DT_S
        )


# -- targets ramped between commands ------------------------------------------------------------
def _targets(interpolation: str, steps: int, period: float = 10.0, delays: list[int] | None = None) -> np.ndarray:
    path = CommandPath(period, delays or [0] * 4, [0.0] * 8, interpolation)
    target, seen = [0.0] * 8, []
    path.command([1.0] * 8)
    for step in range(steps):
        path.deliver(step, target)
        seen.append(list(target))
    return np.array(seen)


def test_a_linear_driver_ramps_to_the_command_over_the_period_and_is_half_way_mid_period() -> None:
    ramped = _targets("linear", 12)[:, 0]
    np.testing.assert_allclose(ramped[:10], np.arange(1, 11) / 10)  # (k + 1) / period of the way
    assert ramped[4] == pytest.approx(0.5)  # mid-period: the midpoint of the old and the new
    assert ramped[-1] == 1.0
    np.testing.assert_array_equal(_targets("hold", 12)[:, 0], 1.0)  # held: there at once


def test_the_ramp_starts_when_the_leg_s_latency_has_passed() -> None:
    ramped = _targets("linear", 20, delays=[0, 3, 0, 0])
    np.testing.assert_array_equal(ramped[:3, 2:4], 0.0)
    assert ramped[3 + 4, 2] == pytest.approx(0.5) and ramped[4, 0] == pytest.approx(0.5)


def test_a_command_before_the_ramp_ends_ramps_on_from_where_the_target_stands() -> None:
    """A period of 16.5 steps ticks at steps 0, 17, 33: the ramp from the second tick is 16 steps
    long, short of its end when the third command arrives."""
    path = CommandPath(16.5, [0] * 4, [0.0] * 8, "linear")
    target = [0.0] * 8
    for step in range(33):
        path.command([1.0 if step < 17 else 2.0] * 8)
        path.deliver(step, target)
    reached = target[0]
    path.command([0.0] * 8)
    path.deliver(33, target)
    assert reached == pytest.approx(1.0 + 16 / 16.5) and target[0] == pytest.approx(reached * (1 - 1 / 16.5))
    with pytest.raises(ValueError, match="interpolation"):
        CommandPath(10.0, [0] * 4, [0.0] * 8, "cubic")


# -- spring end-stops ---------------------------------------------------------------------------
def test_the_end_stop_adds_its_stiffness_beyond_the_deflection_only() -> None:
    params = ActuatorParams(endstop_deflection_rad=1.0, endstop_stiffness_nm_per_rad=20.0)
    assert endstop_torque_nm(0.99, params) == 0.0 and endstop_torque_nm(-0.99, params) == 0.0
    assert endstop_torque_nm(1.1, params) == pytest.approx(2.0)
    assert endstop_torque_nm(-1.1, params) == pytest.approx(-2.0)

    def hip_torque(deflection_rad: float, actuator: ActuatorParams) -> float:
        theta = [deflection_rad if i == 0 else 0.0 for i in range(8)]  # the hip's motor ahead of its joint
        return sea_step(theta, [0.0] * 8, theta, [0.0] * 8, [0.0] * 8, actuator, DT_S)[2][0]

    inside, beyond = hip_torque(0.99, params), hip_torque(1.1, params)
    assert inside == pytest.approx(2.75 * 0.99 - 0.0)
    assert beyond == pytest.approx(2.75 * 1.1 + 20.0 * 0.1)  # the spring's torque jumps to the stop's slope
    assert hip_torque(1.1, ActuatorParams()) == pytest.approx(2.75 * 1.1)  # off by default


def test_a_stiff_end_stop_tightens_the_stable_physics_step() -> None:
    free = ActuatorParams().stable_physics_step_s(164.0)
    stopped = ActuatorParams(endstop_stiffness_nm_per_rad=25.0).stable_physics_step_s(164.0)
    assert stopped < free and stopped == pytest.approx(0.5 / (164.0 * math.sqrt(27.75 / 2.75)))


# -- the default model's trials, unchanged ------------------------------------------------------
# The default model of the time (calibrated, now calibrated-tables), the hand-tuned trot of the time
# (now hand-tuned-guessed), seed 3, 1 s: measured on main at df16e8f, before the options existed
# (speed, R, peak joint velocity, reward). A model file written before the options replays as then.
MAIN_DF16E8F = (0.13172059049896526, 1.2067809091417188, 7.332876627144701, 7.78628220369709)


def _short_trot(model: RobotModel) -> tuple[float, float, float, float]:
    from bertctl.robot.factory import sim_backend
    from bertctl.robot.trial import TrialSettings, run_trial

    gait, sim = load_gait("trot"), sim_backend(model)
    try:
        params = gait.param_sets["hand-tuned-guessed"]
        result = run_trial(gait, params, sim, seed=3, settings=TrialSettings(duration_s=1.0))
    finally:
        sim.close()
    return result.speed_mps, result.mean_ratio, result.max_joint_velocity_radps, result.reward


@pytest.mark.sim
def test_the_old_default_model_s_trial_is_main_s_digit_for_digit_and_the_explicit_old_choices_s(
    tmp_path: Path,
) -> None:
    assert _short_trot(load_model(OLD_DEFAULT)) == MAIN_DF16E8F
    path = tmp_path / "explicit.toml"
    text = Path(load_model(OLD_DEFAULT).source).read_text()
    text = text.replace("[actuator]\n", '[actuator]\nvelocity_limit = "clamp"\nendstop_stiffness_nm_per_rad = 0.0\n')
    path.write_text(text.replace("[command]\n", '[command]\ncommand_interpolation = "hold"\n'))
    assert _short_trot(load_model(str(path))) == MAIN_DF16E8F


def test_an_old_model_s_provenance_holds_none_of_the_new_fields() -> None:
    from bertctl.robot.factory import robot_description

    description = robot_description(load_model(OLD_DEFAULT))
    new = {"command_interpolation", "stall_torque_nm", "no_load_velocity_radps", "endstop_deflection_rad"}
    assert not new & (set(description["model"]) | set(description["actuator"]))
    assert "velocity_limit" not in description["model"] and description["actuator"]["velocity_limit"] == "clamp"


# -- the choices in a model file, a trial and a study ------------------------------------------
@pytest.mark.sim
def test_the_example_model_trots_5_s_without_nan() -> None:
    from bertctl.robot.factory import sim_backend
    from bertctl.robot.trial import run_trial

    model = load_model(EXAMPLE)
    assert (model.velocity_limit, model.command_interpolation) == ("torque_speed", "linear")
    gait, sim = load_gait("trot"), sim_backend(model)
    try:
        result = run_trial(gait, gait.hand_tuned, sim, seed=0, record=True)
    finally:
        sim.close()
    assert result.duration_s == 5.0 and not result.fell
    assert all(np.isfinite(values).all() for values in result.trajectory.values())
    assert result.max_motor_velocity_radps < model.no_load_velocity_radps


def test_a_study_records_the_choices_and_rebuilds_the_model(tmp_path: Path) -> None:
    model = load_model(EXAMPLE)
    db = tmp_path / "study.db"
    optimize(OptimizeRequest(gait="trot", trials=1, storage=str(db), backend="fake", model=model))
    study = optuna.load_study(study_name="trot", storage=f"sqlite:///{db}")
    stored = study_config(study)["robot"]
    assert stored["model"]["velocity_limit"] == "torque_speed"
    assert stored["model"]["command_interpolation"] == "linear"
    assert stored["actuator"]["endstop_stiffness_nm_per_rad"] == 10.0
    assert study_model(study) == (model, False)
    written = load_model(str(write_model(model, tmp_path / "again.toml")))
    assert written == model and model_from_dict(model.as_dict()) == model


# -- bad input ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("line", "message"),
    [
        ('[actuator]\nvelocity_limit = "soft"\n', "velocity_limit must be one of"),
        ('[command]\ncommand_interpolation = "cubic"\n', "command_interpolation must be one of"),
        ("[actuator]\nno_load_velocity_radps = 0.0\n", "no_load_velocity_radps=0 is outside"),
        ("[actuator]\nno_load_velocity_radps = -3.0\n", "no_load_velocity_radps=-3 is outside"),
        ("[actuator]\nendstop_stiffness_nm_per_rad = -1.0\n", "endstop_stiffness_nm_per_rad=-1 is outside"),
        ('[actuator]\ncommand_interpolation = "linear"\n', "it belongs in [command]"),
    ],
)
def test_a_bad_choice_or_envelope_is_one_line_and_exit_2(
    tmp_path: Path, capfd: pytest.CaptureFixture[str], line: str, message: str
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(line)
    code, out, err = run_cli(capfd, "simulate", "trot", "--model", str(path), "--seconds", "0.1")
    lines = [text for text in err.splitlines() if text.strip()]
    assert code == 2 and out == "" and len(lines) == 1 and message in lines[0], err


def test_the_actuator_refuses_a_no_load_speed_of_zero() -> None:
    with pytest.raises(Exception, match="no_load_velocity_radps"):
        replace(ActuatorParams(), no_load_velocity_radps=0.0)
