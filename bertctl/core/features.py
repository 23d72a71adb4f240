"""Named features of a trial: the numbers a calibration compares between the robot and the model.

Each feature is one number from a trial's metrics (``TrialResult.as_dict()``, or a recording's
``metrics_json``) and, for some, its recorded time series at the control rate (``trajectory``:
``time_s`` (N,), ``joint_velocity_radps`` (N, 8), ``motor_velocity_radps`` (N, 8),
``foot_contacts`` (N, 4), ...). ``FEATURES`` maps each name to its ``Feature``; ``feature(name)``
looks one up (``UnknownNameError`` otherwise) and ``compute_feature`` evaluates it.

A calibration averages a feature over the seeds it runs, so a per-trial flag (``fell_share``:
1.0 for a fall) becomes the share of trials. Peaks follow eq. ratio: signed (the positive
peak), not absolute. Pure numpy.

As calibration targets, some features say more than others: the motors' peak velocity is the
4 rad/s cap in nearly every model (their RMS follows the servo gain instead), and the dominant
joint-velocity frequency can jump between the gait's frequency and its harmonic as a parameter
changes (a step, not a slope, for the sampler). The trace features (``fr_hip_*``, ``{leg}_*``:
``bertctl.core.trace_features``) read the shape of one joint's trace and the legs' stance, alike
from a simulated trial and from a recording.
"""

from __future__ import annotations

import json
import math
import zipfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bertctl.core.recording_csv import load_csv_recording
from bertctl.core.trace_features import TRACE_FEATURES
from bertctl.errors import ConfigError, UnknownNameError

__all__ = [
    "FEATURES",
    "Feature",
    "Trajectory",
    "compute_feature",
    "dominant_frequency_hz",
    "feature",
    "load_recording",
    "signed_peak",
]

Trajectory = Mapping[str, np.ndarray]
"""A trial's recorded time series by name (``TrialResult.trajectory`` or a ``.npz`` recording)."""
Metrics = Mapping[str, Any]
FeatureFunction = Callable[[Metrics, Trajectory | None], float]

# The pronk reward's cost terms (bertctl.core.rewards.pronk_reward); a trot has none.
_PRONK_OBJECTIVE = "pronk_reward"


@dataclass(frozen=True)
class Feature:
    """One named feature.

    Attributes:
        name: its registry name, with its unit.
        description: what it measures (one line).
        function: ``function(metrics, trajectory) -> float``.
        needs_trajectory: it reads the recorded time series (a simulated trial must record).
        objective: the gait objective whose reward terms it reads (None: any gait).
    """

    name: str
    description: str
    function: FeatureFunction
    needs_trajectory: bool = False
    objective: str | None = None


def signed_peak(values: np.ndarray) -> np.ndarray:
    """Per column, the largest value over time (eq. ratio's max_t, signed): (N, k) -> (k,)."""
    return np.max(np.asarray(values, dtype=float), axis=0)


def dominant_frequency_hz(time_s: np.ndarray, values: np.ndarray) -> float:
    """The frequency with the most power in one trace (N,) or several (N, k) summed, by FFT.

    Each trace's mean is removed and a Hann window applied; the peak bin is refined by a
    parabola through it and its neighbours (on log power), so that a 1 s trace (1 Hz bins)
    still resolves a fraction of a hertz. Zero power (a constant trace) gives 0.

    Raises:
        ConfigError: fewer than 8 samples, or a time axis that does not increase.
    """
    time_s = np.asarray(time_s, dtype=float)
    traces = np.asarray(values, dtype=float)
    traces = traces[:, None] if traces.ndim == 1 else traces
    if len(time_s) < 8 or len(traces) != len(time_s):
        raise ConfigError("a frequency needs at least 8 samples, with one time per sample")
    dt_s = float(np.median(np.diff(time_s)))
    if not dt_s > 0:
        raise ConfigError("the trajectory's time_s must increase")
    window = np.hanning(len(time_s))[:, None]
    power = (np.abs(np.fft.rfft((traces - traces.mean(axis=0)) * window, axis=0)) ** 2).sum(axis=1)
    power[0] = 0.0
    peak = int(np.argmax(power))
    if power[peak] <= 0:
        return 0.0
    offset = 0.0
    if 0 < peak < len(power) - 1 and power[peak - 1] > 0 and power[peak + 1] > 0:
        left, mid, right = np.log(power[peak - 1 : peak + 2])
        curvature = left - 2 * mid + right
        offset = 0.5 * (left - right) / curvature if curvature < 0 else 0.0
    return float((peak + offset) / (len(time_s) * dt_s))


def _metric(metrics: Metrics, key: str) -> float:
    if key not in metrics:
        raise ConfigError(f"the trial's metrics have no {key!r}")
    return float(metrics[key])


def _term(metrics: Metrics, key: str) -> float:
    terms = metrics.get("reward_terms") or {}
    if key not in terms:
        raise ConfigError(f"the trial's reward has no {key!r} term (a {_PRONK_OBJECTIVE} gait has)")
    return float(terms[key])


def _series(trajectory: Trajectory | None, key: str) -> np.ndarray:
    if trajectory is None:
        raise ConfigError(f"this feature needs a recorded trajectory ({key})")
    if key not in trajectory:
        raise ConfigError(f"the trajectory has no {key!r} series")
    return np.asarray(trajectory[key], dtype=float)


