"""The pure core: CPG, kinematics, actuator model, rewards, metrics, noise, configuration.

numpy and the standard library only (``tests/test_architecture.py`` checks it).
"""

from bertctl.core.actuator import (
    HIP,
    KNEE,
    ActuatorParams,
    motor_step,
    motor_step_lists,
    paper_from_urdf,
    paper_torques_from_urdf,
    sea_step,
    spring_torque_nm,
    urdf_from_paper,
    urdf_torques_from_paper,
)
from bertctl.core.config import OBJECTIVES, GaitConfig, gait_names, load_gait, parse_gait
from bertctl.core.controller import CpgController, FootTargets, motor_targets_rad
from bertctl.core.cpg import (
    PARAM_RANGES,
    CpgParams,
    CpgSettings,
    CpgState,
    derivatives,
    foot_offsets_m,
    in_swing,
    initial_state,
    rk4_step,
)
from bertctl.core.gaits import LEGS, PHASE_OFFSETS_RAD, pattern_names, phase_bias_matrix_rad, phase_offsets_rad
from bertctl.core.kinematics import LegGeometry, forward_kinematics, inverse_kinematics
from bertctl.core.metrics import energies_j, forward_speed_mps, max_height_gain_m, velocity_ratios
from bertctl.core.noise import NoiseSettings, TrialNoise, sample_noise
from bertctl.core.push import Push, PushSettings, sample_push
from bertctl.core.rewards import PronkWeights, pronk_reward, trot_reward, wrap_angle_rad
from bertctl.core.search_space import ParamRange, SearchSpace, TrialLike, parse_search_space
from bertctl.core.sensors import Sensors, TrackingSample
from bertctl.core.stats import Estimate, bootstrap_mean

__all__ = [
    "HIP",
    "KNEE",
    "LEGS",
    "OBJECTIVES",
    "PARAM_RANGES",
    "PHASE_OFFSETS_RAD",
    "ActuatorParams",
    "CpgController",
    "CpgParams",
    "CpgSettings",
    "CpgState",
    "Estimate",
    "FootTargets",
    "GaitConfig",
    "LegGeometry",
    "NoiseSettings",
    "ParamRange",
    "PronkWeights",
    "Push",
    "PushSettings",
    "SearchSpace",
    "Sensors",
    "TrackingSample",
    "TrialLike",
    "TrialNoise",
    "bootstrap_mean",
    "derivatives",
    "energies_j",
    "foot_offsets_m",
    "forward_kinematics",
    "forward_speed_mps",
    "gait_names",
    "in_swing",
    "initial_state",
    "inverse_kinematics",
    "load_gait",
    "max_height_gain_m",
    "motor_step",
    "motor_step_lists",
    "motor_targets_rad",
    "paper_from_urdf",
    "paper_torques_from_urdf",
    "parse_gait",
    "parse_search_space",
    "pattern_names",
    "phase_bias_matrix_rad",
    "phase_offsets_rad",
    "pronk_reward",
    "rk4_step",
    "sample_noise",
    "sample_push",
    "sea_step",
    "spring_torque_nm",
    "trot_reward",
    "urdf_from_paper",
    "urdf_torques_from_paper",
    "velocity_ratios",
    "wrap_angle_rad",
]
