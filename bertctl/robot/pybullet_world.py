"""bert's PyBullet world: one ``BulletClient`` holding the treadmill's floor and the robot, set up
for torque control through the series-elastic actuators.

Building it loads the URDF with the model's hip width and dynamics, disables PyBullet's default
velocity motors (they would fight the springs), measures the legs' spring frequency and damping
rate, refuses a physics step the springs cannot stand, and saves the state that every trial's
reset restores. ``PyBulletSim`` drives it; an analysis or a benchmark that needs PyBullet itself
(a bare torque loop, a joint friction the model has no field for) reaches it as ``sim.world``.
"""

from __future__ import annotations

import contextlib
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from bertctl.core.actuator import ActuatorParams
from bertctl.core.gaits import LEGS
from bertctl.core.model import RobotModel
from bertctl.core.noise import TrialNoise
from bertctl.errors import ModelError
from bertctl.robot.floor import Floor
from bertctl.robot.pybullet_model import apply_model, load_robot, natural_rates, solver_iterations
from bertctl.robot.sim_settings import SimSettings, check_physics_step
from bertctl.robot.viewer import open_physics_client, texture_floor

__all__ = ["GRAVITY_MPS2", "JOINT_NAMES", "PyBulletWorld"]

JOINT_NAMES: tuple[str, ...] = tuple(f"{leg}_{j}" for leg in LEGS for j in ("hip", "knee"))
GRAVITY_MPS2 = 9.81


