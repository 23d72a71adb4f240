"""One trial as on the robot: at most 5 s of a gait, ending early on a fall or leaving the treadmill."""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bertctl import __version__
from bertctl.core.config import GaitConfig
from bertctl.core.controller import CpgController, motor_targets_rad
from bertctl.core.cpg import CpgParams, CpgSettings
from bertctl.core.gaits import LEGS
from bertctl.core.metrics import energies_j, forward_speed_mps, max_height_gain_m, velocity_ratios
from bertctl.core.noise import NoiseSettings, sample_noise
from bertctl.core.push import Push, PushSettings, sample_push
from bertctl.core.rewards import pronk_reward, trot_reward
from bertctl.core.sensors import Sensors, TrackingSample
from bertctl.errors import ConfigError
from bertctl.robot.backend import Backend

__all__ = [
    "TERMINATIONS",
    "TrialResult",
    "TrialSettings",
    "apply_push",
    "measure_trial",
    "run_trial",
    "save_trajectory",
]

TERMINATIONS: tuple[str, ...] = ("timeout", "fell", "left_area")
JOINT_LABELS: tuple[str, ...] = tuple(f"{leg}_{j}" for leg in LEGS for j in ("hip", "knee"))


@dataclass(frozen=True)
class TrialSettings:
    """The rules of a trial (paper, Setup).

    Attributes:
        duration_s: timeout (paper: 5 s).
        max_tilt_rad: a trunk roll or pitch beyond this is a fall (as is the trunk touching the ground).
        treadmill_length_m, treadmill_width_m: the tracked area, centred on the world origin,
            its length along x.
    """

    duration_s: float = 5.0
    max_tilt_rad: float = 0.7
    treadmill_length_m: float = 3.0
    treadmill_width_m: float = 1.0

    def __post_init__(self) -> None:
        if not math.isfinite(self.duration_s) or not 0 < self.duration_s <= 3600:
            raise ConfigError(f"trial duration must be in (0, 3600] s, got {self.duration_s!r}")
        if not 0 < self.max_tilt_rad < math.pi:
            raise ConfigError("max_tilt_rad must be in (0, pi)")


@dataclass
class TrialResult:
    """What one trial measured. ``as_dict`` gives the JSON form (without the trajectory)."""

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
    trajectory: dict[str, np.ndarray] | None = field(default=None, repr=False)

    def as_dict(self) -> dict[str, Any]:
        """The metrics as plain JSON-able values."""
        data = asdict(self)
        data.pop("trajectory")
        return data


class _Recorder:
    """Collects the per-control-step time series of a trial."""

    def __init__(self) -> None:
        self.rows: dict[str, list[np.ndarray]] = {}

    def add(self, sensors: Sensors, controller: CpgController, targets: np.ndarray) -> None:
        feet = controller.foot_targets()
        values = {
            "time_s": np.array(sensors.time_s),
            "joint_position_rad": sensors.joint_position_rad,
            "joint_velocity_radps": sensors.joint_velocity_radps,
            "motor_position_rad": sensors.motor_position_rad,
            "motor_velocity_radps": sensors.motor_velocity_radps,
            "motor_target_rad": targets,
            "spring_torque_nm": sensors.spring_torque_nm,
            "imu_acceleration_mps2": sensors.imu_acceleration_mps2,
            "imu_angular_velocity_radps": sensors.imu_angular_velocity_radps,
            "base_position_m": sensors.tracking.position_m,
            "base_rpy_rad": sensors.tracking.rpy_rad,
            "foot_contacts": sensors.foot_contacts if sensors.foot_contacts is not None else np.zeros(4, bool),
            "cpg_rho": controller.state.rho,
            "cpg_phi_rad": controller.state.phi_rad,
            "foot_target_x_m": feet.x_m,
            "foot_target_z_m": feet.z_m,
        }
        for key, value in values.items():
            self.rows.setdefault(key, []).append(np.asarray(value))

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.stack(v) for k, v in self.rows.items()}


