"""The robot model: every physical parameter of the simulated bert that is not in its URDF, as data.

A model file is TOML under ``models/`` (``models/NAME.toml``), grouped in sections for the
reader and flat in code: every parameter has one unique name (``spring_damping_nms_per_rad``),
which is also its name in a calibration's search space. ``bertctl calibrate`` writes model files;
every command that runs trials takes ``--model NAME`` (or a path to a ``.toml`` file) and stores
the model's parameters in the study's provenance.

Pure: the standard library only. ``actuator_params`` turns a model into the actuator model's
``ActuatorParams``; the PyBullet backend applies the rest (contacts, masses, command path).
"""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from bertctl import defaults
from bertctl.core.kinematics import LegGeometry
from bertctl.core.model_fields import (
    CHOICE_VALUES,
    CHOSEN_DEFAULTS,
    COMMAND_INTERPOLATIONS,
    ENGINES,
    MODEL_CHOICES,
    MODEL_PARAMETERS,
    MODEL_SECTIONS,
    MUJOCO_DEFAULTS,
    STORED_ONLY_IF_CHANGED,
    URDF_HIP_HALF_WIDTH_M,
    VELOCITY_LIMITS,
)
from bertctl.core.number import is_finite_number
from bertctl.core.paths import project_root
from bertctl.core.toml_fields import read_toml
from bertctl.errors import ConfigError, UnknownNameError

__all__ = [
    "COMMAND_INTERPOLATIONS",
    "DEFAULT_MODEL",
    "ENGINES",
    "LEGACY_MODEL",
    "MODEL_PARAMETERS",
    "MODEL_SECTIONS",
    "URDF_HIP_HALF_WIDTH_M",
    "VELOCITY_LIMITS",
    "RobotModel",
    "is_model_file",
    "load_model",
    "model_from_dict",
    "model_names",
    "models_dir",
    "parse_model",
    "resolve_model",
    "write_model",
]

# The model every command runs on unless told otherwise (``--model``).
DEFAULT_MODEL = defaults.MODEL
# The model a study or RL run stored before bertctl recorded models ran on.
LEGACY_MODEL = "nominal"
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")
TOTAL_MASS_KG = 3.1  # paper: "about 3.1 kg"; the trunk takes what the legs leave


