"""What a backend reports: the robot's sensors and the external tracking system."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Sensors", "TrackingSample"]


@dataclass(frozen=True)
class TrackingSample:
    """One pose from the tracking system (60 Hz on the robot).

    Attributes:
        time_s: when the pose was taken, on the trial clock.
        position_m: trunk position (3,) in the world frame (x along the treadmill).
        rpy_rad: trunk roll, pitch, yaw (3,).
    """

    time_s: float
    position_m: np.ndarray
    rpy_rad: np.ndarray


@dataclass(frozen=True)
class Sensors:
    """Readings at the end of one control period. Joint angles use the paper's coordinates.

    Attributes:
        time_s: trial clock.
        joint_position_rad, joint_velocity_radps: q and q_dot (8,).
        motor_position_rad, motor_velocity_radps: theta and theta_dot (8,).
        spring_torque_nm: k (theta - q) (8,), plus c (theta_dot - q_dot) where the model has spring
            damping c; the holding torque with rigid actuators.
        imu_acceleration_mps2: specific force in the trunk frame (3,), gravity included.
        imu_angular_velocity_radps: trunk angular velocity in the trunk frame (3,).
        tracking: the latest tracking sample.
        foot_contacts: which feet touch the ground (4,), or None if the backend cannot tell.
        trunk_contact: whether the trunk touches the ground, or None if unknown.
    """

    time_s: float
    joint_position_rad: np.ndarray
    joint_velocity_radps: np.ndarray
    motor_position_rad: np.ndarray
    motor_velocity_radps: np.ndarray
    spring_torque_nm: np.ndarray
    imu_acceleration_mps2: np.ndarray
    imu_angular_velocity_radps: np.ndarray
    tracking: TrackingSample
    foot_contacts: np.ndarray | None
    trunk_contact: bool | None
