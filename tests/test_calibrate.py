"""``bertctl calibrate``: target files checked before anything is stored, a calibration study that
stores every trial, resumes and writes a loadable model, and the identification of known
parameters from a recording.

The fake robot ignores the robot model, so the calibrations here run on PyBullet, with 1 s trials.
"""

from __future__ import annotations

import json
import os
import socket
from pathlib import Path

import numpy as np
import pytest

from bertctl.calibrate import CalibrateRequest, calibrate, sample_parameters
from bertctl.calibrate.fit_trial import FEATURE_PREFIX, MODEL_ATTR, base_values, calibration_error, run_seeds
from bertctl.calibrate.summary import CALIBRATION_ATTR
from bertctl.cli.calibrate_commands import calibrate as calibrate_command
from bertctl.core.calibration_targets import load_targets, parse_targets
from bertctl.core.model import MODEL_PARAMETERS, load_model, write_model
from bertctl.errors import ConfigError, StudyError
from tests.conftest import run_cli

TINY = """
[calibration]
description = "a tiny calibration"
model = "nominal"
noise = false
duration_s = 1.0

[search]
spring_damping_nms_per_rad = { low = 0.0, high = 0.03 }
servo_kp_nm_per_rad = { low = 60.0, high = 250.0, log = true }
friction = { low = 0.5, high = 1.0 }
command_hz = { fixed = 60.0 }

[[target]]
gait = "trot"
feature = "speed_mps"
value = 0.1
scale = 0.01

[[target]]
gait = "trot"
params = "hand-tuned"
feature = "joint_velocity_rms_radps"
value = 3.0
"""


@pytest.fixture(scope="module", autouse=True)
def _command() -> None:
    """``bertctl calibrate`` as the CLI will list it (until cli/app.py's COMMANDS names it)."""
    import importlib

    cli_app = importlib.import_module("bertctl.cli.app")  # the module: bertctl.cli.app is also the Typer app

    if "calibrate" not in cli_app.COMMANDS:
        help_text = cli_app._sentences(calibrate_command)
        cli_app.app.command("calibrate", cls=cli_app._Command, help=help_text)(calibrate_command)


def _write(folder: Path, text: str, name: str = "tiny.toml") -> Path:
    path = folder / name
    path.write_text(text)
    return path


def _study(db: Path, name: str = "calibration-tiny"):
    import optuna

    return optuna.load_study(study_name=name, storage=f"sqlite:///{db}")


# -- target files ------------------------------------------------------------------------

BAD_FILES = [
    (TINY.replace('"speed_mps"', '"speed"'), "unknown feature 'speed'"),
    (TINY.replace("servo_kp_nm_per_rad =", "servo_gain ="), "unknown model parameter 'servo_gain'"),
    (TINY.replace('gait = "trot"\nfeature = "speed_mps"', 'gait = "gallop"\nfeature = "speed_mps"'), "unknown gait"),
    (TINY.replace('params = "hand-tuned"', 'params = "fastest"'), "has no parameter set 'fastest'"),
    (TINY + '[[target]]\ntrajectory = "missing.npz"\nfeature = "speed_mps"\n', "no trajectory file"),
    (TINY.replace("value = 0.1", "value = nan"), "value must be a finite number"),
    (TINY.replace("scale = 0.01", "scale = 0.01\nweight = inf"), "weight must be a finite number"),
    (TINY.replace("scale = 0.01", "scale = 0.01\nweight = -1.0"), "weight must be above 0"),
    (TINY.replace("high = 0.03 }", "high = 0.03, log = true }"), "log scale: low must be above 0"),
    (TINY.replace("high = 0.03", "high = 5.0"), "leaves its validity range [0, 1]"),
    (TINY.replace("scale = 0.01", "scale = 0.01\nunits = 'm/s'"), "unknown key 'units'"),
    (TINY.replace('"speed_mps"', '"angular_cost"'), "needs a pronk_reward gait"),
    (TINY.replace("scale = 0.01", "scale = 0.01\nover_seeds = 'max'"), "over_seeds 'max': use one of mean, median"),
    (TINY.replace("noise = false", "noise = false\nseeds = 3"), "set seeds = 1"),
    (TINY.replace('model = "nominal"', 'model = "nobody"'), "unknown model 'nobody'"),
    (TINY.replace("command_hz = { fixed = 60.0 }", "friction_fr = { fixed = 0.8 }"), "both set friction_fr"),
    ("[calibration]\n[search]\nlatency_s = { low = 0.0, high = 0.01 }\n", "no [[target]]"),
    ("[[target", "not a readable TOML file"),
]