@dataclass(frozen=True)
class RobotModel:
    """The simulated robot's physical parameters (units in the names).

    Actuators (``[actuator]``): the series-elastic actuator of every joint, see
    ``bertctl.core.actuator``; ``spring_damping_nms_per_rad`` is a damper in parallel with the
    spring (tau = k (theta - q) + c (theta_dot - q_dot)); the servo is a PID position loop on the
    motor with integral gain ``servo_ki_nm_per_rad_s``. ``velocity_limit`` (a choice, not a number)
    is how the motor keeps to ``max_motor_velocity_radps``: ``"clamp"`` (the default) tracks the
    target and clamps the velocity after every step; ``"reference"`` tracks a reference slewed at
    the cap, clamp kept; ``"torque_speed"`` tracks that reference with a DC motor's torque, which
    falls with speed from ``stall_torque_nm`` to 0 at ``no_load_velocity_radps``, and no clamp
    (``bertctl.core.actuator.motor_step_lists``). ``endstop_stiffness_nm_per_rad`` above 0 stiffens
    each spring beyond ``endstop_deflection_rad`` of deflection (0, the default: no end-stop).

    Command path (``[command]``): ``command_hz`` is the rate at which the robot's driver takes a
    new motor target (the authors' loop sends one per 60 Hz control step); the motors hold the
    last target in between (``command_interpolation = "hold"``, the default) or ramp to the new
    one over the period (``"linear"``, ``bertctl.core.command_path``). ``latency_s`` delays every
    target (the trial noise adds its own). ``cpg_clock_scale`` is the CPG's time per second of the
    robot's (``CpgSettings.clock_scale``: the authors' loop runs it at 0.9).

    Contacts (``[contact]``): ``contact_stiffness_n_per_m`` 0 keeps PyBullet's rigid contacts;
    otherwise the feet are compliant with that stiffness and ``contact_damping_ns_per_m``.
    ``friction_*`` are the four feet's lateral friction coefficients (the trial noise scales them).

    Masses (``[mass]``): ``leg_mass_kg`` per leg, ``shank_mass_share`` of it in the shank and foot
    (the URDF's split: 40%), the trunk carries the rest of the robot's 3.1 kg; each link's inertia
    scales with its mass. ``trunk_inertia_scale`` scales the trunk's inertia beyond that (a
    uniform box is 1; bert's eight motors sit near the hips, which raises roll and pitch inertia).

    Geometry (``[geometry]``): ``hip_half_width_m``, each hip's lateral distance from the trunk's
    centre line (the URDF's 0.09 m is an estimate: no dimension of bert's width is published; the
    pronk's roll stability hinges on it, see docs/model.md); ``knee_forward``, the side the knees
    bend to (a choice, not a number, so not in ``MODEL_PARAMETERS``; see
    ``bertctl.core.kinematics.LegGeometry``).

    Engine (``[engine]``, ``[mujoco]``): ``engine`` is the physics engine that integrates the rigid
    bodies and the contacts, ``pybullet`` (the default) or ``mujoco``; the actuators, the
    command path and the noise are the numpy core's on both. ``mujoco_solref_*`` and
    ``mujoco_solimp_*`` are MuJoCo's contact softness (``solref``: the contact's time constant and
    damping ratio, a mass-spring-damper of that period; ``solimp``: the impedance at zero and at
    ``width`` of penetration); PyBullet ignores them, as MuJoCo ignores ``contact_stiffness_*``.
    """

    stiffness_nm_per_rad: float = 2.75
    spring_damping_nms_per_rad: float = 0.0
    joint_damping_nms_per_rad: float = 0.01
    rotor_inertia_kgm2: float = 5e-3
    servo_kp_nm_per_rad: float = 150.0
    servo_kd_nms_per_rad: float = 1.7
    servo_ki_nm_per_rad_s: float = 0.0
    max_motor_torque_nm: float = 4.0
    max_motor_velocity_radps: float = 4.0
    command_hz: float = 200.0
    latency_s: float = 0.0
    cpg_clock_scale: float = 1.0
    contact_stiffness_n_per_m: float = 0.0
    contact_damping_ns_per_m: float = 0.0
    friction_fr: float = 0.9
    friction_fl: float = 0.9
    friction_hr: float = 0.9
    friction_hl: float = 0.9
    leg_mass_kg: float = 0.1
    shank_mass_share: float = 0.4
    trunk_inertia_scale: float = 1.0
    hip_half_width_m: float = URDF_HIP_HALF_WIDTH_M
    knee_forward: bool = True
    velocity_limit: str = "clamp"
    stall_torque_nm: float = CHOSEN_DEFAULTS["stall_torque_nm"]  # chosen, not read: see model_fields
    no_load_velocity_radps: float = CHOSEN_DEFAULTS["no_load_velocity_radps"]
    endstop_deflection_rad: float = CHOSEN_DEFAULTS["endstop_deflection_rad"]
    endstop_stiffness_nm_per_rad: float = CHOSEN_DEFAULTS["endstop_stiffness_nm_per_rad"]
    command_interpolation: str = "hold"
    engine: str = ENGINES[0]
    mujoco_solref_timeconst_s: float = MUJOCO_DEFAULTS["mujoco_solref_timeconst_s"]  # chosen: MuJoCo's defaults
    mujoco_solref_dampratio: float = MUJOCO_DEFAULTS["mujoco_solref_dampratio"]
    mujoco_solimp_dmin: float = MUJOCO_DEFAULTS["mujoco_solimp_dmin"]
    mujoco_solimp_dmax: float = MUJOCO_DEFAULTS["mujoco_solimp_dmax"]
    mujoco_solimp_width_m: float = MUJOCO_DEFAULTS["mujoco_solimp_width_m"]
    name: str = field(default="nominal", compare=False)
    description: str = field(default="", compare=False)
    source: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        for name, (low, high) in MODEL_PARAMETERS.items():
            value = getattr(self, name)
            if not is_finite_number(value):
                raise ConfigError(f"model parameter {name} must be a finite number, got {value!r}")
            if not low <= value <= high:
                raise ConfigError(f"model parameter {name}={value:g} is outside [{low:g}, {high:g}]")
            object.__setattr__(self, name, float(value))
        if not isinstance(self.knee_forward, bool):
            raise ConfigError(f"model knee_forward must be true or false, got {self.knee_forward!r}")
        for name, allowed in CHOICE_VALUES.items():
            if getattr(self, name) not in allowed:
                raise ConfigError(
                    f"model {name} must be one of {', '.join(map(repr, allowed))}, got {getattr(self, name)!r}"
                )
        if self.contact_stiffness_n_per_m == 0.0 and self.contact_damping_ns_per_m != 0.0:
            raise ConfigError("contact_damping_ns_per_m needs a contact_stiffness_n_per_m above 0")

    @property
    def foot_friction(self) -> tuple[float, float, float, float]:
        """The feet's friction coefficients, in leg order (FR, FL, HR, HL)."""
        return (self.friction_fr, self.friction_fl, self.friction_hr, self.friction_hl)

    @property
    def trunk_mass_kg(self) -> float:
        """What the legs leave of the robot's total mass."""
        return TOTAL_MASS_KG - 4 * self.leg_mass_kg

    def geometry(self) -> LegGeometry:
        """The legs' geometry on this model (the default dimensions, the model's knee side)."""
        return LegGeometry(knee_forward=self.knee_forward)

    def parameters(self) -> dict[str, float]:
        """The physical parameters by name (no name, description or source)."""
        return {name: getattr(self, name) for name in MODEL_PARAMETERS}

    def with_parameters(self, values: dict[str, float], **labels: str) -> RobotModel:
        """A copy with some parameters replaced (``UnknownNameError`` for a name not in
        ``MODEL_PARAMETERS``) and, optionally, a new ``name``/``description``/``source``."""
        unknown = sorted(set(values) - set(MODEL_PARAMETERS))
        if unknown:
            raise UnknownNameError(f"unknown model parameter {unknown[0]!r}; known: {', '.join(MODEL_PARAMETERS)}")
        return replace(self, **values, **labels)

    def with_engine(self, engine: str | None) -> RobotModel:
        """A copy on ``engine`` (one of ``ENGINES``; None: this one), its name and parameters kept.

        Raises:
            UnknownNameError: an engine not in ``ENGINES``.
        """
        if engine is None or engine == self.engine:
            return self
        if engine not in ENGINES:
            raise UnknownNameError(f"unknown engine {engine!r}; known: {', '.join(ENGINES)}")
        return replace(self, engine=engine)

    def as_dict(self) -> dict[str, Any]:
        """JSON-able form: the name and every parameter (stored in each study's provenance).
        The fields of ``STORED_ONLY_IF_CHANGED`` only where they are not their defaults, so that
        the provenance of every model from before they existed stays what it was (a stored model
        without them is read with the defaults)."""
        data = asdict(self)
        data.pop("source")
        for name, default in STORED_ONLY_IF_CHANGED.items():
            if data[name] == default:
                data.pop(name)
        return data


