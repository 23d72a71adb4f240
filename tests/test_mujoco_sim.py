"""The MuJoCo backend (``bertctl.robot.mujoco_sim``): the same robot as PyBullet's on another
engine. Its Backend contract is ``tests/test_backend_contract.py``'s (kind ``mujoco``); here: the
model both engines share, reproducibility, the sensors' frames, and the physics on the default
model. Every figure comes from running the engines.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest

from bertctl.core.actuator import ActuatorParams
from bertctl.core.config import GaitConfig
from bertctl.core.controller import standing_motor_targets_rad
from bertctl.core.model import load_model
from bertctl.core.noise import NoiseSettings, TrialNoise, sample_noise
from bertctl.errors import ConfigError, ModelError, SimulationError
from bertctl.robot.floor import FLOOR_CELL_M, FLOOR_LENGTH_M, FLOOR_WIDTH_M, bump_heights_m
from bertctl.robot.mujoco_sim import MujocoSim
from bertctl.robot.pybullet_sim import PyBulletSim
from bertctl.robot.sim_settings import SimSettings
from bertctl.robot.trial import TrialResult, run_trial

pytestmark = pytest.mark.sim
ROOT = Path(__file__).resolve().parents[1]
CONTROL_S = 0.005


@pytest.fixture(scope="module")
def mj() -> Iterator[MujocoSim]:
    backend = MujocoSim(model=load_model().with_engine("mujoco"))
    yield backend
    backend.close()


def _metrics(result: TrialResult) -> dict[str, object]:
    data = result.as_dict()
    data.pop("wall_s")
    return data


def _noise(seed: int = 0, settings: NoiseSettings | None = None) -> TrialNoise:
    return sample_noise(settings or NoiseSettings(), np.random.default_rng(seed))


def _hold(backend: MujocoSim | PyBulletSim, targets: np.ndarray, seconds: float) -> None:
    for _ in range(round(seconds / CONTROL_S)):
        backend.command(targets)
        backend.advance(CONTROL_S)


# -- one model, both engines ---------------------------------------------------------------
@pytest.mark.parametrize("name", ["calibrated", "nominal"])
def test_both_engines_give_every_body_the_same_mass(name: str) -> None:
    model = load_model(name)
    pybullet, mujoco_sim = PyBulletSim(model=model), MujocoSim(model=model)
    try:
        c, robot = pybullet.world.client, pybullet.world.robot_id
        pybullet_masses = [c.getDynamicsInfo(robot, link)[0] for link in range(-1, c.getNumJoints(robot))]
        mujoco_masses = mujoco_sim.bert.model.body_mass[1:].tolist()  # trunk, then thigh and shank per leg
        np.testing.assert_allclose(mujoco_masses, pybullet_masses, rtol=0, atol=1e-9)
        assert mujoco_sim.total_mass_kg == pytest.approx(pybullet.total_mass_kg, abs=1e-9)
        assert mujoco_sim.total_mass_kg == pytest.approx(3.1, abs=1e-9)  # the paper's bert
    finally:
        pybullet.close()
        mujoco_sim.close()


def test_the_model_runs_on_mujoco_whatever_engine_it_names() -> None:
    backend = MujocoSim(model="calibrated")
    assert backend.model.engine == backend.engine == "mujoco"
    assert backend.model.name == "calibrated"
    assert backend.name == "sim"


def test_the_knees_limits_follow_the_knee_side(mj: MujocoSim) -> None:
    m = mj.bert.model
    knee = m.joint("FR_knee").id
    assert mj.model.knee_forward
    np.testing.assert_allclose(m.jnt_range[knee], [0.0, 2.6])  # the URDF's (-2.6, 0), mirrored
    rear = MujocoSim(model=replace(load_model(), knee_forward=False))
    np.testing.assert_allclose(rear.bert.model.jnt_range[knee], [-2.6, 0.0])


def test_the_feet_carry_pybullets_friction_product(mj: MujocoSim) -> None:
    noise = _noise(4)
    mj.reset(noise, standing_motor_targets_rad(mj.geometry))
    m = mj.bert.model
    expected = [f * s for f, s in zip(mj.model.foot_friction, noise.foot_friction_scale, strict=True)]
    np.testing.assert_allclose([m.geom_friction[g, 0] for g in mj.bert.foot_geoms], expected, rtol=1e-12)
    assert all(m.geom_priority[g] > m.geom_priority[mj.bert.plane_geom] for g in mj.bert.foot_geoms)


def test_what_mujoco_cannot_run_is_refused_by_name() -> None:
    rigid = replace(ActuatorParams.from_model(load_model()), rigid=True)
    with pytest.raises(ConfigError, match="pybullet"):
        MujocoSim(actuator=rigid)
    with pytest.raises(ConfigError, match="too coarse"):
        MujocoSim(SimSettings(physics_hz=100.0))


def test_a_collapsed_robot_rests_on_its_knee_limits_as_on_pybullet(mj: MujocoSim) -> None:
    """Springs of zero stiffness: the legs fold to the knees' limit (2.6 rad) and hold the trunk
    up there, as PyBullet's nearly hard limits do (MuJoCo's default softness let them give way)."""
    limp = replace(_noise(settings=NoiseSettings.off()), stiffness_scale=np.zeros(8))
    heights = []
    for backend in (mj, PyBulletSim()):
        sensors = backend.reset(limp, standing_motor_targets_rad(backend.geometry))
        knees = sensors.joint_position_rad[1::2] - sensors.joint_position_rad[0::2]  # relative, the URDF's
        np.testing.assert_allclose(knees, 2.6, atol=0.01)
        heights.append(sensors.tracking.position_m[2])
        assert not backend.trunk_on_ground()
    assert heights[0] == pytest.approx(heights[1], abs=0.002)


def test_the_trunk_touching_the_floor_is_a_trunk_contact(mj: MujocoSim) -> None:
    standing = standing_motor_targets_rad(mj.geometry)
    mj.reset(_noise(), standing)
    assert not mj.trunk_on_ground() and not mj.sensors().trunk_contact
    mj.data.qpos[2] = 0.03  # the trunk's box (7 cm tall) 5 mm into the floor
    mj.advance(0.001)
    assert mj.trunk_on_ground() and mj.sensors().trunk_contact


_NO_LEGS = "<robot name='x'><link name='a'/></robot>"
_BAD_JOINT = "<robot name='x'><link name='a'/><joint name='j' type='revolute'><parent link='a'/></joint></robot>"


@pytest.mark.parametrize(
    ("text", "message"),
    [(None, "not found"), ("<robot><link name='x'>", "cannot read"), (_NO_LEGS, "no joint"), (_BAD_JOINT, "MuJoCo")],
)
def test_a_missing_or_broken_urdf_is_a_one_line_model_error(tmp_path: Path, text: str | None, message: str) -> None:
    path = tmp_path / "bert.urdf"
    if text is not None:
        path.write_text(text)
    with pytest.raises(ModelError, match=message) as error:
        MujocoSim(SimSettings(urdf_path=path))
    assert "\n" not in str(error.value)


# -- reproducibility -------------------------------------------------------------------------
def test_same_seed_same_trial_number_for_number(mj: MujocoSim, trot: GaitConfig) -> None:
    first = _metrics(run_trial(trot, trot.hand_tuned, mj, seed=11))
    other = _metrics(run_trial(trot, trot.hand_tuned, mj, seed=12))
    assert _metrics(run_trial(trot, trot.hand_tuned, mj, seed=11)) == first
    assert other["speed_mps"] != first["speed_mps"] and other["mean_ratio"] != first["mean_ratio"]


_FRESH_PROCESS = """
import json
from bertctl.core.config import load_gait
from bertctl.core.model import load_model
from bertctl.robot.mujoco_sim import MujocoSim
from bertctl.robot.trial import run_trial
gait = load_gait("trot")
data = run_trial(gait, gait.hand_tuned, MujocoSim(model=load_model().with_engine("mujoco")), seed=5).as_dict()
data.pop("wall_s")
print(json.dumps(data))
"""


def test_same_seed_same_trial_in_a_fresh_process(mj: MujocoSim, trot: GaitConfig) -> None:
    run = subprocess.run(
        [sys.executable, "-c", _FRESH_PROCESS], capture_output=True, text=True, check=True, timeout=120, cwd=ROOT
    )
    here = json.loads(json.dumps(_metrics(run_trial(trot, trot.hand_tuned, mj, seed=5))))
    assert json.loads(run.stdout) == here


# -- sensors ----------------------------------------------------------------------------------
def _yawed(yaw_rad: float) -> TrialNoise:
    return replace(_noise(settings=NoiseSettings.off()), start_yaw_rad=yaw_rad)


def test_the_imu_reads_in_the_trunks_frame(mj: MujocoSim) -> None:
    """Yawed a quarter turn, a push along world +y is a push along the trunk's +x, and a pitching
    trunk turns about its own y axis (the free joint's angular velocity is the body's already)."""
    standing = standing_motor_targets_rad(mj.geometry)
    mj.reset(_yawed(math.pi / 2), standing)
    assert mj.sensors().imu_acceleration_mps2 == pytest.approx([0.0, 0.0, 9.81], abs=0.1)
    mj.push((0.0, 30.0, 0.0), 0.02)
    mj.command(standing)
    mj.advance(0.01)
    acceleration = mj.sensors().imu_acceleration_mps2
    assert acceleration[0] > 3.0 and abs(acceleration[1]) < 0.3 * acceleration[0]
    for yaw in (0.0, math.pi / 2):
        mj.reset(_yawed(yaw), standing)
        gyro = []
        for k in range(60):  # front hips back and forth: the trunk pitches
            mj.command(standing + np.array([1, 0, 1, 0, 0, 0, 0, 0]) * 0.3 * math.sin(k * 0.3))
            mj.advance(CONTROL_S)
            gyro.append(mj.sensors().imu_angular_velocity_radps)
        rms = np.sqrt(np.mean(np.square(gyro), axis=0))
        assert rms[1] > 0.1 and rms[1] > 3 * rms[0], (yaw, rms)


@pytest.mark.parametrize("speed_mps", [math.nan, 1e11])  # non-finite, or beyond MuJoCo's 1e10 bound
def test_a_diverged_state_raises_a_simulation_error(
    mj: MujocoSim, speed_mps: float, capfd: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)  # where MuJoCo would write its MUJOCO_LOG.TXT
    standing = standing_motor_targets_rad(mj.geometry)
    mj.reset(_noise(), standing)
    capfd.readouterr()
    mj.data.qvel[0] = speed_mps  # the trunk's, as an unstable step would leave it
    with pytest.raises(SimulationError, match="diverged"):
        _hold(mj, standing, 0.1)
    assert capfd.readouterr() == ("", "")  # MuJoCo's C warnings are logged, not printed
    assert not list(tmp_path.iterdir())
    assert mj.reset(_noise(), standing).time_s == 0.0  # and the next trial starts clean
    _hold(mj, standing, 0.1)


def test_the_rough_floor_lays_the_pybullet_floors_bumps(mj: MujocoSim) -> None:
    noise = _noise(3, NoiseSettings(floor_roughness_m=0.005))
    mj.reset(noise, standing_motor_targets_rad(mj.geometry))
    rows = round(FLOOR_LENGTH_M / FLOOR_CELL_M) + 1
    heights = bump_heights_m(0.005, noise.floor_seed, rows * (round(FLOOR_WIDTH_M / FLOOR_CELL_M) + 1))
    for i, j in ((10, 5), (80, 30), (150, 57)):  # grid points: x fastest, as Floor lays them
        x, y = -FLOOR_LENGTH_M / 2 + i * FLOOR_CELL_M, -FLOOR_WIDTH_M / 2 + j * FLOOR_CELL_M
        down = mujoco.mj_rayHfield(
            mj.bert.model, mj.data, mj.bert.field_geom, np.array([x, y, 1.0]), np.array([0, 0, -1.0])
        )
        assert 1.0 - down == pytest.approx(heights[i + j * rows], abs=1e-9)
    assert mj.bert.model.geom_conaffinity[mj.bert.plane_geom] == 0  # the plane is out of the way
    mj.reset(_noise(3), standing_motor_targets_rad(mj.geometry))
    assert mj.bert.model.geom_conaffinity[mj.bert.field_geom] == 0  # and back for a flat trial


def test_a_rough_floor_trial_is_reproducible_and_differs_from_a_flat_one(mj: MujocoSim, trot: GaitConfig) -> None:
    rough = NoiseSettings(floor_roughness_m=0.003)
    first = _metrics(run_trial(trot, trot.hand_tuned, mj, seed=2, noise=rough))
    assert _metrics(run_trial(trot, trot.hand_tuned, mj, seed=2, noise=rough)) == first
    assert first["speed_mps"] != run_trial(trot, trot.hand_tuned, mj, seed=2).speed_mps


# -- physics on the default model -------------------------------------------------------------
def test_standing_still_it_stays_up_at_pybullets_height(mj: MujocoSim) -> None:
    heights = []
    for backend in (mj, PyBulletSim()):
        standing = standing_motor_targets_rad(backend.geometry)
        backend.reset(_noise(settings=NoiseSettings.off()), standing)
        _hold(backend, standing, 2.0)
        sensors = backend.sensors()
        assert sensors.foot_contacts.all() and not sensors.trunk_contact
        assert abs(sensors.tracking.rpy_rad[:2]).max() < 0.02
        heights.append(sensors.tracking.position_m[2])
    assert heights[0] == pytest.approx(heights[1], abs=0.003)


@pytest.mark.parametrize("seed", range(3))
def test_hand_tuned_trot_moves_forward_without_falling(mj: MujocoSim, trot: GaitConfig, seed: int) -> None:
    result = run_trial(trot, trot.hand_tuned, mj, seed=seed)
    assert result.termination == "timeout" and not result.fell
    assert result.duration_s == pytest.approx(5.0)
    assert result.speed_mps >= 0.08


def test_the_gymnasium_env_runs_on_mujoco_when_asked_and_repeats_a_seed() -> None:
    import gymnasium as gym

    from bertctl.core.config import load_gait
    from bertctl.rl.env import register_envs

    register_envs()

    def first_steps() -> tuple[str, np.ndarray]:
        env = gym.make("bertctl/ResidualTrot-v0", params=load_gait("trot").hand_tuned, engine="mujoco")
        try:
            obs, _ = env.reset(seed=3)
            for _ in range(3):
                obs, *_ = env.step(np.zeros(env.action_space.shape))
            return type(env.unwrapped.backend).__name__, obs
        finally:
            env.close()

    (kind, obs), (_, again) = first_steps(), first_steps()
    assert kind == "MujocoSim"
    assert np.isfinite(obs).all()
    np.testing.assert_array_equal(obs, again)


def test_sim_to_sim_replays_run_a_policy_and_a_trial_on_the_other_engine(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    """``simulate --run RUN --engine mujoco`` runs a PyBullet-trained policy on MuJoCo (and
    ``--engine pybullet`` is its stored episode again); ``simulate --trial N --engine mujoco``
    replays a PyBullet trial there and says the robot description differs in its engine."""
    from bertctl.optimize.optimizer import OptimizeRequest, optimize
    from bertctl.rl import TrainRequest, train
    from tests.conftest import run_cli

    db = tmp_path / "rl.db"
    optimize(OptimizeRequest(gait="trot", trials=1, storage=str(db), study="trot"))
    result = train(TrainRequest(storage=str(db), cpg="hand-tuned", steps=64, preset="smoke", eval_episodes=1))
    stored = result.evaluation.episodes[0]["speed_mps"]
    speeds = {}
    for engine in ("pybullet", "mujoco"):
        code, out, err = run_cli(
            capfd, "simulate", "--run", str(result.run_id), "--storage", str(db), "--engine", engine, "--json"
        )
        assert code == 0, err
        data = json.loads(out)
        assert data["replay"]["engine"] == engine
        speeds[engine] = data["speed_mps"]
    assert speeds["pybullet"] == stored  # the stored episode, exactly
    assert speeds["mujoco"] != stored and math.isfinite(speeds["mujoco"])
    code, _, err = run_cli(capfd, "simulate", "--storage", str(db), "--trial", "0", "--engine", "mujoco")
    assert code == 0, err
    assert "model.engine" in err
