"""A Gymnasium environment for residual RL on top of the CPG (paper, eq. cpg_rl).

The env is a thin Gymnasium face of the episode loop (``bertctl.robot.rollout.Rollout``, the
loop ``run_trial`` runs), composed of a backend and a foot-target generator
(``bertctl.core.gait_generator``). Its defaults are the authors' setting (``bertctl.rl.train_request``;
sources in docs/rl.md): control at ``control_hz`` (60 Hz), the policy acting every
``action_repeat`` control periods (2: 30 Hz in training; an evaluation env has 1: 60 Hz), its
action held in between while the generator runs at its own 200 Hz. With the CPG
(``CpgGenerator``) the action is a Cartesian offset (x, z) per foot, scaled by
``residual_scale_m`` (4 mm) and added to the CPG's foot targets before inverse kinematics; with
``symmetry="trot"`` (the trot's default) it has 4 values, the front feet's, mirrored onto the
hind diagonal (``expand_action``). The observation: joint positions and velocities, spring
torques, IMU linear acceleration and angular velocity, the generator's desired foot positions
and its phase (sin, cos), and with ``observe_rpy`` the tracked roll, pitch and yaw. Rewards per
policy step, with the terms in ``info``: ``reward="authors"`` the authors' (trot: the speed
task, pronk: the balance task; ``bertctl.core.rewards``), ``"objective"`` the optimization's
task reward over the step. Episodes end as trials do: ``terminated`` on a fall or leaving the
treadmill, ``truncated`` at the 5 s timeout.

With ``cpg=False`` (the RL-from-scratch baseline, ``ScratchGenerator``) there is no CPG: the
action is the whole foot target in the CPG's own workspace, x = nominal ± ``SCRATCH_SCALE_M`` and
z from ``SCRATCH_Z_RANGE_M`` about the nominal point; the generator slots of the observation then
hold the last foot targets and a zero phase. ``push`` adds one lateral push per episode
(``bertctl.core.push``). At the end of an episode ``episode_result()`` measures it as a trial is
measured. With ``render_mode="rgb_array"``, ``render()`` returns the backend's tracking-camera
frame (a ``RenderableBackend``'s ``render_rgb``, as ``PyBulletSim``'s); with the default ``None``
nothing is rendered.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from bertctl.core.config import GaitConfig, load_gait
from bertctl.core.controller import CpgController
from bertctl.core.cpg import CpgParams, CpgSettings
from bertctl.core.gait_generator import (
    SCRATCH_SCALE_M,
    SCRATCH_Z_RANGE_M,
    CpgGenerator,
    GeneratorFactory,
    ScratchGenerator,
)
from bertctl.core.kinematics import LegGeometry
from bertctl.core.model import RobotModel, resolve_model
from bertctl.core.noise import NoiseSettings
from bertctl.core.push import PushSettings
from bertctl.core.rewards import balance_task_reward, pronk_reward, speed_task_reward, trot_step_reward
from bertctl.core.sensors import Sensors, TrackingSample
from bertctl.errors import ConfigError
from bertctl.rl.train_request import (
    ACTION_REPEAT,
    CONTROL_HZ,
    CONTROL_HZ_RANGE,
    MAX_ACTION_REPEAT,
    RESIDUAL_SCALE_M,
    REWARD,
    REWARDS,
    SYMMETRIES,
    default_symmetry,
)
from bertctl.robot.backend import supports_render
from bertctl.robot.factory import sim_backend
from bertctl.robot.rollout import Rollout
from bertctl.robot.trial import TrialResult, TrialSettings, measure_trial

if TYPE_CHECKING:
    from bertctl.robot.backend import Backend
    from bertctl.robot.viewer import CameraSettings

__all__ = [
    "OBSERVATION_SIZE",
    "SCRATCH_SCALE_M",
    "SCRATCH_Z_RANGE_M",
    "ResidualCpgEnv",
    "action_size",
    "expand_action",
    "observation_size",
    "register_envs",
]


def observation_size(observe_rpy: bool = True) -> int:
    """The observation's length: 46 values, 49 with the tracked roll, pitch and yaw."""
    return 8 + 8 + 8 + 3 + 3 + 8 + 8 + (3 if observe_rpy else 0)


