"""The PyBullet backend: bert's URDF driven through the series-elastic actuator model.

The actuators live outside PyBullet (``bertctl.core.actuator``): every physics step reads the joints
with one batched call, integrates the motors, and writes the spring torques with one batched
``TORQUE_CONTROL`` call (a torque lasts one ``stepSimulation``). The client and the bodies are a
``PyBulletWorld`` (``bertctl.robot.pybullet_world``: set-up, the saved state, dynamics), the
settings a ``SimSettings`` (``bertctl.robot.sim_settings``). Frames and PyBullet's window, only
when asked: ``render_rgb`` and ``SimSettings.gui`` (``bertctl.robot.viewer``).
"""

from __future__ import annotations

import math
import time

import numpy as np

from bertctl.core.actuator import ActuatorParams, motor_step_lists, paper_torques_from_urdf, sea_step, urdf_from_paper
from bertctl.core.command_path import CommandPath
from bertctl.core.controller import standing_motor_targets_rad
from bertctl.core.kinematics import LegGeometry
from bertctl.core.model import RobotModel, resolve_model
from bertctl.core.noise import TrialNoise
from bertctl.core.sensors import Sensors, TrackingSample
from bertctl.errors import SimulationError
from bertctl.robot.pybullet_model import TO_PAPER, command_rigid
from bertctl.robot.pybullet_world import GRAVITY_MPS2, JOINT_NAMES, PyBulletWorld
from bertctl.robot.sim_settings import SimSettings
from bertctl.robot.viewer import CameraSettings, follow_in_window, render_frame

__all__ = ["JOINT_NAMES", "PyBulletSim", "SimSettings"]

_NO_LOAD = [0.0] * 8


