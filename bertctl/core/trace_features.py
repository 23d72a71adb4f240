"""Trace features: the shape of one joint's velocity trace and of the legs' stance, computed the
same way from a simulated trajectory and from a recording (the robot's digitized figures).

Each feature names what it measures: ``fr_hip_*`` reads the front-right hip (column 0 of
``joint_velocity_radps`` and ``motor_velocity_radps``, bertctl's joint order), ``{leg}_*`` one
leg's stance (``fr``, ``fl``, ``hr``, ``hl``: column 0..3 of the stance). The stance is the
trajectory's ``foot_stance`` (N, 4) where it has one (a recording: the figures' stance bars and
shading; NaN for a leg it lacks), else the CPG's stance phase, sin(phi) <= 0, from
``cpg_phi_rad`` (a simulated trial): bert reports no foot contact through its driver, so the
paper's stance must be the controller's, and the like of it in a simulation is the CPG's phase.

Cycles: a cycle starts where the motor velocity rises through the upper hysteresis threshold
(``rising_edges``: the midpoint of its 5th and 95th percentiles plus a tenth of that range) and
lasts to the next; steady state is every complete cycle after the first. A stance cycle starts at
a stance onset. Where a trace has too few cycles for a feature, the feature is NaN. Pure numpy.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from itertools import pairwise
from typing import Any

import numpy as np

from bertctl.core.cpg import in_swing
from bertctl.errors import ConfigError

__all__ = [
    "LEGS",
    "MOTOR_CAP_RADPS",
    "TRACE_FEATURES",
    "cap_share",
    "cycle_period_s",
    "duty_factor",
    "peak_lag_s",
    "ringing",
    "rising_edges",
    "stance_onsets",
    "stance_plateau",
    "steady_peaks",
]

Trajectory = Mapping[str, np.ndarray]
MOTOR_CAP_RADPS = 4.0  # the paper's motor velocity cap
CAP_FRACTION = 0.975  # "at the cap": |motor velocity| at or above 97.5% of it
LEGS = ("fr", "fl", "hr", "hl")
FR_HIP = 0  # [FR_hip, FR_knee, FL_hip, FL_knee, HR_hip, HR_knee, HL_hip, HL_knee]
PEAK_END_FRACTION = 0.95  # the motor's peak lasts while it stays within 5% of its value
RINGING_FLOOR = 0.1  # the ringing's half-waves: those down to a tenth of the largest
_HYSTERESIS = 0.1  # of the 5-95 percentile range, each side of the midpoint


def rising_edges(time_s: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Times where ``values`` rises through its upper threshold after being below the lower one
    (midpoint of the 5th and 95th percentiles, +- a tenth of that range), interpolated."""
    low, high = np.percentile(values, [5, 95])
    if not high > low:
        return np.empty(0)
    upper, lower = 0.5 * (low + high) + _HYSTERESIS * (high - low), 0.5 * (low + high) - _HYSTERESIS * (high - low)
    edges, armed = [], bool(values[0] < lower)
    for i in range(1, len(values)):
        if values[i] < lower:
            armed = True
        elif armed and values[i] >= upper:
            fraction = (upper - values[i - 1]) / (values[i] - values[i - 1])
            edges.append(time_s[i - 1] + fraction * (time_s[i] - time_s[i - 1]))
            armed = False
    return np.array(edges)


def stance_onsets(time_s: np.ndarray, stance: np.ndarray) -> np.ndarray:
    """Times where a leg's stance begins (the first stance sample after a swing sample)."""
    begins = np.flatnonzero(~stance[:-1] & stance[1:]) + 1
    return time_s[begins]


def cycle_period_s(edges: np.ndarray) -> float:
    """The median time between successive cycle starts (NaN with fewer than two)."""
    return float(np.median(np.diff(edges))) if len(edges) >= 2 else float("nan")


def _steady_cycles(edges: np.ndarray) -> list[tuple[float, float]]:
    return [(float(a), float(b)) for a, b in pairwise(edges[1:])]