OBSERVATION_SIZE = observation_size()  # the default env's (with roll, pitch and yaw)
# Where each foot (FR, FL, HR, HL) takes its offset from under symmetry="trot": the front feet
# their own, the hind feet their diagonal partner's (HR = FL, HL = FR; the authors' "rear right
# same as front left, rear left same as front right").
_TROT_SOURCES = (0, 1, 1, 0)


def action_size(symmetry: str) -> int:
    """The action's length: 8 ((x, z) of each foot), 4 under ``trot`` (the front feet's)."""
    return 4 if symmetry == "trot" else 8


def expand_action(action: np.ndarray, symmetry: str) -> np.ndarray:
    """The per-foot action (8,): x of FR, FL, HR, HL, then their z. Under ``trot`` the action is
    (4,): x of FR, FL, then their z, and each hind foot takes its diagonal partner's."""
    if symmetry != "trot":
        return action
    x, z = np.reshape(action, (2, 2))
    return np.concatenate([x[list(_TROT_SOURCES)], z[list(_TROT_SOURCES)]])


class ResidualCpgEnv(gym.Env):
    """bert with a foot-target generator (the CPG, by default) and a policy acting through it.

    Args:
        gait: the gait's study file name, or its config.
        params: the CPG parameters (default: the gait's hand-tuned ones).
        control_hz: the control rate (default: training's, ``bertctl.rl.train_request.CONTROL_HZ``).
        residual_scale_m: the largest offset an action of 1 means, per axis (x, z) (default:
            training's, ``RESIDUAL_SCALE_M`` on both).
        backend_factory: builds the backend (default: the simulated bert, made on first reset).
        noise: trial noise settings.
        settings: trial rules (timeout, fall, area).
        cpg: False for RL from scratch: no CPG, the action is the whole foot target.
        push: one lateral push per episode, drawn after the noise from the episode's generator.
        generator_factory: builds the foot-target generator from the backend's leg geometry
            (default: the CPG with the residual, or the scratch baseline's with ``cpg=False``).
        render_mode: ``"rgb_array"`` for ``render()`` frames (its rate, ``metadata["render_fps"]``,
            is the policy's), or None.
        camera: the tracking camera's frame size and view (default: ``CameraSettings()``).
        model: the robot model of the default backend (a ``RobotModel`` or a model's name or
            file; default: the default model, ``nominal``); a ``backend_factory`` ignores it.
        rigid: the default backend's joints are rigid (the no-spring ablation).
        engine: the default backend's physics engine (``pybullet`` or ``mujoco``; default: the
            model's own).
        action_repeat: control periods per policy step (the policy's rate is
            ``control_hz / action_repeat``).
        symmetry: ``trot`` (4 actions mirrored onto the diagonals), ``none`` (8), or ``auto``:
            the authors' for the gait (``bertctl.rl.train_request.default_symmetry``).
        reward: ``authors`` (the authors' RL rewards) or ``objective`` (the optimization's).
        observe_rpy: the tracked roll, pitch and yaw end the observation.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_HZ / ACTION_REPEAT}  # noqa: RUF012 - Gymnasium's convention

    def __init__(
        self,
        gait: str | GaitConfig = "trot",
        params: CpgParams | None = None,
        control_hz: float = CONTROL_HZ,
        residual_scale_m: tuple[float, float] = (RESIDUAL_SCALE_M, RESIDUAL_SCALE_M),
        backend_factory: Callable[[], Backend] | None = None,
        noise: NoiseSettings | None = None,
        settings: TrialSettings | None = None,
        cpg: bool = True,
        push: PushSettings | None = None,
        *,
        generator_factory: GeneratorFactory | None = None,
        render_mode: str | None = None,
        camera: CameraSettings | None = None,
        model: RobotModel | str | None = None,
        rigid: bool = False,
        engine: str | None = None,
        action_repeat: int = ACTION_REPEAT,
        symmetry: str = "auto",
        reward: str = REWARD,
        observe_rpy: bool = True,
    ) -> None:
        _check_settings(control_hz, action_repeat, symmetry, reward)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}"
            )
        self.render_mode = render_mode
        self.camera = camera
        self.metadata = {**self.metadata, "render_fps": control_hz / action_repeat}
        self.gait = gait if isinstance(gait, GaitConfig) else load_gait(gait)
        self.symmetry = default_symmetry(self.gait.pattern, cpg) if symmetry == "auto" else symmetry
        self.action_repeat = int(action_repeat)
        self.reward_kind = reward
        self.observe_rpy = observe_rpy
        if params is None and cpg and generator_factory is None:
            warnings.warn(
                f"no CPG parameters given: the {self.gait.name} env falls back to the gait's hand-tuned CPG "
                f"(studies/{self.gait.name}.toml); a policy trained on another CPG (the optimized one) does "
                "much worse on it. Pass params=CpgParams.from_mapping({...}), e.g. "
                f"gym.make('bertctl/Residual{self.gait.name.capitalize()}-v0', params=...), or rebuild a "
                "run's env from its folder with bertctl.rl.load_run(run_folder)",
                UserWarning,
                stacklevel=2,
            )
        self.params = params or self.gait.hand_tuned
        self.push = push
        self.control_dt_s = 1.0 / control_hz  # one control period; a policy step is action_repeat of them
        self.residual_scale_m = np.asarray(residual_scale_m, dtype=float)
        self.noise = noise if noise is not None else NoiseSettings()
        self.settings = settings or TrialSettings()
        self._backend_factory = backend_factory
        # gym.make's boundary: a name or a file becomes the model here, not at the first reset
        self.model = resolve_model(model).with_engine(engine)
        self.rigid = rigid
        self._generator_factory = generator_factory or (self._cpg_generator if cpg else ScratchGenerator)
        self.backend: Backend | None = None
        self.rollout: Rollout | None = None
        self._periods = 0  # control periods of this episode
        self._termination: str | None = None
        size = (action_size(self.symmetry),)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=size, dtype=np.float32)
        shape = (observation_size(observe_rpy),)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=shape, dtype=np.float32)

    def _cpg_generator(self, geometry: LegGeometry) -> CpgGenerator:
        # the CPG clocked as the robot's loop clocks it (RobotModel.cpg_clock_scale), as in run_trial
        settings = CpgSettings(clock_scale=getattr(self.backend, "cpg_clock_scale", 1.0))
        return CpgGenerator(CpgController(self.gait.pattern, self.params, geometry, settings), self.residual_scale_m)

    def _make_backend(self) -> Backend:
        if self._backend_factory is not None:
            return self._backend_factory()
        return sim_backend(self.model, rigid=self.rigid)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        if self.rollout is None:
            if self.backend is None:
                self.backend = self._make_backend()
            generator = self._generator_factory(self.backend.geometry)
            self.rollout = Rollout(
                self.backend,
                generator,
                noise=self.noise,
                settings=self.settings,
                push=self.push,
                start_x_m=self.gait.start_x_m,
            )
        sensors = self.rollout.start(self.np_random)
        self._periods = 0
        self._termination = None
        return self._observation(sensors), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        rollout = self._started()
        action = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
        if action.shape != self.action_space.shape:
            raise ConfigError(f"action of shape {action.shape}; this env takes {self.action_space.shape}")
        before = rollout.tracking[-1]
        self._periods += self.action_repeat
        # the step's end from the control periods: no drift between 6 and 7 generator periods
        samples, reason = rollout.advance_until(self._periods * self.control_dt_s, expand_action(action, self.symmetry))
        sensors = self.backend.sensors()
        reward, terms = self._reward([before, *samples], sensors, terminated=reason is not None)
        truncated = reason is None and rollout.reached(self.settings.duration_s)
        if reason is not None or truncated:
            self._termination = reason or "timeout"
        info = {
            "reward_terms": terms,
            "termination": reason or ("timeout" if truncated else None),
            "time_s": rollout.time_s,
        }
        return self._observation(sensors), reward, reason is not None, truncated, info

    def _reward(
        self, track: list[TrackingSample], sensors: Sensors, terminated: bool
    ) -> tuple[float, dict[str, float]]:
        """The task's reward over the step, from the tracking sample before it to the step's
        last (and, for the authors', the body's angular velocity at its end)."""
        pronk = self.gait.objective == "pronk_reward"
        if self.reward_kind == "authors":
            displacement_m = track[-1].position_m - track[0].position_m
            gyro = sensors.imu_angular_velocity_radps
            if pronk:
                return balance_task_reward(displacement_m, track[-1].time_s - track[0].time_s, gyro)
            return speed_task_reward(displacement_m[0], gyro, terminal=terminated)
        times = np.array([s.time_s for s in track])
        positions = np.stack([s.position_m for s in track])
        if pronk:
            rpys = np.stack([s.rpy_rad for s in track])
            origin_xy_m = self._started().tracking[0].position_m[:2]
            return pronk_reward(times, positions, rpys, self.gait.pronk_weights, origin_xy_m)
        return trot_step_reward(times, positions)

    def episode_result(self, seed: int) -> TrialResult:
        """The finished (or cut-short) episode measured as a trial: speed, R, reward, height gain.

        Raises:
            ConfigError: no episode was started.
        """
        if self.backend is None:
            raise ConfigError("no episode to measure: call reset() and step() first")
        return measure_trial(self.gait, self._started(), seed=seed, termination=self._termination or "cut_short")

    def render(self) -> np.ndarray | None:
        """The tracking camera's frame, ``(height, width, 3)`` uint8, with ``render_mode="rgb_array"``;
        None without a render mode.

        Raises:
            ConfigError: no episode was started, or the backend cannot render.
        """
        if self.render_mode is None:
            return None
        self._started()
        if not supports_render(self.backend):
            raise ConfigError(f"the {self.backend.name} backend cannot render")
        return self.backend.render_rgb(self.camera)

    def _started(self) -> Rollout:
        if self.rollout is None:
            raise ConfigError("no episode: call reset() first")
        return self.rollout

    def _observation(self, sensors: Sensors) -> np.ndarray:
        generator = self._started().generator
        feet, phase = generator.foot_targets(), generator.phase_rad()
        parts = [
            sensors.joint_position_rad,
            sensors.joint_velocity_radps,
            sensors.spring_torque_nm,
            sensors.imu_acceleration_mps2,
            sensors.imu_angular_velocity_radps,
            feet.x_m,
            feet.z_m,
            np.sin(phase),
            np.cos(phase),
        ]
        if self.observe_rpy:
            parts.append(sensors.tracking.rpy_rad)
        return np.concatenate(parts).astype(np.float32)

    def close(self) -> None:
        if self.backend is not None:
            self.backend.close()
            self.backend = None
        self.rollout = None


def _check_settings(control_hz: float, action_repeat: int, symmetry: str, reward: str) -> None:
    """Raises ConfigError for a control rate, action repeat, symmetry or reward out of range."""
    low_hz, high_hz = CONTROL_HZ_RANGE
    if not low_hz <= control_hz <= high_hz:
        raise ConfigError(f"control rate must be in [{low_hz:g}, {high_hz:g}] Hz, got {control_hz!r}")
    if (
        isinstance(action_repeat, bool)
        or not isinstance(action_repeat, int)
        or not 1 <= action_repeat <= MAX_ACTION_REPEAT
    ):
        raise ConfigError(f"action repeat must be an integer in [1, {MAX_ACTION_REPEAT}], got {action_repeat!r}")
    if symmetry not in SYMMETRIES:
        raise ConfigError(f"symmetry must be one of {', '.join(SYMMETRIES)}, got {symmetry!r}")
    if reward not in REWARDS:
        raise ConfigError(f"reward must be one of {', '.join(REWARDS)}, got {reward!r}")


def register_envs() -> None:
    """Register ``bertctl/ResidualTrot-v0``, ``bertctl/ResidualPronk-v0`` and the CPG-free
    ``bertctl/ScratchTrot-v0``, ``bertctl/ScratchPronk-v0`` with Gymnasium."""
    for gait, name in (("trot", "Trot"), ("pronk", "Pronk")):
        for prefix, cpg in (("Residual", True), ("Scratch", False)):
            env_id = f"bertctl/{prefix}{name}-v0"
            if env_id not in gym.registry:
                gym.register(id=env_id, entry_point="bertctl.rl.env:ResidualCpgEnv", kwargs={"gait": gait, "cpg": cpg})