class PyBulletWorld:
    """The client, the floor and bert's body, as a trial's reset finds them.

    Args:
        settings: the URDF, physics rate, belt friction and window.
        model: the robot model (hip width, link masses, foot friction, ...).
        actuator: the series-elastic actuators, for the stability check.
        q_standing_urdf: the standing pose (URDF joint angles) at which the springs' frequency is
            measured; the saved state holds the robot in it.

    Attributes:
        client: the ``BulletClient``, this world's PyBullet API.
        pb: the ``pybullet`` module, for its constants (``pb.TORQUE_CONTROL``, ...).
        robot_id: bert's body.
        joint_ids: the URDF joints in ``JOINT_NAMES`` order (hip and knee of each leg).
        foot_links: the links whose contacts are the feet's (the shanks, with the feet merged in).
        floor: the treadmill's surface (``Floor``); ``floor.place`` lays it for a trial.
        spring_frequency_radps, damping_rate_per_s: the legs' fastest spring mode and damping
            rate in the standing pose (what the physics step is checked against).
        nominal_trunk_mass_kg, nominal_trunk_inertia_kgm2: the trunk's mass and inertia diagonal
            as the model set them, before a trial's mass noise.
        total_mass_kg: the mass of every link together.

    Raises:
        ModelError: the URDF is missing or lacks one of ``JOINT_NAMES``.
        ConfigError: the physics step is too coarse for the springs, dampers and servo gains.
    """

    def __init__(
        self, settings: SimSettings, model: RobotModel, actuator: ActuatorParams, q_standing_urdf: np.ndarray
    ) -> None:
        self.settings, self.dt_s = settings, 1.0 / settings.physics_hz
        self.client, self.pb = self._connect(actuator.rigid)
        self.robot_id, plane = self._load_bodies(model.hip_half_width_m)
        self.floor = Floor(self.client, self.pb, plane, settings.ground_friction)
        self.joint_ids, self.foot_links = self._index_joints()
        self.client.setJointMotorControlArray(self.robot_id, self.joint_ids, self.pb.VELOCITY_CONTROL, forces=[0.0] * 8)
        apply_model(self.client, self.robot_id, model, self.foot_links)
        self.spring_frequency_radps, self.damping_rate_per_s = natural_rates(
            self.client, self.robot_id, self.joint_ids, actuator, q_standing_urdf
        )
        check_physics_step(self.dt_s, actuator, self.spring_frequency_radps, self.damping_rate_per_s)
        trunk = self.client.getDynamicsInfo(self.robot_id, -1)
        self.nominal_trunk_mass_kg, self.nominal_trunk_inertia_kgm2 = trunk[0], trunk[2]
        self.total_mass_kg = sum(
            self.client.getDynamicsInfo(self.robot_id, link)[0]
            for link in range(-1, self.client.getNumJoints(self.robot_id))
        )
        self._initial_state = self.client.saveState()

    # -- set-up -------------------------------------------------------------------------
    def _connect(self, rigid: bool) -> tuple[Any, ModuleType]:
        client, pb = open_physics_client(gui=self.settings.gui)
        client.setGravity(0, 0, -GRAVITY_MPS2)
        client.setPhysicsEngineParameter(
            fixedTimeStep=self.dt_s,
            numSubSteps=0,
            deterministicOverlappingPairs=1,
            numSolverIterations=solver_iterations(rigid),
        )
        return client, pb

    def _load_bodies(self, hip_half_width_m: float) -> tuple[int, int]:
        path = Path(self.settings.urdf_path)
        if not path.is_file():
            raise ModelError(f"robot model not found: {path}")
        c = self.client
        plane_shape = c.createCollisionShape(self.pb.GEOM_PLANE)
        plane = c.createMultiBody(baseMass=0, baseCollisionShapeIndex=plane_shape)
        c.changeDynamics(plane, -1, lateralFriction=self.settings.ground_friction)
        texture_floor(c, plane)  # for the renderers alone
        robot = load_robot(c, self.pb, path, hip_half_width_m)
        for link in range(-1, c.getNumJoints(robot)):
            # PyBullet adds 0.04 linear and angular damping to every link by default.
            c.changeDynamics(robot, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0)
        return robot, plane

    def _index_joints(self) -> tuple[list[int], list[int]]:
        c, robot = self.client, self.robot_id
        by_name = {c.getJointInfo(robot, i)[1].decode(): i for i in range(c.getNumJoints(robot))}
        missing = [n for n in JOINT_NAMES if n not in by_name]
        if missing:
            raise ModelError(f"robot model {self.settings.urdf_path} has no joint {missing[0]!r}")
        # Fixed foot links are merged into the shanks at load time (URDF_MERGE_FIXED_LINKS,
        # 15% cheaper physics steps), so a foot's contact is a contact of its shank's link,
        # whose only collision shape is the foot sphere.
        ids = [by_name[n] for n in JOINT_NAMES]
        return ids, ids[1::2]

    # -- between trials -----------------------------------------------------------------
    def restore_initial_state(self) -> None:
        """Put every body back where the world was built: bert standing in the pose it was measured
        in, at rest (PyBullet's ``restoreState``; motor settings and dynamics are not part of it)."""
        self.client.restoreState(self._initial_state)

    def apply_dynamics_noise(self, noise: TrialNoise, foot_friction: tuple[float, ...]) -> None:
        """A trial's dynamics: the trunk's mass and inertia scaled by ``noise.trunk_mass_scale``
        (from their nominal values), each foot's friction ``foot_friction`` scaled by its own."""
        scale = noise.trunk_mass_scale
        self.client.changeDynamics(
            self.robot_id,
            -1,
            mass=self.nominal_trunk_mass_kg * scale,
            localInertiaDiagonal=[v * scale for v in self.nominal_trunk_inertia_kgm2],
        )
        for link, friction, scale in zip(self.foot_links, foot_friction, noise.foot_friction_scale, strict=True):
            self.client.changeDynamics(self.robot_id, link, lateralFriction=friction * scale)

    def set_joint_dry_friction(self, friction_nm: float) -> None:
        """Coulomb friction of ``friction_nm`` on every URDF joint, in PyBullet's implicit idiom:
        each joint's velocity motor held at target 0 with ``friction_nm`` as its largest force
        (0 disables the motors again, as the world is built). The robot model has no such
        parameter; the setting outlives resets. For analyses of joint losses."""
        self.client.setJointMotorControlArray(
            self.robot_id,
            self.joint_ids,
            self.pb.VELOCITY_CONTROL,
            targetVelocities=[0.0] * 8,
            forces=[float(friction_nm)] * 8,
        )

    def close(self) -> None:
        """Disconnect the client (idempotent)."""
        if self.client is not None:
            with contextlib.suppress(self.pb.error):
                self.client.disconnect()
            self.client = None
