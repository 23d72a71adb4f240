"""The eight SEAs' physics step set up once for a trial (``sea_stepper``): the same numbers as
``bertctl.core.actuator.sea_step``, to the last bit, at about half its cost (10.0 -> 5.4 us a
physics step on the development VM).

It runs at every physics step of both engines. Python floats, as ``sea_step`` (an 8-element numpy
call costs about 1 us); the cost that goes is the per-step calls, the lists built anew, and the
parameters looked up again at every step.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial

from bertctl.core.actuator import ActuatorParams, sea_step

__all__ = ["SeaStep", "sea_stepper"]

_MOTOR_STATE = tuple((n, n + 8) for n in range(8))  # each motor and its servo reference in the state list

SeaStep = Callable[[list[float], list[float], list[float], list[float], list[float]], list[float]]
"""``step(theta, theta_dot, target, q_urdf, qd_urdf) -> urdf_torques``: see ``sea_stepper``."""


def sea_stepper(
    params: ActuatorParams, dt_s: float, stiffness_nm_per_rad: list[float], integral: list[float]
) -> SeaStep:
    """``sea_step`` set up once for a trial: ``step(theta, theta_dot, target, q_urdf, qd_urdf)``
    updates the motors' ``theta`` and ``theta_dot`` (8,) in place and returns the URDF torques
    (a list it reuses), the same numbers as ``sea_step`` to the last bit.

    With ``velocity_limit = "torque_speed"`` (the default model's) it is fused: one pass per leg
    for the springs' loads, end-stops and joint torques, then one loop over the motors' envelope
    step, its constants bound once; every float expression keeps the operands and the order of
    ``sea_step`` and ``motor_step_lists``. The clamped and the reference motor call ``sea_step``.

    Args:
        params: the actuators.
        dt_s: the physics step.
        stiffness_nm_per_rad: each joint's spring (8,), copied.
        integral: the servos' state list, updated in place (``motor_step_lists``'s ``integral``).
    """
    if params.velocity_limit != "torque_speed":
        return partial(_general_step, params, dt_s, stiffness_nm_per_rad, integral)
    kp, kd, ki = params.servo_kp_nm_per_rad, params.servo_kd_nms_per_rad, params.servo_ki_nm_per_rad_s
    limit, stall, two_stall = params.max_motor_torque_nm, params.stall_torque_nm, 2.0 * params.stall_torque_nm
    slope, ki_dt = stall / params.no_load_velocity_radps, ki * dt_s
    gain, step_max = dt_s / params.rotor_inertia_kgm2, params.max_motor_velocity_radps * dt_s
    friction, c = params.joint_damping_nms_per_rad, params.spring_damping_nms_per_rad
    free, k_stop, use_integral = params.endstop_deflection_rad, params.endstop_stiffness_nm_per_rad, ki > 0.0
    neg_limit, neg_step, neg_free = -limit, -step_max, -free
    ks, state, loads, torques = list(stiffness_nm_per_rad), integral, [0.0] * 8, [0.0] * 8

    def step(
        theta: list[float], theta_dot: list[float], target: list[float], q: list[float], qd: list[float]
    ) -> list[float]:
        if len(state) == 8:
            state.extend(theta)
        for i in (0, 2, 4, 6):  # per leg: the springs' loads (knee angle = hip + relative) and Q = T^T tau
            k = i + 1
            q_hip, qd_hip, q_rel = q[i], qd[i], q[k]
            bent = theta[i] - q_hip  # the hip spring's deflection, for its load and its end-stop
            hip, knee = ks[i] * bent, ks[k] * (theta[k] - (q_hip + q_rel))
            if c:
                hip += c * (theta_dot[i] - qd_hip)
                knee += c * (theta_dot[k] - (qd_hip + qd[k]))
            if k_stop:  # endstop_torque_nm, inline
                hip += k_stop * (bent - free) if bent > free else k_stop * (bent + free) if bent < neg_free else 0.0
                bent = theta[k] - q_hip - q_rel
                knee += k_stop * (bent - free) if bent > free else k_stop * (bent + free) if bent < neg_free else 0.0
            loads[i], loads[k] = hip, knee
            torques[i] = hip + knee - friction * qd_hip
            torques[k] = knee - friction * qd[k]
        for n, r in _MOTOR_STATE:  # each motor's step under its load (``_envelope_step_lists``)
            angle, velocity = theta[n], theta_dot[n]
            ref = state[r]
            move = target[n] - ref
            ref += neg_step if move < neg_step else step_max if move > step_max else move
            state[r] = ref
            torque = kp * (ref - angle) - kd * velocity
            if use_integral:
                held = state[n] + ki_dt * (ref - angle)
                state[n] = held = neg_limit if held < neg_limit else limit if held > limit else held
                torque += held
            high = stall - slope * velocity  # the envelope: [high - 2 stall, high], its low end taken only when reached
            if torque > high:
                torque = high
            elif torque < high - two_stall:
                torque = high - two_stall
            torque = neg_limit if torque < neg_limit else limit if torque > limit else torque
            velocity += gain * (torque - loads[n])
            theta[n], theta_dot[n] = angle + dt_s * velocity, velocity
        return torques

    return step


def _general_step(
    params: ActuatorParams,
    dt_s: float,
    stiffness: list[float],
    integral: list[float],
    theta: list[float],
    theta_dot: list[float],
    target: list[float],
    q: list[float],
    qd: list[float],
) -> list[float]:
    """``sea_stepper``'s step for the clamped and the reference motor: ``sea_step``, in place."""
    theta[:], theta_dot[:], torques = sea_step(theta, theta_dot, target, q, qd, params, dt_s, stiffness, integral)
    return torques
