"""The robot model (``bertctl.core.model``) applied to a PyBullet bert: the hips' width (in the
URDF, before loading), masses, foot contacts, and the natural rates that bound the physics step."""

from __future__ import annotations

import math
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np

from bertctl.core.actuator import ActuatorParams, urdf_from_paper
from bertctl.core.model import RobotModel
from bertctl.errors import ModelError
from bertctl.robot._quiet import quiet_stdout
from bertctl.robot.sim_settings import spring_rates

__all__ = [
    "RIGID_SOLVER_ITERATIONS",
    "SOLVER_ITERATIONS",
    "TO_PAPER",
    "apply_model",
    "command_rigid",
    "load_robot",
    "natural_rates",
    "solver_iterations",
    "urdf_with_hip_width",
]

# q_paper = TO_PAPER @ q_urdf (knee angle against the trunk = hip + relative knee); its
# transpose maps torques on the paper's coordinates to URDF joint torques (virtual work).
TO_PAPER = np.eye(8) + np.kron(np.eye(4), np.array([[0.0, 0.0], [1.0, 0.0]]))


# urdf/bert.urdf's joint limits (relative knee), for knees bending to the rear.
_HIP_LIMIT_RAD = (-1.0, 1.6)
_KNEE_LIMIT_RAD = (-2.6, 0.0)


def urdf_with_hip_width(path: Path, half_width_m: float) -> str | None:
    """The URDF at ``path`` with every ``*_hip`` joint's origin moved to y = +-``half_width_m``
    (each keeps its side), or None where the hips already sit there (load the file as it is).

    Raises:
        ModelError: the file is not XML, or a hip has no origin or sits on the centre line.
    """
    try:
        tree = ET.parse(path)
    except (OSError, ET.ParseError) as exc:
        raise ModelError(f"cannot read robot model {path}: {exc}") from None
    hips = [j for j in tree.getroot().iter("joint") if j.get("name", "").endswith("_hip")]
    if not hips:
        return None  # no hips to place: loading reports the missing joints
    changed = False
    for hip in hips:
        origin = hip.find("origin")
        if origin is None:
            raise ModelError(f"robot model {path}: joint {hip.get('name')!r} has no <origin> to place it by")
        x, y, z = (float(v) for v in origin.get("xyz", "0 0 0").split())
        if y == 0.0:
            raise ModelError(f"robot model {path}: a hip on the centre line (y = 0) has no side to move to")
        if not math.isclose(abs(y), half_width_m, abs_tol=1e-12):
            origin.set("xyz", f"{x!r} {math.copysign(half_width_m, y)!r} {z!r}")
            changed = True
    return ET.tostring(tree.getroot(), encoding="unicode") if changed else None


def load_robot(client: Any, pb: Any, path: Path, hip_half_width_m: float) -> int:
    """Load bert's URDF at ``path`` into ``client`` (``pb``: the pybullet module), its hips
    moved to y = +-``hip_half_width_m`` (``urdf_with_hip_width``); inertias from the file, fixed
    links merged. Raises ``ModelError`` for a file PyBullet refuses."""
    flags = pb.URDF_USE_INERTIA_FROM_FILE | pb.URDF_MERGE_FIXED_LINKS

    def load(file: Path) -> int:
        try:
            with quiet_stdout():
                return client.loadURDF(str(file), [0, 0, 0.2], flags=flags)
        except pb.error as exc:
            raise ModelError(f"cannot load robot model {path}: {exc}") from None

    moved = urdf_with_hip_width(path, hip_half_width_m)
    if moved is None:  # the hips already sit where the model puts them
        return load(path)
    with tempfile.TemporaryDirectory(prefix="bertctl-urdf-") as folder:  # PyBullet loads files only
        copy = Path(folder) / path.name
        copy.write_text(moved, encoding="utf-8")
        return load(copy)