def steady_peaks(time_s: np.ndarray, values: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Per steady cycle (each complete cycle after the first) the largest value and its time,
    (k, 2); empty without one."""
    rows = []
    for start, stop in _steady_cycles(edges):
        inside = np.flatnonzero((time_s >= start) & (time_s < stop))
        if len(inside):
            best = inside[np.argmax(values[inside])]
            rows.append((values[best], time_s[best]))
    return np.array(rows).reshape(-1, 2)


def steady_window(time_s: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """The samples of the steady cycles: from the second cycle start to the last."""
    if len(edges) < 3:
        return np.zeros(len(time_s), dtype=bool)
    return (time_s >= edges[1]) & (time_s < edges[-1])


def peak_lag_s(time_s: np.ndarray, joint: np.ndarray, motor: np.ndarray, edges: np.ndarray) -> float:
    """Mean over steady cycles of the joint's peak time minus the end of the motor's peak (the
    cycle's last sample at or above ``PEAK_END_FRACTION`` of the motor's peak in it): the paper's
    points A and B. Above zero the joint peaks after the motor has started to fall (A, the
    hand-tuned trot); at or below zero while the motor is still at its peak (B, the optimized).
    A motor held at its cap has a plateau for a peak, whose end this measures, not its first sample.
    """
    lags = []
    for start, stop in _steady_cycles(edges):
        inside = np.flatnonzero((time_s >= start) & (time_s < stop))
        if len(inside):
            high = inside[motor[inside] >= PEAK_END_FRACTION * np.max(motor[inside])]
            lags.append(time_s[inside[np.argmax(joint[inside])]] - time_s[high[-1]])
    return float(np.mean(lags)) if lags else float("nan")


def stance_plateau(motor: np.ndarray, stance: np.ndarray, window: np.ndarray) -> float:
    """The median motor velocity over the stance samples of the window (NaN without one)."""
    chosen = motor[stance & window]
    return float(np.median(chosen)) if len(chosen) else float("nan")


def cap_share(motor: np.ndarray, window: np.ndarray) -> float:
    """Share of the window's samples with |motor velocity| >= 97.5% of the 4 rad/s cap."""
    if not window.any():
        return float("nan")
    return float(np.mean(np.abs(motor[window]) >= CAP_FRACTION * MOTOR_CAP_RADPS))


def ringing(time_s: np.ndarray, signal: np.ndarray, segments: np.ndarray) -> tuple[float, float]:
    """The swing ringing's frequency (Hz) and damping ratio from ``signal`` (the joint velocity
    minus the motor's) over the samples ``segments`` marks (the swing samples of the steady
    window), each contiguous run taken apart.

    Per run, its mean removed: the zero crossings (interpolated between samples) split it into
    half-waves; the ringing is the half-waves from the largest on, as long as each peak stays
    above ``RINGING_FLOOR`` of the largest (below it a trace's ripple, not the ringing, makes the
    crossings). The frequency is 1 / (2 x the median half-wave duration) over all runs (a stray
    slow half-wave moves it little); the damping comes from the peak magnitudes a_k: the
    least-squares slope of ln a_k against k is minus the half-period log decrement d, and with
    delta = 2 d, zeta = delta / sqrt(4 pi^2 + delta^2) (averaged over runs with three half-waves
    or more). (NaN, NaN) with fewer than three half-waves in all.
    """
    durations: list[float] = []
    decrements = []
    for run in _runs(segments):
        t, r = time_s[run], signal[run] - signal[run].mean()
        crossings = np.flatnonzero(np.signbit(r[:-1]) != np.signbit(r[1:])) + 1
        if len(crossings) < 2:
            continue
        at_s = t[crossings - 1] - r[crossings - 1] * (t[crossings] - t[crossings - 1]) / (
            r[crossings] - r[crossings - 1]
        )
        peaks = np.array([np.max(np.abs(r[a:b])) for a, b in pairwise(crossings)])
        first = int(np.argmax(peaks))
        count = first + int(np.argmin(np.append(peaks[first:] >= RINGING_FLOOR * peaks[first], False)))
        durations.extend(np.diff(at_s)[first:count])
        if count - first >= 3:
            decrements.append(-np.polyfit(np.arange(count - first), np.log(peaks[first:count]), 1)[0])
    if len(durations) < 3:
        return float("nan"), float("nan")
    frequency_hz = 1.0 / (2.0 * float(np.median(durations)))
    if not decrements:
        return frequency_hz, float("nan")
    delta = 2.0 * float(np.mean(decrements))
    return frequency_hz, delta / float(np.sqrt(4 * np.pi**2 + delta**2))


def _runs(mask: np.ndarray) -> list[np.ndarray]:
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    return [np.arange(a, b) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def duty_factor(time_s: np.ndarray, stance: np.ndarray) -> float:
    """A leg's share of time in stance over its steady stance cycles (from its second stance onset
    to its last; NaN with fewer than three onsets)."""
    onsets = stance_onsets(time_s, stance)
    if len(onsets) < 3:
        return float("nan")
    window = (time_s >= onsets[1]) & (time_s < onsets[-1])
    return float(np.mean(stance[window]))


# --- reading a trajectory -------------------------------------------------------------------


def _time(trajectory: Trajectory) -> np.ndarray:
    if "time_s" not in trajectory:
        raise ConfigError("the trajectory has no 'time_s' series")
    time_s = np.asarray(trajectory["time_s"], dtype=float)
    if len(time_s) < 2 or not np.all(np.diff(time_s) > 0):
        raise ConfigError("the trajectory's time_s must increase, sample by sample")
    return time_s


def _column(trajectory: Trajectory, key: str, index: int, what: str) -> np.ndarray:
    values = np.asarray(trajectory[key], dtype=float) if key in trajectory else None
    if values is None or values.ndim != 2 or values.shape[1] <= index or not np.isfinite(values[:, index]).all():
        raise ConfigError(f"the trajectory has no {what} ({key} column {index})")
    return values[:, index]


def leg_stance(trajectory: Trajectory, leg: int) -> np.ndarray:
    """Leg ``leg``'s stance per sample: the recording's ``foot_stance``, else the CPG's phase.

    Raises:
        ConfigError: neither is there for that leg.
    """
    if "foot_stance" in trajectory:
        return _column(trajectory, "foot_stance", leg, f"{LEGS[leg]} stance") > 0.5
    if "cpg_phi_rad" in trajectory:
        return ~in_swing(_column(trajectory, "cpg_phi_rad", leg, f"{LEGS[leg]} stance"))
    raise ConfigError(f"the trajectory has no {LEGS[leg]} stance (foot_stance or cpg_phi_rad)")


def _fr_hip(trajectory: Trajectory | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """time, FR hip joint and motor velocity, and the motor's cycle starts."""
    if trajectory is None:
        raise ConfigError("this feature needs a recorded trajectory")
    time_s = _time(trajectory)
    joint = _column(trajectory, "joint_velocity_radps", FR_HIP, "FR hip joint velocity")
    motor = _column(trajectory, "motor_velocity_radps", FR_HIP, "FR hip motor velocity")
    return time_s, joint, motor, rising_edges(time_s, motor)


def _period(metrics: Any, trajectory: Trajectory | None) -> float:
    return cycle_period_s(_fr_hip(trajectory)[3])


def _peak(which: int) -> Callable[[Any, Trajectory | None], float]:
    def peak(metrics: Any, trajectory: Trajectory | None) -> float:
        time_s, *signals, edges = _fr_hip(trajectory)
        peaks = steady_peaks(time_s, signals[which], edges)
        return float(np.mean(peaks[:, 0])) if len(peaks) else float("nan")

    return peak


def _lag(metrics: Any, trajectory: Trajectory | None) -> float:
    return peak_lag_s(*_fr_hip(trajectory))


def _plateau(metrics: Any, trajectory: Trajectory | None) -> float:
    time_s, _, motor, edges = _fr_hip(trajectory)
    return stance_plateau(motor, leg_stance(trajectory, 0), steady_window(time_s, edges))


def _cap(metrics: Any, trajectory: Trajectory | None) -> float:
    time_s, _, motor, edges = _fr_hip(trajectory)
    return cap_share(motor, steady_window(time_s, edges))


def _ringing(which: int) -> Callable[[Any, Trajectory | None], float]:
    def ring(metrics: Any, trajectory: Trajectory | None) -> float:
        time_s, joint, motor, edges = _fr_hip(trajectory)
        swing = ~leg_stance(trajectory, 0) & steady_window(time_s, edges)
        return ringing(time_s, joint - motor, swing)[which]

    return ring


def _stance_period(metrics: Any, trajectory: Trajectory | None) -> float:
    if trajectory is None:
        raise ConfigError("this feature needs a recorded trajectory")
    return cycle_period_s(stance_onsets(_time(trajectory), leg_stance(trajectory, 0)))


def _duty(leg: int) -> Callable[[Any, Trajectory | None], float]:
    def duty(metrics: Any, trajectory: Trajectory | None) -> float:
        if trajectory is None:
            raise ConfigError("this feature needs a recorded trajectory")
        return duty_factor(_time(trajectory), leg_stance(trajectory, leg))

    return duty


TRACE_FEATURES: tuple[tuple[str, str, Callable[[Any, Trajectory | None], float]], ...] = (
    ("fr_hip_cycle_period_s", "FR hip: median time between the motor velocity's rising edges", _period),
    ("fr_hip_joint_peak_radps", "FR hip: mean over steady cycles of the joint velocity's peak", _peak(0)),
    ("fr_hip_motor_peak_radps", "FR hip: mean over steady cycles of the motor velocity's peak", _peak(1)),
    ("fr_hip_motor_stance_plateau_radps", "FR hip: median motor velocity over FR stance, steady cycles", _plateau),
    ("fr_hip_motor_cap_share", "FR hip: share of steady time with |motor velocity| >= 97.5% of 4 rad/s", _cap),
    ("fr_hip_peak_lag_s", "FR hip: mean over steady cycles of joint peak time minus the motor peak's end", _lag),
    ("fr_hip_ringing_frequency_hz", "FR hip: swing ringing frequency of joint - motor velocity", _ringing(0)),
    ("fr_hip_ringing_damping_ratio", "FR hip: swing ringing damping ratio (log decrement)", _ringing(1)),
    ("fr_stance_period_s", "FR: median time between stance onsets", _stance_period),
    *(
        (f"{leg}_duty_factor", f"{leg.upper()}: share of steady stance cycles in stance", _duty(i))
        for i, leg in enumerate(LEGS)
    ),
)
"""(name, description, function(metrics, trajectory) -> float) of each trace feature."""
