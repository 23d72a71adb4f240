"""The robot model file and the command path: pure, no simulator."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from bertctl.core.command_path import CommandPath
from bertctl.core.model import (
    DEFAULT_MODEL,
    MODEL_PARAMETERS,
    RobotModel,
    load_model,
    model_from_dict,
    model_names,
    write_model,
)
from bertctl.core.noise import NoiseSettings, sample_noise
from bertctl.errors import ConfigError, UnknownNameError


def test_the_default_model_ships_and_loads() -> None:
    assert DEFAULT_MODEL in model_names()
    model = load_model()
    assert model.name == DEFAULT_MODEL
    assert model.stiffness_nm_per_rad == 2.75  # paper, eq. torque
    assert model.max_motor_velocity_radps == 4.0  # paper: the safety cap
    assert model.trunk_mass_kg + 4 * model.leg_mass_kg == pytest.approx(3.1)


def test_every_shipped_model_file_is_valid() -> None:
    for name in model_names():
        assert load_model(name).parameters().keys() == MODEL_PARAMETERS.keys()


def test_write_then_load_gives_the_same_model(tmp_path: Path) -> None:
    model = RobotModel(
        spring_damping_nms_per_rad=0.031, command_hz=60.0, friction_hl=0.7, knee_forward=False, description='say "hi"'
    )
    path = write_model(model, tmp_path / "mine.toml", comments={"command_hz": "the authors' loop"})
    loaded = load_model(str(path))
    assert loaded == model and loaded.name == "mine" and loaded.description == 'say "hi"'
    assert "# the authors' loop" in path.read_text()


def test_the_nominal_model_is_the_first_guess_with_knees_to_the_rear() -> None:
    nominal = load_model("nominal")
    assert not nominal.knee_forward and not nominal.geometry().knee_forward
    assert nominal.command_hz == 200.0 and nominal.cpg_clock_scale == 1.0


def test_the_stored_form_rebuilds_the_model() -> None:
    model = RobotModel(servo_kp_nm_per_rad=90.0, name="fitted")
    rebuilt = model_from_dict(model.as_dict())
    assert rebuilt == model and rebuilt.name == "fitted"


def test_the_hips_width_is_a_geometry_parameter_stored_only_when_moved(tmp_path: Path) -> None:
    """A lab sets its robot's width in ``[geometry]``; models and studies from before the
    parameter existed keep their stored form (the URDF's 0.09 m is left out of it)."""
    narrow = RobotModel(hip_half_width_m=0.06, name="narrow")
    assert load_model(str(write_model(narrow, tmp_path / "narrow.toml"))) == narrow
    assert "[geometry]\nhip_half_width_m = 0.06" in (tmp_path / "narrow.toml").read_text()
    assert model_from_dict(narrow.as_dict()) == narrow
    assert "hip_half_width_m" not in RobotModel().as_dict()
    assert model_from_dict(RobotModel().as_dict()).hip_half_width_m == 0.09


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[actuator]\nstiffnes_nm_per_rad = 3\n", "unknown model parameter 'stiffnes_nm_per_rad'"),
        ("[contact]\ncommand_hz = 60\n", "belongs in [command]"),
        ("[motor]\nx = 1\n", "unknown section [motor]"),
        ("[command]\ncommand_hz = 0\n", "outside"),
        ("[actuator]\nservo_kp_nm_per_rad = nan\n", "finite number"),
        ("[actuator]\nservo_kp_nm_per_rad = true\n", "finite number"),
        ("[contact]\ncontact_damping_ns_per_m = 5\n", "needs a contact_stiffness"),
        ("[actuator\n", "cannot read model file"),
        ("[geometry]\nhip_half_width_m = 0.01\n", "outside"),
        ("[mass]\nhip_half_width_m = 0.06\n", "belongs in [geometry]"),
    ],
)
def test_a_broken_model_file_is_refused_with_its_reason(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "broken.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("(", r"\(")):
        load_model(str(path))


def test_an_unknown_model_name_lists_the_known_ones() -> None:
    with pytest.raises(UnknownNameError, match=r"unknown model 'no-such'.*nominal"):
        load_model("no-such")
    with pytest.raises(UnknownNameError, match="unknown model parameter 'mass'"):
        RobotModel().with_parameters({"mass": 1.0})


# -- the command path ------------------------------------------------------------------------
def _drive(path: CommandPath, steps: int, command_every: int = 1) -> list[list[float]]:
    """Command the step number as every target; the motors' targets after each step."""
    target = [0.0] * 8
    seen = []
    for step in range(steps):
        if step % command_every == 0:
            path.command([float(step)] * 8)
        path.deliver(step, target)
        seen.append(list(target))
    return seen


def test_the_driver_holds_each_command_for_its_period() -> None:
    seen = _drive(CommandPath(1000 / 60, [0] * 4, [0.0] * 8), 100)
    values = [row[0] for row in seen]
    # ticks at 0, 16.7, 33.3, 50, ...: the motors see the command of the tick's step, held
    assert sorted(set(values)) == [0.0, 17.0, 34.0, 50.0, 67.0, 84.0]
    assert values[16] == 0.0 and values[17] == 17.0


def test_each_leg_receives_commands_after_its_own_latency() -> None:
    seen = _drive(CommandPath(5, [0, 2, 4, 7], [0.0] * 8), 40)
    for leg, delay in enumerate([0, 2, 4, 7]):
        column = [row[2 * leg] for row in seen]
        for step, value in enumerate(column):
            latest_tick = max(t for t in range(0, 40, 5) if t + delay <= step) if step >= delay else None
            assert value == (float(latest_tick) if latest_tick is not None else 0.0), (leg, step)
        assert [row[2 * leg + 1] for row in seen] == column  # hip and knee of a leg together


def test_restarting_the_clock_ticks_at_once() -> None:
    path = CommandPath(10, [0] * 4, [0.0] * 8)
    target = [0.0] * 8
    for step in range(25):
        path.deliver(step, target)
    path.restart_clock()
    path.command([5.0] * 8)
    path.deliver(0, target)
    assert target == [5.0] * 8


# -- per-leg variation -----------------------------------------------------------------------
def test_the_trial_noise_varies_each_leg_within_its_settings() -> None:
    settings = NoiseSettings()
    draws = [sample_noise(settings, np.random.default_rng(seed)) for seed in range(200)]
    stiffness = np.array([d.stiffness_scale for d in draws])
    friction = np.array([d.foot_friction_scale for d in draws])
    offsets = np.array([d.motor_offsets_rad for d in draws])
    latency = np.array([d.leg_latency_s for d in draws])
    assert stiffness.shape == (200, 8) and np.abs(stiffness - 1).max() <= settings.stiffness_halfwidth
    assert np.abs(stiffness - 1).max() > 0.9 * settings.stiffness_halfwidth  # the whole range is used
    assert friction.min() >= settings.friction_scale_range[0] and friction.max() <= settings.friction_scale_range[1]
    assert np.abs(offsets).max() <= settings.motor_offset_rad
    assert latency.min() >= settings.latency_range_s[0] and latency.max() <= settings.latency_range_s[1]
    assert np.std(stiffness[:, 0] - stiffness[:, 2]) > 0  # legs differ from each other


def test_no_noise_means_identical_legs() -> None:
    draw = sample_noise(NoiseSettings.off(), np.random.default_rng(3))
    assert np.all(draw.stiffness_scale == 1.0) and draw.foot_friction_scale == (1.0,) * 4
    assert np.all(draw.motor_offsets_rad == 0.0) and draw.leg_latency_s == (0.0,) * 4
    assert math.isclose(draw.latency_s, 0.0)