def apply_model(client: Any, robot: int, model: RobotModel, foot_links: list[int]) -> None:
    """Set the model's masses (every leg link scaled from the URDF's split to ``leg_mass_kg`` per
    leg, the trunk the rest of the total, inertias scaled with their masses) and the feet's
    contact compliance. Friction is the trial's (it carries the noise): see ``PyBulletSim.reset``."""
    leg_links = list(range(client.getNumJoints(robot)))  # thigh, shank per leg (feet merged)
    thighs, shanks = leg_links[0::2], leg_links[1::2]
    thigh_mass = sum(client.getDynamicsInfo(robot, link)[0] for link in thighs) / 4
    shank_mass = sum(client.getDynamicsInfo(robot, link)[0] for link in shanks) / 4
    shank_share = model.shank_mass_share
    for links, urdf_mass, share in ((thighs, thigh_mass, 1 - shank_share), (shanks, shank_mass, shank_share)):
        scale = model.leg_mass_kg * share / urdf_mass
        for link in links:
            mass, _, inertia = client.getDynamicsInfo(robot, link)[:3]
            client.changeDynamics(robot, link, mass=mass * scale, localInertiaDiagonal=[v * scale for v in inertia])
    trunk_mass, _, trunk_inertia = client.getDynamicsInfo(robot, -1)[:3]
    trunk_scale = model.trunk_mass_kg / trunk_mass * model.trunk_inertia_scale
    client.changeDynamics(
        robot, -1, mass=model.trunk_mass_kg, localInertiaDiagonal=[v * trunk_scale for v in trunk_inertia]
    )
    if model.knee_forward:  # the URDF's limits are the knee-to-the-rear robot's, mirrored here
        for hip, knee in zip(leg_links[0::2], leg_links[1::2], strict=True):
            client.changeDynamics(robot, hip, jointLowerLimit=-_HIP_LIMIT_RAD[1], jointUpperLimit=-_HIP_LIMIT_RAD[0])
            client.changeDynamics(robot, knee, jointLowerLimit=-_KNEE_LIMIT_RAD[1], jointUpperLimit=-_KNEE_LIMIT_RAD[0])
    if model.contact_stiffness_n_per_m > 0:
        for link in foot_links:
            client.changeDynamics(
                robot,
                link,
                contactStiffness=model.contact_stiffness_n_per_m,
                contactDamping=model.contact_damping_ns_per_m,
            )


def natural_rates(
    client: Any, robot: int, joint_ids: list[int], actuator: ActuatorParams, q_urdf: np.ndarray
) -> tuple[float, float]:
    """The legs' fastest spring frequency and fastest damping rate at pose ``q_urdf``
    (``bertctl.robot.sim_settings.spring_rates`` on PyBullet's mass matrix). The robot is left in
    that pose.
    """
    for jid, q in zip(joint_ids, q_urdf, strict=False):
        client.resetJointState(robot, jid, q)
    full = np.array(client.calculateMassMatrix(robot, list(q_urdf)))
    return spring_rates(full[-8:, -8:], actuator)  # floating base: the last 8 DoF are the joints


# A stiff gear train transmits whatever torque an impact needs; this bound only keeps the
# rigid ablation's constraint finite.
_RIGID_TORQUE_LIMIT_NM = 50.0
# PyBullet's position motor asks for velocity = velocityGain * target_velocity + positionGain *
# position_error / dt. The motor's velocity is fed forward, so the position term only removes
# drift; at 0.05 it does so over 20 physics steps (20 ms) instead of one, whose dead-beat
# corrections would show up as joint velocity that no rigid joint has.
_RIGID_POSITION_GAIN = 0.05


# PyBullet's default, under which the model was calibrated (the SEA joints are torque-driven:
# no constraint of theirs needs the solver to converge).
SOLVER_ITERATIONS = 50
# The rigid ablation locks each joint to its motor with a constraint, which the iterative solver
# must converge against the feet's contacts at every impact. At 50 iterations it does not: the
# joints slip past their motors for 1-2 ms and the hand-tuned trot's R came out 1.10-1.16 where
# an ideal transmission has 1. Measured on 5 seeds: 200 iterations give R 1.076-1.080 and 500
# the same (converged), at 1.5x the step's cost.
RIGID_SOLVER_ITERATIONS = 200


def solver_iterations(rigid: bool) -> int:
    """PyBullet's constraint-solver iterations for the sprung model or the rigid ablation."""
    return RIGID_SOLVER_ITERATIONS if rigid else SOLVER_ITERATIONS


def command_rigid(
    client: Any, pb: Any, robot: int, joint_ids: list[int], theta: list[float], theta_dot: list[float]
) -> None:
    """Rigid ablation: an ideal stiff transmission. The motor is a velocity-capped position
    source (its servo feels no spring) and PyBullet's implicit joint constraint locks the
    joint to it; the torque that constraint needs is the actuator's torque."""
    client.setJointMotorControlArray(
        robot,
        joint_ids,
        pb.POSITION_CONTROL,
        targetPositions=urdf_from_paper(theta).tolist(),
        targetVelocities=urdf_from_paper(theta_dot).tolist(),
        forces=[_RIGID_TORQUE_LIMIT_NM] * 8,
        positionGains=[_RIGID_POSITION_GAIN] * 8,
        velocityGains=[1.0] * 8,
    )
