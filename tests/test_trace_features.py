"""Trace features (bertctl.core.trace_features) on signals with known answers, the robot's
digitized recordings (studies/calibration/robot/) and the script that makes them, bad input."""

from __future__ import annotations

import itertools
import math
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from bertctl.core.calibration_targets import parse_targets
from bertctl.core.features import FEATURES, compute_feature, load_recording
from bertctl.core.paths import project_root
from bertctl.core.recording_csv import parse_csv_recording
from bertctl.core.trace_features import TRACE_FEATURES, ringing
from bertctl.errors import ConfigError
from tests.conftest import run_cli

ROBOT = project_root() / "studies" / "calibration" / "robot"
VELOCITY, FOOTFALL = "trot-optimized-fr-velocity", "trot-optimized-footfall"
FIGURES = {VELOCITY: "Motor_vel_vs_joint_vel_trotting_optimized.png", FOOTFALL: "pattern_trot_optimized.png"}
RATE_HZ = 1000.0
HEADER = "[calibration]\nnoise = false\n[search]\nfriction = { low = 0.5, high = 1.0 }\n"


def _trajectory(time_s: np.ndarray, joint: np.ndarray, motor: np.ndarray, stance: np.ndarray) -> dict:
    """A simulated-looking trajectory: FR hip in column 0, the others zero, the stance as the
    CPG's phase (sin phi <= 0 in stance) for every leg."""
    n = len(time_s)
    joints, motors = np.zeros((n, 8)), np.zeros((n, 8))
    joints[:, 0], motors[:, 0] = joint, motor
    phi = np.repeat(np.where(stance, -np.pi / 2, np.pi / 2)[:, None], 4, axis=1)
    return {"time_s": time_s, "joint_velocity_radps": joints, "motor_velocity_radps": motors, "cpg_phi_rad": phi}


def _feature(name: str, trajectory: dict) -> float:
    return compute_feature(name, {}, trajectory)


def _gait(period_s: float = 0.5, cycles: int = 6, duty: float = 0.5):
    """A square-ish motor (+3 rad/s in stance, -3.95 in swing, stance first in each cycle) and a
    joint peaking at 5 + k rad/s in cycle k, 20 ms after the motor's peak."""
    time_s = np.arange(0, period_s * cycles, 1 / RATE_HZ)
    phase = (time_s % period_s) / period_s
    stance = phase < duty
    cycle = np.floor(time_s / period_s)
    motor = np.where(stance, 3.0 + 0.5 * np.sin(np.pi * phase / duty), -3.95)
    peak_s = 0.25 * period_s + 0.02  # the motor peaks mid-stance, at a quarter of the period
    joint = (5.0 + cycle) * np.exp(-((((time_s % period_s) - peak_s) / 0.02) ** 2))
    return time_s, joint, motor, stance


def test_cycle_peaks_lag_plateau_and_cap_share_of_a_known_gait() -> None:
    trajectory = _trajectory(*_gait())
    assert _feature("fr_hip_cycle_period_s", trajectory) == pytest.approx(0.5, abs=1 / RATE_HZ)
    # cycles start at 0.5, 1.0, ... (the first rising edge is at 0.5: the trace starts in stance);
    # steady cycles skip the first complete one (peak 6): cycles 2..4, peaks 7, 8, 9
    assert _feature("fr_hip_joint_peak_radps", trajectory) == pytest.approx(8.0, abs=1e-6)
    assert _feature("fr_hip_motor_peak_radps", trajectory) == pytest.approx(3.5, abs=1e-4)
    # the motor's peak ends where 3 + 0.5 sin(pi u) falls below 95% of 3.5, u = 1 - asin(0.65) / pi
    peak_end_s = 0.5 * 0.5 * (1 - math.asin((0.95 * 3.5 - 3.0) / 0.5) / math.pi)
    assert _feature("fr_hip_peak_lag_s", trajectory) == pytest.approx(0.145 - peak_end_s, abs=1 / RATE_HZ)
    # stance: 3 + 0.5 sin(pi u), u uniform on [0, 1): median 3 + 0.5 sin(pi/4) ... sin(3 pi/4)
    assert _feature("fr_hip_motor_stance_plateau_radps", trajectory) == pytest.approx(
        3.0 + 0.5 * math.sin(math.pi / 4), abs=2e-3
    )
    # |v| >= 3.9: the swing half (3.95), none of the stance (at most 3.5)
    assert _feature("fr_hip_motor_cap_share", trajectory) == pytest.approx(0.5, abs=2 / RATE_HZ)


