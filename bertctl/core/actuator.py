"""Series-elastic actuators (SEA) of bert, modelled outside the physics engine, in pure numpy.

Eight actuators, ordered ``[FR_hip, FR_knee, FL_hip, FL_knee, HR_hip, HR_knee, HL_hip, HL_knee]``.
Each has a motor-side state (theta, theta_dot) after the gearbox and a linear torsion spring
to its joint: tau = k (theta - q) (eq. torque), with an end-stop beyond a maximum deflection
(off by default). The motor is a position servo whose torque is limited to
``max_motor_torque_nm``; ``velocity_limit`` says how it keeps to ``max_motor_velocity_radps``:
clamped after every step (``"clamp"``), tracking a reference slewed at the cap (``"reference"``),
or that reference within a DC motor's torque-speed envelope, unclamped (``"torque_speed"``: the
cap is the driver's limit on the commanded motion); see ``motor_step_lists``.

The joint coordinates q here are the paper's; ``bertctl.core.joint_coordinates`` (re-exported
here) translates to the URDF's relative knee joint through the belt transmission.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from bertctl.core.joint_coordinates import (  # re-exported
    HIP,
    KNEE,
    paper_from_urdf,
    paper_torques_from_urdf,
    urdf_from_paper,
    urdf_torques_from_paper,
)
from bertctl.core.model import VELOCITY_LIMITS, RobotModel
from bertctl.core.model_fields import CHOSEN_DEFAULTS
from bertctl.core.number import is_finite_number
from bertctl.errors import ConfigError

__all__ = [
    "HIP",
    "KNEE",
    "ActuatorParams",
    "endstop_torque_nm",
    "motor_step",
    "motor_step_lists",
    "paper_from_urdf",
    "paper_torques_from_urdf",
    "sea_step",
    "spring_torque_nm",
    "urdf_from_paper",
    "urdf_torques_from_paper",
]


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
        velocity_limit: ``"clamp"``, ``"reference"`` or ``"torque_speed"``: see the module.
        stall_torque_nm, no_load_velocity_radps: the envelope of ``"torque_speed"``
            (``motor_step_lists``); unused otherwise.
        endstop_deflection_rad, endstop_stiffness_nm_per_rad: beyond this deflection
            |theta - q| each spring is stiffer by this much (stiffness 0: no end-stop).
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
    stall_torque_nm: float = CHOSEN_DEFAULTS["stall_torque_nm"]
    no_load_velocity_radps: float = CHOSEN_DEFAULTS["no_load_velocity_radps"]
    endstop_deflection_rad: float = CHOSEN_DEFAULTS["endstop_deflection_rad"]
    endstop_stiffness_nm_per_rad: float = CHOSEN_DEFAULTS["endstop_stiffness_nm_per_rad"]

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
            stall_torque_nm=model.stall_torque_nm,
            no_load_velocity_radps=model.no_load_velocity_radps,
            endstop_deflection_rad=model.endstop_deflection_rad,
            endstop_stiffness_nm_per_rad=model.endstop_stiffness_nm_per_rad,
        )

    def as_dict(self) -> dict[str, object]:
        """JSON-able form (a study's provenance): the fields of ``CHOSEN_DEFAULTS`` only where not
        their defaults, so that every stored actuator from before they existed reads the same."""
        return {k: v for k, v in asdict(self).items() if k not in CHOSEN_DEFAULTS or v != CHOSEN_DEFAULTS[k]}

    def __post_init__(self) -> None:
        positive = (
            "stiffness_nm_per_rad",
            "max_motor_velocity_radps",
            "max_motor_torque_nm",
            "rotor_inertia_kgm2",
            "servo_kp_nm_per_rad",
            "stall_torque_nm",
            "no_load_velocity_radps",
            "endstop_deflection_rad",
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
            "endstop_stiffness_nm_per_rad",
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
        spring = self.stiffness_nm_per_rad + self.endstop_stiffness_nm_per_rad  # the end-stop, where it is
        omega_servo = math.sqrt((self.servo_kp_nm_per_rad + spring) / self.rotor_inertia_kgm2)
        omega_spring = spring_frequency_radps * math.sqrt(spring / self.stiffness_nm_per_rad)
        limit_s = 0.5 / max(omega_spring, omega_servo)
        damping = self.servo_kd_nms_per_rad  # the servo's damping, explicit too: dt * damping / J < 1
        if self.velocity_limit == "torque_speed":  # a saturated envelope damps by its slope
            damping = max(damping, self.stall_torque_nm / self.no_load_velocity_radps)
        if damping > 0:
            limit_s = min(limit_s, self.rotor_inertia_kgm2 / damping)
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

    With ``"torque_speed"`` (a DC motor behind a driver) the servo tracks that reference too (the
    cap is the driver's limit on the commanded motion), its torque is clamped to what the motor
    gives at its speed w, and nothing clamps the velocity: in the direction of motion at most
    tau_stall (1 - |w| / w_noload) (the back-EMF's line: the stall torque at rest, none at the
    no-load speed, a braking torque beyond it), against the motion up to tau_stall (1 + |w| /
    w_noload); both within the torque limit ``max_motor_torque_nm``, which wins where they
    conflict (a driver's current limit holds at any speed, so braking never exceeds it).

    Args:
        theta_rad, theta_dot_radps: motor positions and velocities.
        target_rad: the motors' position targets.
        load_torque_nm: torque the springs exert back on the motors, i.e. tau_spring.
        params: actuator parameters.
        dt_s: step length.
        integral: the servo's state, updated in place: the integral terms in Nm (8,), needed
            when ``servo_ki_nm_per_rad_s`` > 0 (None: no integral action); with
            ``velocity_limit = "reference"`` or ``"torque_speed"`` (then required) followed by the references (8,),
            which the first step appends from ``theta_rad`` (a fresh ``[0.0] * 8`` restarts both).

    Returns:
        (theta, theta_dot, motor_torque): the new state and the torque each motor produced.

    Raises:
        ValueError: ``velocity_limit = "reference"`` or ``"torque_speed"`` without a state list.
    """
    if params.velocity_limit == "torque_speed":  # its own loop: the default's stays as it was
        return _envelope_step_lists((theta_rad, theta_dot_radps, target_rad, load_torque_nm), params, dt_s, integral)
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


def _envelope_step_lists(
    motors: tuple[list[float], list[float], list[float], list[float]],
    params: ActuatorParams,
    dt_s: float,
    state: list[float] | None,
) -> tuple[list[float], list[float], list[float]]:
    """``motor_step_lists`` with ``velocity_limit = "torque_speed"``; ``motors``: its theta,
    theta_dot, target and load lists."""
    if state is None:
        raise ValueError("velocity_limit 'torque_speed' needs the servo's state list (integral)")
    if len(state) == 8:
        state.extend(motors[0])
    kp, kd, ki = params.servo_kp_nm_per_rad, params.servo_kd_nms_per_rad, params.servo_ki_nm_per_rad_s
    limit, stall = params.max_motor_torque_nm, params.stall_torque_nm
    slope = stall / params.no_load_velocity_radps  # Nm lost per rad/s of speed
    gain, step_max = dt_s / params.rotor_inertia_kgm2, params.max_motor_velocity_radps * dt_s
    thetas, velocities, torques = [], [], []
    for i, (theta, velocity, target, load) in enumerate(zip(*motors, strict=True)):
        ref = state[8 + i]
        move = target - ref
        ref += -step_max if move < -step_max else step_max if move > step_max else move
        state[8 + i] = ref
        torque = kp * (ref - theta) - kd * velocity
        if ki > 0.0:
            held = state[i] + ki * dt_s * (ref - theta)
            state[i] = held = -limit if held < -limit else limit if held > limit else held
            torque += held
        high = stall - slope * velocity  # the envelope: [high - 2 stall, high]
        torque = high if torque > high else high - 2.0 * stall if torque < high - 2.0 * stall else torque
        torque = -limit if torque < -limit else limit if torque > limit else torque  # the driver's limit wins
        velocity += gain * (torque - load)  # no clamp: the envelope and the load set the speed
        thetas.append(theta + dt_s * velocity)
        velocities.append(velocity)
        torques.append(torque)
    return thetas, velocities, torques


def endstop_torque_nm(deflection_rad: float, params: ActuatorParams) -> float:
    """The end-stop's torque for a spring deflection theta - q: k_stop times the deflection beyond
    ``endstop_deflection_rad`` on either side, 0 within it (and with stiffness 0)."""
    free, k_stop = params.endstop_deflection_rad, params.endstop_stiffness_nm_per_rad
    if deflection_rad > free:
        return k_stop * (deflection_rad - free)
    if deflection_rad < -free:
        return k_stop * (deflection_rad + free)
    return 0.0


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
    if params.endstop_stiffness_nm_per_rad:  # off by default: a pass of its own, the loop above as it was
        for i in range(0, 8, 2):
            load[i] += endstop_torque_nm(theta_rad[i] - q_urdf_rad[i], params)
            load[i + 1] += endstop_torque_nm(theta_rad[i + 1] - q_urdf_rad[i] - q_urdf_rad[i + 1], params)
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
