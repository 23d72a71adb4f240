"""What a simulated bert is whatever the engine: the engine-free half of ``PyBulletSim`` and
``MujocoSim`` (``SimulatedRobot``).

The motors' state, the driver's command path, the trial's noise streams and clock, the tracking
system's samples, the velocity peaks and the pushes are the same on both engines; an engine's
backend adds the bodies and contacts: its ``_run_physics`` (the hot loop: ``_sea_step``, set up
for the trial, updates the motors' state lists in place, and each step ends with ``_track``),
``_trunk_velocity_mps``, the tracking pose and the raw sensor readings.
"""

from __future__ import annotations

import numpy as np

from bertctl.core.actuator import ActuatorParams
from bertctl.core.command_path import CommandPath
from bertctl.core.kinematics import LegGeometry
from bertctl.core.model import RobotModel, resolve_model
from bertctl.core.noise import TrialNoise
from bertctl.core.sea_stepper import sea_stepper
from bertctl.core.sensors import Sensors, TrackingSample
from bertctl.robot.sim_settings import SimSettings

__all__ = ["SimulatedRobot", "track_peaks"]


def track_peaks(peak_q: list[float], peak_m: list[float], qd_urdf: list[float], theta_dot: list[float]) -> None:
    """Eq. ratio's signed peaks, max_t q_dot and max_t theta_dot, on the 1 kHz signals the robot's
    spring logs hold (the paper's joint velocities: knee = hip + relative). Updates ``peak_q`` and
    ``peak_m`` in place (Python floats, one pass: this runs every physics step); a motor's peak
    takes the new value unless the old one is greater, as ``max(new, old)`` would."""
    for i in (0, 2, 4, 6):
        k = i + 1
        hip = qd_urdf[i]
        knee = hip + qd_urdf[k]
        if hip > peak_q[i]:
            peak_q[i] = hip
        if knee > peak_q[k]:
            peak_q[k] = knee
        if not peak_m[i] > (velocity := theta_dot[i]):
            peak_m[i] = velocity
        if not peak_m[k] > (velocity := theta_dot[k]):
            peak_m[k] = velocity