class PyBulletSim:
    """A PyBullet simulation of bert (headless, or in a window); implements ``bertctl.robot.Backend``.

    One instance owns one ``BulletClient``: create it inside the process that uses it.
    """

    name = "sim"
    supports_push = True  # a PushableBackend: ``push`` applies the lateral-push tests' force
    supports_render = True  # a RenderableBackend: ``render_rgb`` films the tracking camera
    supports_peak_restart = True  # a PeakRestartBackend: ``restart_peaks`` (the steady-state R)

    def __init__(
        self,
        settings: SimSettings | None = None,
        actuator: ActuatorParams | None = None,
        geometry: LegGeometry | None = None,
        model: RobotModel | str | None = None,
    ) -> None:
        self.settings = settings or SimSettings()
        self.model = resolve_model(model)
        self.actuator = actuator or ActuatorParams.from_model(self.model)
        self.geometry = geometry or self.model.geometry()
        self.cpg_clock_scale = self.model.cpg_clock_scale  # how the robot's loop clocks the CPG
        self.dt_s = 1.0 / self.settings.physics_hz
        q_standing = urdf_from_paper(standing_motor_targets_rad(self.geometry))
        self.world = PyBulletWorld(self.settings, self.model, self.actuator, q_standing)
        w = self.world
        # the hot path's handles, looked up once
        self._client, self._pb, self._robot, self._joint_ids = w.client, w.pb, w.robot_id, w.joint_ids
        self._floor, self._plane, self._foot_links = w.floor, w.floor.plane, w.foot_links
        self.spring_frequency_radps, self.damping_rate_per_s = w.spring_frequency_radps, w.damping_rate_per_s
        self.total_mass_kg = w.total_mass_kg
        self._theta = np.zeros(8)
        self._theta_dot = np.zeros(8)
        self._target = np.zeros(8)
        self._integral = [0.0] * 8
        self._path = self._command_path([0] * 4, [0.0] * 8)
        self._offsets = np.zeros(8)
        self._push_force: list[float] = [0.0, 0.0, 0.0]
        self._push_steps_left = 0

    # -- Backend contract ---------------------------------------------------------------
    def reset(self, noise: TrialNoise, standing_targets_rad: np.ndarray, start_x_m: float | None = None) -> Sensors:
        c = self._client
        self.world.restore_initial_state()
        # restoreState keeps the contact manifolds of the last episode (their warm-start
        # impulses): lift the robot clear and detect collisions once, so that every reset
        # starts from the same solver state and a seed gives the same episode.
        c.resetBasePositionAndOrientation(self._robot, [0.0, 0.0, 10.0], [0.0, 0.0, 0.0, 1.0])
        c.performCollisionDetection()
        self._plane = self._floor.place(noise.settings.floor_roughness_m, noise.floor_seed)
        self._noise = noise
        # Two streams from the trial's seed: the sensors' noise and the tracking system's, so that
        # reading the sensors more often (recording, a policy) leaves the tracking samples alone.
        sensor_seq, tracking_seq = np.random.SeedSequence(noise.sensor_seed).spawn(2)
        self._rng, self._tracking_rng = np.random.default_rng(sensor_seq), np.random.default_rng(tracking_seq)
        self.world.apply_dynamics_noise(noise, self.model.foot_friction)
        foot_clearance_m = 0.012 + 0.001  # foot radius plus 1 mm so the robot starts in the air
        x0 = (self.settings.start_x_m if start_x_m is None else start_x_m) + noise.start_xy_m[0]
        base_z = -self.geometry.nominal_foot_z_m + foot_clearance_m
        orientation = c.getQuaternionFromEuler([0.0, 0.0, noise.start_yaw_rad])
        c.resetBasePositionAndOrientation(self._robot, [x0, noise.start_xy_m[1], base_z], orientation)
        c.resetBaseVelocity(self._robot, [0, 0, 0], [0, 0, 0])
        targets = np.asarray(standing_targets_rad, dtype=float)
        q_start = urdf_from_paper(targets + noise.joint_offsets_rad)
        for jid, q in zip(self._joint_ids, q_start, strict=False):
            c.resetJointState(self._robot, jid, float(q), 0.0)
        self._theta = targets.copy()
        self._theta_dot = np.zeros(8)
        self._integral = [0.0] * 8
        self._push_steps_left = 0
        self._peak_joint, self._peak_motor = np.zeros(8), np.zeros(8)
        self._offsets = np.asarray(noise.motor_offsets_rad, dtype=float)
        self._stiffness = (self.actuator.stiffness_nm_per_rad * np.asarray(noise.stiffness_scale, dtype=float)).tolist()
        hz = self.settings.physics_hz
        delays = [round((self.model.latency_s + lat) * hz) for lat in noise.leg_latency_s]
        self._path = self._command_path(delays, (targets + self._offsets).tolist())
        self._target = targets + self._offsets  # the motors settle on their own zeros
        self._step = 0
        self._run_physics(round(self.settings.settle_s * self.settings.physics_hz), track=False)
        return self._start_clock()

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
        self._lin_before = self._client.getBaseVelocity(self._robot)[0]
        self._period_s = steps * self.dt_s
        self._new_tracking = []
        self._run_physics(steps, track=True)
        if self.settings.gui:
            follow_in_window(self._client, self._robot, self._step * self.dt_s, self._wall_start)
        return tuple(self._new_tracking)

    def render_rgb(self, camera: CameraSettings | None = None) -> np.ndarray:
        """The tracking camera's view now, ``(height_px, width_px, 3)`` uint8 RGB; headless, and it
        changes nothing in the simulation."""
        return render_frame(self._client, self._robot, camera or CameraSettings())

    def sensors(self) -> Sensors:
        c, s, rng = self._client, self._noise.settings, self._rng
        states = c.getJointStates(self._robot, self._joint_ids)
        q = TO_PAPER @ [st[0] for st in states]
        qd = TO_PAPER @ [st[1] for st in states]
        _, orientation = c.getBasePositionAndOrientation(self._robot)
        rotation = np.array(c.getMatrixFromQuaternion(orientation)).reshape(3, 3)
        lin, ang = (np.array(v) for v in c.getBaseVelocity(self._robot))
        specific_force = (lin - self._lin_before) / self._period_s + np.array([0.0, 0.0, GRAVITY_MPS2])
        touching = {pt[3] for pt in c.getContactPoints(bodyA=self._robot, bodyB=self._plane)}
        noise = rng.normal(0.0, 1.0, 22)
        return Sensors(
            time_s=self._step * self.dt_s,
            joint_position_rad=q + s.joint_position_sigma_rad * noise[:8],
            joint_velocity_radps=qd + s.joint_velocity_sigma_radps * noise[8:16],
            motor_position_rad=self._theta.copy(),
            motor_velocity_radps=self._theta_dot.copy(),
            spring_torque_nm=self._spring_torque_nm(q, qd, states),
            imu_acceleration_mps2=rotation.T @ specific_force + s.imu_acceleration_sigma_mps2 * noise[16:19],
            imu_angular_velocity_radps=rotation.T @ ang + s.imu_gyro_sigma_radps * noise[19:22],
            tracking=self._tracking,
            foot_contacts=np.array([link in touching for link in self._foot_links]),
            trunk_contact=-1 in touching,
        )

    def trunk_on_ground(self) -> bool:
        return bool(self._client.getContactPoints(bodyA=self._robot, bodyB=self._plane, linkIndexA=-1))

    def peak_velocities(self) -> tuple[np.ndarray, np.ndarray]:
        return self._peak_joint.copy(), self._peak_motor.copy()

    def restart_peaks(self) -> None:
        self._peak_joint, self._peak_motor = np.zeros(8), np.zeros(8)

    def end_trial(self) -> None:
        pass  # the simulation simply waits for the next reset

    def close(self) -> None:
        if getattr(self, "world", None) is not None:
            self.world.close()
            self._client = None

    # -- internals ----------------------------------------------------------------------
    def _command_path(self, delays: list[int], targets: list[float]) -> CommandPath:
        """The driver's command path on this model: its rate, each leg's delay in physics steps,
        the targets it starts from, and how it passes a command on (held or ramped)."""
        period = self.settings.physics_hz / self.model.command_hz
        return CommandPath(period, delays, targets, self.model.command_interpolation)

    def _start_clock(self) -> Sensors:
        self._step = 0
        self._path.restart_clock()
        self._wall_start = time.perf_counter()
        self._peak_joint = np.zeros(8)
        self._peak_motor = np.zeros(8)
        self._track_period = self.settings.physics_hz / self.settings.tracking_hz
        self._next_track_index = 0
        self._new_tracking = []
        self._sample_tracking()
        self._lin_before = self._client.getBaseVelocity(self._robot)[0]
        self._period_s = self.dt_s
        return self.sensors()

    def _run_physics(self, steps: int, *, track: bool) -> None:
        """The hot path: one batched read, the actuator model, one batched write, one step.

        On Python floats: on 8-element arrays each numpy call costs about 1 us, which would
        make this loop dearer than the physics step itself.
        """
        c, robot, ids, act, dt = self._client, self._robot, self._joint_ids, self.actuator, self.dt_s
        get_states, set_array, step_sim = c.getJointStates, c.setJointMotorControlArray, c.stepSimulation
        torque_mode = self._pb.TORQUE_CONTROL
        theta, theta_dot, target = self._theta.tolist(), self._theta_dot.tolist(), self._target.tolist()
        peak_q, peak_m = self._peak_joint.tolist(), self._peak_motor.tolist()
        stiffness, integral, deliver = self._stiffness, self._integral, self._path.deliver
        for _ in range(steps):
            deliver(self._step, target)
            states = get_states(robot, ids)
            q_urdf = [s[0] for s in states]
            qd_urdf = [s[1] for s in states]
            if act.rigid:
                theta, theta_dot, _ = motor_step_lists(theta, theta_dot, target, _NO_LOAD, act, dt, integral)
                command_rigid(self._client, self._pb, self._robot, self._joint_ids, theta, theta_dot)
            else:
                theta, theta_dot, torques = sea_step(
                    theta, theta_dot, target, q_urdf, qd_urdf, act, dt, stiffness, integral
                )
                set_array(robot, ids, torque_mode, forces=torques)
            if self._push_steps_left:
                self._apply_push()
            step_sim()
            self._step += 1
            if track:
                # Eq. ratio's signed peaks, max_t q_dot and max_t theta_dot, on the 1 kHz signals the
                # robot's spring logs hold (the paper's joint velocities: knee = hip + relative).
                for i in range(0, 8, 2):
                    hip, knee = qd_urdf[i], qd_urdf[i] + qd_urdf[i + 1]
                    if hip > peak_q[i]:
                        peak_q[i] = hip
                    if knee > peak_q[i + 1]:
                        peak_q[i + 1] = knee
                peak_m = [p if p > v else v for p, v in zip(peak_m, theta_dot, strict=True)]
                if self._step >= self._next_track_index * self._track_period:
                    self._sample_tracking()
        self._theta, self._theta_dot, self._target = np.array(theta), np.array(theta_dot), np.array(target)
        self._peak_joint, self._peak_motor = np.array(peak_q), np.array(peak_m)

    def _apply_push(self) -> None:
        position = self._client.getBasePositionAndOrientation(self._robot)[0]
        self._client.applyExternalForce(self._robot, -1, self._push_force, position, self._pb.WORLD_FRAME)
        self._push_steps_left -= 1

    def _sample_tracking(self) -> None:
        c, s = self._client, self._noise.settings
        position, orientation = c.getBasePositionAndOrientation(self._robot)
        if not all(map(math.isfinite, position)):
            raise SimulationError("the simulation diverged (non-finite trunk position)")
        rpy = np.array(c.getEulerFromQuaternion(orientation))
        sample = TrackingSample(
            time_s=self._step * self.dt_s,
            position_m=np.array(position) + self._tracking_rng.normal(0.0, s.tracking_position_sigma_m, 3),
            rpy_rad=rpy + self._tracking_rng.normal(0.0, s.tracking_angle_sigma_rad, 3),
        )
        self._tracking = sample
        self._new_tracking.append(sample)
        self._next_track_index += 1

    def _spring_torque_nm(self, q: np.ndarray, qd: np.ndarray, states: list) -> np.ndarray:
        if self.actuator.rigid:
            return paper_torques_from_urdf([st[3] for st in states])
        spring = np.asarray(self._stiffness) * (self._theta - q)
        if self.actuator.spring_damping_nms_per_rad:
            spring += self.actuator.spring_damping_nms_per_rad * (self._theta_dot - qd)
        return spring