def termination_reason(sample: TrackingSample, trunk_contact: bool | None, settings: TrialSettings) -> str | None:
    """Why a trial ends at this tracking sample: ``fell``, ``left_area``, or None."""
    roll, pitch = sample.rpy_rad[0], sample.rpy_rad[1]
    if abs(roll) > settings.max_tilt_rad or abs(pitch) > settings.max_tilt_rad or trunk_contact:
        return "fell"
    x, y = sample.position_m[0], sample.position_m[1]
    if abs(x) > settings.treadmill_length_m / 2 or abs(y) > settings.treadmill_width_m / 2:
        return "left_area"
    return None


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

    Raises:
        SimulationError: the backend diverged.
        ConfigError: a push was asked of a backend that cannot push.
    """
    noise = noise if noise is not None else NoiseSettings()
    settings = settings or TrialSettings()
    wall_start = time.perf_counter()
    controller = CpgController(gait.pattern, params, backend.geometry, cpg_settings)
    rng = np.random.default_rng(seed)
    trial_noise = sample_noise(noise, rng)
    drawn = pending = sample_push(push, rng) if push is not None else None
    if drawn is not None and not hasattr(backend, "push"):
        raise ConfigError(f"the {backend.name} backend cannot apply pushes")
    sensors = backend.reset(trial_noise, controller.standing_targets_rad())
    tracking = [sensors.tracking]
    recorder = _Recorder() if record else None
    termination = "timeout"
    steps_done = 0
    try:
        for _ in range(round(settings.duration_s / controller.dt_s)):
            steps_done += 1
            pending = apply_push(backend, pending, (steps_done - 1) * controller.dt_s)
            targets = motor_targets_rad(controller.step(), backend.geometry)
            backend.command(targets)
            samples = backend.advance(controller.dt_s)
            if recorder is not None:
                recorder.add(backend.sensors(), controller, targets)
            if samples:  # falls and the area are judged at the tracking rate, as on the robot
                tracking.extend(samples)
                reason = termination_reason(samples[-1], backend.trunk_on_ground(), settings)
                if reason is not None:
                    termination = reason
                    break
    finally:
        backend.end_trial()
    duration_s = steps_done * controller.dt_s
    result = measure_trial(gait, params, backend, seed, noise, tracking, termination, recorder, wall_start, duration_s)
    if drawn is not None:
        result.push = asdict(drawn)
    return result


def apply_push(backend: Any, push: Push | None, time_s: float) -> Push | None:
    """Start ``push`` on the backend once ``time_s`` reaches its start; returns the push still
    waiting (None once applied)."""
    if push is not None and time_s >= push.start_s - 1e-9:
        backend.push(push.force_n, push.duration_s)
        return None
    return push


def measure_trial(
    gait: GaitConfig,
    params: CpgParams | None,
    backend: Backend,
    seed: int,
    noise: NoiseSettings,
    tracking: list[TrackingSample],
    termination: str,
    recorder: _Recorder | None,
    wall_start: float,
    duration_s: float,
) -> TrialResult:
    """A trial's metrics from its tracking samples and the backend's velocity peaks."""
    times = np.array([s.time_s for s in tracking])
    positions = np.stack([s.position_m for s in tracking])
    rpys = np.stack([s.rpy_rad for s in tracking])
    peak_joint, peak_motor = backend.peak_velocities()
    ratios = velocity_ratios(peak_joint, peak_motor)
    speed = forward_speed_mps(times, positions)
    if gait.objective == "pronk_reward":
        reward, terms = pronk_reward(times, positions, rpys, gait.pronk_weights)
        objective = reward
    else:
        reward, terms = trot_reward(times, positions)
        objective = speed
    trajectory = None
    if recorder is not None:
        trajectory = recorder.arrays()
        trajectory.update(tracking_time_s=times, tracking_position_m=positions, tracking_rpy_rad=rpys)
        trajectory.update(_energies(trajectory, backend))
    return TrialResult(
        gait=gait.name,
        seed=seed,
        deterministic=noise == NoiseSettings.off(),
        params=params.as_dict() if params is not None else {},
        backend=backend.name,
        duration_s=duration_s,
        termination=termination,
        fell=termination == "fell",
        speed_mps=speed,
        mean_ratio=float(np.nanmean(ratios)) if np.isfinite(ratios).any() else float("nan"),
        ratio_per_joint={label: float(r) for label, r in zip(JOINT_LABELS, ratios, strict=False)},
        max_motor_velocity_radps=float(peak_motor.max()),
        max_joint_velocity_radps=float(peak_joint.max()),
        max_height_gain_m=max_height_gain_m(positions),
        reward=reward,
        reward_terms=terms,
        objective=objective,
        wall_s=time.perf_counter() - wall_start,
        trajectory=trajectory,
    )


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

    The file holds every time series (see ``_Recorder``) plus ``metrics_json``, the JSON of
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
        tmp.unlink(missing_ok=True)
        raise ConfigError(f"cannot write trajectory {path}: {exc.strerror or exc}") from None
    return path