@pytest.mark.parametrize("duty", [0.3, 0.5, 0.65])
def test_the_duty_factor_and_stance_period_of_a_known_pattern(duty: float) -> None:
    time_s, joint, motor, stance = _gait(period_s=0.4, cycles=8, duty=duty)
    trajectory = _trajectory(time_s, joint, motor, stance)
    for leg in ("fr", "fl", "hr", "hl"):
        assert _feature(f"{leg}_duty_factor", trajectory) == pytest.approx(duty, abs=2 / RATE_HZ)
    assert _feature("fr_stance_period_s", trajectory) == pytest.approx(0.4, abs=1 / RATE_HZ)
    # a recording's stance (foot_stance) wins over the CPG's phase
    other = {**trajectory, "foot_stance": np.repeat(((time_s % 0.4) < 0.1)[:, None], 4, axis=1).astype(float)}
    assert _feature("fl_duty_factor", other) == pytest.approx(0.25, abs=2 / RATE_HZ)


@pytest.mark.parametrize(("frequency_hz", "zeta"), [(22.0, 0.05), (12.0, 0.12), (30.0, 0.2)])
def test_the_ringing_of_a_decaying_oscillation(frequency_hz: float, zeta: float) -> None:
    """r = exp(-zeta w_n t) cos(w_d t) in each of three swing phases: its damped frequency and
    damping ratio come back."""
    w_d = 2 * np.pi * frequency_hz
    w_n = w_d / math.sqrt(1 - zeta**2)
    time_s = np.arange(0, 3.0, 1 / RATE_HZ)
    local = time_s % 1.0
    swing = local >= 0.6
    r = np.where(swing, 2.0 * np.exp(-zeta * w_n * (local - 0.6)) * np.cos(w_d * (local - 0.6)), 0.0)
    found_hz, found_zeta = ringing(time_s, r, swing)
    assert found_hz == pytest.approx(frequency_hz, rel=0.03)
    assert found_zeta == pytest.approx(zeta, rel=0.1)


def test_the_ringing_feature_reads_joint_minus_motor_in_swing() -> None:
    time_s = np.arange(0, 4.0, 1 / RATE_HZ)
    local = time_s % 0.8
    stance = local < 0.4
    motor = np.where(stance, 3.0, -4.0)
    w_d, zeta = 2 * np.pi * 20.0, 0.1
    decay = np.exp(-zeta * w_d / math.sqrt(1 - zeta**2) * (local - 0.4))
    joint = motor + np.where(stance, 0.0, 3.0 * decay * np.cos(w_d * (local - 0.4)))
    trajectory = _trajectory(time_s, joint, motor, stance)
    assert _feature("fr_hip_ringing_frequency_hz", trajectory) == pytest.approx(20.0, rel=0.03)
    assert _feature("fr_hip_ringing_damping_ratio", trajectory) == pytest.approx(0.1, rel=0.1)


def test_a_trace_with_too_few_cycles_has_no_value() -> None:
    time_s = np.arange(0, 0.4, 1 / RATE_HZ)
    trajectory = _trajectory(time_s, np.sin(time_s), np.full(len(time_s), 1.0), time_s < 0.2)
    for name in ("fr_hip_cycle_period_s", "fr_hip_joint_peak_radps", "fr_duty_factor", "fr_hip_motor_cap_share"):
        assert math.isnan(_feature(name, trajectory)), name


# -- the robot's recordings ------------------------------------------------------------------


def _sidecar(stem: str) -> dict:
    return tomllib.loads((ROBOT / f"{stem}.toml").read_text(encoding="utf-8"))


