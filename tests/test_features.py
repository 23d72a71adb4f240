"""Trial features (bertctl.core.features) on synthetic arrays, where the right answer is known,
and on a real trial's metrics and trajectory (the fake robot's: the keys, not the physics)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from bertctl.core.features import (
    FEATURES,
    compute_feature,
    dominant_frequency_hz,
    feature,
    load_recording,
    signed_peak,
)
from bertctl.errors import ConfigError, UnknownNameError

RATE_HZ = 200.0


def _time(duration_s: float) -> np.ndarray:
    return np.arange(int(duration_s * RATE_HZ)) / RATE_HZ


@pytest.mark.parametrize(("frequency_hz", "duration_s"), [(1.7, 3.0), (3.3, 1.0), (7.25, 2.0), (12.0, 0.5)])
def test_the_dominant_frequency_of_a_sine_is_its_frequency(frequency_hz: float, duration_s: float) -> None:
    time_s = _time(duration_s)
    trace = 2.0 + 3.0 * np.sin(2 * np.pi * frequency_hz * time_s + 0.4)  # an offset is not a frequency
    # 1 s of samples gives 1 Hz bins: the interpolation must resolve well inside one
    assert dominant_frequency_hz(time_s, trace) == pytest.approx(frequency_hz, abs=0.1)


def test_the_strongest_of_several_traces_sets_the_frequency() -> None:
    time_s = _time(2.0)
    weak = 0.5 * np.sin(2 * np.pi * 9.0 * time_s)
    strong = 2.0 * np.sin(2 * np.pi * 2.5 * time_s)
    traces = np.stack([weak, strong + 0.1 * weak, weak], axis=1)
    assert dominant_frequency_hz(time_s, traces) == pytest.approx(2.5, abs=0.1)


def test_a_constant_trace_has_no_frequency_and_a_short_one_is_refused() -> None:
    assert dominant_frequency_hz(_time(1.0), np.full(200, 4.0)) == 0.0
    with pytest.raises(ConfigError, match="at least 8 samples"):
        dominant_frequency_hz(_time(1.0)[:5], np.zeros(5))
    with pytest.raises(ConfigError, match="increase"):
        dominant_frequency_hz(np.zeros(20), np.arange(20.0))


def test_peaks_are_signed_as_in_eq_ratio() -> None:
    values = np.array([[1.0, -9.0], [3.0, -1.0], [-7.0, 2.0]])
    assert signed_peak(values).tolist() == [3.0, 2.0]  # the positive peak, not max |value|


def _trajectory(duration_s: float = 1.0) -> dict[str, np.ndarray]:
    time_s = _time(duration_s)
    n = len(time_s)
    joint = np.stack([(i + 1) * np.sin(2 * np.pi * 5.0 * time_s) for i in range(8)], axis=1)
    motor = np.full((n, 8), 2.0)
    motor[: n // 2] = -2.0
    contacts = np.ones((n, 4), dtype=bool)
    contacts[n // 4 : n // 2] = False  # a quarter of the steps in the air
    contacts[n // 2 :: 10, 0] = False  # one foot up is not airborne
    return {"time_s": time_s, "joint_velocity_radps": joint, "motor_velocity_radps": motor, "foot_contacts": contacts}


def test_trajectory_features_on_known_arrays() -> None:
    trajectory = _trajectory()
    metrics: dict = {}
    assert compute_feature("airborne_share", metrics, trajectory) == pytest.approx(0.25)
    # feet 1-3 are up only in the airborne quarter; foot 0 also every 10th step of the second half
    assert compute_feature("min_foot_lift_share", metrics, trajectory) == pytest.approx(0.25)
    dragging = {**trajectory, "foot_contacts": trajectory["foot_contacts"].copy()}
    dragging["foot_contacts"][:, 2] = True  # one foot never lifts
    assert compute_feature("min_foot_lift_share", metrics, dragging) == 0.0
    # mean over joints of each joint's peak (a sample at each crest): amplitudes 1..8
    assert compute_feature("joint_velocity_peak_radps", metrics, trajectory) == pytest.approx(4.5, rel=1e-3)
    assert compute_feature("motor_velocity_peak_radps", metrics, trajectory) == pytest.approx(2.0)
    assert compute_feature("motor_velocity_rms_radps", metrics, trajectory) == pytest.approx(2.0)
    rms = math.sqrt(np.mean([(i + 1) ** 2 / 2 for i in range(8)]))
    assert compute_feature("joint_velocity_rms_radps", metrics, trajectory) == pytest.approx(rms, rel=1e-3)
    assert compute_feature("joint_velocity_frequency_hz", metrics, trajectory) == pytest.approx(5.0, abs=0.1)


def test_metric_features_read_the_trial_metrics() -> None:
    metrics = {
        "speed_mps": 0.15,
        "mean_ratio": 1.4,
        "max_height_gain_m": 0.073,
        "fell": True,
        "reward_terms": {"z_velocity": 900.0, "angular_velocity_cost": 204.0, "drift_cost": 1.3},
    }
    expected = {
        "speed_mps": 0.15,
        "mean_ratio": 1.4,
        "max_height_gain_m": 0.073,
        "fell_share": 1.0,
        "angular_cost": 204.0,
        "drift_cost": 1.3,
    }
    for name, value in expected.items():
        assert compute_feature(name, metrics) == value
    assert compute_feature("fell_share", {**metrics, "fell": False}) == 0.0
    assert math.isnan(compute_feature("mean_ratio", {**metrics, "mean_ratio": float("nan")}))


def test_missing_inputs_are_config_errors() -> None:
    with pytest.raises(ConfigError, match="needs a recorded trajectory"):
        compute_feature("airborne_share", {"speed_mps": 0.1})
    with pytest.raises(ConfigError, match="no 'foot_contacts'"):
        compute_feature("airborne_share", {}, {"time_s": np.zeros(3)})
    with pytest.raises(ConfigError, match="no 'angular_velocity_cost' term"):
        compute_feature("angular_cost", {"reward_terms": {"forward_velocity": 30.0}})
    with pytest.raises(ConfigError, match="no 'speed_mps'"):
        compute_feature("speed_mps", {})


def test_unknown_feature_names_the_known_ones() -> None:
    with pytest.raises(UnknownNameError, match="unknown feature 'speed'; known: speed_mps, mean_ratio"):
        feature("speed")
    with pytest.raises(UnknownNameError):
        compute_feature("height", {})


def test_only_the_pronk_reward_features_need_a_pronk_gait() -> None:
    assert {n for n, f in FEATURES.items() if f.objective} == {"angular_cost", "drift_cost"}
    assert all(f.objective in (None, "pronk_reward") for f in FEATURES.values())


def test_every_feature_computes_on_a_real_trial(pronk) -> None:
    """The registry against a trial's real metrics keys and trajectory series (the fake robot)."""
    from bertctl.robot.fake_backend import FakeBackend
    from bertctl.robot.trial import TrialSettings, run_trial

    result = run_trial(
        pronk, pronk.hand_tuned, FakeBackend(), seed=3, settings=TrialSettings(duration_s=1.0), record=True
    )
    metrics = json.loads(json.dumps(result.as_dict()))  # as a recording stores it
    rings = {"fr_hip_ringing_frequency_hz", "fr_hip_ringing_damping_ratio"}  # the fake robot's legs do not ring
    for name in FEATURES:
        value = compute_feature(name, metrics, result.trajectory)
        assert math.isfinite(value) != (name in rings), name
    assert compute_feature("speed_mps", metrics) == result.speed_mps


def test_load_recording(tmp_path: Path) -> None:
    path = tmp_path / "run.npz"
    trajectory = _trajectory()
    np.savez(path, metrics_json=np.array(json.dumps({"speed_mps": 0.2})), **trajectory)
    metrics, arrays = load_recording(path)
    assert metrics == {"speed_mps": 0.2}
    assert set(arrays) == set(trajectory)
    assert compute_feature("airborne_share", metrics, arrays) == pytest.approx(0.25)
    with pytest.raises(ConfigError, match="no trajectory file"):
        load_recording(tmp_path / "missing.npz")
    np.savez(tmp_path / "bare.npz", **trajectory)
    with pytest.raises(ConfigError, match="holds no metrics_json"):
        load_recording(tmp_path / "bare.npz")
    (tmp_path / "text.npz").write_text("not a zip")
    with pytest.raises(ConfigError, match="not a trajectory recording"):
        load_recording(tmp_path / "text.npz")
