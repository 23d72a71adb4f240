"""A fake robot for testing the tooling without PyBullet: numpy only, about 20 ms for a 5 s trial.

``FakeBackend`` implements ``bertctl.robot.Backend`` with a few lines of made-up mechanics, so
that ``optimize``, ``evaluate``, ``report`` and the CLI can be tested (``--backend fake``)
where no simulator is installed or where the test is about storage, resuming, interrupts,
tables or exit codes rather than about the robot (as SB3 ships its own test environments).

It is a stand-in for testing the tooling, NOT a model of bert: its numbers say nothing about
the robot and belong in no table of results. What it does, so that an optimizer has something
to optimize and a trial can end in each of its ways:

- motors: first-order servos towards their targets (after the trial's latency), capped at the
  actuators' ``max_motor_velocity_radps`` (4 rad/s);
- joints: each joint hangs on its motor through a damped spring, so a joint may outrun its
  motor; the spring torque is ``k (theta - q)``;
- feet: forward kinematics of the joints; a foot touches the ground where its leg reaches down
  to the trunk's height;
- trunk: its forward speed relaxes towards the speed at which the touching feet sweep to the
  rear, times a grip that grows with the foot friction (so the speed grows smoothly with step
  length x step frequency, until the motors saturate); its height follows the longest leg on
  the ground and flies ballistically when the legs retract faster than it falls; pitch and roll
  follow the legs' height differences;
- falls: where the motors lag far behind their targets (a low-passed mean |target - theta|
  above ``lag_limit_rad``: the gait asks more than the velocity cap allows), the trunk rolls
  over, so extreme gaits fall.

The same noise (``TrialNoise``, its ``sensor_seed`` included) and the same calls give the same
trial. The tracking stream and the sensor noise draw from separate generators, so reading the
sensors (recording a trajectory) does not change the tracking samples.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np

from bertctl.core.actuator import ActuatorParams
from bertctl.core.kinematics import LegGeometry
from bertctl.core.noise import TrialNoise
from bertctl.core.sensors import Sensors, TrackingSample
from bertctl.errors import ConfigError, SimulationError

__all__ = ["FakeBackend", "FakeSettings"]

_GRAVITY_MPS2 = 9.81


@dataclass(frozen=True)
class FakeSettings:
    """The made-up mechanics of the fake robot (see the module's docstring).

    Attributes:
        tracking_hz: rate of the tracking samples (the robot's: 60 Hz).
        max_step_s: longest integration step; ``advance`` splits longer durations.
        start_x_m: start of the trunk along the treadmill (as the simulation's).
        motor_time_constant_s: time constant of the motor servos below their velocity cap.
        spring_frequency_radps, spring_damping_ratio: the joint-on-spring oscillator.
        contact_band_m: a foot this far above the ground no longer touches it.
        speed_time_constant_s: how fast the trunk's speed follows the feet's sweep.
        lag_time_constant_s: low-pass of the motors' lag behind their targets.
        lag_limit_rad: mean lag above which the trunk starts rolling over.
        fall_rate_radps_per_rad: roll rate per radian of lag above the limit.
        trunk_length_m, trunk_width_m: hip to hip, for pitch and roll from the leg heights.
        foot_radius_m: the feet's radius.
        min_trunk_height_m: below this the trunk touches the ground.
        total_mass_kg: reported mass (bert's URDF: 3.1 kg).
    """

    tracking_hz: float = 60.0
    max_step_s: float = 0.005
    start_x_m: float = -1.3
    motor_time_constant_s: float = 0.01
    spring_frequency_radps: float = 40.0
    spring_damping_ratio: float = 0.3
    contact_band_m: float = 0.005
    speed_time_constant_s: float = 0.2
    lag_time_constant_s: float = 0.5
    lag_limit_rad: float = 0.2
    fall_rate_radps_per_rad: float = 10.0
    trunk_length_m: float = 0.2
    trunk_width_m: float = 0.1
    foot_radius_m: float = 0.012
    min_trunk_height_m: float = 0.04
    total_mass_kg: float = 3.1

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value) or (value <= 0 and f.name != "start_x_m"):
                raise ConfigError(f"fake backend {f.name} must be a positive number, got {value!r}")
        if self.max_step_s * self.spring_frequency_radps > 0.5:
            raise ConfigError("fake backend max_step_s is too coarse for its spring_frequency_radps")


class FakeBackend:
    """A cheap, deterministic fake robot; implements ``bertctl.robot.Backend`` (``make_backend("fake")``).

    The hot path works on Python floats: on 8-element arrays each numpy call costs about 1 us,
    more than the arithmetic of a whole step.
    """

    name = "fake"
    supports_peak_restart = True  # a PeakRestartBackend: ``restart_peaks`` (the steady-state R)

    def __init__(
        self,
        settings: FakeSettings | None = None,
        actuator: ActuatorParams | None = None,
        geometry: LegGeometry | None = None,
    ) -> None:
        self.settings = settings or FakeSettings()
        self.actuator = actuator or ActuatorParams()
        self.geometry = geometry or LegGeometry()
        self.total_mass_kg = self.settings.total_mass_kg
        self.closed = False

    # -- Backend contract ---------------------------------------------------------------
    def reset(self, noise: TrialNoise, standing_targets_rad: np.ndarray, start_x_m: float | None = None) -> Sensors:
        sensor_seed, tracking_seed = np.random.SeedSequence(noise.sensor_seed).spawn(2)
        self._noise = noise
        self._sensor_rng = np.random.default_rng(sensor_seed)
        self._tracking_rng = np.random.default_rng(tracking_seed)
        targets = np.asarray(standing_targets_rad, dtype=float)
        self._theta, self._theta_dot = targets.tolist(), [0.0] * 8
        self._q, self._q_dot = (targets + noise.joint_offsets_rad).tolist(), [0.0] * 8
        self._target, self._pending = targets.tolist(), []
        self._peak_joint, self._peak_motor = [0.0] * 8, [0.0] * 8
        friction = 0.9 * float(np.mean(noise.foot_friction_scale))
        self._grip = friction / (friction + 0.3)
        self._time_s, self._next_sample = 0.0, 0
        x0 = self.settings.start_x_m if start_x_m is None else start_x_m
        self._xy = [x0 + noise.start_xy_m[0], noise.start_xy_m[1]]
        self._yaw = noise.start_yaw_rad
        self._speed_mps = self._vz_mps = self._lag_rad = self._roll_over_rad = 0.0
        self._feet_x, feet_z = self._feet()
        self._height_m = self._leg_height_m(feet_z)
        self._tilt = self._leg_tilt_rad(feet_z)
        self._rates_radps, self._accel_mps2 = (0.0, 0.0), (0.0, 0.0)
        self._contacts = self._contact_weights(feet_z)
        self._pose = self._current_pose()
        self._tracking = self._sample(0.0, self._pose)
        return self.sensors()

    def command(self, motor_targets_rad: np.ndarray) -> None:
        targets = np.asarray(motor_targets_rad, dtype=float).tolist()
        if self._noise.latency_s == 0.0:
            self._target = targets
        else:
            self._pending.append((self._time_s + self._noise.latency_s, targets))

    def advance(self, duration_s: float) -> tuple[TrackingSample, ...]:
        if not duration_s > 0:
            raise ConfigError(f"advance needs a positive duration, got {duration_s!r}")
        steps = max(1, math.ceil(duration_s / self.settings.max_step_s - 1e-9))
        dt = duration_s / steps
        samples: list[TrackingSample] = []
        for _ in range(steps):
            start_s, before = self._time_s, self._pose
            self._step(dt)
            self._pose = self._current_pose()
            samples += self._take_samples(before, self._pose, start_s, dt)
        return tuple(samples)

    def sensors(self) -> Sensors:
        s = self._noise.settings
        noise = self._sensor_rng.normal(0.0, 1.0, 22)
        theta, q = np.array(self._theta), np.array(self._q)
        accel = np.array([self._accel_mps2[0], 0.0, _GRAVITY_MPS2 + self._accel_mps2[1]])
        return Sensors(
            time_s=self._time_s,
            joint_position_rad=q + s.joint_position_sigma_rad * noise[:8],
            joint_velocity_radps=np.array(self._q_dot) + s.joint_velocity_sigma_radps * noise[8:16],
            motor_position_rad=theta,
            motor_velocity_radps=np.array(self._theta_dot),
            spring_torque_nm=self.actuator.stiffness_nm_per_rad * (theta - q),
            imu_acceleration_mps2=accel + s.imu_acceleration_sigma_mps2 * noise[16:19],
            imu_angular_velocity_radps=np.array([*self._rates_radps, 0.0]) + s.imu_gyro_sigma_radps * noise[19:22],
            tracking=self._tracking,
            foot_contacts=np.array(self._contacts) > 0.5,
            trunk_contact=self.trunk_on_ground(),
        )

    def trunk_on_ground(self) -> bool:
        return self._height_m < self.settings.min_trunk_height_m

    def peak_velocities(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self._peak_joint), np.array(self._peak_motor)

    def restart_peaks(self) -> None:
        self._peak_joint, self._peak_motor = [0.0] * 8, [0.0] * 8

    def end_trial(self) -> None:
        self._pending = []  # a robot would disarm and hold; the fake waits for the next reset

    def close(self) -> None:
        self.closed = True  # nothing to release; closing twice is fine

    # -- the made-up mechanics ------------------------------------------------------------
    def _step(self, dt: float) -> None:
        """Motors, joints and trunk over one step of ``dt`` seconds."""
        s, t = self.settings, self._time_s + dt
        while self._pending and self._pending[0][0] <= t + 1e-12:
            self._target = self._pending.pop(0)[1]
        cap_rad = self.actuator.max_motor_velocity_radps * dt
        gain = 1.0 - math.exp(-dt / s.motor_time_constant_s)
        w = s.spring_frequency_radps
        stiff, damp = w * w * dt, 2.0 * s.spring_damping_ratio * w * dt
        theta, theta_dot, q, q_dot = self._theta, self._theta_dot, self._q, self._q_dot
        peak_q, peak_m, lag_rad = self._peak_joint, self._peak_motor, 0.0
        for i, target in enumerate(self._target):
            error = target - theta[i]
            move = min(cap_rad, max(-cap_rad, error * gain))  # the velocity cap, in every step
            theta[i] += move
            theta_dot[i] = move / dt
            q_dot[i] += stiff * (theta[i] - q[i]) - damp * q_dot[i]  # the joint on its spring
            q[i] += q_dot[i] * dt
            peak_q[i] = max(peak_q[i], q_dot[i])  # eq. ratio's signed peaks
            peak_m[i] = max(peak_m[i], theta_dot[i])
            lag_rad += abs(error - move)
        self._move_trunk(dt)
        self._roll_over(lag_rad / 8.0, dt)
        self._time_s = t

    def _move_trunk(self, dt: float) -> None:
        """Speed, height, tilt and position of the trunk after the legs moved."""
        s = self.settings
        feet_x, feet_z = self._feet()
        sweep_mps = [(before - now) / dt for before, now in zip(self._feet_x, feet_x, strict=True)]  # > 0: to the rear
        self._feet_x = feet_x
        contacts = self._contacts = self._contact_weights(feet_z)
        support = sum(contacts)
        speed_before, vz_before = self._speed_mps, self._vz_mps
        if support > 0.5:
            stumble = max(0.0, 1.0 - abs(self._roll_over_rad) / 0.7)
            push_mps = self._grip * stumble * sum(c * v for c, v in zip(contacts, sweep_mps, strict=True)) / support
            self._speed_mps += (push_mps - self._speed_mps) * min(1.0, dt / s.speed_time_constant_s)
        self._height_m, self._vz_mps = self._vertical(self._leg_height_m(feet_z), dt)
        tilt = self._leg_tilt_rad(feet_z)
        self._rates_radps = ((tilt[0] - self._tilt[0]) / dt, (tilt[1] - self._tilt[1]) / dt)
        self._tilt = tilt
        self._accel_mps2 = ((self._speed_mps - speed_before) / dt, (self._vz_mps - vz_before) / dt)
        self._xy[0] += self._speed_mps * math.cos(self._yaw) * dt
        self._xy[1] += self._speed_mps * math.sin(self._yaw) * dt

    def _roll_over(self, lag_rad: float, dt: float) -> None:
        """Roll the trunk over while the motors lag too far behind their targets."""
        s = self.settings
        self._lag_rad += (lag_rad - self._lag_rad) * min(1.0, dt / s.lag_time_constant_s)
        excess = self._lag_rad - s.lag_limit_rad
        if excess > 0:
            self._roll_over_rad += s.fall_rate_radps_per_rad * excess * dt
        else:  # recovers within about 0.3 s
            self._roll_over_rad -= self._roll_over_rad * min(1.0, dt / 0.3)

    def _vertical(self, leg_height_m: float, dt: float) -> tuple[float, float]:
        """The trunk's new height and vertical speed: held up by the longest leg, or flying."""
        if leg_height_m >= self._height_m:  # the legs push the trunk up (and may launch it)
            return leg_height_m, (leg_height_m - self._height_m) / dt
        vz = self._vz_mps - _GRAVITY_MPS2 * dt
        height = self._height_m + vz * dt
        if height <= leg_height_m:  # landed
            return leg_height_m, 0.0
        return height, vz

    def _feet(self) -> tuple[list[float], list[float]]:
        """Foot positions (4) relative to each hip, x forward and z up: the formula of
        ``bertctl.core.kinematics.forward_kinematics``, on floats."""
        l1, l2, q = self.geometry.thigh_length_m, self.geometry.shank_length_m, self._q
        sin, cos = math.sin, math.cos
        x = [-l1 * sin(q[i]) - l2 * sin(q[i + 1]) for i in range(0, 8, 2)]
        z = [-l1 * cos(q[i]) - l2 * cos(q[i + 1]) for i in range(0, 8, 2)]
        return x, z

    def _leg_height_m(self, feet_z: list[float]) -> float:
        return self.settings.foot_radius_m - min(feet_z)

    def _contact_weights(self, feet_z: list[float]) -> list[float]:
        """1 for a foot on the ground, falling to 0 at ``contact_band_m`` above it."""
        ground_m, band_m = self._height_m - self.settings.foot_radius_m, self.settings.contact_band_m
        return [min(1.0, max(0.0, 1.0 - (ground_m + z) / band_m)) for z in feet_z]

    def _leg_tilt_rad(self, feet_z: list[float]) -> tuple[float, float]:
        """Roll and pitch the legs' heights give the trunk (shorter right legs: roll > 0)."""
        fr, fl, hr, hl = feet_z
        roll = (fr + hr - fl - hl) / (2.0 * self.settings.trunk_width_m)
        pitch = (fr + fl - hr - hl) / (2.0 * self.settings.trunk_length_m)
        return roll, pitch

    def _current_pose(self) -> tuple[float, ...]:
        """Trunk position and roll, pitch, yaw."""
        roll, pitch = self._tilt
        return (self._xy[0], self._xy[1], self._height_m, roll + self._roll_over_rad, pitch, self._yaw)

    def _take_samples(
        self, before: tuple[float, ...], after: tuple[float, ...], start_s: float, dt: float
    ) -> list[TrackingSample]:
        """The tracking samples due in (start_s, start_s + dt], interpolated at their exact times."""
        if not all(map(math.isfinite, after)):
            raise SimulationError("the fake robot diverged (non-finite trunk pose)")
        period_s, samples = 1.0 / self.settings.tracking_hz, []
        while self._next_sample * period_s <= start_s + dt + 1e-9:
            time_s = self._next_sample * period_s
            share = min(1.0, max(0.0, (time_s - start_s) / dt))
            samples.append(self._sample(time_s, [b + (a - b) * share for b, a in zip(before, after, strict=True)]))
        return samples

    def _sample(self, time_s: float, pose: Sequence[float]) -> TrackingSample:
        """The next tracking sample, of ``pose`` at ``time_s``, with the tracking noise."""
        s = self._noise.settings
        noise = self._tracking_rng.normal(0.0, 1.0, 6)
        self._tracking = TrackingSample(
            time_s=time_s,
            position_m=np.array(pose[:3]) + s.tracking_position_sigma_m * noise[:3],
            rpy_rad=np.array(pose[3:]) + s.tracking_angle_sigma_rad * noise[3:],
        )
        self._next_sample += 1
        return self._tracking