assert set(MODEL_PARAMETERS) == {f.name for f in fields(RobotModel)} - {"name", "description", "source"} - set(
    CHOICE_VALUES
) - {"knee_forward"}


def _file_sections() -> dict[str, tuple[str, ...]]:
    """A model file's sections and their keys: the parameters, then the choices."""
    names = list(MODEL_SECTIONS) + [s for s in MODEL_CHOICES if s not in MODEL_SECTIONS]
    return {s: MODEL_SECTIONS.get(s, ()) + MODEL_CHOICES.get(s, ()) for s in names}


def models_dir() -> Path:
    """``models/`` of the project: one TOML file per robot model."""
    return project_root() / "models"


def model_names() -> list[str]:
    """The models ``models/`` holds, sorted."""
    folder = models_dir()
    return sorted(p.stem for p in folder.glob("*.toml")) if folder.is_dir() else []


def parse_model(data: dict[str, Any], name: str, source: str = "") -> RobotModel:
    """Validate a model file's TOML tables into a ``RobotModel``.

    Raises:
        ConfigError: an unknown section or key, a parameter in the wrong section, a value that is
            not a finite number in its range.
    """
    where = source or name
    sections = _file_sections()
    unknown_sections = sorted(set(data) - set(sections) - {"model"})
    if unknown_sections:
        raise ConfigError(
            f"{where}: unknown section [{unknown_sections[0]}]; known: [model], "
            + ", ".join(f"[{s}]" for s in sections)
        )
    header = data.get("model", {})
    if not isinstance(header, dict) or set(header) - {"description"}:
        raise ConfigError(f"{where}: [model] holds only 'description'")
    values: dict[str, Any] = {}
    for section, names in sections.items():
        table = data.get(section, {})
        if not isinstance(table, dict):
            raise ConfigError(f"{where}: [{section}] must be a table")
        for key, value in table.items():
            if key not in names:
                home = next((s for s, ns in sections.items() if key in ns), None)
                hint = f" (it belongs in [{home}])" if home else f"; known in [{section}]: {', '.join(names)}"
                raise UnknownNameError(f"{where}: unknown model parameter {key!r} in [{section}]{hint}")
            values[key] = value
    description = header.get("description", "")
    if not isinstance(description, str):
        raise ConfigError(f"{where}: [model] description must be a string")
    try:
        return RobotModel(**values, name=name, description=description, source=source)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def is_model_file(spec: str) -> bool:
    """Whether ``load_model`` reads ``spec`` as a file's path (``.toml`` or with a ``/``), not a name."""
    return spec.endswith(".toml") or "/" in spec


