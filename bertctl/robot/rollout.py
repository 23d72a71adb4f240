"""The episode loop, written once: a foot-target generator driving a backend, one CPG period at a time.

``run_trial`` drives a ``Rollout`` to the timeout with no policy; the RL environment drives the
same ``Rollout`` one policy step at a time, handing it each action. Either way an episode is
stepped, pushed, judged and recorded alike.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from bertctl.core.controller import motor_targets_rad, standing_motor_targets_rad
from bertctl.core.gait_generator import CpgGenerator, FootTargetGenerator
from bertctl.core.interrupt import raise_if_stop_requested
from bertctl.core.metrics import first_cycle_s
from bertctl.core.noise import NoiseSettings, sample_noise
from bertctl.core.push import Push, PushSettings, sample_push
from bertctl.core.sensors import Sensors, TrackingSample
from bertctl.errors import ConfigError
from bertctl.robot.backend import Backend, PushableBackend, supports_peak_restart, supports_push

__all__ = ["Rollout", "TrialSettings", "VelocityPeaks", "apply_push", "steady_start_s", "termination_reason"]

# Slack on the clock's comparisons: a step due "at" a time is due a hair before it.
_CLOCK_SLACK_S = 1e-9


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


def termination_reason(sample: TrackingSample, trunk_contact: bool | None, settings: TrialSettings) -> str | None:
    """Why a trial ends at this tracking sample: ``fell``, ``left_area``, or None."""
    roll, pitch = sample.rpy_rad[0], sample.rpy_rad[1]
    if abs(roll) > settings.max_tilt_rad or abs(pitch) > settings.max_tilt_rad or trunk_contact:
        return "fell"
    x, y = sample.position_m[0], sample.position_m[1]
    if abs(x) > settings.treadmill_length_m / 2 or abs(y) > settings.treadmill_width_m / 2:
        return "left_area"
    return None


def apply_push(backend: PushableBackend, push: Push | None, time_s: float) -> Push | None:
    """Start ``push`` on the backend once ``time_s`` reaches its start; returns the push still
    waiting (None once applied)."""
    if push is not None and time_s >= push.start_s - _CLOCK_SLACK_S:
        backend.push(push.force_n, push.duration_s)
        return None
    return push


class VelocityPeaks(NamedTuple):
    """The signed peaks max_t q_dot and max_t theta_dot (8,) of eq. ratio over some window."""

    joint_radps: np.ndarray
    motor_radps: np.ndarray


def steady_start_s(generator: FootTargetGenerator) -> float | None:
    """When the steady state starts on the episode's clock: the end of the CPG's first cycle
    (``bertctl.core.metrics.first_cycle_s``: swing plus stance, over the loop's CPG clock
    scale); None for a generator without a CPG (the RL-from-scratch baseline has no cycle)."""
    if not isinstance(generator, CpgGenerator) or generator.params is None:
        return None
    params, settings = generator.params, generator.controller.settings
    return first_cycle_s(params.swing_duration_s, params.stance_duration_s, settings.clock_scale)


class _Recorder:
    """Collects the per-control-step time series of an episode."""

    def __init__(self) -> None:
        self.rows: dict[str, list[np.ndarray]] = {}

    def add(self, sensors: Sensors, generator: FootTargetGenerator, targets: np.ndarray) -> None:
        feet = generator.foot_targets()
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
            **generator.signals(),
            "foot_target_x_m": feet.x_m,
            "foot_target_z_m": feet.z_m,
        }
        for key, value in values.items():
            self.rows.setdefault(key, []).append(np.asarray(value))

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.stack(v) for k, v in self.rows.items()}


class Rollout:
    """One episode of a foot-target generator on a backend, stepped one generator period at a time.

    ``start`` draws the episode's noise and then its push from one generator and resets the
    robot; ``advance_until`` steps it: a due push, foot targets, inverse kinematics, command,
    advance, and the fall and area rules judged at every tracking sample, as on the robot.
    The clock is the step count times the period (the backend's clock, with no drift).

    Args:
        backend: where the episode runs.
        generator: the foot targets (the CPG, or the RL-from-scratch baseline's action map).
        noise: trial noise settings (default: ``NoiseSettings()``).
        settings: trial rules (fall, area; the timeout is the driver's to apply).
        push: draw one lateral push per episode; the backend must support pushes.
        record: keep every step's sensors, targets and generator signals (``trajectory``).
        on_step: called with the rollout after ``start`` and after every generator period (a
            video samples its frames so); it may read the backend but must not change it.
        start_x_m: where the gait starts along the treadmill (``GaitConfig.start_x_m``).

    Attributes (after ``start``):
        tracking: every tracking sample of the episode, the start's first.
        drawn_push: the push this episode drew, or None.
        steps: generator periods run so far.
        wall_start: ``time.perf_counter()`` when the episode started.
        steady_from_s: when the steady-state peaks started (the first generator period ending
            at or after ``steady_start_s``), or None until then, on a backend that cannot
            restart its peaks, or without a CPG.
    """

    def __init__(
        self,
        backend: Backend,
        generator: FootTargetGenerator,
        *,
        noise: NoiseSettings | None = None,
        settings: TrialSettings | None = None,
        push: PushSettings | None = None,
        record: bool = False,
        on_step: Callable[[Rollout], None] | None = None,
        start_x_m: float | None = None,
    ) -> None:
        self.start_x_m = start_x_m
        self.backend = backend
        self.generator = generator
        self.noise = noise if noise is not None else NoiseSettings()
        self.settings = settings or TrialSettings()
        self.push_settings = push
        self.record = record
        self.on_step = on_step
        self.tracking: list[TrackingSample] = []
        self.drawn_push: Push | None = None
        self._pending: Push | None = None
        self.steps = 0
        self.wall_start = time.perf_counter()
        self._recorder: _Recorder | None = None
        self.steady_from_s: float | None = None
        self._steady_start_s: float | None = None
        self._first_cycle_peaks: VelocityPeaks | None = None

    @property
    def time_s(self) -> float:
        """The episode clock: periods run so far times the generator's period."""
        return self.steps * self.generator.dt_s

    def reached(self, time_s: float) -> bool:
        """Whether the episode clock has reached ``time_s`` (with the clock's slack)."""
        return self.time_s >= time_s - _CLOCK_SLACK_S

    def start(self, rng: np.random.Generator) -> Sensors:
        """Draw the noise (then the push) from ``rng``, reset generator and robot.

        Returns:
            The sensors at time 0.

        Raises:
            ConfigError: a push was asked of a backend that cannot push.
        """
        self.wall_start = time.perf_counter()
        noise = sample_noise(self.noise, rng)
        pushes = self.push_settings
        self.drawn_push = self._pending = sample_push(pushes, rng) if pushes is not None else None
        if self.drawn_push is not None and not supports_push(self.backend):
            raise ConfigError(f"the {self.backend.name} backend cannot apply pushes")
        self.generator.reset()
        sensors = self.backend.reset(noise, standing_motor_targets_rad(self.backend.geometry), self.start_x_m)
        self.tracking = [sensors.tracking]
        self.steps = 0
        self.steady_from_s, self._first_cycle_peaks = None, None
        self._steady_start_s = steady_start_s(self.generator)
        self._recorder = _Recorder() if self.record else None
        if self.on_step is not None:
            self.on_step(self)
        return sensors

    def advance_until(self, end_s: float, action: np.ndarray | None = None) -> tuple[list[TrackingSample], str | None]:
        """Run generator periods until the clock reaches ``end_s`` or the episode ends.

        Args:
            end_s: when to stop on the episode clock.
            action: the policy's action for these periods (None: the generator alone).

        Returns:
            The new tracking samples, and ``fell`` or ``left_area`` if the episode ended.

        Raises:
            SimulationError: the backend diverged.
        """
        backend, generator, dt_s = self.backend, self.generator, self.generator.dt_s
        due_s = end_s - _CLOCK_SLACK_S  # ``reached``'s comparison, taken apart: this runs every period
        samples: list[TrackingSample] = []
        reason = None
        while not self.steps * dt_s >= due_s and reason is None:
            raise_if_stop_requested()  # a safe point for Ctrl-C (core.interrupt)
            if self._pending is not None and supports_push(backend):
                self._pending = apply_push(backend, self._pending, self.time_s)
            targets = motor_targets_rad(generator.step(action), backend.geometry)
            backend.command(targets)
            new = backend.advance(dt_s)
            self.steps += 1
            if self.steady_from_s is None:  # until the steady state starts
                self._start_steady_peaks()
            if self._recorder is not None:
                self._recorder.add(backend.sensors(), self.generator, targets)
            if new:  # falls and the area are judged at the tracking rate, as on the robot
                samples.extend(new)
                self.tracking.extend(new)
                reason = termination_reason(new[-1], backend.trunk_on_ground(), self.settings)
            if self.on_step is not None:
                self.on_step(self)
        return samples, reason

    def _start_steady_peaks(self) -> None:
        """At the first period's end past the first cycle: keep the peaks so far, restart them."""
        start_s = self._steady_start_s
        if self.steady_from_s is not None or start_s is None or not self.reached(start_s):
            return
        if supports_peak_restart(self.backend):
            self._first_cycle_peaks = VelocityPeaks(*self.backend.peak_velocities())
            self.backend.restart_peaks()
            self.steady_from_s = self.time_s

    def peaks(self) -> tuple[VelocityPeaks, VelocityPeaks | None]:
        """The episode's peaks so far: over the whole episode (as the backend's clock has them),
        and in steady state (since ``steady_from_s``; None before it or where not measured)."""
        now = VelocityPeaks(*self.backend.peak_velocities())
        first = self._first_cycle_peaks
        if first is None:
            return now, None
        joint, motor = np.maximum(first.joint_radps, now.joint_radps), np.maximum(first.motor_radps, now.motor_radps)
        return VelocityPeaks(joint, motor), now

    def trajectory(self) -> dict[str, np.ndarray] | None:
        """The recorded time series so far (see ``_Recorder``), or None without ``record``."""
        return self._recorder.arrays() if self._recorder is not None else None