def test_the_robot_trace_matches_the_figures_read_by_eye_within_the_digitizing_error() -> None:
    """A check of the digitization: the issue's figures (read off the plot by eye, NOTES.md) and
    the dashed lines the figure draws at the trace maxima."""
    side = _sidecar(VELOCITY)
    error, error_s = side["error"]["velocity_radps"], side["error"]["time_s"]
    metrics, trajectory = load_recording(ROBOT / f"{VELOCITY}.csv")
    joint = trajectory["joint_velocity_radps"][:, 0]
    motor = trajectory["motor_velocity_radps"][:, 0]
    assert abs(joint.max() - side["check"]["dashed_joint_max_radps"]) <= error
    assert abs(motor.max() - side["check"]["dashed_motor_max_radps"]) <= error
    assert _feature("fr_hip_cycle_period_s", trajectory) == pytest.approx(0.60, abs=0.005 + error_s)
    assert 6.6 - error <= _feature("fr_hip_joint_peak_radps", trajectory) <= 7.8 + error
    assert 2.9 - error <= _feature("fr_hip_motor_stance_plateau_radps", trajectory) <= 3.0 + error
    assert np.mean(np.abs(motor) >= 3.9) == pytest.approx(0.20, abs=0.03)  # "about 20%" of the figure
    assert _feature("fr_hip_ringing_frequency_hz", trajectory) == pytest.approx(22.0, rel=0.1)
    assert 0 < _feature("fr_hip_ringing_damping_ratio", trajectory) < 0.2  # lightly damped
    assert metrics == {}


def test_the_robot_footfall_has_equal_stance_and_swing() -> None:
    """The issue's 0.28-0.29 s, read by eye to the nearest 10 ms (so +- 5 ms)."""
    side = _sidecar(FOOTFALL)
    error_s = side["error"]["time_s"]
    for leg in ("fr", "fl", "hr", "hl"):
        spans = side["stance"][f"{leg}_s"]
        whole = [b - a for a, b in spans if a > 0 and b < 2.0]  # bars not cut by the figure's edges
        # swings after a whole stance bar (the first, after the bar the figure cuts at 0 s, is 0.267 s)
        swings = [c - b for (a, b), (c, _) in itertools.pairwise(spans) if a > 0]
        assert whole and all(0.28 - 0.005 - error_s <= d <= 0.29 + 0.005 + error_s for d in whole + swings), leg
    _, trajectory = load_recording(ROBOT / f"{FOOTFALL}.csv")
    for leg in ("fr", "fl", "hr", "hl"):
        assert _feature(f"{leg}_duty_factor", trajectory) == pytest.approx(0.50, abs=0.01)


def _paper() -> Path | None:
    root = project_root()
    for folder in (root, root.parent, root.parent.parent):
        if (folder / "shared" / "paper" / FIGURES[VELOCITY]).is_file():
            return folder / "shared" / "paper"
    return None


@pytest.mark.parametrize(("stem", "kind"), [(VELOCITY, "velocity"), (FOOTFALL, "footfall")])
def test_the_script_reproduces_the_committed_recordings(tmp_path: Path, stem: str, kind: str) -> None:
    paper = _paper()
    if paper is None:
        pytest.skip("the paper's figures (shared/paper/) are not beside this checkout")
    script = project_root() / "scripts" / "digitize_figure.py"
    subprocess.run([sys.executable, str(script), kind, str(paper / FIGURES[stem]), str(tmp_path)], check=True)
    for suffix in (".csv", ".toml"):
        assert (tmp_path / f"{stem}{suffix}").read_bytes() == (ROBOT / f"{stem}{suffix}").read_bytes(), suffix


def test_every_trace_feature_is_registered_and_reads_a_trajectory() -> None:
    for name, _, _ in TRACE_FEATURES:
        assert FEATURES[name].needs_trajectory, name


# -- bad input ----------------------------------------------------------------------------

GOOD_CSV = "# a log\ntime_s,fr_hip_joint_velocity_radps,fr_stance\n0.0,1.0,0\n0.1,2.0,1\n0.2,1.5,1\n"
BAD_CSV = [
    (GOOD_CSV.replace("0.2,1.5", "0.1,1.5"), "time_s does not increase at row 3"),
    (GOOD_CSV.replace("0.1,2.0,1", "0.1,2.0"), "line 4: 2 fields, the header names 3"),
    (GOOD_CSV.replace("2.0", "fast"), "line 4: not a row of numbers"),
    (GOOD_CSV.replace("2.0", "nan"), "not a finite number"),
    (GOOD_CSV.replace("fr_stance", "fr_contact"), "unknown column 'fr_contact'"),
    (GOOD_CSV.replace("time_s,", "t,"), "no time_s column"),
    (GOOD_CSV.replace(",1\n0.2", ",0.5\n0.2"), "fr_stance must be 0 or 1"),
    ("# only a comment\n", "no header row"),
    ("time_s\n0.0\n", "fewer than two samples"),
]


