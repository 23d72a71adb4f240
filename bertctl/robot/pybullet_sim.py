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

from bertctl.core.actuator import ActuatorParams, motor_step_lists, paper_torques_from_urdf, urdf_from_paper
from bertctl.core.controller import standing_motor_targets_rad
from bertctl.core.kinematics import LegGeometry
from bertctl.core.model import RobotModel, resolve_model
from bertctl.core.noise import TrialNoise
from bertctl.core.sensors import Sensors, TrackingSample
from bertctl.errors import ConfigError, SimulationError
from bertctl.robot.pybullet_model import TO_PAPER, command_rigid
from bertctl.robot.pybullet_world import GRAVITY_MPS2, JOINT_NAMES, PyBulletWorld
from bertctl.robot.sim_settings import SimSettings
from bertctl.robot.simulated_robot import SimulatedRobot
from bertctl.robot.viewer import CameraSettings, follow_in_window, render_frame

__all__ = ["JOINT_NAMES", "PyBulletSim", "SimSettings"]

_NO_LOAD = [0.0] * 8


class PyBulletSim(SimulatedRobot):
    """A PyBullet simulation of bert (headless, or in a window); implements ``bertctl.robot.Backend``
    (its engine-free half is ``SimulatedRobot``'s).

    One instance owns one ``BulletClient``: create it inside the process that uses it.
    """

    engine = "pybullet"
    supports_render = True  # a RenderableBackend: ``render_rgb`` films the tracking camera

    def __init__(
        self,
        settings: SimSettings | None = None,
        actuator: ActuatorParams | None = None,
        geometry: LegGeometry | None = None,
        model: RobotModel | str | None = None,
    ) -> None:
        chosen = resolve_model(model) if model is not None else None
        if chosen is not None and chosen.engine != self.engine:
            # a model made for another engine must not run here unseen (a caller that builds
            # PyBulletSim itself, not through ``bertctl.robot.factory.sim_backend``)
            raise ConfigError(
                f"model {chosen.name} runs on {chosen.engine}, not pybullet: build its simulation with "
                "bertctl.robot.factory.sim_backend"
            )
        self._configure(settings, actuator, geometry, chosen)  # the model resolved once
        q_standing = urdf_from_paper(standing_motor_targets_rad(self.geometry))
        self.world = PyBulletWorld(self.settings, self.model, self.actuator, q_standing)
        w = self.world
        # the hot path's handles, looked up once
        self._client, self._pb, self._robot, self._joint_ids = w.client, w.pb, w.robot_id, w.joint_ids
        self._floor, self._plane, self._foot_links = w.floor, w.floor.plane, w.foot_links
        self.spring_frequency_radps, self.damping_rate_per_s = w.spring_frequency_radps, w.damping_rate_per_s
        self.total_mass_kg = w.total_mass_kg
        self._init_state()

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
        self._begin_trial(noise, targets)
        self._run_physics(round(self.settings.settle_s * self.settings.physics_hz), track=False)
        return self._start_clock()

    def advance(self, duration_s: float) -> tuple[TrackingSample, ...]:
        samples = super().advance(duration_s)
        if self.settings.gui:
            follow_in_window(self._client, self._robot, self._step * self.dt_s, self._wall_start)
        return samples

    def render_rgb(self, camera: CameraSettings | None = None) -> np.ndarray:
        """The tracking camera's view now, ``(height_px, width_px, 3)`` uint8 RGB; headless, and it
        changes nothing in the simulation."""
        return render_frame(self._client, self._robot, camera or CameraSettings())

    def sensors(self) -> Sensors:
        c = self._client
        states = c.getJointStates(self._robot, self._joint_ids)
        q = TO_PAPER @ [st[0] for st in states]
        qd = TO_PAPER @ [st[1] for st in states]
        _, orientation = c.getBasePositionAndOrientation(self._robot)
        rotation = np.array(c.getMatrixFromQuaternion(orientation)).reshape(3, 3)
        lin, ang = (np.array(v) for v in c.getBaseVelocity(self._robot))
        specific_force = (lin - self._lin_before) / self._period_s + np.array([0.0, 0.0, GRAVITY_MPS2])
        touching = {pt[3] for pt in c.getContactPoints(bodyA=self._robot, bodyB=self._plane)}
        return self._read_out(
            q,
            qd,
            self._spring_torque_nm(q, qd, states),
            (rotation.T @ specific_force, rotation.T @ ang),
            (np.array([link in touching for link in self._foot_links]), -1 in touching),
        )

    def trunk_on_ground(self) -> bool:
        return bool(self._client.getContactPoints(bodyA=self._robot, bodyB=self._plane, linkIndexA=-1))

    def close(self) -> None:
        if getattr(self, "world", None) is not None:
            self.world.close()
            self._client = None

    # -- internals ----------------------------------------------------------------------
    def _start_clock(self) -> Sensors:
        self._wall_start = time.perf_counter()
        return super()._start_clock()

    def _trunk_velocity_mps(self) -> list[float]:
        return list(self._client.getBaseVelocity(self._robot)[0])

    def _run_physics(self, steps: int, *, track: bool) -> None:
        """The hot path: one batched read, the actuator model, one batched write, one step.

        On Python floats: on 8-element arrays each numpy call costs about 1 us, which would
        make this loop dearer than the physics step itself.
        """
        c, robot, ids, act, dt = self._client, self._robot, self._joint_ids, self.actuator, self.dt_s
        get_states, set_array, step_sim = c.getJointStates, c.setJointMotorControlArray, c.stepSimulation
        torque_mode, rigid = self._pb.TORQUE_CONTROL, act.rigid
        theta, theta_dot, target = self._motor_theta, self._motor_theta_dot, self._motor_target  # updated in place
        peak_q, peak_m = self._peak_q, self._peak_m
        sea, integral, deliver = self._sea_step, self._integral, self._path.deliver
        for _ in range(steps):
            deliver(self._step, target)
            states = get_states(robot, ids)
            q_urdf = [s[0] for s in states]
            qd_urdf = [s[1] for s in states]
            if rigid:
                theta[:], theta_dot[:], _ = motor_step_lists(theta, theta_dot, target, _NO_LOAD, act, dt, integral)
                command_rigid(self._client, self._pb, self._robot, self._joint_ids, theta, theta_dot)
            else:  # theta and theta_dot in place
                set_array(robot, ids, torque_mode, forces=sea(theta, theta_dot, target, q_urdf, qd_urdf))
            if self._push_steps_left:
                self._apply_push()
            step_sim()
            self._step += 1
            if track:
                self._track(peak_q, peak_m, qd_urdf, theta_dot)

    def _apply_push(self) -> None:
        position = self._client.getBasePositionAndOrientation(self._robot)[0]
        self._client.applyExternalForce(self._robot, -1, self._push_force, position, self._pb.WORLD_FRAME)
        self._push_steps_left -= 1

    def _sample_tracking(self) -> None:
        position, orientation = self._client.getBasePositionAndOrientation(self._robot)
        if not all(map(math.isfinite, position)):
            raise SimulationError("the simulation diverged (non-finite trunk position)")
        self._record_tracking(np.array(position), np.array(self._client.getEulerFromQuaternion(orientation)))

    def _spring_torque_nm(self, q: np.ndarray, qd: np.ndarray, states: list) -> np.ndarray:
        if self.actuator.rigid:
            return paper_torques_from_urdf([st[3] for st in states])
        return self._sea_torque_nm(q, qd)
