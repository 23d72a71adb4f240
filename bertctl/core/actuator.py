"""Series-elastic actuators (SEA) of bert, modelled outside the physics engine, in pure numpy.

Eight actuators, ordered ``[FR_hip, FR_knee, FL_hip, FL_knee, HR_hip, HR_knee, HL_hip, HL_knee]``.
Each has a motor-side state (theta, theta_dot) after the gearbox and a linear torsion spring
to its joint: tau = k (theta - q) (eq. torque). The motor is a position servo whose output
torque is limited to ``max_motor_torque_nm`` and whose velocity is capped at
``max_motor_velocity_radps``; the cap is applied after every integration step, so no step
ever exceeds it. With ``velocity_limit = "reference"`` the servo also tracks a reference slewed
towards the target at no more than the cap, instead of the target itself (see
``motor_step_lists``).

The joint coordinates q here are the paper's (both angles against the trunk's vertical, see
``bertctl.core.kinematics``); ``paper_from_urdf`` and ``urdf_torques_from_paper`` translate to the
URDF's relative knee joint through the belt transmission.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bertctl.core.model import VELOCITY_LIMITS, RobotModel
from bertctl.core.number import is_finite_number
from bertctl.errors import ConfigError

__all__ = [
    "HIP",
    "KNEE",
    "ActuatorParams",
    "motor_step",
    "motor_step_lists",
    "paper_from_urdf",
    "paper_torques_from_urdf",
    "sea_step",
    "spring_torque_nm",
    "urdf_from_paper",
    "urdf_torques_from_paper",
]

HIP = slice(0, 8, 2)
KNEE = slice(1, 8, 2)


@dataclass(frozen=True)
class ActuatorParams:
    """Parameters of the eight identical SEAs.

    Attributes:
        stiffness_nm_per_rad: spring constant k (paper: about 2.75 Nm/rad).
        rigid: ablation without springs: the joint is locked to the motor by the physics
            engine's implicit joint constraint (an explicit spring as stiff as a gearbox
            would need a 4 kHz step and rings at impacts); ``stiffness_nm_per_rad`` is unused.
        max_motor_velocity_radps: safety cap on the motor velocity (paper: 4 rad/s).
        max_motor_torque_nm: the motor's peak output torque (paper: about 4 Nm).
        rotor_inertia_kgm2: rotor inertia reflected through the gearbox (estimate).
        servo_kp_nm_per_rad, servo_kd_nms_per_rad, servo_ki_nm_per_rad_s: gains of the motor's
            PID position servo (the integral term is clamped to the torque limit, so it cannot wind up).
        joint_damping_nms_per_rad: viscous friction of bearings and belts on each joint.
        spring_damping_nms_per_rad: a damper in parallel with each spring:
            tau = k (theta - q) + c (theta_dot - q_dot).
        velocity_limit: how the servo keeps to the velocity cap: ``"clamp"`` (track the target,
            clamp the velocity after each step) or ``"reference"`` (track a reference slewed at
            the cap, clamp kept as the safety limit); see ``motor_step_lists``.
    """

    stiffness_nm_per_rad: float = 2.75
    rigid: bool = False
    max_motor_velocity_radps: float = 4.0
    max_motor_torque_nm: float = 4.0
    rotor_inertia_kgm2: float = 5e-3
    servo_kp_nm_per_rad: float = 150.0
    servo_kd_nms_per_rad: float = 1.7
    joint_damping_nms_per_rad: float = 0.01
    servo_ki_nm_per_rad_s: float = 0.0
    spring_damping_nms_per_rad: float = 0.0
    velocity_limit: str = "clamp"

    @classmethod
    def from_model(cls, model: RobotModel, *, rigid: bool = False) -> ActuatorParams:
        """The actuator part of a robot model (``bertctl.core.model``)."""
        return cls(
            stiffness_nm_per_rad=model.stiffness_nm_per_rad,
            rigid=rigid,
            max_motor_velocity_radps=model.max_motor_velocity_radps,
            max_motor_torque_nm=model.max_motor_torque_nm,
            rotor_inertia_kgm2=model.rotor_inertia_kgm2,
            servo_kp_nm_per_rad=model.servo_kp_nm_per_rad,
            servo_kd_nms_per_rad=model.servo_kd_nms_per_rad,
            joint_damping_nms_per_rad=model.joint_damping_nms_per_rad,
            servo_ki_nm_per_rad_s=model.servo_ki_nm_per_rad_s,
            spring_damping_nms_per_rad=model.spring_damping_nms_per_rad,
            velocity_limit=model.velocity_limit,
        )

    def __post_init__(self) -> None:
        positive = (
            "stiffness_nm_per_rad",
            "max_motor_velocity_radps",
            "max_motor_torque_nm",
            "rotor_inertia_kgm2",
            "servo_kp_nm_per_rad",
        )
        for name in positive:
            value = getattr(self, name)
            if not is_finite_number(value) or value <= 0:
                raise ConfigError(f"actuator {name} must be a positive number, got {value!r}")
        for name in (
            "servo_kd_nms_per_rad",
            "joint_damping_nms_per_rad",
            "servo_ki_nm_per_rad_s",
            "spring_damping_nms_per_rad",
        ):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0:
                raise ConfigError(f"actuator {name} must be >= 0, got {value!r}")
        if self.velocity_limit not in VELOCITY_LIMITS:
            raise ConfigError(
                f"actuator velocity_limit must be one of {', '.join(map(repr, VELOCITY_LIMITS))}, "
                f"got {self.velocity_limit!r}"
            )

    def stable_physics_step_s(self, spring_frequency_radps: float) -> float:
        """Largest physics step for which the explicit spring and the motor servo stay well
        inside the stability limit of explicit integration (dt * omega <= 0.5, a quarter of
        the limit 2).

        Args:
            spring_frequency_radps: highest natural frequency of the springs on the legs,
                sqrt(k / I) at the smallest inertia (the simulation computes it from the
                mass matrix).
        """
        omega_servo = math.sqrt((self.servo_kp_nm_per_rad + self.stiffness_nm_per_rad) / self.rotor_inertia_kgm2)
        limit_s = 0.5 / max(spring_frequency_radps, omega_servo)
        if self.servo_kd_nms_per_rad > 0:  # the servo's damping, explicit too: dt * kd / J < 1
            limit_s = min(limit_s, self.rotor_inertia_kgm2 / self.servo_kd_nms_per_rad)
        return limit_s


def spring_torque_nm(theta_rad: np.ndarray, q_rad: np.ndarray, stiffness_nm_per_rad: float) -> np.ndarray:
    """Eq. torque: tau = k (theta - q)."""
    return stiffness_nm_per_rad * (theta_rad - q_rad)


def motor_step_lists(
    theta_rad: list[float],
    theta_dot_radps: list[float],
    target_rad: list[float],
    load_torque_nm: list[float],
    params: ActuatorParams,
    dt_s: float,
    integral: list[float] | None = None,
) -> tuple[list[float], list[float], list[float]]:
    """Advance every motor by one semi-implicit Euler step, on Python floats.

    This runs at every physics step, where numpy's per-call overhead on 8-element arrays
    (about 1 us a call) would cost more than the physics step itself; ``motor_step`` is the
    same model for arrays.

    The servo: tau = kp e - kd theta_dot + I, I += ki dt e (clamped to the torque limit), tau
    clamped to the torque limit, then the velocity clamped to the cap. With
    ``velocity_limit = "clamp"`` the error is e = target - theta. With ``"reference"`` it is
    e = r - theta, where the reference r moves towards the target by at most cap * dt a step:
    a target that jumps (the 60 Hz sample-and-hold of ``bertctl.core.command_path``) is
    approached at the cap instead of by a torque step that the velocity clamp cuts off, which
    made a capped motor chatter between the cap and half of it at every new target.

    Args:
        theta_rad, theta_dot_radps: motor positions and velocities.
        target_rad: the motors' position targets.
        load_torque_nm: torque the springs exert back on the motors, i.e. tau_spring.
        params: actuator parameters.
        dt_s: step length.
        integral: the servo's state, updated in place: the integral terms in Nm (8,), needed
            when ``servo_ki_nm_per_rad_s`` > 0 (None: no integral action); with
            ``velocity_limit = "reference"`` (then required) followed by the references (8,),
            which the first step appends from ``theta_rad`` (a fresh ``[0.0] * 8`` restarts both).

    Returns:
        (theta, theta_dot, motor_torque): the new state and the torque each motor produced.

    Raises:
        ValueError: ``velocity_limit = "reference"`` without a state list.
    """
    kp, kd, ki = params.servo_kp_nm_per_rad, params.servo_kd_nms_per_rad, params.servo_ki_nm_per_rad_s
    limit, cap = params.max_motor_torque_nm, params.max_motor_velocity_radps
    gain = dt_s / params.rotor_inertia_kgm2
    use_integral = integral is not None and ki > 0.0
    profiled = params.velocity_limit == "reference"
    if profiled:
        if integral is None:
            raise ValueError("velocity_limit 'reference' needs the servo's state list (integral)")
        if len(integral) == 8:
            integral.extend(theta_rad)
    step_max = cap * dt_s
    thetas, velocities, torques = [], [], []
    for i, (theta, velocity, target, load) in enumerate(
        zip(theta_rad, theta_dot_radps, target_rad, load_torque_nm, strict=True)
    ):
        if profiled:
            ref = integral[8 + i]  # type: ignore[index]
            move = target - ref
            ref += -step_max if move < -step_max else step_max if move > step_max else move
            integral[8 + i] = ref  # type: ignore[index]
            target = ref
        torque = kp * (target - theta) - kd * velocity
        if use_integral:
            held = integral[i] + ki * dt_s * (target - theta)  # type: ignore[index]
            held = -limit if held < -limit else limit if held > limit else held
            integral[i] = held  # type: ignore[index]
            torque += held
        torque = -limit if torque < -limit else limit if torque > limit else torque
        velocity += gain * (torque - load)
        velocity = -cap if velocity < -cap else cap if velocity > cap else velocity
        thetas.append(theta + dt_s * velocity)
        velocities.append(velocity)
        torques.append(torque)
    return thetas, velocities, torques


def sea_step(
    theta_rad: list[float],
    theta_dot_radps: list[float],
    target_rad: list[float],
    q_urdf_rad: list[float],
    qd_urdf_radps: list[float],
    params: ActuatorParams,
    dt_s: float,
    stiffness_nm_per_rad: list[float] | None = None,
    integral: list[float] | None = None,
) -> tuple[list[float], list[float], list[float]]:
    """One physics step of the eight SEAs, from the URDF joint readings to the URDF joint torques.

    Per leg: the paper's joint angles (knee against the trunk), the spring torques
    tau = k (theta - q) + c (theta_dot - q_dot) (eq. torque, plus the spring's damping c), the
    motors' step under that load, and the generalized torques Q = T^T tau minus the joints'
    viscous friction (the knee spring loads the hip joint too). Python floats, one pass: see
    ``motor_step_lists``.

    Args:
        stiffness_nm_per_rad: each joint's own k (8,), e.g. with per-leg variation (None: the
            params' k for all).
        integral: the servos' integral state, see ``motor_step_lists``.

    Returns:
        (theta, theta_dot, urdf_torques): the motors' new state and the torques to apply.
    """
    friction, c = params.joint_damping_nms_per_rad, params.spring_damping_nms_per_rad
    ks = stiffness_nm_per_rad or [params.stiffness_nm_per_rad] * 8
    load = [0.0] * 8
    for i in range(0, 8, 2):
        q_hip, q_knee = q_urdf_rad[i], q_urdf_rad[i] + q_urdf_rad[i + 1]
        load[i], load[i + 1] = ks[i] * (theta_rad[i] - q_hip), ks[i + 1] * (theta_rad[i + 1] - q_knee)
        if c:
            qd_hip, qd_knee = qd_urdf_radps[i], qd_urdf_radps[i] + qd_urdf_radps[i + 1]
            load[i] += c * (theta_dot_radps[i] - qd_hip)
            load[i + 1] += c * (theta_dot_radps[i + 1] - qd_knee)
    theta, theta_dot, _ = motor_step_lists(theta_rad, theta_dot_radps, target_rad, load, params, dt_s, integral)
    torques = [0.0] * 8
    for i in range(0, 8, 2):
        torques[i] = load[i] + load[i + 1] - friction * qd_urdf_radps[i]
        torques[i + 1] = load[i + 1] - friction * qd_urdf_radps[i + 1]
    return theta, theta_dot, torques


def motor_step(
    theta_rad: np.ndarray,
    theta_dot_radps: np.ndarray,
    target_rad: np.ndarray,
    load_torque_nm: np.ndarray,
    params: ActuatorParams,
    dt_s: float,
    state: list[float] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``motor_step_lists`` on arrays (8,): the new (theta, theta_dot, motor_torque).
    ``state``: the servo's state list, updated in place (``motor_step_lists``'s ``integral``)."""
    lists = motor_step_lists(
        np.asarray(theta_rad, dtype=float).tolist(),
        np.asarray(theta_dot_radps, dtype=float).tolist(),
        np.asarray(target_rad, dtype=float).tolist(),
        np.asarray(load_torque_nm, dtype=float).tolist(),
        params,
        dt_s,
        state,
    )
    theta, velocity, torque = (np.array(column) for column in lists)
    return theta, velocity, torque


def paper_from_urdf(q_urdf: np.ndarray) -> np.ndarray:
    """Paper joint coordinates (absolute knee angle) from the URDF's relative ones.
    The same map converts velocities."""
    q = np.array(q_urdf, dtype=float)
    q[KNEE] += q[HIP]
    return q


def urdf_from_paper(q_paper: np.ndarray) -> np.ndarray:
    """Inverse of ``paper_from_urdf``."""
    q = np.array(q_paper, dtype=float)
    q[KNEE] -= q[HIP]
    return q


def urdf_torques_from_paper(tau_paper: np.ndarray) -> np.ndarray:
    """Generalized URDF joint torques from torques on the paper's coordinates.

    The knee spring acts between trunk and shank, i.e. on q2 = q_hip + q_knee_rel, so by virtual
    work it loads both the hip joint and the knee joint: Q = T^T tau with T = [[1, 0], [1, 1]].
    """
    tau = np.array(tau_paper, dtype=float)
    tau[HIP] += tau[KNEE]
    return tau


def paper_torques_from_urdf(tau_urdf: np.ndarray) -> np.ndarray:
    """Inverse of ``urdf_torques_from_paper``."""
    tau = np.array(tau_urdf, dtype=float)
    tau[HIP] -= tau[KNEE]
    return tau
