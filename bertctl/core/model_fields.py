"""The robot model's fields as tables: every parameter's physical range, the sections a model file
groups them in, the choices (settings that are not numbers) and the values each choice takes, and
the fields a study's stored model leaves out at their defaults.

Pure: the standard library only; ``bertctl.core.model`` builds ``RobotModel`` on these tables.
"""

from __future__ import annotations

__all__ = [
    "CHOICE_VALUES",
    "CHOSEN_DEFAULTS",
    "COMMAND_INTERPOLATIONS",
    "ENGINES",
    "ENGINE_PARAMETERS",
    "MODEL_CHOICES",
    "MODEL_PARAMETERS",
    "MODEL_SECTIONS",
    "MUJOCO_DEFAULTS",
    "STORED_ONLY_IF_CHANGED",
    "URDF_HIP_HALF_WIDTH_M",
    "VELOCITY_LIMITS",
]

# urdf/bert.urdf's hips sit at y = +-0.09 m (an estimate); a model's ``hip_half_width_m`` moves them.
URDF_HIP_HALF_WIDTH_M = 0.09
# How the motor keeps to the velocity cap (``RobotModel.velocity_limit``): "clamp" (the velocity
# clamped after every step), "reference" (a reference slewed at the cap, the clamp kept) or
# "torque_speed" (the reference slewed at the cap, the motor's torque within a DC motor's
# torque-speed envelope, no clamp); see ``bertctl.core.actuator.motor_step_lists``.
VELOCITY_LIMITS = ("clamp", "reference", "torque_speed")
# How the driver passes a 60 Hz command to the motors (``RobotModel.command_interpolation``):
# "hold" it for the period, or ramp "linear" from the last target to it over the period.
COMMAND_INTERPOLATIONS = ("hold", "linear")
# The physics engine that integrates the rigid bodies and the contacts (``RobotModel.engine``);
# the actuators and the command path are the numpy core's on either.
ENGINES = ("pybullet", "mujoco")
# MuJoCo's contact softness (``[mujoco]``), its own defaults (MuJoCo's documentation, "Solver
# parameters"), chosen, not read from bert: ``solref`` as a time constant and damping ratio (the
# contact behaves as a mass-spring-damper of that period and ratio), ``solimp`` as the impedance
# at zero and at ``width`` of penetration. PyBullet ignores them, as MuJoCo ignores ``[contact]``'s
# stiffness and damping.
MUJOCO_DEFAULTS: dict[str, float] = {
    "mujoco_solref_timeconst_s": 0.02,
    "mujoco_solref_dampratio": 1.0,
    "mujoco_solimp_dmin": 0.9,
    "mujoco_solimp_dmax": 0.95,
    "mujoco_solimp_width_m": 0.001,
}

# The parameters only one engine reads (the contact models differ; everything else, masses,
# actuator and command path, both read): a calibration searches them only on their engine
# (``bertctl.core.calibration_search``).
ENGINE_PARAMETERS: dict[str, tuple[str, ...]] = {
    "pybullet": ("contact_stiffness_n_per_m", "contact_damping_ns_per_m"),
    "mujoco": tuple(MUJOCO_DEFAULTS),
}