@pytest.mark.parametrize(("text", "message"), BAD_FILES, ids=[m for _, m in BAD_FILES])
def test_a_bad_target_file_exits_2_with_one_line_and_stores_nothing(
    tmp_path: Path, capfd: pytest.CaptureFixture[str], text: str, message: str
) -> None:
    path = _write(tmp_path, text)
    db = tmp_path / "studies.db"
    code, out, err = run_cli(capfd, "calibrate", str(path), "--storage", str(db), "--trials", "1")
    assert code == 2
    assert len(err.strip().splitlines()) == 1, err
    assert message in err
    assert str(path) in err  # the line names the file
    assert not db.exists()
    assert out == ""


def test_bad_requests_are_refused_before_anything_runs(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    path = _write(tmp_path, TINY)
    db = tmp_path / "studies.db"
    outside = tmp_path / "outside.toml"
    write_model(load_model("nominal").with_parameters({"servo_kp_nm_per_rad": 300.0}), outside)
    for args, message in (
        (["--trials", "0"], "--trials must be at least 1"),
        (["--out", str(tmp_path / "model.json")], "ends in .toml"),
        (["--out", str(tmp_path / "no" / "model.toml")], "does not exist"),
        (["--resume"], "no study database"),
        (["--study", ""], "--study is empty"),
        (["--sampler", "cmaes"], "unknown sampler 'cmaes'; known: tpe, random"),
        (["--start-from", str(outside)], "lies outside the search ranges: servo_kp_nm_per_rad 300 (range 60-250)"),
        (["--start-from", str(tmp_path / "none.toml")], "none.toml"),
    ):
        code, _, err = run_cli(capfd, "calibrate", str(path), "--storage", str(db), *args)
        assert (code, len(err.strip().splitlines())) == (2, 1), err
        assert message in err
        assert not db.exists()
    code, _, err = run_cli(capfd, "calibrate", str(tmp_path / "none.toml"), "--storage", str(db))
    assert code == 2 and "no calibration target file" in err


def test_the_first_paper_targets_are_the_hand_tuned_gaits() -> None:
    from bertctl.core.paths import project_root

    targets = load_targets(project_root() / "studies" / "calibration" / "paper-tables.toml")
    assert {(t.run.gait, t.source) for t in targets.targets} == {("trot", "hand-tuned"), ("pronk", "hand-tuned")}
    assert {t.label: t.value for t in targets.targets} == {
        "trot/hand-tuned speed_mps": 0.15,  # paper, Table I
        "trot/hand-tuned mean_ratio": 1.4,
        "pronk/hand-tuned max_height_gain_m": 0.073,  # paper, Table II
        "pronk/hand-tuned mean_ratio": 2.9,
    }
    assert targets.model_values({})["cpg_clock_scale"] == 0.9  # the authors' loop
    assert len(targets.runs()) == 2  # each gait's trials serve both of its targets
    assert targets.model_values({})["command_hz"] == 60.0  # the authors' loop


def test_a_target_file_parses_to_shared_runs(tmp_path: Path) -> None:
    targets = load_targets(_write(tmp_path, TINY))
    assert targets.name == "tiny"
    assert [t.label for t in targets.targets] == [
        "trot/hand-tuned speed_mps",
        "trot/hand-tuned joint_velocity_rms_radps",
    ]
    assert len(targets.runs()) == 1  # one simulated trial serves both features
    assert targets.targets[1].scale == pytest.approx(0.3)  # 10% of the value by default
    values = targets.model_values({"spring_damping_nms_per_rad": 0.01, "servo_kp_nm_per_rad": 90.0, "friction": 0.7})
    assert values["command_hz"] == 60.0  # fixed
    assert [values[f"friction_{leg}"] for leg in ("fr", "fl", "hr", "hl")] == [0.7] * 4
    assert set(values) <= set(MODEL_PARAMETERS)


def test_a_model_file_is_found_beside_the_target_file_from_any_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "models").mkdir()
    model = load_model("nominal").with_parameters({"servo_kp_nm_per_rad": 123.0}, name="mine")
    write_model(model, tmp_path / "models" / "mine.toml")
    monkeypatch.chdir(tmp_path / "models")  # not the target file's folder
    targets = load_targets(_write(tmp_path, TINY.replace('model = "nominal"', 'model = "models/mine.toml"')))
    assert load_model(targets.model).servo_kp_nm_per_rad == 123.0
    with pytest.raises(ConfigError, match="model file not found"):
        load_targets(_write(tmp_path, TINY.replace('model = "nominal"', 'model = "mine.toml"'), "other.toml"))


