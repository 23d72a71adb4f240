"""The pure core: CPG, kinematics, actuator model, rewards, metrics, noise, configuration.

numpy and the standard library only (``tests/test_architecture.py`` checks it).
"""

from bertctl._lazy import lazy_exports

_EXPORTS = {
    "ScratchGenerator": "gait_generator",
    "SCRATCH_Z_RANGE_M": "gait_generator",
    "SCRATCH_SCALE_M": "gait_generator",
    "GeneratorFactory": "gait_generator",
    "FootTargetGenerator": "gait_generator",
    "CpgGenerator": "gait_generator",
    "CpgController": "controller",
    "Estimate": "stats",
    "FootTargets": "controller",
    "GaitConfig": "config",
    "LEGS": "gaits",
    "LegGeometry": "kinematics",
    "NoiseSettings": "noise",
    "OBJECTIVES": "config",
    "PHASE_OFFSETS_RAD": "gaits",
    "ParamRange": "search_space",
    "PronkWeights": "rewards",
    "Push": "push",
    "PushSettings": "push",
    "SearchSpace": "search_space",
    "Sensors": "sensors",
    "TrackingSample": "sensors",
    "TrialLike": "search_space",
    "TrialNoise": "noise",
    "bootstrap_mean": "stats",
    "energies_j": "metrics",
    "forward_kinematics": "kinematics",
    "forward_speed_mps": "metrics",
    "gait_names": "config",
    "inverse_kinematics": "kinematics",
    "load_gait": "config",
    "max_height_gain_m": "metrics",
    "motor_targets_rad": "controller",
    "parse_gait": "config",
    "parse_search_space": "search_space",
    "pattern_names": "gaits",
    "phase_bias_matrix_rad": "gaits",
    "phase_offsets_rad": "gaits",
    "pronk_reward": "rewards",
    "sample_noise": "noise",
    "sample_push": "push",
    "standing_motor_targets_rad": "controller",
    "trot_reward": "rewards",
    "trot_step_reward": "rewards",
    "velocity_ratios": "metrics",
    "wrap_angle_rad": "rewards",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
