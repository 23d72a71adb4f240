"""CLI tests: the commands users type, their output, and their answer to bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import typer

from bertctl.cli.app import app
from bertctl.core.paths import project_root
from tests.conftest import run_cli

REQUIRED_JSON_KEYS = {
    "gait",
    "seed",
    "params",
    "duration_s",
    "termination",
    "fell",
    "speed_mps",
    "mean_ratio",
    "ratio_per_joint",
    "max_motor_velocity_radps",
    "max_height_gain_m",
    "reward",
    "reward_terms",
    "wall_s",
}


def test_every_command_has_help_with_an_example() -> None:
    command = typer.main.get_command(app)
    for name, sub in command.commands.items():  # type: ignore[attr-defined]
        assert sub.help, name
        assert "Example: bertctl " + name in sub.help, name


def test_help_reads_as_sentences_and_shows_no_bool_type(capfd: pytest.CaptureFixture[str]) -> None:
    command = typer.main.get_command(app)
    for name, sub in command.commands.items():  # type: ignore[attr-defined]
        paragraphs = sub.help.split("\n\n")
        assert all("\n" not in p for p in paragraphs), name  # no line break inside a sentence
    for args in ([], *([name] for name in command.commands)):  # type: ignore[attr-defined]
        code, out, _ = run_cli(capfd, *args, "--help")
        assert code == 0 and "Usage: bertctl" in out, args
        assert "<bool>" not in out, args


def test_version(capfd: pytest.CaptureFixture[str]) -> None:
    from bertctl import __version__

    code, out, _ = run_cli(capfd, "--version")
    assert code == 0
    assert out == f"bertctl {__version__}\n"


def test_train_residual_seed_help_names_what_it_seeds(capfd: pytest.CaptureFixture[str]) -> None:
    command = typer.main.get_command(app)
    seed = next(p for p in command.commands["train-residual"].params if p.name == "seed")  # type: ignore[attr-defined]
    assert "sampler" not in seed.help and "learner" in seed.help


def test_both_training_commands_keep_the_replay_buffer_on_request(
    capfd: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import bertctl.rl  # the command imports train from here as it runs

    requests = []

    def stopped(request: object, *_: object) -> None:
        requests.append(request)
        raise typer.Exit(0)

    monkeypatch.setattr(bertctl.rl, "train", stopped)
    for args in (["train-residual"], ["train-scratch", "trot"]):
        assert run_cli(capfd, *args, "--keep-replay-buffer")[0] == 0
        assert run_cli(capfd, *args)[0] == 0
    assert [r.keep_replay_buffer for r in requests] == [True, False, True, False]  # type: ignore[attr-defined]


def test_report_no_clips_reaches_the_request(
    capfd: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import bertctl.report  # the command imports build_report from here as it runs

    requests = []

    def stopped(request: object) -> None:
        requests.append(request)
        raise typer.Exit(0)

    monkeypatch.setattr(bertctl.report, "build_report", stopped)
    assert run_cli(capfd, "report", "--no-clips")[0] == 0 and run_cli(capfd, "report")[0] == 0
    assert [(r.figures, r.clips) for r in requests] == [(True, False), (True, True)]  # type: ignore[attr-defined]


def test_the_backend_help_names_the_fake_robot() -> None:
    command = typer.main.get_command(app)
    for name in ("optimize", "evaluate"):
        backend = next(p for p in command.commands[name].params if p.name == "backend")  # type: ignore[attr-defined]
        assert "fake (a numpy stand-in for testing the tooling)" in backend.help, name


@pytest.mark.sim
def test_simulate_json_is_one_object_with_the_metrics(capfd: pytest.CaptureFixture[str]) -> None:
    code, out, err = run_cli(capfd, "simulate", "pronk", "--seconds", "1", "--seed", "3", "--json")
    assert code == 0, err
    data = json.loads(out)  # nothing but the JSON object on stdout
    assert data.keys() >= REQUIRED_JSON_KEYS
    assert data["gait"] == "pronk"
    assert data["seed"] == 3
    assert data["duration_s"] == pytest.approx(1.0)
    assert set(data["ratio_per_joint"]) == {f"{leg}_{j}" for leg in ("FR", "FL", "HR", "HL") for j in ("hip", "knee")}


@pytest.mark.sim
def test_simulate_param_override_reaches_the_trial(capfd: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run_cli(
        capfd, "simulate", "trot", "--seconds", "0.5", "--param", "step_length_m=0.04", "--deterministic", "--json"
    )
    assert code == 0
    data = json.loads(out)
    assert data["params"]["step_length_m"] == 0.04
    assert data["deterministic"] is True


@pytest.mark.sim
def test_simulate_saves_a_trajectory(capfd: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    target = tmp_path / "trot.npz"
    code, _, err = run_cli(capfd, "simulate", "trot", "--seconds", "0.5", "--save-trajectory", str(target))
    assert code == 0, err
    with np.load(target) as data:
        assert data["joint_velocity_radps"].shape[1] == 8


@pytest.mark.sim
def test_simulate_renders_a_table(capfd: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run_cli(capfd, "simulate", "trot", "--seconds", "0.5")
    assert code == 0
    assert "speed (m/s)" in out and "mean ratio R" in out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["simulate", "gallop"], "unknown gait 'gallop'"),
        (["simulate", "trot", "--param", "speed=1"], "unknown CPG parameter 'speed'"),
        (["simulate", "trot", "--param", "step_length_m=0.5"], "outside its physical range"),
        (["simulate", "trot", "--param", "step_length_m"], "NAME=VALUE"),
        (["simulate", "trot", "--param", "step_length_m=fast"], "not a number"),
        (["simulate", "trot", "--seconds", "-1"], "trial duration"),
        pytest.param(
            ["simulate", "trot", "--urdf", "/nonexistent/bert.urdf"], "robot model not found", marks=pytest.mark.sim
        ),  # the PyBullet backend finds the model missing
        (["simulate", "trot", "--stiffness", "soft"], "--stiffness"),
        (["simulate", "trot", "--stiffness", "-2"], "stiffness_nm_per_rad"),
        (["simulate", "trot", "--no-such-option"], "No such option"),
        (["simulate"], "Missing argument"),
    ],
)
def test_bad_input_is_one_line_and_exit_code_2(
    capfd: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    code, out, err = run_cli(capfd, *args)
    assert code == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert message in lines[0]
    assert "Traceback" not in err


def test_numbers_too_large_and_broken_files_are_one_line_and_exit_code_2(
    capfd: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """Inputs a review found raising tracebacks: a TOML integer too large for a float, a
    truncated recording, a port that is not a number."""
    huge = "1" + "0" * 400
    model = (project_root() / "models" / "calibrated.toml").read_text()
    (tmp_path / "big-model.toml").write_text(
        model.replace("max_motor_torque_nm = 4.0", f"max_motor_torque_nm = {huge}")
    )
    params = (project_root() / "research" / "results" / "trot-cpg-optimized.toml").read_text()
    step = next(line for line in params.splitlines() if line.startswith("step_length_m"))
    (tmp_path / "big-params.toml").write_text(params.replace(step, f"step_length_m = {huge}"))
    targets = (project_root() / "studies" / "calibration" / "paper.toml").read_text()
    (tmp_path / "big-targets.toml").write_text(targets.replace("value = 0.15", f"value = {huge}", 1))
    np.savez_compressed(tmp_path / "run.npz", time_s=np.arange(1000.0), metrics_json=np.array("{}"))
    (tmp_path / "cut.npz").write_bytes((tmp_path / "run.npz").read_bytes()[:300])
    (tmp_path / "cut-targets.toml").write_text(
        '[calibration]\nmodel = "nominal"\n[search]\nfriction = { low = 0.5, high = 1.0 }\n'
        '[[target]]\ntrajectory = "cut.npz"\nfeature = "speed_mps"\n'
    )
    cases = [
        (["studies", "--storage", "postgresql://u@localhost:abc/db"], "not a storage URL"),
        (["simulate", "trot", "--model", str(tmp_path / "big-model.toml")], "an integer longer than 30 digits"),
        (["simulate", "trot", "--params", str(tmp_path / "big-params.toml")], "an integer longer than 30 digits"),
        (["calibrate", str(tmp_path / "big-targets.toml"), "--storage", str(tmp_path / "c.db")], "30 digits"),
        (["calibrate", str(tmp_path / "cut-targets.toml"), "--storage", str(tmp_path / "c.db")], "not a trajectory"),
        (["optimize", "trot", "--backend", "hardware", "--robot", "h:\u00b2", "--storage", str(tmp_path / "o.db")],
         "--robot expects HOST:PORT"),
    ]  # fmt: skip
    for args, message in cases:
        code, out, err = run_cli(capfd, *args)
        lines = err.strip().splitlines()
        assert (code, out, len(lines)) == (2, "", 1), (args, err)
        assert message in lines[0] and "Traceback" not in err, (args, err)
    assert not (tmp_path / "c.db").exists() and not (tmp_path / "o.db").exists()


@pytest.mark.sim  # the missing model is found missing by the PyBullet backend
def test_bad_input_from_a_real_process_has_no_traceback(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "bertctl", "simulate", "trot", "--urdf", str(tmp_path / "missing.urdf")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [f"error: robot model not found: {tmp_path / 'missing.urdf'}"]


def test_gaits_lists_the_study_files(capfd: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run_cli(capfd, "gaits", "--json")
    assert code == 0
    gaits = {g["gait"]: g for g in json.loads(out)}
    assert {"trot", "pronk"} <= set(gaits)
    assert gaits["trot"]["param_sets"][:1] == ["hand-tuned"] and "paper-optimized" in gaits["trot"]["param_sets"]
    code, out, _ = run_cli(capfd, "gaits")
    assert code == 0 and "parameter sets" in out and "paper-optimized" in out


def test_bare_command_prints_help(capfd: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run_cli(capfd)
    assert code == 0
    assert "simulate" in out
