"""Trial metrics (paper, Metrics): speed, joint/motor velocity ratio, height, energies. Pure numpy."""

from __future__ import annotations

import numpy as np

__all__ = [
    "energies_j",
    "first_cycle_s",
    "forward_speed_mps",
    "max_height_gain_m",
    "mean_ratio",
    "velocity_ratios",
]

_GRAVITY_MPS2 = 9.81


def velocity_ratios(peak_joint_radps: np.ndarray, peak_motor_radps: np.ndarray) -> np.ndarray:
    """Eq. ratio per joint: R_i = max_t q_dot_i / max_t theta_dot_i, from the signed peaks (the
    paper's equation has no absolute value and its figure marks the positive peak); NaN where a
    motor never moved forward."""
    joint = np.asarray(peak_joint_radps, dtype=float)
    motor = np.asarray(peak_motor_radps, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(motor > 1e-6, joint / motor, np.nan)


def mean_ratio(ratios: np.ndarray) -> float:
    """The mean R over the joints whose motor moved forward; NaN where none did."""
    ratios = np.asarray(ratios, dtype=float)
    return float(np.nanmean(ratios)) if np.isfinite(ratios).any() else float("nan")


def first_cycle_s(swing_duration_s: float, stance_duration_s: float, clock_scale: float) -> float:
    """How long the gait's first cycle lasts on the robot's clock: one swing and one stance of the
    CPG (``pi / omega`` each, in CPG time), over the CPG's time per second of the robot's
    (``CpgSettings.clock_scale``; 0.9 on the authors' loop). The steady-state R is measured
    from the end of this cycle on: the first step starts from the standing pose, its feet
    out of phase with the limit cycle, and its peaks are the trial's start, not its gait."""
    return (swing_duration_s + stance_duration_s) / clock_scale


def forward_speed_mps(time_s: np.ndarray, position_m: np.ndarray) -> float:
    """Mean forward speed Delta x / Delta t between the first and last tracking sample."""
    if len(time_s) < 2 or time_s[-1] <= time_s[0]:
        return 0.0
    return float((position_m[-1, 0] - position_m[0, 0]) / (time_s[-1] - time_s[0]))


def max_height_gain_m(position_m: np.ndarray) -> float:
    """Highest trunk height above its height at the start of the trial."""
    return float(np.max(position_m[:, 2]) - position_m[0, 2]) if len(position_m) else 0.0


def energies_j(
    time_s: np.ndarray,
    height_m: np.ndarray,
    spring_torque_nm: np.ndarray,
    stiffness_nm_per_rad: float | None,
    mass_kg: float,
    position_m: np.ndarray,
) -> dict[str, np.ndarray]:
    """Energy over time: spring potential, gravitational (relative to the start) and kinetic.

    Like the paper, kinetic energy counts only the trunk's translation (the task's motion), from
    finite differences of ``position_m``; the trunk stands in for the centre of mass (it carries
    87% of the mass). ``stiffness_nm_per_rad=None`` (rigid actuators) gives zero spring energy.

    Args:
        time_s: (N,) sample times.
        height_m: (N,) trunk height.
        spring_torque_nm: (N, 8) spring torques; the spring energy is tau^2 / (2 k). An estimate:
            tau includes the spring damper's share where the model has one, and k is the nominal
            stiffness where the trial noise varies each joint's (+-10% by default).
        stiffness_nm_per_rad: k, or None for rigid actuators.
        mass_kg: the robot's mass.
        position_m: (N, 3) trunk position.
    """
    n = len(time_s)
    if stiffness_nm_per_rad:
        spring = (np.asarray(spring_torque_nm) ** 2).sum(axis=1) / (2 * stiffness_nm_per_rad)
    else:
        spring = np.zeros(n)
    velocity = np.zeros((n, 3))
    if n >= 2:
        velocity = np.gradient(position_m, time_s, axis=0)
    return {
        "spring_potential_j": spring,
        "gravitational_j": mass_kg * _GRAVITY_MPS2 * (np.asarray(height_m) - height_m[0]),
        "kinetic_j": 0.5 * mass_kg * (velocity**2).sum(axis=1),
    }
