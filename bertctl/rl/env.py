"""A Gymnasium environment for residual RL on top of the CPG (paper, eq. cpg_rl).

The policy acts at ``control_hz`` (30 Hz in the paper's training): its action in ``Box(-1, 1)``
is a Cartesian offset (x, z) per foot, scaled by ``residual_scale_m`` and added to the CPG's
foot targets before inverse kinematics. Between two actions the CPG keeps running at its own
200 Hz. The observation is the paper's: joint positions and velocities, spring torques, IMU
linear acceleration and angular velocity, and the CPG's desired foot positions, plus the CPG
phase (sin, cos). Rewards are the tasks' (trot: forward velocity; pronk: the optimize reward),
from the tracking samples of the step, with the terms in ``info``. Episodes end as trials do:
``terminated`` on a fall or leaving the treadmill, ``truncated`` at the 5 s timeout.

With ``cpg=False`` (the RL-from-scratch baseline) there is no CPG: the action is the whole foot
target in the CPG's own workspace, x = nominal ± ``SCRATCH_SCALE_M[0]`` and z from
``SCRATCH_Z_RANGE_M`` about the nominal point; the CPG slots of the observation then hold the
last foot targets and a zero phase. ``push`` adds one lateral push per episode (``bertctl.core.push``).
At the end of an episode ``episode_result()`` measures it as a trial is measured.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from bertctl.core.config import GaitConfig, load_gait
from bertctl.core.controller import CpgController, FootTargets, motor_targets_rad
from bertctl.core.cpg import CpgParams
from bertctl.core.noise import NoiseSettings, sample_noise
from bertctl.core.push import PushSettings, sample_push
from bertctl.core.rewards import pronk_reward
from bertctl.errors import ConfigError
from bertctl.robot.trial import TrialResult, TrialSettings, apply_push, measure_trial, termination_reason

__all__ = ["OBSERVATION_SIZE", "SCRATCH_SCALE_M", "SCRATCH_Z_RANGE_M", "ResidualCpgEnv", "register_envs"]

OBSERVATION_SIZE = 8 + 8 + 8 + 3 + 3 + 8 + 8
# The CPG's workspace (search-space bounds): step length up to 6 cm, clearance up to 8 cm,
# penetration up to 3 cm. The scratch policy's action spans the same box.
SCRATCH_SCALE_M = 0.06
SCRATCH_Z_RANGE_M = (-0.03, 0.08)


class ResidualCpgEnv(gym.Env):
    """bert with a CPG gait and a residual policy on top.

    Args:
        gait: the gait's study file name, or its config.
        params: the CPG parameters (default: the gait's hand-tuned ones).
        control_hz: the policy's rate.
        residual_scale_m: the largest offset an action of 1 means, per axis (x, z).
        backend_factory: builds the backend (default: the PyBullet model, made on first reset).
        noise: trial noise settings.
        settings: trial rules (timeout, fall, area).
        cpg: False for RL from scratch: no CPG, the action is the whole foot target.
        push: one lateral push per episode, drawn after the noise from the episode's generator.
    """

    metadata = {"render_modes": []}  # noqa: RUF012 - Gymnasium's convention

    def __init__(
        self,
        gait: str | GaitConfig = "trot",
        params: CpgParams | None = None,
        control_hz: float = 30.0,
        residual_scale_m: tuple[float, float] = (0.02, 0.02),
        backend_factory: Callable[[], Any] | None = None,
        noise: NoiseSettings | None = None,
        settings: TrialSettings | None = None,
        cpg: bool = True,
        push: PushSettings | None = None,
    ) -> None:
        if not 1.0 <= control_hz <= 200.0:
            raise ConfigError(f"control rate must be in [1, 200] Hz, got {control_hz!r}")
        self.gait = gait if isinstance(gait, GaitConfig) else load_gait(gait)
        self.params = params or self.gait.hand_tuned
        self.cpg = cpg
        self.push = push
        self.control_dt_s = 1.0 / control_hz
        self.residual_scale_m = np.asarray(residual_scale_m, dtype=float)
        self.noise = noise if noise is not None else NoiseSettings()
        self.settings = settings or TrialSettings()
        self._backend_factory = backend_factory
        self.backend: Any = None
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(8,), dtype=np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(OBSERVATION_SIZE,), dtype=np.float32)

    def _make_backend(self) -> Any:
        if self._backend_factory is not None:
            return self._backend_factory()
        from bertctl.robot.pybullet_sim import PyBulletSim

        return PyBulletSim()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        if self.backend is None:
            self.backend = self._make_backend()
        self.controller = CpgController(self.gait.pattern, self.params, self.backend.geometry)
        noise = sample_noise(self.noise, self.np_random)
        self._push = sample_push(self.push, self.np_random) if self.push is not None else None
        if self._push is not None and not hasattr(self.backend, "push"):
            raise ConfigError(f"the {self.backend.name} backend cannot apply pushes")
        self._push_drawn = self._push
        sensors = self.backend.reset(noise, self.controller.standing_targets_rad())
        self._time_s = 0.0
        self._steps = 0
        self._last = sensors.tracking
        self._start = sensors.tracking
        self._tracking = [sensors.tracking]
        self._termination: str | None = None
        self._wall_start = time.perf_counter()
        g = self.backend.geometry
        self._scratch_feet = FootTargets(x_m=np.full(4, g.nominal_foot_x_m), z_m=np.full(4, g.nominal_foot_z_m))
        return self._observation(sensors), {}

    def _foot_targets(self, action: np.ndarray) -> tuple[FootTargets, FootTargets | None]:
        """The base foot targets and the residual of one action (eq. cpg_rl)."""
        a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0).reshape(2, 4)
        if self.cpg:
            offsets = a * self.residual_scale_m[:, None]
            return self.controller.foot_targets(), FootTargets(x_m=offsets[0], z_m=offsets[1])
        g = self.backend.geometry
        low, high = SCRATCH_Z_RANGE_M
        z = g.nominal_foot_z_m + low + (a[1] + 1.0) * 0.5 * (high - low)
        return FootTargets(x_m=g.nominal_foot_x_m + a[0] * SCRATCH_SCALE_M, z_m=z), None

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        base, residual = self._foot_targets(action)
        if not self.cpg:
            self._scratch_feet = base
        samples, reason = [], None
        self._steps += 1
        end = self._steps * self.control_dt_s  # from the step count: no drift between 6 and 7 CPG steps
        while self._time_s < end - 1e-9 and reason is None:
            self._push = apply_push(self.backend, self._push, self._time_s)
            # eq. cpg_rl: x_des = CPG x + pi_x(s), z_des = CPG z + pi_z(s), then IK
            feet = self.controller.step() if self.cpg else base
            targets = motor_targets_rad(feet, self.backend.geometry, residual)
            self.backend.command(targets)
            new = self.backend.advance(self.controller.dt_s)
            self._time_s += self.controller.dt_s
            samples.extend(new)
            if new:
                reason = termination_reason(new[-1], self.backend.trunk_on_ground(), self.settings)
        reward, terms = self._reward(samples)
        if samples:
            self._last = samples[-1]
            self._tracking.extend(samples)
        truncated = reason is None and self._time_s >= self.settings.duration_s - 1e-9
        if reason is not None or truncated:
            self._termination = reason or "timeout"
        info = {
            "reward_terms": terms,
            "termination": reason or ("timeout" if truncated else None),
            "time_s": self._time_s,
        }
        return self._observation(self.backend.sensors()), reward, reason is not None, truncated, info

    def _reward(self, samples: list[Any]) -> tuple[float, dict[str, float]]:
        track = [self._last, *samples]
        times = np.array([s.time_s for s in track])
        positions = np.stack([s.position_m for s in track])
        if self.gait.objective == "pronk_reward":
            rpys = np.stack([s.rpy_rad for s in track])
            return pronk_reward(times, positions, rpys, self.gait.pronk_weights, self._start.position_m[:2])
        if len(track) < 2 or times[-1] <= times[0]:
            return 0.0, {"forward_velocity": 0.0}
        velocity = float((positions[-1, 0] - positions[0, 0]) / (times[-1] - times[0]))
        return velocity, {"forward_velocity": velocity}

    def episode_result(self, seed: int) -> TrialResult:
        """The finished (or cut-short) episode measured as a trial: speed, R, reward, height gain.

        Raises:
            ConfigError: no episode was started.
        """
        if self.backend is None or not hasattr(self, "_tracking"):
            raise ConfigError("no episode to measure: call reset() and step() first")
        result = measure_trial(
            self.gait,
            self.params if self.cpg else None,
            self.backend,
            seed,
            self.noise,
            self._tracking,
            self._termination or "cut_short",
            None,
            self._wall_start,
            self._time_s,
        )
        if self._push_drawn is not None:
            from dataclasses import asdict

            result.push = asdict(self._push_drawn)
        return result

    def _observation(self, sensors: Any) -> np.ndarray:
        if self.cpg:
            feet, phase = self.controller.foot_targets(), self.controller.state.phi_rad
        else:
            feet, phase = self._scratch_feet, np.full(4, -np.pi / 2)  # sin -1, cos 0: "no phase"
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
        return np.concatenate(parts).astype(np.float32)

    def close(self) -> None:
        if self.backend is not None:
            self.backend.close()
            self.backend = None


def register_envs() -> None:
    """Register ``bertctl/ResidualTrot-v0``, ``bertctl/ResidualPronk-v0`` and the CPG-free
    ``bertctl/ScratchTrot-v0``, ``bertctl/ScratchPronk-v0`` with Gymnasium."""
    for gait, name in (("trot", "Trot"), ("pronk", "Pronk")):
        for prefix, cpg in (("Residual", True), ("Scratch", False)):
            env_id = f"bertctl/{prefix}{name}-v0"
            if env_id not in gym.registry:
                gym.register(id=env_id, entry_point="bertctl.rl.env:ResidualCpgEnv", kwargs={"gait": gait, "cpg": cpg})
