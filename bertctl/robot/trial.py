"""One trial as on the robot: at most 5 s of a gait, ending early on a fall or leaving the treadmill.

The stepping is ``bertctl.robot.rollout.Rollout``'s (the RL env steps the same loop); here it
runs the CPG alone to the timeout, and ``measure_trial`` measures any episode of it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bertctl import __version__
from bertctl.core.atomic_file import remove_quietly
from bertctl.core.config import GaitConfig
from bertctl.core.controller import CpgController
from bertctl.core.cpg import CpgParams, CpgSettings
from bertctl.core.gait_generator import CpgGenerator
from bertctl.core.gaits import LEGS
from bertctl.core.metrics import energies_j, forward_speed_mps, max_height_gain_m, mean_ratio, velocity_ratios
from bertctl.core.noise import NoiseSettings
from bertctl.core.push import PushSettings
from bertctl.core.rewards import pronk_reward, trot_reward
from bertctl.errors import ConfigError
from bertctl.robot.backend import Backend
from bertctl.robot.rollout import Rollout, TrialSettings, apply_push, termination_reason

__all__ = [
    "TERMINATIONS",
    "TrialResult",
    "TrialSettings",
    "apply_push",
    "measure_trial",
    "run_trial",
    "save_trajectory",
    "termination_reason",
]

TERMINATIONS: tuple[str, ...] = ("timeout", "fell", "left_area")
JOINT_LABELS: tuple[str, ...] = tuple(f"{leg}_{j}" for leg in LEGS for j in ("hip", "knee"))


@dataclass
class TrialResult:
    """What one trial measured. ``as_dict`` gives the JSON form (without the trajectory).

    ``mean_ratio`` and ``ratio_per_joint`` are eq. ratio over the whole trial (as the robot's
    trials give it); ``steady_mean_ratio`` and ``steady_ratio_per_joint`` the same from
    ``steady_from_s`` on, the end of the gait's first cycle (``bertctl.robot.rollout.steady_start_s``),
    NaN where not measured: the trial ended first, the generator has no CPG, or the backend
    cannot restart its peaks (the robot, on protocol v1). A result stored before the steady R
    existed lacks the three keys.
    """

    gait: str
    seed: int
    deterministic: bool
    params: dict[str, float]
    backend: str
    duration_s: float
    termination: str
    fell: bool
    speed_mps: float
    mean_ratio: float
    ratio_per_joint: dict[str, float]
    max_motor_velocity_radps: float
    max_joint_velocity_radps: float
    max_height_gain_m: float
    reward: float
    reward_terms: dict[str, float]
    objective: float
    wall_s: float
    version: str = __version__
    push: dict[str, Any] | None = None
    steady_mean_ratio: float = float("nan")
    steady_ratio_per_joint: dict[str, float] = field(default_factory=dict)
    steady_from_s: float | None = None
    trajectory: dict[str, np.ndarray] | None = field(default=None, repr=False)

    def as_dict(self) -> dict[str, Any]:
        """The metrics as plain JSON-able values."""
        data = asdict(self)
        data.pop("trajectory")
        return data


def run_trial(
    gait: GaitConfig,
    params: CpgParams,
    backend: Backend,
    *,
    seed: int,
    noise: NoiseSettings | None = None,
    settings: TrialSettings | None = None,
    cpg_settings: CpgSettings | None = None,
    record: bool = False,
    push: PushSettings | None = None,
    on_step: Callable[[Rollout], None] | None = None,
) -> TrialResult:
    """Run one trial of ``gait`` with ``params`` on ``backend`` and measure it.

    Args:
        gait: the gait's study configuration (pattern, objective).
        params: the CPG parameters to run.
        backend: where the trial runs (it is reset first).
        seed: seeds the trial noise; the same seed gives the same trial.
        noise: noise magnitudes; ``NoiseSettings.off()`` for a deterministic trial.
        settings: trial rules (timeout, fall, area).
        cpg_settings: oscillator constants.
        record: keep the time series in ``TrialResult.trajectory``.
        push: draw one lateral push (after the noise, from the same seed) and apply it.
        on_step: the ``Rollout``'s hook, called after the start and after every generator
            period (``bertctl.robot.video`` films from it); it must not change the backend.

    Raises:
        SimulationError: the backend diverged.
        ConfigError: a push was asked of a backend that cannot push.
    """
    settings = settings or TrialSettings()
    cpg_settings = cpg_settings or CpgSettings(clock_scale=getattr(backend, "cpg_clock_scale", 1.0))
    generator = CpgGenerator(CpgController(gait.pattern, params, backend.geometry, cpg_settings))
    rollout = Rollout(
        backend,
        generator,
        noise=noise,
        settings=settings,
        push=push,
        record=record,
        on_step=on_step,
        start_x_m=gait.start_x_m,
    )
    rollout.start(np.random.default_rng(seed))
    try:
        _, reason = rollout.advance_until(round(settings.duration_s / generator.dt_s) * generator.dt_s)
    finally:
        backend.end_trial()
    return measure_trial(gait, rollout, seed=seed, termination=reason or "timeout")


def measure_trial(gait: GaitConfig, rollout: Rollout, *, seed: int, termination: str) -> TrialResult:
    """An episode's metrics from its tracking samples and the backend's velocity peaks.

    Args:
        gait: the gait's study configuration (its objective picks the reward).
        rollout: the episode, run (``run_trial``) or cut short (the RL env).
        seed: the seed the episode started from.
        termination: how it ended (``TERMINATIONS``, or the env's ``cut_short``).
    """
    backend, tracking, params = rollout.backend, rollout.tracking, rollout.generator.params
    times = np.array([s.time_s for s in tracking])
    positions = np.stack([s.position_m for s in tracking])
    rpys = np.stack([s.rpy_rad for s in tracking])
    (peak_joint, peak_motor), steady = rollout.peaks()
    ratios = velocity_ratios(peak_joint, peak_motor)
    steady_ratios = velocity_ratios(*steady) if steady is not None else np.full(len(ratios), np.nan)
    speed = forward_speed_mps(times, positions)
    if gait.objective == "pronk_reward":
        reward, terms = pronk_reward(times, positions, rpys, gait.pronk_weights)
        objective = reward
    else:
        reward, terms = trot_reward(times, positions)
        objective = speed
    trajectory = rollout.trajectory()
    if trajectory is not None:
        trajectory.update(tracking_time_s=times, tracking_position_m=positions, tracking_rpy_rad=rpys)
        trajectory.update(_energies(trajectory, backend))
    return TrialResult(
        gait=gait.name,
        seed=seed,
        deterministic=rollout.noise == NoiseSettings.off(),
        params=params.as_dict() if params is not None else {},
        backend=backend.name,
        duration_s=rollout.time_s,
        termination=termination,
        fell=termination == "fell",
        speed_mps=speed,
        mean_ratio=mean_ratio(ratios),
        ratio_per_joint=_per_joint(ratios),
        max_motor_velocity_radps=float(peak_motor.max()),
        max_joint_velocity_radps=float(peak_joint.max()),
        max_height_gain_m=max_height_gain_m(positions),
        reward=reward,
        reward_terms=terms,
        objective=objective,
        wall_s=time.perf_counter() - rollout.wall_start,
        push=asdict(rollout.drawn_push) if rollout.drawn_push is not None else None,
        steady_mean_ratio=mean_ratio(steady_ratios),
        steady_ratio_per_joint=_per_joint(steady_ratios),
        steady_from_s=rollout.steady_from_s,
        trajectory=trajectory,
    )


def _per_joint(ratios: np.ndarray) -> dict[str, float]:
    return {label: float(r) for label, r in zip(JOINT_LABELS, ratios, strict=False)}


def _energies(trajectory: dict[str, np.ndarray], backend: Backend) -> dict[str, np.ndarray]:
    actuator = getattr(backend, "actuator", None)
    stiffness = None if actuator is None or actuator.rigid else actuator.stiffness_nm_per_rad
    # The 60 Hz tracking samples, interpolated onto the control steps: differentiating the
    # sample-and-hold series would give zero velocity between samples and spikes at each one.
    time_s, tracked = trajectory["tracking_time_s"], trajectory["tracking_position_m"]
    position = np.stack([np.interp(trajectory["time_s"], time_s, tracked[:, axis]) for axis in range(3)], axis=1)
    return energies_j(
        trajectory["time_s"],
        position[:, 2],
        trajectory["spring_torque_nm"],
        stiffness,
        backend.total_mass_kg,
        position,
    )


def save_trajectory(result: TrialResult, path: Path) -> Path:
    """Write a recorded trajectory and the trial's metrics to a compressed ``.npz`` file.

    The file holds every time series (see ``bertctl.robot.rollout``) plus ``metrics_json``, the JSON of
    ``TrialResult.as_dict``. It is written to a temporary file first, then renamed.
    """
    import json
    import os

    if result.trajectory is None:
        raise ConfigError("the trial was run without record=True; nothing to save")
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_suffix(path.suffix + ".npz") if path.suffix else path.with_suffix(".npz")
    tmp = path.with_name(path.name + ".tmp.npz")
    try:
        with open(tmp, "wb") as handle:
            np.savez_compressed(handle, metrics_json=np.array(json.dumps(result.as_dict())), **result.trajectory)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        remove_quietly(tmp)
        raise ConfigError(f"cannot write trajectory {path}: {exc.strerror or exc}") from None
    return path
