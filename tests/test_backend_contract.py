"""The backend contract (``bertctl.robot.backend.Backend``), one suite over every backend: the
fake robot, the PyBullet model, the MuJoCo model, and the hardware client talking to ``bertctl driver-stub`` on
loopback. A new backend joins ``KINDS``; passing this suite is what "it works" means.
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest

from bertctl.core.config import load_gait
from bertctl.core.controller import FootTargets, motor_targets_rad
from bertctl.core.model import load_model
from bertctl.core.noise import NoiseSettings, TrialNoise, sample_noise
from bertctl.core.sensors import Sensors
from bertctl.robot.backend import Backend
from bertctl.robot.factory import make_backend
from bertctl.testing import FakeBackend
from tests.conftest import StubProcess

KINDS = [
    pytest.param("fake", id="fake"),
    pytest.param("sim", id="sim", marks=pytest.mark.sim),
    pytest.param("mujoco", id="mujoco", marks=pytest.mark.sim),
    pytest.param("hardware", id="hardware", marks=pytest.mark.sim),  # the stub runs PyBullet
]
CAP_RADPS = 4.0  # the motors' velocity cap (paper: 4 rad/s)
CONTROL_S = 0.005  # the CPG's control period (200 Hz)


@pytest.fixture(scope="module")
def driver_stub() -> Iterator[StubProcess]:
    running = StubProcess()
    yield running
    running.stop()


@pytest.fixture(params=KINDS)
def backend(request: pytest.FixtureRequest) -> Iterator[Backend]:
    """A fresh backend of each kind, built as the commands build it (``make_backend``)."""
    if request.param == "hardware":
        made = make_backend("hardware", request.getfixturevalue("driver_stub").address)
    elif request.param == "mujoco":  # the simulated bert on the model's engine, as --engine mujoco builds it
        made = make_backend("sim", model=load_model().with_engine("mujoco"))
        assert type(made).__name__ == "MujocoSim"
    else:
        made = make_backend(request.param)
    yield made
    made.close()


def _noise(seed: int = 0, settings: NoiseSettings | None = None) -> TrialNoise:
    return sample_noise(settings or NoiseSettings(), np.random.default_rng(seed))


def _standing(backend: Backend) -> np.ndarray:
    g = backend.geometry
    return motor_targets_rad(FootTargets(x_m=np.full(4, g.nominal_foot_x_m), z_m=np.full(4, g.nominal_foot_z_m)), g)


def _run(backend: Backend, targets: np.ndarray, seconds: float) -> list:
    """Hold ``targets`` for ``seconds`` at the control rate; the tracking samples it returned."""
    samples = []
    for _ in range(round(seconds / CONTROL_S)):
        backend.command(targets)
        samples += backend.advance(CONTROL_S)
    return samples


def _check_shapes(sensors: Sensors) -> None:
    for name in ("joint_position_rad", "joint_velocity_radps", "motor_position_rad", "motor_velocity_radps"):
        assert np.shape(getattr(sensors, name)) == (8,), name
    assert np.shape(sensors.spring_torque_nm) == (8,)
    assert np.shape(sensors.imu_acceleration_mps2) == np.shape(sensors.imu_angular_velocity_radps) == (3,)
    assert np.shape(sensors.tracking.position_m) == np.shape(sensors.tracking.rpy_rad) == (3,)
    assert sensors.foot_contacts is None or np.shape(sensors.foot_contacts) == (4,)
    assert sensors.trunk_contact is None or isinstance(sensors.trunk_contact, bool | np.bool_)
    for name in ("joint_position_rad", "motor_position_rad", "imu_acceleration_mps2"):
        assert np.isfinite(getattr(sensors, name)).all(), name


def test_a_backend_has_a_name_a_geometry_and_a_mass(backend: Backend) -> None:
    assert isinstance(backend.name, str) and backend.name
    assert backend.geometry.thigh_length_m > 0
    assert 0 < backend.total_mass_kg < 100


def test_reset_returns_the_sensors_at_time_zero(backend: Backend) -> None:
    standing = _standing(backend)
    sensors = backend.reset(_noise(), standing)
    _check_shapes(sensors)
    assert sensors.time_s == pytest.approx(0.0, abs=1e-9)
    assert sensors.tracking.time_s == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(sensors.motor_position_rad, standing, atol=0.05)  # standing on its targets
    assert abs(sensors.tracking.rpy_rad[:2]).max() < 0.3  # upright


def test_advance_returns_tracking_samples_at_60_hz(backend: Backend) -> None:
    standing = _standing(backend)
    backend.reset(_noise(), standing)
    samples = _run(backend, standing, 1.0)
    times = np.array([s.time_s for s in samples])
    assert 58 <= len(samples) <= 62
    assert (np.diff(times) > 0).all() and 0.0 < times[0] <= 0.02
    assert np.diff(times).mean() == pytest.approx(1 / 60, rel=0.05)
    assert backend.sensors().time_s == pytest.approx(1.0, abs=CONTROL_S)
    for sample in samples:
        assert np.shape(sample.position_m) == np.shape(sample.rpy_rad) == (3,)


def test_commands_move_the_motors_within_the_velocity_cap(backend: Backend) -> None:
    standing = _standing(backend)
    backend.reset(_noise(settings=NoiseSettings.off()), standing)
    target = standing.copy()
    target[0] += 0.6  # FR hip, 0.6 rad: at 4 rad/s at least 150 ms away
    start = backend.sensors().motor_position_rad[0]
    _run(backend, target, 0.1)  # covers the model's latency and command hold (calibrated: ~40 ms)
    moved = backend.sensors().motor_position_rad[0] - start
    assert 0.05 < moved <= CAP_RADPS * 0.1 + 0.01  # towards the target, no faster than the cap
    _run(backend, target, 0.5)
    assert backend.sensors().motor_position_rad[0] == pytest.approx(target[0], abs=0.03)  # and it gets there
    _, peak_motor = backend.peak_velocities()
    assert peak_motor.max() <= CAP_RADPS + 1e-6
    assert peak_motor[0] > 0.5 * CAP_RADPS


def test_peak_velocities_are_eight_joints_and_eight_motors(backend: Backend) -> None:
    standing = _standing(backend)
    backend.reset(_noise(), standing)
    wiggle = standing + 0.1 * np.sin(np.arange(8))
    _run(backend, wiggle, 0.2)
    peak_joint, peak_motor = backend.peak_velocities()
    assert peak_joint.shape == peak_motor.shape == (8,)
    assert np.isfinite(peak_joint).all() and (peak_joint >= 0).all() and peak_joint.max() > 0
    assert (peak_motor >= 0).all() and peak_motor.max() > 0


def test_end_trial_then_reset_starts_a_new_trial(backend: Backend) -> None:
    standing = _standing(backend)
    backend.reset(_noise(1), standing)
    _run(backend, standing + 0.1, 0.3)
    backend.end_trial()
    time.sleep(0.15)  # the study is being written: a robot's watchdog must not trip meanwhile
    sensors = backend.reset(_noise(2), standing)
    assert sensors.time_s == pytest.approx(0.0, abs=1e-9)
    peak_joint, peak_motor = backend.peak_velocities()
    assert peak_motor.max() <= 1e-6 and peak_joint.max() <= 1e-6  # the peaks restart with the trial
    assert len(_run(backend, standing, 0.1)) >= 5


def test_close_is_idempotent(backend: Backend) -> None:
    backend.reset(_noise(), _standing(backend))
    backend.end_trial()
    backend.close()
    backend.close()


# -- the fake robot's own promises ---------------------------------------------------------------
def _fake_trial(params: dict[str, float], gait: str = "trot", seed: int = 0):
    from bertctl.core.cpg import CpgParams
    from bertctl.robot.trial import run_trial

    config = load_gait(gait)
    chosen = CpgParams.from_mapping({**config.hand_tuned.as_dict(), **params})
    return run_trial(config, chosen, FakeBackend(), seed=seed)


def test_the_fake_is_deterministic_for_a_given_noise() -> None:
    first, second = _fake_trial({}, seed=3), _fake_trial({}, seed=3)
    assert first.as_dict() | {"wall_s": 0} == second.as_dict() | {"wall_s": 0}
    assert _fake_trial({}, seed=4).speed_mps != first.speed_mps


def test_the_fake_walks_faster_with_longer_or_quicker_steps_and_falls_at_extremes() -> None:
    slow = _fake_trial({"step_length_m": 0.02, "omega_swing_radps": 12.0, "omega_stance_radps": 12.0})
    longer = _fake_trial({"step_length_m": 0.04, "omega_swing_radps": 12.0, "omega_stance_radps": 12.0})
    quicker = _fake_trial({"step_length_m": 0.02, "omega_swing_radps": 20.0, "omega_stance_radps": 20.0})
    assert 0 < slow.speed_mps < longer.speed_mps and slow.speed_mps < quicker.speed_mps
    assert not (slow.fell or longer.fell or quicker.fell)
    assert _fake_trial({}).termination == "timeout"  # the hand-tuned gait
    assert _fake_trial({}, gait="pronk").termination == "timeout"
    extreme = {"step_length_m": 0.06, "ground_clearance_m": 0.06, "omega_swing_radps": 31.4, "omega_stance_radps": 31.4}
    assert _fake_trial(extreme).termination == "fell"


def test_the_fake_is_cheap() -> None:
    backend = FakeBackend()
    standing = _standing(backend)
    backend.reset(_noise(), standing)
    start = time.process_time()  # this process's CPU time: a loaded machine does not stretch it
    _run(backend, standing, 5.0)
    assert time.process_time() - start < 0.5  # about 20 ms on one core; PyBullet takes seconds