def test_sampling_error_and_seeds_are_plain_functions(tmp_path: Path) -> None:
    import optuna

    targets = load_targets(_write(tmp_path, TINY))
    fixed = optuna.trial.FixedTrial({"spring_damping_nms_per_rad": 0.02, "servo_kp_nm_per_rad": 80.0, "friction": 0.6})
    assert sample_parameters(fixed, targets) == {
        "spring_damping_nms_per_rad": 0.02,
        "servo_kp_nm_per_rad": 80.0,
        "friction": 0.6,
    }
    labels = [t.label for t in targets.targets]
    # (0.12 - 0.1) / 0.01 = 2 and (3.6 - 3.0) / 0.3 = 2: 4 + 4
    assert calibration_error(targets, dict(zip(labels, [0.12, 3.6], strict=True))) == pytest.approx(8.0)
    base = load_model("nominal")
    assert base_values(targets, base) == {
        "spring_damping_nms_per_rad": 0.0,
        "servo_kp_nm_per_rad": 150.0,
        "friction": 0.9,
    }
    assert base_values(targets, base.with_parameters({"friction_fr": 0.8})) is None  # four frictions, not one
    (run,) = targets.runs()
    assert run_seeds(run, targets, 0) == run_seeds(run, targets, 0) != run_seeds(run, targets, 1)


# -- a calibration on PyBullet -----------------------------------------------------------