@pytest.mark.parametrize(("text", "message"), BAD_CSV, ids=[m for _, m in BAD_CSV])
def test_a_broken_csv_recording_is_refused(text: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_csv_recording(text)


def test_a_csv_recording_fills_its_joints_column_and_leaves_the_rest_empty() -> None:
    trajectory = parse_csv_recording(GOOD_CSV)
    assert trajectory["joint_velocity_radps"].shape == (3, 8)
    assert trajectory["joint_velocity_radps"][:, 0].tolist() == [1.0, 2.0, 1.5]
    assert np.isnan(trajectory["joint_velocity_radps"][:, 1:]).all()
    assert "motor_velocity_radps" not in trajectory


@pytest.mark.parametrize(
    ("recording", "name", "message"),
    [
        (FOOTFALL, "fr_hip_joint_peak_radps", "no FR hip joint velocity"),
        (VELOCITY, "hl_duty_factor", "no hl stance"),
        (VELOCITY, "joint_velocity_peak_radps", "not a finite number"),  # mean over 8 joints, 7 absent
    ],
)
def test_a_feature_of_a_recording_without_its_signal_exits_2(
    tmp_path: Path, capfd: pytest.CaptureFixture[str], recording: str, name: str, message: str
) -> None:
    path = tmp_path / "robot.toml"
    csv = ROBOT / f"{recording}.csv"
    path.write_text(
        HEADER + f'[[target]]\ntrajectory = "{csv}"\ngait = "trot"\nparams = "paper-optimized"\nfeature = "{name}"\n'
    )
    db = tmp_path / "studies.db"
    code, out, err = run_cli(capfd, "calibrate", str(path), "--storage", str(db), "--trials", "1")
    assert (code, out, len(err.strip().splitlines())) == (2, "", 1), err
    assert message in err
    assert not db.exists()


def test_a_digitized_file_with_time_going_back_exits_2(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "robot.csv").write_text(GOOD_CSV.replace("0.2,1.5", "0.05,1.5"))
    path = tmp_path / "robot.toml"
    path.write_text(
        HEADER + '[[target]]\ntrajectory = "robot.csv"\ngait = "trot"\nfeature = "fr_hip_joint_peak_radps"\n'
    )
    db = tmp_path / "studies.db"
    code, _, err = run_cli(capfd, "calibrate", str(path), "--storage", str(db), "--trials", "1")
    assert (code, len(err.strip().splitlines())) == (2, 1), err
    assert "time_s does not increase at row 3" in err
    assert not db.exists()


def test_the_robot_recordings_are_targets_with_a_gait(tmp_path: Path) -> None:
    csv = ROBOT / f"{VELOCITY}.csv"
    text = HEADER + (
        f'[[target]]\ntrajectory = "{csv}"\ngait = "trot"\n'
        'params = "paper-optimized"\nfeature = "fr_hip_joint_peak_radps"\n'
        '[[target]]\ngait = "trot"\nfeature = "fr_hip_motor_cap_share"\nvalue = 0.2\n'
    )
    targets = parse_targets(tomllib.loads(text), tmp_path / "robot.toml").targets
    assert targets[0].value == pytest.approx(7.1, abs=0.1) and targets[0].run.gait == "trot"
    assert targets[0].run.params == parse_targets(tomllib.loads(text), tmp_path / "r.toml").targets[0].run.params
    assert targets[1].feature == "fr_hip_motor_cap_share"
    missing = text.replace('gait = "trot"\nparams', "params", 1)
    with pytest.raises(ConfigError, match=r"a \.csv recording holds no gait"):
        parse_targets(tomllib.loads(missing), tmp_path / "robot.toml")