def _airborne_share(metrics: Metrics, trajectory: Trajectory | None) -> float:
    contacts = _series(trajectory, "foot_contacts")
    return float(np.mean(~contacts.astype(bool).any(axis=1))) if len(contacts) else 0.0


def _min_foot_lift_share(metrics: Metrics, trajectory: Trajectory | None) -> float:
    contacts = _series(trajectory, "foot_contacts")
    return float(np.min(np.mean(~contacts.astype(bool), axis=0))) if len(contacts) else 0.0


def _joint_peak(metrics: Metrics, trajectory: Trajectory | None) -> float:
    return float(np.mean(signed_peak(_series(trajectory, "joint_velocity_radps"))))


def _motor_peak(metrics: Metrics, trajectory: Trajectory | None) -> float:
    return float(np.mean(signed_peak(_series(trajectory, "motor_velocity_radps"))))


def _rms(key: str) -> FeatureFunction:
    def rms(metrics: Metrics, trajectory: Trajectory | None) -> float:
        values = _series(trajectory, key)
        return float(np.sqrt(np.mean(values**2))) if values.size else 0.0

    return rms


def _joint_frequency(metrics: Metrics, trajectory: Trajectory | None) -> float:
    return dominant_frequency_hz(_series(trajectory, "time_s"), _series(trajectory, "joint_velocity_radps"))


def _features(*features: Feature) -> dict[str, Feature]:
    return {f.name: f for f in features}


FEATURES: dict[str, Feature] = _features(
    Feature("speed_mps", "mean forward speed over the trial (tracking)", lambda m, t: _metric(m, "speed_mps")),
    Feature(
        "mean_ratio",
        "eq. ratio R: mean over joints of peak joint / peak motor velocity",
        lambda m, t: _metric(m, "mean_ratio"),
    ),
    Feature("max_height_gain_m", "highest trunk height above its start", lambda m, t: _metric(m, "max_height_gain_m")),
    Feature("fell_share", "1 for a fall, 0 otherwise (a share over seeds)", lambda m, t: float(bool(m.get("fell")))),
    Feature(
        "angular_cost",
        "the pronk reward's angular-velocity cost, w2 sum(roll_rate^2 + yaw_rate^2)",
        lambda m, t: _term(m, "angular_velocity_cost"),
        objective=_PRONK_OBJECTIVE,
    ),
    Feature(
        "drift_cost",
        "the pronk reward's drift cost, w3 sum(drift^2)",
        lambda m, t: _term(m, "drift_cost"),
        objective=_PRONK_OBJECTIVE,
    ),
    Feature("airborne_share", "share of control steps with no foot on the ground", _airborne_share, True),
    Feature(
        "min_foot_lift_share",
        "the least any foot is off the ground: its share of control steps without contact",
        _min_foot_lift_share,
        True,
    ),
    Feature("joint_velocity_peak_radps", "mean over joints of max_t q_dot (control rate)", _joint_peak, True),
    Feature("motor_velocity_peak_radps", "mean over motors of max_t theta_dot (control rate)", _motor_peak, True),
    Feature("joint_velocity_rms_radps", "RMS of every joint's velocity", _rms("joint_velocity_radps"), True),
    Feature("motor_velocity_rms_radps", "RMS of every motor's velocity", _rms("motor_velocity_radps"), True),
    Feature(
        "joint_velocity_frequency_hz",
        "dominant frequency of the joint velocities (FFT, power summed over joints)",
        _joint_frequency,
        True,
    ),
    # the shape of the FR hip's trace and the legs' stance (bertctl.core.trace_features)
    *(Feature(name, description, function, True) for name, description, function in TRACE_FEATURES),
)


def feature(name: str) -> Feature:
    """The feature called ``name``.

    Raises:
        UnknownNameError: no such feature (the message lists the known ones).
    """
    if name not in FEATURES:
        raise UnknownNameError(f"unknown feature {name!r}; known: {', '.join(FEATURES)}")
    return FEATURES[name]


def compute_feature(name: str, metrics: Metrics, trajectory: Trajectory | None = None) -> float:
    """The feature ``name`` of one trial (NaN where the trial does not define it, e.g. R of a
    trial whose motors never moved).

    Raises:
        UnknownNameError: no such feature.
        ConfigError: the metrics or trajectory lack what the feature reads.
    """
    value = feature(name).function(metrics, trajectory)
    return float(value) if math.isfinite(value) else float("nan")


def load_recording(path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """A recorded trial (``bertctl.robot.trial.save_trajectory``'s ``.npz``): its metrics (the
    ``metrics_json``) and its time series; or a ``.csv`` recording (``bertctl.core.recording_csv``:
    a lab's log, a digitized figure), whose metrics are empty.

    Raises:
        ConfigError: no such file, not a recording, or no ``metrics_json`` object in it.
    """
    path = Path(path)
    if path.suffix.lower() == ".csv":
        return {}, load_csv_recording(path)
    if not path.is_file():
        raise ConfigError(f"no trajectory file {path}")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {key: data[key] for key in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:  # a truncated .npz: BadZipFile
        raise ConfigError(f"{path} is not a trajectory recording (.npz): {exc}") from None
    try:
        metrics = json.loads(str(arrays.pop("metrics_json")))
    except (KeyError, json.JSONDecodeError):
        metrics = None
    if not isinstance(metrics, dict):
        raise ConfigError(f"{path} holds no metrics_json object (record it with bertctl's save_trajectory)")
    return metrics, arrays
