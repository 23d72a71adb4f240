"""The PyBullet backend: bert's URDF driven through the series-elastic actuator model.

The actuators live outside PyBullet (``bertctl.core.actuator``): every physics step reads the joints
with one batched call, integrates the motors, and writes the spring torques with one batched
``TORQUE_CONTROL`` call (a torque lasts one ``stepSimulation``). PyBullet's default velocity
motors are disabled first, or they would fight the springs. Frames and PyBullet's window, only
when asked: ``render_rgb`` and ``SimSettings.gui`` (``bertctl.robot.viewer``).
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bertctl.core.actuator import ActuatorParams, motor_step_lists, paper_torques_from_urdf, sea_step, urdf_from_paper
from bertctl.core.command_path import CommandPath
from bertctl.core.controller import standing_motor_targets_rad
from bertctl.core.gaits import LEGS
from bertctl.core.kinematics import LegGeometry
from bertctl.core.model import RobotModel, resolve_model
from bertctl.core.noise import TrialNoise
from bertctl.core.paths import default_urdf_path
from bertctl.core.sensors import Sensors, TrackingSample
from bertctl.errors import ConfigError, ModelError, SimulationError
from bertctl.robot.floor import Floor
from bertctl.robot.pybullet_model import (
    TO_PAPER,
    apply_model,
    command_rigid,
    load_robot,
    natural_rates,
    solver_iterations,
)
from bertctl.robot.viewer import CameraSettings, connect, follow_in_window, render_frame, texture_floor

__all__ = ["JOINT_NAMES", "PyBulletSim", "SimSettings"]

JOINT_NAMES: tuple[str, ...] = tuple(f"{leg}_{j}" for leg in LEGS for j in ("hip", "knee"))
_GRAVITY_MPS2 = 9.81
_NO_LOAD = [0.0] * 8


@dataclass(frozen=True)
class SimSettings:
    """How the simulation runs.

    Attributes:
        urdf_path: the robot's URDF; the model's ``hip_half_width_m`` places its ``*_hip`` joints
            sideways (0.09 m, this project's URDF's own, unless the model says otherwise).
        physics_hz: physics rate; checked against the springs' stability limit at start-up.
        tracking_hz: rate of the simulated tracking system (the paper's: 60 Hz).
        start_x_m: start of the trunk along the treadmill, from its centre (the robot faces +x
            and starts 0.2 m from the rear end of the 3 m treadmill).
        settle_s: time the robot stands on its springs before the trial clock starts.
        ground_friction: the treadmill belt's friction coefficient (PyBullet multiplies it
            with the feet's).
        gui: show the trial in PyBullet's window (one per process; needs a display), in real time.
    """

    urdf_path: Path = field(default_factory=default_urdf_path)
    physics_hz: float = 1000.0
    tracking_hz: float = 60.0
    start_x_m: float = -1.3
    settle_s: float = 0.5
    ground_friction: float = 1.0
    gui: bool = False

    def __post_init__(self) -> None:
        if not self.physics_hz > 0 or not self.tracking_hz > 0:
            raise ConfigError("physics_hz and tracking_hz must be positive")
        if self.tracking_hz > self.physics_hz:
            raise ConfigError("tracking_hz cannot exceed physics_hz")
        if self.settle_s < 0:
            raise ConfigError("settle_s must be >= 0")


class PyBulletSim:
    """A PyBullet simulation of bert (headless, or in a window); implements ``bertctl.robot.Backend``.

    One instance owns one ``BulletClient``: create it inside the process that uses it.
    """

    name = "sim"
    supports_push = True  # a PushableBackend: ``push`` applies the lateral-push tests' force
    supports_render = True  # a RenderableBackend: ``render_rgb`` films the tracking camera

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
        self._client = self._connect()
        self._robot, plane = self._load_world()
        self._floor = Floor(self._client, self._pb, plane, self.settings.ground_friction)
        self._plane = plane
        self._joint_ids, self._foot_links = self._index_joints()
        self._disable_default_motors()
        apply_model(self._client, self._robot, self.model, self._foot_links)
        q_standing = urdf_from_paper(standing_motor_targets_rad(self.geometry))
        self.spring_frequency_radps, self.damping_rate_per_s = natural_rates(
            self._client, self._robot, self._joint_ids, self.actuator, q_standing
        )
        self._check_step_stability()
        self._nominal_mass = self._client.getDynamicsInfo(self._robot, -1)[0]
        self._nominal_inertia = self._client.getDynamicsInfo(self._robot, -1)[2]
        self.total_mass_kg = sum(
            self._client.getDynamicsInfo(self._robot, link)[0]
            for link in range(-1, self._client.getNumJoints(self._robot))
        )
        self._saved_state = self._client.saveState()
        self._theta = np.zeros(8)
        self._theta_dot = np.zeros(8)
        self._target = np.zeros(8)
        self._integral = [0.0] * 8
        self._path = CommandPath(self.settings.physics_hz / self.model.command_hz, [0] * 4, [0.0] * 8)
        self._offsets = np.zeros(8)
        self._push_force: list[float] = [0.0, 0.0, 0.0]
        self._push_steps_left = 0

    # -- set-up -------------------------------------------------------------------------
    def _connect(self):
        client, self._pb = connect(gui=self.settings.gui)
        client.setGravity(0, 0, -_GRAVITY_MPS2)
        client.setPhysicsEngineParameter(
            fixedTimeStep=self.dt_s,
            numSubSteps=0,
            deterministicOverlappingPairs=1,
            numSolverIterations=solver_iterations(self.actuator.rigid),
        )
        return client

    def _load_world(self) -> tuple[int, int]:
        path = Path(self.settings.urdf_path)
        if not path.is_file():
            raise ModelError(f"robot model not found: {path}")
        c = self._client
        plane_shape = c.createCollisionShape(self._pb.GEOM_PLANE)
        plane = c.createMultiBody(baseMass=0, baseCollisionShapeIndex=plane_shape)
        c.changeDynamics(plane, -1, lateralFriction=self.settings.ground_friction)
        texture_floor(c, plane)  # for the renderers alone
        robot = load_robot(c, self._pb, path, self.model.hip_half_width_m)
        for link in range(-1, c.getNumJoints(robot)):
            # PyBullet adds 0.04 linear and angular damping to every link by default.
            c.changeDynamics(robot, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0)
        return robot, plane

    def _index_joints(self) -> tuple[list[int], list[int]]:
        c = self._client
        by_name = {c.getJointInfo(self._robot, i)[1].decode(): i for i in range(c.getNumJoints(self._robot))}
        missing = [n for n in JOINT_NAMES if n not in by_name]
        if missing:
            raise ModelError(f"robot model {self.settings.urdf_path} has no joint {missing[0]!r}")
        # Fixed foot links are merged into the shanks at load time (URDF_MERGE_FIXED_LINKS,
        # 15% cheaper physics steps), so a foot's contact is a contact of its shank's link,
        # whose only collision shape is the foot sphere.
        ids = [by_name[n] for n in JOINT_NAMES]
        return ids, ids[1::2]

    def _disable_default_motors(self) -> None:
        self._client.setJointMotorControlArray(
            self._robot, self._joint_ids, self._pb.VELOCITY_CONTROL, forces=[0.0] * 8
        )

    def _check_step_stability(self) -> None:
        if self.actuator.rigid:
            return
        limit_s = self.actuator.stable_physics_step_s(self.spring_frequency_radps)
        if self.damping_rate_per_s > 0:  # explicit damping is stable while dt * rate < 2: keep < 1
            limit_s = min(limit_s, 1.0 / self.damping_rate_per_s)
        if self.dt_s > limit_s:
            act = self.actuator
            raise ConfigError(
                f"physics step {self.dt_s * 1e3:.3g} ms is too coarse for k={act.stiffness_nm_per_rad:g} Nm/rad, "
                f"spring damping {act.spring_damping_nms_per_rad:g} Nm s/rad and the servo's gains "
                f"(stable below {limit_s * 1e3:.3g} ms)"
            )

    # -- Backend contract ---------------------------------------------------------------
    def reset(self, noise: TrialNoise, standing_targets_rad: np.ndarray, start_x_m: float | None = None) -> Sensors:
        c = self._client
        c.restoreState(self._saved_state)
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
        self._apply_dynamics_noise(noise)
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
        self._path = CommandPath(hz / self.model.command_hz, delays, (targets + self._offsets).tolist())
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
        specific_force = (lin - self._lin_before) / self._period_s + np.array([0.0, 0.0, _GRAVITY_MPS2])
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

    def end_trial(self) -> None:
        pass  # the simulation simply waits for the next reset

    def close(self) -> None:
        if getattr(self, "_client", None) is not None:
            with contextlib.suppress(self._pb.error):
                self._client.disconnect()
            self._client = None

    # -- internals ----------------------------------------------------------------------
    def _apply_dynamics_noise(self, noise: TrialNoise) -> None:
        c = self._client
        scale = noise.trunk_mass_scale
        c.changeDynamics(
            self._robot,
            -1,
            mass=self._nominal_mass * scale,
            localInertiaDiagonal=[v * scale for v in self._nominal_inertia],
        )
        for link, friction, scale in zip(
            self._foot_links, self.model.foot_friction, noise.foot_friction_scale, strict=True
        ):
            c.changeDynamics(self._robot, link, lateralFriction=friction * scale)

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