class SimulatedRobot:
    """The Backend contract's engine-free half; a subclass calls ``_configure`` and
    ``_init_state`` in its constructor, and calls
    ``_begin_trial`` then ``_run_physics(settle steps)`` and ``_start_clock`` in its ``reset``.
    """

    name = "sim"
    supports_push = True  # a PushableBackend: ``push`` applies the lateral-push tests' force
    supports_peak_restart = True  # a PeakRestartBackend: ``restart_peaks`` (the steady-state R)

    engine: str  # the subclass's engine, one of ``bertctl.core.model_fields.ENGINES``
    settings: SimSettings
    model: RobotModel
    actuator: ActuatorParams
    geometry: LegGeometry
    cpg_clock_scale: float
    dt_s: float

    def _configure(
        self,
        settings: SimSettings | None,
        actuator: ActuatorParams | None,
        geometry: LegGeometry | None,
        model: RobotModel | str | None,
    ) -> None:
        """The constructor's shared part: settings, the model on this class's ``engine`` (the
        model a backend holds says what it runs on), its actuator and geometry, the CPG's clock
        and the physics step."""
        self.settings = settings or SimSettings()
        self.model = resolve_model(model).with_engine(self.engine)
        self.actuator = actuator or ActuatorParams.from_model(self.model)
        self.geometry = geometry or self.model.geometry()
        self.cpg_clock_scale = self.model.cpg_clock_scale  # how the robot's loop clocks the CPG
        self.dt_s = 1.0 / self.settings.physics_hz

    def _init_state(self) -> None:
        # The motors' state and the peaks live as Python float lists, which the hot loop updates
        # in place (``_run_physics``): no conversion to and from arrays at every control step.
        self._motor_theta, self._motor_theta_dot, self._motor_target = [0.0] * 8, [0.0] * 8, [0.0] * 8
        self._peak_q, self._peak_m = [0.0] * 8, [0.0] * 8
        self._integral = [0.0] * 8
        self._path = self._command_path([0] * 4, [0.0] * 8)
        self._offsets = np.zeros(8)
        self._push_force: list[float] = [0.0, 0.0, 0.0]
        self._push_steps_left = 0

    # -- Backend contract, the engine-free part ---------------------------------------------
    def command(self, motor_targets_rad: np.ndarray) -> None:
        """The newest motor targets: the driver takes the latest at each of its command ticks
        (``RobotModel.command_hz``) and each leg's motors receive it after that leg's latency;
        each motor's zero is off by the trial's ``motor_offsets_rad``."""
        self._path.command((np.asarray(motor_targets_rad, dtype=float) + self._offsets).tolist())

    def push(self, force_n: tuple[float, float, float], duration_s: float) -> None:
        """Apply a constant world-frame force at the trunk's centre of mass for ``duration_s``,
        starting with the next physics step (a lateral push)."""
        self._push_force = [float(f) for f in force_n]
        self._push_steps_left = max(1, round(duration_s * self.settings.physics_hz))

    def advance(self, duration_s: float) -> tuple[TrackingSample, ...]:
        steps = max(1, round(duration_s * self.settings.physics_hz))
        self._lin_before = self._trunk_velocity_mps()
        self._period_s = steps * self.dt_s
        self._new_tracking: list[TrackingSample] = []
        self._run_physics(steps, track=True)
        return tuple(self._new_tracking)

    def peak_velocities(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self._peak_q), np.array(self._peak_m)

    def restart_peaks(self) -> None:
        self._peak_q, self._peak_m = [0.0] * 8, [0.0] * 8

    @property
    def _theta(self) -> np.ndarray:
        """The motors' positions now (8,), a new array (the driver stub holds them on a fault)."""
        return np.array(self._motor_theta)

    @property
    def _theta_dot(self) -> np.ndarray:
        """The motors' velocities now (8,), a new array."""
        return np.array(self._motor_theta_dot)

    def end_trial(self) -> None:
        pass  # the simulation simply waits for the next reset

    # -- the engine's part ------------------------------------------------------------------
    def _run_physics(self, steps: int, *, track: bool) -> None:
        raise NotImplementedError

    def _trunk_velocity_mps(self) -> list[float]:
        """The trunk's linear velocity now, world frame (for the IMU's specific force)."""
        raise NotImplementedError

    def _sample_tracking(self) -> None:
        raise NotImplementedError

    # -- shared internals -------------------------------------------------------------------
    def _command_path(self, delays: list[int], targets: list[float]) -> CommandPath:
        """The driver's command path on this model: its rate, each leg's delay in physics steps,
        the targets it starts from, and how it passes a command on (held or ramped)."""
        period = self.settings.physics_hz / self.model.command_hz
        return CommandPath(period, delays, targets, self.model.command_interpolation)

    def _begin_trial(self, noise: TrialNoise, targets: np.ndarray) -> None:
        """The trial's noise streams, the motors standing on ``targets`` (their own zeros off by
        the noise), the springs' per-joint stiffness, each leg's latency, no push, no peaks."""
        self._noise = noise
        # Two streams from the trial's seed: the sensors' noise and the tracking system's, so that
        # reading the sensors more often (recording, a policy) leaves the tracking samples alone.
        sensor_seq, tracking_seq = np.random.SeedSequence(noise.sensor_seed).spawn(2)
        self._rng, self._tracking_rng = np.random.default_rng(sensor_seq), np.random.default_rng(tracking_seq)
        self._motor_theta, self._motor_theta_dot = targets.tolist(), [0.0] * 8
        self._integral = [0.0] * 8
        self._push_steps_left = 0
        self._peak_q, self._peak_m = [0.0] * 8, [0.0] * 8
        self._offsets = np.asarray(noise.motor_offsets_rad, dtype=float)
        self._stiffness = (self.actuator.stiffness_nm_per_rad * np.asarray(noise.stiffness_scale, dtype=float)).tolist()
        self._sea_step = sea_stepper(self.actuator, self.dt_s, self._stiffness, self._integral)
        hz = self.settings.physics_hz
        delays = [round((self.model.latency_s + lat) * hz) for lat in noise.leg_latency_s]
        self._path = self._command_path(delays, (targets + self._offsets).tolist())
        self._motor_target = (targets + self._offsets).tolist()  # the motors settle on their own zeros
        self._step = 0

    def _start_clock(self) -> Sensors:
        self._step = 0
        self._path.restart_clock()
        self._peak_q, self._peak_m = [0.0] * 8, [0.0] * 8
        self._track_period = self.settings.physics_hz / self.settings.tracking_hz
        self._next_track_index, self._next_track_step = 0, 0.0
        self._new_tracking = []
        self._sample_tracking()
        self._lin_before = self._trunk_velocity_mps()
        self._period_s = self.dt_s
        return self.sensors()

    def sensors(self) -> Sensors:
        raise NotImplementedError

    def _track(self, peak_q: list[float], peak_m: list[float], qd_urdf: list[float], theta_dot: list[float]) -> None:
        """After a tracked physics step: the peaks (``track_peaks``, in place), and a tracking
        sample when one is due."""
        track_peaks(peak_q, peak_m, qd_urdf, theta_dot)
        if self._step >= self._next_track_step:
            self._sample_tracking()

    def _record_tracking(self, position_m: np.ndarray, rpy_rad: np.ndarray) -> None:
        """A tracking sample of the trunk's pose now, with the tracking system's noise."""
        s = self._noise.settings
        sample = TrackingSample(
            time_s=self._step * self.dt_s,
            position_m=position_m + self._tracking_rng.normal(0.0, s.tracking_position_sigma_m, 3),
            rpy_rad=rpy_rad + self._tracking_rng.normal(0.0, s.tracking_angle_sigma_rad, 3),
        )
        self._tracking = sample
        self._new_tracking.append(sample)
        self._next_track_index += 1
        self._next_track_step = self._next_track_index * self._track_period  # when the next is due

    def _read_out(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        spring_nm: np.ndarray,
        imu: tuple[np.ndarray, np.ndarray],
        contacts: tuple[np.ndarray, bool],
    ) -> Sensors:
        """The sensors from the engine's readings (paper joint angles and velocities, spring
        torques, IMU specific force and angular velocity in the trunk's frame, foot and trunk
        contacts), with the sensors' noise."""
        s, noise = self._noise.settings, self._rng.normal(0.0, 1.0, 22)
        return Sensors(
            time_s=self._step * self.dt_s,
            joint_position_rad=q + s.joint_position_sigma_rad * noise[:8],
            joint_velocity_radps=qd + s.joint_velocity_sigma_radps * noise[8:16],
            motor_position_rad=self._theta,
            motor_velocity_radps=self._theta_dot,
            spring_torque_nm=spring_nm,
            imu_acceleration_mps2=imu[0] + s.imu_acceleration_sigma_mps2 * noise[16:19],
            imu_angular_velocity_radps=imu[1] + s.imu_gyro_sigma_radps * noise[19:22],
            tracking=self._tracking,
            foot_contacts=contacts[0],
            trunk_contact=contacts[1],
        )

    def _sea_torque_nm(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """The springs' torques (8,) on the paper's joint angles and velocities."""
        spring = np.asarray(self._stiffness) * (self._theta - q)
        if self.actuator.spring_damping_nms_per_rad:
            spring += self.actuator.spring_damping_nms_per_rad * (self._theta_dot - qd)
        return spring