def test_a_tiny_calibration_stores_its_trials_writes_a_model_and_resumes(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    from bertctl.study.metadata import study_config

    path = _write(tmp_path, TINY)
    db, model_path = tmp_path / "studies.db", tmp_path / "fit.toml"
    code, out, err = run_cli(
        capfd, "calibrate", str(path), "--storage", str(db), "--trials", "3", "--out", str(model_path)
    )
    assert code == 0, err
    assert "Targets" in out and "trot/hand-tuned speed_mps" in out
    study = _study(db)
    trials = study.get_trials()
    assert [t.state.name for t in trials] == ["COMPLETE"] * 3
    assert trials[0].params == {"spring_damping_nms_per_rad": 0.0, "servo_kp_nm_per_rad": 150.0, "friction": 0.9}
    for trial in trials:
        assert {
            f"{FEATURE_PREFIX}{t}" for t in ("trot/hand-tuned speed_mps", "trot/hand-tuned joint_velocity_rms_radps")
        } <= set(trial.user_attrs)
        assert trial.user_attrs[MODEL_ATTR]["command_hz"] == 60.0
    config = study_config(study)
    assert config["targets_file"] == path.read_text()
    assert config["base_model"]["name"] == "nominal"
    assert config["base_result"]["values"].keys() == {t.label for t in load_targets(path).targets}

    best = min(trials, key=lambda t: t.value)
    model = load_model(model_path)
    fitted = best.user_attrs[MODEL_ATTR]
    assert {name: getattr(model, name) for name in fitted} == fitted
    nominal = load_model("nominal")
    assert model.stiffness_nm_per_rad == nominal.stiffness_nm_per_rad
    assert model.knee_forward == nominal.knee_forward
    text = model_path.read_text()
    assert f"calibrated: study calibration-tiny trial {best.number}, range [60, 250]" in text
    assert "fixed by tiny.toml" in text

    code, _, err = run_cli(capfd, "calibrate", str(path), "--storage", str(db), "--trials", "3")
    assert code == 2 and "exists: continue it with --resume" in err
    code, _, err = run_cli(capfd, "calibrate", str(path), "--storage", str(db), "--trials", "5", "--resume")
    assert code == 0, err
    assert len(_study(db).get_trials()) == 5

    changed = _write(tmp_path, TINY.replace("value = 0.1", "value = 0.2"), "changed.toml")
    code, _, err = run_cli(
        capfd, "calibrate", str(changed), "--storage", str(db), "--resume", "--study", "calibration-tiny"
    )
    assert code == 2 and "is not the target file study 'calibration-tiny' was started with" in err
    code, _, err = run_cli(capfd, "calibrate", str(path), "--storage", str(db), "--resume", "--seed", "4")
    assert code == 2 and "runs with --seed 0" in err

    exported = tmp_path / "exported.toml"
    args = ["calibrate", str(path), "--storage", str(db), "--export-only", "--out", str(exported), "--json"]
    code, out, err = run_cli(capfd, *args)
    assert code == 0, err
    assert json.loads(out)["model_path"] == str(exported)
    best = min(_study(db).get_trials(), key=lambda t: t.value)
    assert load_model(exported).parameters() == nominal.with_parameters(best.user_attrs[MODEL_ATTR]).parameters()
    assert len(_study(db).get_trials()) == 5  # nothing ran


def test_a_random_survey_draws_other_models_than_tpe_and_records_its_sampler(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    """``--sampler random`` surveys the model family: past TPE's start-up trials the two samplers,
    on the same seed, propose different models, and each invocation records the sampler its
    trials came from, also where a study mixes them."""
    from bertctl.study.metadata import study_invocations

    path = _write(tmp_path, TINY)
    studies = {}
    for sampler in ("tpe", "random"):
        db = tmp_path / f"{sampler}.db"
        args = ["calibrate", str(path), "--storage", str(db), "--trials", "14", "--seed", "3", "--sampler", sampler]
        code, _, err = run_cli(capfd, *args)
        assert code == 0, err
        studies[sampler] = _study(db)
        assert study_invocations(studies[sampler])[-1]["sampler"] == sampler
    tpe, random = (studies[s].get_trials() for s in ("tpe", "random"))
    assert [t.state.name for t in random] == ["COMPLETE"] * 14
    # TPE's first 10 trials (the base model's included) are random draws too; past them it models
    assert all(a.params != b.params for a, b in zip(tpe[10:], random[10:], strict=True))

    # a survey then a fit in one study: each invocation keeps the sampler its trials came from
    db = tmp_path / "random.db"
    args = ["calibrate", str(path), "--storage", str(db), "--trials", "16", "--resume", "--sampler", "tpe"]
    code, _, err = run_cli(capfd, *args)
    assert code == 0, err
    assert [i["sampler"] for i in study_invocations(_study(db))] == ["random", "tpe"]
    assert len(_study(db).get_trials()) == 16


def test_a_study_a_crash_left_before_its_configuration_is_made_anew(tmp_path: Path) -> None:
    import optuna

    db = tmp_path / "s.db"
    half = optuna.create_study(study_name="calibration-tiny", storage=f"sqlite:///{db}", direction="minimize")
    half.set_user_attr(CALIBRATION_ATTR, "tiny")  # what a crash right after create_study leaves
    summary = calibrate(CalibrateRequest(targets=str(_write(tmp_path, TINY)), trials=2, storage=str(db)))
    assert summary.finished == 2
    # a study with trials is never taken over
    with pytest.raises(StudyError, match="exists: continue it with --resume"):
        calibrate(CalibrateRequest(targets=str(_write(tmp_path, TINY)), trials=2, storage=str(db)))


def test_the_dashboard_shows_a_calibration_study(tmp_path: Path) -> None:
    dashboard = pytest.importorskip("optuna_dashboard")
    from tests.test_dashboard import _get

    db = tmp_path / "studies.db"
    calibrate(CalibrateRequest(targets=str(_write(tmp_path, TINY)), trials=2, storage=str(db)))
    app = dashboard.wsgi(f"sqlite:///{db}")
    status, studies = _get(app, "/api/studies")
    (summary,) = studies["study_summaries"]
    assert (status[:3], summary["study_name"]) == ("200", "calibration-tiny")
    _, study = _get(app, f"/api/studies/{summary['study_id']}")
    assert study["objective_names"] == ["calibration_error"]
    attrs = {a["key"] for a in study["trials"][1]["user_attrs"]}
    assert {f"{FEATURE_PREFIX}trot/hand-tuned speed_mps", MODEL_ATTR} <= attrs


def test_a_model_the_simulation_refuses_is_a_pruned_trial(tmp_path: Path) -> None:
    # above ~0.08 Nm s/rad the spring damper is unstable at the 1 kHz physics step
    text = TINY.replace("low = 0.0, high = 0.03", "low = 0.3, high = 1.0")
    summary = calibrate(CalibrateRequest(targets=str(_write(tmp_path, text)), trials=2, storage=str(tmp_path / "s.db")))
    assert (summary.finished, summary.complete, summary.pruned, summary.failed) == (2, 0, 2, 0)
    assert [f["trial"] for f in summary.failures] == [0, 1]
    assert all("physics step" in f["reason"] for f in summary.failures)
    assert summary.best_trial is None and summary.base_value is not None  # the base model itself runs
    with pytest.raises(StudyError, match="no finished trial"):
        calibrate(
            CalibrateRequest(
                targets=str(tmp_path / "tiny.toml"),
                trials=2,
                storage=str(tmp_path / "s.db"),
                resume=True,
                out=str(tmp_path / "m.toml"),
            )
        )


def test_parallel_workers_share_the_study(tmp_path: Path) -> None:
    db = tmp_path / "studies.db"
    summary = calibrate(CalibrateRequest(targets=str(_write(tmp_path, TINY)), trials=4, n_jobs=2, storage=str(db)))
    # both workers may start the last trial at once (up to n_jobs - 1 past --trials, as optimize):
    # seen under load, 5 of 4; never fewer than asked
    assert 4 <= summary.finished <= 4 + (2 - 1) and summary.failed == 0
    trials = _study(db).get_trials()
    assert sum(t.state.name == "COMPLETE" for t in trials) >= 4
    assert trials[0].user_attrs["baseline"]  # the base model, scored before the workers start
    parent = f"{socket.gethostname()}:{os.getpid()}"
    workers = {t.user_attrs["worker"] for t in trials[1:]}
    assert workers and parent not in workers  # the spawned workers ran the rest


# -- identifiability ---------------------------------------------------------------------


@pytest.mark.slow
def test_a_calibration_recovers_known_parameters_from_a_recording(tmp_path: Path) -> None:
    """A "robot" simulated from a model with known spring damping and servo gain, recorded, and
    the nominal model calibrated against the recording finds both within 15%.

    Both are identified by the hand-tuned trot's velocity RMS over 1 s: the motors' RMS follows
    the servo gain (the motors spend part of each swing below the 4 rad/s cap, reached sooner with
    a stiffer servo; peak motor velocity would not do, it is the cap in every model) and the
    joints' RMS drops with the spring damping (and, less, with the servo gain). No noise: the
    recording and every trial are deterministic, so 60 TPE trials (about 15 s) suffice.
    """
    from bertctl.core.config import load_gait
    from bertctl.core.noise import NoiseSettings
    from bertctl.robot.pybullet_sim import PyBulletSim
    from bertctl.robot.trial import TrialSettings, run_trial, save_trajectory

    truth = {"spring_damping_nms_per_rad": 0.015, "servo_kp_nm_per_rad": 90.0}
    trot = load_gait("trot")
    robot = PyBulletSim(model=load_model("nominal").with_parameters(truth))
    try:
        result = run_trial(
            trot,
            trot.hand_tuned,
            robot,
            seed=7,
            noise=NoiseSettings.off(),
            settings=TrialSettings(duration_s=1.0),
            record=True,
        )
    finally:
        robot.close()
    save_trajectory(result, tmp_path / "robot.npz")
    text = """
[calibration]
noise = false
[search]
spring_damping_nms_per_rad = { low = 0.0, high = 0.04 }
servo_kp_nm_per_rad = { low = 50.0, high = 250.0, log = true }
""" + "".join(
        f'[[target]]\ntrajectory = "robot.npz"\nfeature = "{name}"\nscale = 0.01\n'
        for name in ("motor_velocity_rms_radps", "joint_velocity_rms_radps")
    )
    targets = _write(tmp_path, text, "identify.toml")
    assert {t.run.seed for t in load_targets(targets).targets} == {7}  # the recording's seed
    summary = calibrate(CalibrateRequest(targets=str(targets), trials=60, storage=str(tmp_path / "s.db")))
    fitted = {row["name"]: row["best"] for row in summary.parameters}
    for name, value in truth.items():
        assert fitted[name] == pytest.approx(value, rel=0.15), (name, fitted)
    base_error = summary.base_value
    assert base_error is not None and summary.best_value < base_error / 100


def test_parse_errors_name_the_entry(tmp_path: Path) -> None:
    import tomllib

    data = tomllib.loads(TINY.replace("value = 0.1", "value = 'fast'"))
    with pytest.raises(ConfigError, match=r"x\.toml: \[\[target\]\] #1 value must be a finite number"):
        parse_targets(data, tmp_path / "x.toml")
    assert np.isfinite(load_targets(_write(tmp_path, TINY)).targets[0].value)
