"""The robot model (``bertctl.core.model``) applied to a MuJoCo bert: the URDF with the model's hip
width and a free trunk, the same masses as PyBullet's, the knees' side, the feet's contacts with
the model's ``mujoco_*`` softness, the treadmill's floor (a plane, or a heightfield of bumps).

MuJoCo against PyBullet, where a choice was made so that both engines run the same robot:

- Masses: ``apply_model``'s arithmetic on the same URDF masses (the foot fused into its shank
  by both engines), so every body's mass and the total agree (``tests/test_mujoco_sim.py``).
  The inertias are scaled the same way, but from each engine's own fused shank: MuJoCo's keeps
  the shank and foot's centre of mass at 55 mm below the knee, PyBullet's merge puts it at 30 mm
  (its shank has 1.10e-4 kg m^2 about the knee, MuJoCo's the physical 1.50e-4).
- Friction: PyBullet multiplies the foot's with the belt's; MuJoCo takes the larger of the two
  geoms' unless one has priority. Every robot geom has priority 1 over the floor and carries the
  product itself (the foot's friction times ``SimSettings.ground_friction``; the thighs and trunk
  PyBullet's default 0.5 times it), so the effective friction is PyBullet's. ``condim`` 3:
  sliding friction only (PyBullet's URDF also gives the feet spinning and rolling friction,
  0.005 and 1e-4; MuJoCo has none here).
- Contact softness: every geom's ``solref`` (time constant, damping ratio) and ``solimp``
  (dmin, dmax, width, midpoint 0.5, power 2) from the model; PyBullet's ``contact_stiffness_*``
  do not apply.
- Self-collision off, as PyBullet loads the URDF (robot geoms collide with the floor only).
- Joint limits: the URDF's (mirrored for knees forward), made as stiff as MuJoCo's step allows
  (``solref`` time constant two physics steps), as PyBullet's are nearly hard.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from bertctl.core.model import RobotModel
from bertctl.errors import ConfigError, ModelError
from bertctl.robot.floor import FLOOR_CELL_M, FLOOR_LENGTH_M, FLOOR_WIDTH_M, bump_heights_m
from bertctl.robot.pybullet_model import urdf_with_hip_width
from bertctl.robot.pybullet_world import GRAVITY_MPS2, JOINT_NAMES
from bertctl.robot.sim_settings import SimSettings

__all__ = ["MujocoBert", "build_bert", "place_floor", "set_trunk_mass"]

_ROBOT_PRIORITY = 1  # over the floor's 0: a robot geom's friction, solref and solimp decide a contact
_LINK_FRICTION = 0.5  # PyBullet's lateral friction for a link whose URDF names none (thighs, trunk)
_FIELD_RANGE_M = 0.2  # the heightfield's fixed elevation range (bumps of 3 cm standard deviation fit)
_FIELD_BASE_M = 0.05  # its thickness below the lowest bump
_COMPILER = '<mujoco><compiler fusestatic="false" discardvisual="true" angle="radian"/></mujoco>'


@dataclass
class MujocoBert:
    """bert compiled for MuJoCo, and the handles a trial needs.

    Attributes:
        model: the compiled ``MjModel`` (masses as ``RobotModel`` sets them).
        trunk_body: the trunk's body id (its free joint's state is ``qpos[0:7]``, ``qvel[0:6]``).
        joint_qpos, joint_dofs: the URDF joints in ``JOINT_NAMES`` order, as ``qpos`` and ``qvel``
            indices (slices where they are contiguous, as in bert's URDF).
        foot_geoms: the foot spheres (leg order), trunk_geoms: the trunk's collision geoms.
        plane_geom, field_geom: the flat floor and the bumpy one (one of them collides).
        nominal_trunk_mass_kg, nominal_trunk_inertia_kgm2: the trunk as the model sets it.
    """

    model: mujoco.MjModel
    trunk_body: int
    joint_qpos: slice | np.ndarray
    joint_dofs: slice | np.ndarray
    foot_geoms: list[int]
    trunk_geoms: frozenset[int]
    plane_geom: int
    field_geom: int
    nominal_trunk_mass_kg: float
    nominal_trunk_inertia_kgm2: np.ndarray


def build_bert(settings: SimSettings, model: RobotModel) -> MujocoBert:
    """Compile bert from ``settings.urdf_path`` with ``model`` applied (module docstring).

    Raises:
        ModelError: the URDF is missing, unreadable, or lacks one of ``JOINT_NAMES``.
    """
    spec = _robot_spec(Path(settings.urdf_path), model, 1.0 / settings.physics_hz)
    _set_options(spec, 1.0 / settings.physics_hz)
    _set_contacts(spec, model, settings.ground_friction)
    _add_floor(spec, model)
    try:
        compiled = spec.compile()
    except ValueError as exc:
        raise ModelError(f"MuJoCo cannot compile robot model {settings.urdf_path}: {_one_line(exc)}") from None
    bert = _handles(compiled)
    _apply_masses(compiled, model)
    mujoco.mj_setConst(compiled, mujoco.MjData(compiled))  # the solver's weights for these masses
    bert.nominal_trunk_mass_kg = float(compiled.body_mass[bert.trunk_body])
    bert.nominal_trunk_inertia_kgm2 = compiled.body_inertia[bert.trunk_body].copy()
    place_floor(bert, 0.0, 0)
    return bert


def set_trunk_mass(bert: MujocoBert, data: mujoco.MjData, scale: float) -> None:
    """The trunk's mass and inertia at ``scale`` times their nominal values, and MuJoCo's derived
    constants (its solver's weights) recomputed for them, as if compiled so."""
    bert.model.body_mass[bert.trunk_body] = bert.nominal_trunk_mass_kg * scale
    bert.model.body_inertia[bert.trunk_body] = bert.nominal_trunk_inertia_kgm2 * scale
    mujoco.mj_setConst(bert.model, data)


def place_floor(bert: MujocoBert, roughness_m: float, seed: int) -> None:
    """Lay the treadmill for a trial: the plane when ``roughness_m`` is 0, else the heightfield
    with ``bump_heights_m``'s bumps (the PyBullet floor's draw from the same seed)."""
    m = bert.model
    rough = roughness_m > 0
    m.geom_conaffinity[bert.plane_geom], m.geom_conaffinity[bert.field_geom] = (0, 1) if rough else (1, 0)
    if not rough:
        return
    rows, cols = _field_shape()
    heights = np.asarray(bump_heights_m(roughness_m, seed, rows * cols))
    low = float(heights.min())
    if heights.max() - low > _FIELD_RANGE_M:
        raise ConfigError(f"floor roughness {roughness_m:g} m makes bumps beyond the {_FIELD_RANGE_M:g} m field")
    # PyBullet's grid runs along x fastest; so does MuJoCo's (ncol along x): the same flat order.
    m.hfield_data[:] = (heights - low) / _FIELD_RANGE_M
    m.geom_pos[bert.field_geom] = [0.0, 0.0, low]


# -- building ---------------------------------------------------------------------------
def _robot_spec(path: Path, model: RobotModel, dt_s: float) -> mujoco.MjSpec:
    if not path.is_file():
        raise ModelError(f"robot model not found: {path}")
    text = urdf_with_hip_width(path, model.hip_half_width_m) or path.read_text(encoding="utf-8")
    root = ET.fromstring(text)
    root.insert(0, ET.fromstring(_COMPILER))  # keep the trunk a body of its own, to free it
    try:
        spec = mujoco.MjSpec.from_string(ET.tostring(root, encoding="unicode"))
    except ValueError as exc:
        raise ModelError(f"MuJoCo cannot read robot model {path}: {_one_line(exc)}") from None
    names = {j.name for j in spec.joints}
    missing = [n for n in JOINT_NAMES if n not in names]
    if missing:
        raise ModelError(f"robot model {path} has no joint {missing[0]!r}")
    trunk = spec.joint(JOINT_NAMES[0]).parent.parent
    trunk.add_freejoint()
    spec.compiler.fusestatic = True  # the feet into their shanks, as PyBullet merges them
    for joint in spec.joints:
        joint.damping, joint.armature, joint.frictionloss = [0.0, 0.0, 0.0], 0.0, 0.0  # the actuator model's
        # The stiffest limit MuJoCo integrates stably (time constant 2 steps): at its default 0.02 s a
        # limit on these light links gives way, a collapsed knee ends 0.25 rad past 2.6 rad (PyBullet:
        # at it) and the trunk 17 mm lower; at 2 steps 5 mrad past and the trunk where PyBullet's is.
        joint.solref_limit = [2.0 * dt_s, 1.0]
    if model.knee_forward:  # the URDF's limits are the knee-to-the-rear robot's, mirrored
        for name in JOINT_NAMES:
            low, high = spec.joint(name).range
            spec.joint(name).range = [-high, -low]
    return spec


def _one_line(exc: Exception) -> str:
    """MuJoCo's message on one line (it adds the XML element on a second)."""
    return " ".join(str(exc).split())


def _set_options(spec: mujoco.MjSpec, dt_s: float) -> None:
    spec.option.timestep = dt_s
    spec.option.gravity = [0.0, 0.0, -GRAVITY_MPS2]
    # Semi-implicit Euler, PyBullet's step: no joint has MuJoCo damping to treat implicitly.
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    # A diverged state stays non-finite (SimulationError) instead of MuJoCo's silent reset.
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET


def _softness(model: RobotModel) -> tuple[list[float], list[float]]:
    solref = [model.mujoco_solref_timeconst_s, model.mujoco_solref_dampratio]
    solimp = [model.mujoco_solimp_dmin, model.mujoco_solimp_dmax, model.mujoco_solimp_width_m, 0.5, 2.0]
    return solref, solimp


def _set_contacts(spec: mujoco.MjSpec, model: RobotModel, ground_friction: float) -> None:
    solref, solimp = _softness(model)
    for geom in spec.geoms:
        geom.contype, geom.conaffinity = 1, 0  # the floor's only: no self-collision
        geom.condim, geom.priority = 3, _ROBOT_PRIORITY
        geom.solref, geom.solimp = solref, solimp
        # the feet's friction is each trial's (PyBullet: the foot's times the belt's)
        geom.friction = [_LINK_FRICTION * ground_friction, 0.0, 0.0]


def _field_shape() -> tuple[int, int]:
    """The bump grid's (rows along x, columns along y), as ``Floor`` lays it."""
    return round(FLOOR_LENGTH_M / FLOOR_CELL_M) + 1, round(FLOOR_WIDTH_M / FLOOR_CELL_M) + 1


def _add_floor(spec: mujoco.MjSpec, model: RobotModel) -> None:
    solref, solimp = _softness(model)
    rows, cols = _field_shape()
    field = spec.add_hfield(name="bumps", nrow=cols, ncol=rows)
    field.size = [FLOOR_LENGTH_M / 2, FLOOR_WIDTH_M / 2, _FIELD_RANGE_M, _FIELD_BASE_M]
    field.userdata = [0.0] * (rows * cols)
    # both collide as compiled (the compiler discards a geom that collides with nothing);
    # ``place_floor`` leaves one colliding
    for name, kind in (("plane", mujoco.mjtGeom.mjGEOM_PLANE), ("field", mujoco.mjtGeom.mjGEOM_HFIELD)):
        geom = spec.worldbody.add_geom(name=f"floor_{name}", type=kind, size=[0.0, 0.0, 1.0])
        geom.contype, geom.conaffinity, geom.condim = 0, 1, 3
        geom.solref, geom.solimp = solref, solimp
        if kind == mujoco.mjtGeom.mjGEOM_HFIELD:
            geom.hfieldname = "bumps"


def _handles(m: mujoco.MjModel) -> MujocoBert:
    joints = [m.joint(n).id for n in JOINT_NAMES]
    trunk = int(m.body_parentid[m.jnt_bodyid[joints[0]]])  # the first hip's parent
    shanks = [int(m.jnt_bodyid[j]) for j in joints[1::2]]
    sphere = mujoco.mjtGeom.mjGEOM_SPHERE
    feet = [next(g for g in range(m.ngeom) if m.geom_bodyid[g] == b and m.geom_type[g] == sphere) for b in shanks]
    return MujocoBert(
        model=m,
        trunk_body=trunk,
        joint_qpos=_indices([int(m.jnt_qposadr[j]) for j in joints]),
        joint_dofs=_indices([int(m.jnt_dofadr[j]) for j in joints]),
        foot_geoms=feet,
        trunk_geoms=frozenset(g for g in range(m.ngeom) if m.geom_bodyid[g] == trunk),
        plane_geom=m.geom("floor_plane").id,
        field_geom=m.geom("floor_field").id,
        nominal_trunk_mass_kg=0.0,
        nominal_trunk_inertia_kgm2=np.zeros(3),
    )


def _indices(addresses: list[int]) -> slice | np.ndarray:
    """A slice where ``addresses`` run contiguously (cheaper to read), else an index array."""
    if addresses == list(range(addresses[0], addresses[0] + len(addresses))):
        return slice(addresses[0], addresses[0] + len(addresses))
    return np.array(addresses)


def _apply_masses(m: mujoco.MjModel, model: RobotModel) -> None:
    """``bertctl.robot.pybullet_model.apply_model``'s masses, the same arithmetic on the same
    URDF masses: the legs scaled to ``leg_mass_kg`` in the URDF's thigh/shank split moved to
    ``shank_mass_share``, the trunk the rest, inertias scaled with their masses."""
    joints = [m.joint(n).id for n in JOINT_NAMES]
    bodies = [int(m.jnt_bodyid[j]) for j in joints]
    thighs, shanks = bodies[0::2], bodies[1::2]
    thigh_mass = sum(float(m.body_mass[b]) for b in thighs) / 4
    shank_mass = sum(float(m.body_mass[b]) for b in shanks) / 4
    share = model.shank_mass_share
    for links, urdf_mass, part in ((thighs, thigh_mass, 1 - share), (shanks, shank_mass, share)):
        scale = model.leg_mass_kg * part / urdf_mass
        for b in links:
            m.body_mass[b] = float(m.body_mass[b]) * scale
            m.body_inertia[b] = [float(v) * scale for v in m.body_inertia[b]]
    trunk = int(m.body_parentid[thighs[0]])
    trunk_scale = model.trunk_mass_kg / float(m.body_mass[trunk]) * model.trunk_inertia_scale
    m.body_mass[trunk] = model.trunk_mass_kg
    m.body_inertia[trunk] = [float(v) * trunk_scale for v in m.body_inertia[trunk]]