def load_model(name_or_path: str | Path | None = None) -> RobotModel:
    """A model by name (``models/NAME.toml``) or from a ``.toml`` file's path; None: the default.

    Raises:
        UnknownNameError: no such model.
        ConfigError: the file is broken (see ``parse_model``).
    """
    spec = str(name_or_path) if name_or_path is not None else DEFAULT_MODEL
    if not spec.strip():
        raise ConfigError("--model must name a model")
    if is_model_file(spec):
        path = Path(spec)
        if not path.is_file():
            raise ConfigError(f"model file not found: {path}")
        name = path.stem
    else:
        if not _NAME.fullmatch(spec):
            raise UnknownNameError(f"unknown model {spec!r}; known: {', '.join(model_names()) or 'none'}")
        path = models_dir() / f"{spec}.toml"
        if not path.is_file():
            raise UnknownNameError(f"unknown model {spec!r}; known: {', '.join(model_names()) or 'none'}")
        name = spec
    return parse_model(read_toml(path, f"cannot read model file {path}"), name, str(path))


def resolve_model(model: RobotModel | str | Path | None) -> RobotModel:
    """A model as given (a ``RobotModel``), or loaded by name or path (None: the default)."""
    return model if isinstance(model, RobotModel) else load_model(model)


def model_from_dict(data: dict[str, Any]) -> RobotModel:
    """The model a study's provenance stored (``RobotModel.as_dict``); unknown keys are refused."""
    values = {k: v for k, v in data.items() if k not in ("name", "description", "knee_forward", *CHOICE_VALUES)}
    labels = {"name": str(data.get("name", "stored")), "description": str(data.get("description", ""))}
    # a model stored before the knee was a choice is the nominal one, whose knees bent to the rear
    model = RobotModel().with_parameters(values, **labels)
    try:
        return replace(
            model,
            knee_forward=bool(data.get("knee_forward", False)),
            **{name: data.get(name, STORED_ONLY_IF_CHANGED[name]) for name in CHOICE_VALUES},  # stored if changed
        )
    except ConfigError as exc:
        raise ConfigError(f"stored model {labels['name']!r}: {exc}") from None


def write_model(model: RobotModel, path: Path, comments: dict[str, str] | None = None) -> Path:
    """Write ``model`` as a model file (sections as ``MODEL_SECTIONS``), atomically.

    Args:
        model: the model.
        path: the file to write (its stem becomes the model's name when loaded).
        comments: a note per parameter name, written after its value (e.g. its source).
    """
    from bertctl.core.atomic_file import atomic_write

    comments = comments or {}
    lines = [f"# Robot model {path.stem}: physical parameters of the simulated bert (see docs/model.md).", ""]
    lines += ["[model]", f"description = {_toml_string(model.description)}", ""]
    for section, names in _file_sections().items():
        lines.append(f"[{section}]")
        for name in names:
            note = comments.get(name)
            value = getattr(model, name)
            if isinstance(value, bool):
                text = "true" if value else "false"
            else:
                text = _toml_string(value) if isinstance(value, str) else repr(value)
            lines.append(f"{name} = {text}" + (f"  # {note}" if note else ""))
        lines.append("")
    text = "\n".join(lines).encode("utf-8")
    return atomic_write(Path(path), lambda handle: handle.write(text))


def _toml_string(text: str) -> str:
    escaped = text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
    return f'"{escaped}"'