# Every parameter's validity range: physical bounds, not a search space.
MODEL_PARAMETERS: dict[str, tuple[float, float]] = {
    "stiffness_nm_per_rad": (0.1, 1000.0),
    "spring_damping_nms_per_rad": (0.0, 1.0),
    "joint_damping_nms_per_rad": (0.0, 1.0),
    "rotor_inertia_kgm2": (1e-5, 1.0),
    "servo_kp_nm_per_rad": (0.1, 1e4),
    "servo_kd_nms_per_rad": (0.0, 100.0),
    "servo_ki_nm_per_rad_s": (0.0, 1e5),
    "max_motor_torque_nm": (0.01, 100.0),
    "max_motor_velocity_radps": (0.01, 100.0),
    # the envelope (``velocity_limit = "torque_speed"``): a no-load speed of 0 would leave no
    # torque at any speed, so the range starts above it
    "stall_torque_nm": (0.01, 100.0),
    "no_load_velocity_radps": (0.1, 100.0),
    # the springs' end-stop: stiffness 0 is no end-stop
    "endstop_deflection_rad": (0.01, 3.2),
    "endstop_stiffness_nm_per_rad": (0.0, 1000.0),
    "command_hz": (1.0, 1000.0),
    "latency_s": (0.0, 0.1),
    "cpg_clock_scale": (0.1, 1.0),
    "contact_stiffness_n_per_m": (0.0, 1e8),
    "contact_damping_ns_per_m": (0.0, 1e5),
    "friction_fr": (0.05, 3.0),
    "friction_fl": (0.05, 3.0),
    "friction_hr": (0.05, 3.0),
    "friction_hl": (0.05, 3.0),
    "leg_mass_kg": (0.02, 0.5),
    "shank_mass_share": (0.1, 0.9),
    "trunk_inertia_scale": (0.2, 5.0),
    "hip_half_width_m": (0.03, 0.3),  # the legs must clear each other: thighs are 1 cm in radius
    # MuJoCo's contacts: a time constant below two 1 kHz steps is not resolved (MuJoCo clamps it)
    "mujoco_solref_timeconst_s": (0.002, 1.0),
    "mujoco_solref_dampratio": (0.05, 10.0),
    "mujoco_solimp_dmin": (0.0001, 0.9999),
    "mujoco_solimp_dmax": (0.0001, 0.9999),
    "mujoco_solimp_width_m": (1e-5, 0.1),
}
# How a model file groups the parameters (``write_model``'s layout; ``parse_model`` takes each
# name in its own section only).
MODEL_SECTIONS: dict[str, tuple[str, ...]] = {
    "actuator": (
        "stiffness_nm_per_rad",
        "spring_damping_nms_per_rad",
        "joint_damping_nms_per_rad",
        "rotor_inertia_kgm2",
        "servo_kp_nm_per_rad",
        "servo_kd_nms_per_rad",
        "servo_ki_nm_per_rad_s",
        "max_motor_torque_nm",
        "max_motor_velocity_radps",
        "stall_torque_nm",
        "no_load_velocity_radps",
        "endstop_deflection_rad",
        "endstop_stiffness_nm_per_rad",
    ),
    "command": ("command_hz", "latency_s", "cpg_clock_scale"),
    "contact": (
        "contact_stiffness_n_per_m",
        "contact_damping_ns_per_m",
        "friction_fr",
        "friction_fl",
        "friction_hr",
        "friction_hl",
    ),
    "mass": ("leg_mass_kg", "shank_mass_share", "trunk_inertia_scale"),
    "geometry": ("hip_half_width_m",),
    "mujoco": tuple(MUJOCO_DEFAULTS),
}
# Settings that are not numbers (not searchable), by section, and the values each takes
# (``knee_forward``: a TOML boolean).
MODEL_CHOICES: dict[str, tuple[str, ...]] = {
    "actuator": ("velocity_limit",),
    "command": ("command_interpolation",),
    "geometry": ("knee_forward",),
    "engine": ("engine",),
}
CHOICE_VALUES: dict[str, tuple[str, ...]] = {
    "velocity_limit": VELOCITY_LIMITS,
    "command_interpolation": COMMAND_INTERPOLATIONS,
    "engine": ENGINES,
}
# The defaults of the envelope and the end-stop, chosen, not read (docs/model.md, "The actuator's
# options"): the stall torque the driver's 4 Nm torque limit; the no-load speed twice the 4 rad/s
# cap, so that the cap binds an unloaded motor and the envelope a loaded one; the end-stop beyond
# the ~1.05 rad from the standing pose to the nearest joint limit (the paper: bert "can be pushed
# into joint limits without motor movement"), and off (stiffness 0).
CHOSEN_DEFAULTS: dict[str, float] = {
    "stall_torque_nm": 4.0,
    "no_load_velocity_radps": 8.0,
    "endstop_deflection_rad": 1.2,
    "endstop_stiffness_nm_per_rad": 0.0,
}
# Fields a study's stored model (``RobotModel.as_dict``) and actuator hold only where they differ
# from these values, their defaults: so that the provenance of every model from before they
# existed stays what it was (a stored model without them is read with these values).
STORED_ONLY_IF_CHANGED: dict[str, object] = {
    "velocity_limit": "clamp",
    "command_interpolation": "hold",
    "hip_half_width_m": URDF_HIP_HALF_WIDTH_M,
    "engine": ENGINES[0],
    **CHOSEN_DEFAULTS,
    **MUJOCO_DEFAULTS,
}
assert sorted(n for names in MODEL_SECTIONS.values() for n in names) == sorted(MODEL_PARAMETERS)
assert set(CHOICE_VALUES) | {"knee_forward"} == {n for names in MODEL_CHOICES.values() for n in names}
