"""Replay and export (issue 13): ``simulate --study S --trial N`` runs a stored trial again and
measures its value exactly; ``--candidate best`` and ``--run RUN`` replay evaluate's choice and a
policy; ``export`` writes a parameter set file that ``simulate --params`` and ``train-residual
--cpg`` read; named sets live in the gait's study file. The tooling is tested on the fake robot;
exactness on a tiny PyBullet study (``sim``)."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import optuna
import pytest
from optuna.trial import TrialState

from bertctl.core.config import HAND_TUNED_SET, load_gait, parse_gait
from bertctl.core.cpg import CpgParams
from bertctl.core.model import load_model
from bertctl.core.param_set import (
    ParamSet,
    is_param_file,
    load_param_set,
    param_set_toml,
    parse_param_set,
    resolve_params,
)
from bertctl.core.paths import studies_dir
from bertctl.errors import ConfigError, StudyError, UnknownNameError
from bertctl.optimize import EvaluateRequest, OptimizeRequest, evaluate, optimize
from bertctl.rl.train_request import TrainRequest
from tests.conftest import run_cli


def _stored_trials(db: Path, study: str = "trot") -> dict[int, optuna.trial.FrozenTrial]:
    loaded = optuna.load_study(study_name=study, storage=f"sqlite:///{db}")
    return {t.number: t for t in loaded.get_trials()}


@pytest.fixture(scope="module")
def fake_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 4-trial trot study on the fake robot, plus one failed trial (number 4)."""
    db = tmp_path_factory.mktemp("replay") / "fake.db"
    optimize(OptimizeRequest(gait="trot", trials=4, storage=str(db), backend="fake", study="trot"))
    study = optuna.load_study(study_name="trot", storage=f"sqlite:///{db}")
    study.tell(study.ask(), state=TrialState.FAIL)
    return db


@pytest.fixture(scope="module")
def sim_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 3-trial trot study on the PyBullet model."""
    db = tmp_path_factory.mktemp("replay_sim") / "sim.db"
    optimize(OptimizeRequest(gait="trot", trials=3, storage=str(db), backend="sim", study="trot"))
    return db


# -- named parameter sets in the gait's study file -----------------------------------------------
def test_the_paper_optimized_sets_hold_the_papers_durations_and_step() -> None:
    trot, pronk = load_gait("trot"), load_gait("pronk")
    clock = load_model().cpg_clock_scale  # the default model's: the authors' loop, 0.9
    optimized = trot.named_params("paper-optimized")  # the footfall figure: 0.29 s each on the robot
    assert optimized.swing_duration_s / clock == pytest.approx(0.29, abs=1e-6)
    assert optimized.stance_duration_s / clock == pytest.approx(0.29, abs=1e-6)
    derived = trot.named_params("paper-optimized-derived")  # the text's swing as the CPG's, stance derived
    assert derived.swing_duration_s == pytest.approx(0.29, abs=1e-6)
    assert derived.stance_duration_s == pytest.approx(0.26, abs=1e-5)
    unchanged = ("ground_clearance_m", "ground_penetration_m")  # the slides' ellipse, as guessed
    guessed = trot.named_params("hand-tuned-guessed")
    for params in (optimized, derived):
        assert params.step_length_m == 0.05
        assert all(getattr(params, n) == getattr(guessed, n) for n in unchanged)
    jump = pronk.named_params("paper-optimized")
    assert jump.swing_duration_s == pytest.approx(0.10, abs=1e-6)
    assert jump.stance_duration_s == pytest.approx(0.22, abs=1e-6)
    assert trot.named_params(HAND_TUNED_SET) == trot.hand_tuned
    assert trot.param_set_names == ["hand-tuned", "hand-tuned-guessed", "paper-optimized", "paper-optimized-derived"]


def _trot_data() -> dict:
    return tomllib.loads((studies_dir() / "trot.toml").read_text(encoding="utf-8"))


@pytest.mark.parametrize(
    ("param_sets", "message"),
    [
        ({"x": {"step_length_m": 0.03}}, "missing CPG parameter"),
        ({"x": {**load_gait("trot").hand_tuned.as_dict(), "speed": 1.0}}, "unknown CPG parameter 'speed'"),
        ({"x": {**load_gait("trot").hand_tuned.as_dict(), "step_length_m": 0.5}}, "outside its physical range"),
        ({"hand-tuned": load_gait("trot").hand_tuned.as_dict()}, "is the [hand_tuned] table"),
        ({"../x": load_gait("trot").hand_tuned.as_dict()}, "a set is named with"),
        ({"x": 3}, "must be a table"),
        (3, "param_sets must be tables"),
    ],
)
def test_a_bad_param_set_in_a_study_file_is_refused(param_sets: object, message: str) -> None:
    data = {**_trot_data(), "param_sets": param_sets}
    with pytest.raises(ConfigError, match=r"trot\.toml") as caught:
        parse_gait("trot", data, studies_dir() / "trot.toml")
    assert message in str(caught.value)


def test_an_unknown_set_name_lists_the_known_ones() -> None:
    with pytest.raises(UnknownNameError, match="known: hand-tuned, hand-tuned-guessed, paper-optimized"):
        load_gait("trot").named_params("fastest")


# -- parameter set files ----------------------------------------------------------------------------
def _param_set(**provenance: object) -> ParamSet:
    params = CpgParams.from_mapping({**load_gait("trot").hand_tuned.as_dict(), "step_length_m": 0.0312345678901234})
    return ParamSet("trot", "trot-x-trial3", params, {"study": "x", "trial": 3, **provenance})


def test_a_param_set_file_round_trips_exactly() -> None:
    written = _param_set(value=0.25, evaluation={"episodes": 5, "objective_mean": 0.2})
    text = param_set_toml(written)
    assert text.startswith("# A bertctl parameter set")
    read = parse_param_set(tomllib.loads(text))
    assert read.params == written.params  # floats written with every digit
    assert read.provenance == written.provenance
    assert (read.gait, read.name) == ("trot", "trot-x-trial3")


def test_none_and_nan_are_left_out_of_the_file() -> None:
    text = param_set_toml(_param_set(value=None, evaluation={"objective_mean": math.nan, "episodes": 1}))
    read = parse_param_set(tomllib.loads(text))
    assert "value" not in read.provenance and read.provenance["evaluation"] == {"episodes": 1}


_PARAMS = "[params]\n" + "".join(f"{k} = {v}\n" for k, v in load_gait("trot").hand_tuned.as_dict().items())


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[param_set]\ngait = 'trot'\n", "needs 'name'"),
        ("[param_set]\ngait = 'trot'\nname = 'x'\n", "missing table [params]"),
        ("[param_set]\ngait='trot'\nname='x'\nspeed=1\n", "unknown key 'speed' in [param_set]"),
        ("[param_set]\ngait='trot'\nname='x'\n[params]\nstep_length_m=0.02\n", "missing CPG parameter"),
        ("[param_set]\ngait='trot'\nname='x'\n[other]\n", "unknown key 'other' in the file"),
        (f"[param_set]\ngait='trot'\nname='x'\n{_PARAMS}[provenance]\nsecret=1\n", "'secret' in [provenance]"),
        (f"[param_set]\ngait='trot'\nname='x'\n{_PARAMS}[provenance]\nevaluation=1\n", "evaluation must be a table"),
        (f"[param_set]\ngait='trot'\nname='x/y'\n{_PARAMS}", "parameter set name 'x/y'"),
        ("[param_set\n", "not a readable TOML file"),
    ],
)
def test_a_malformed_param_file_is_refused(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as caught:
        load_param_set(path)
    assert message in str(caught.value)


def test_resolve_params_takes_a_name_or_a_file_of_the_same_gait(tmp_path: Path) -> None:
    trot = load_gait("trot")
    assert resolve_params(trot, None) == trot.hand_tuned
    assert resolve_params(trot, "paper-optimized") == trot.named_params("paper-optimized")
    path = tmp_path / "set.toml"
    path.write_text(param_set_toml(_param_set()))
    assert resolve_params(trot, str(path)) == _param_set().params
    with pytest.raises(ConfigError, match="holds parameters of the trot gait, not of pronk"):
        resolve_params(load_gait("pronk"), str(path))
    assert is_param_file("a/B.TOML") and not is_param_file("paper-optimized")


# -- export -------------------------------------------------------------------------------------------
def test_export_writes_the_trials_parameters_and_provenance(
    fake_db: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "deep" / "t2.toml"  # its folder is created
    code, stdout, err = run_cli(capfd, "export", "--storage", str(fake_db), "--trial", "2", "--out", str(out), "--json")
    assert code == 0, err
    shown = json.loads(stdout)
    written = load_param_set(out)
    trial = _stored_trials(fake_db)[2]
    assert written.params.as_dict() == trial.user_attrs["all_params"]
    assert written.name == "trot-trot-trial2" == shown["name"]
    provenance = written.provenance
    assert provenance["study"] == "trot" and provenance["trial"] == 2 and provenance["value"] == trial.value
    assert provenance["storage"] == f"sqlite:///{fake_db}"
    assert provenance["sim_seed"] == trial.user_attrs["sim_seed"]
    assert provenance["metric"] == "speed_mps" and "bertctl_version" in provenance and "created_at" in provenance
    assert "evaluation" not in provenance  # not evaluated


def test_export_writes_to_studies_params_by_default(
    fake_db: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capfd: pytest.CaptureFixture[str]
) -> None:
    import bertctl.core.param_set as param_set

    monkeypatch.setattr(param_set, "studies_dir", lambda: tmp_path)
    code, _, err = run_cli(capfd, "export", "--storage", str(fake_db), "--trial", "1", "--name", "mine")
    assert code == 0, err
    assert load_param_set(tmp_path / "params" / "mine.toml").name == "mine"
    assert "mine.toml" in _, err


def test_export_best_is_optunas_best_before_evaluate_and_the_most_reliable_after(
    fake_db: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    db = tmp_path / "copy.db"
    db.write_bytes(fake_db.read_bytes())
    trials = _stored_trials(db)
    best = max((t for t in trials.values() if t.state == TrialState.COMPLETE), key=lambda t: t.value)
    out = tmp_path / "best.toml"
    assert run_cli(capfd, "export", "--storage", str(db), "--out", str(out))[0] == 0  # --trial best by default
    assert load_param_set(out).provenance["trial"] == best.number
    assert "best trial" in load_param_set(out).provenance["chosen_by"]
    summary = evaluate(EvaluateRequest(storage=str(db), top=2, episodes=2, backend="fake"))
    reliable = int(summary.most_reliable.removeprefix("trial-"))
    assert run_cli(capfd, "export", "--storage", str(db), "--trial", "best", "--out", str(out))[0] == 0
    provenance = load_param_set(out).provenance
    assert provenance["trial"] == reliable and "most reliable" in provenance["chosen_by"]
    evaluation = provenance["evaluation"]
    assert evaluation["episodes"] == 2 and evaluation["most_reliable"] is True
    assert evaluation["objective_low"] <= evaluation["objective_mean"] <= evaluation["objective_high"]


# -- train-residual --cpg FILE.toml -------------------------------------------------------------------
def test_train_residual_takes_a_param_file_as_its_cpg(fake_db: Path, tmp_path: Path) -> None:
    from bertctl.rl.run_config import cpg_choice
    from bertctl.study.export import export_param_set
    from bertctl.study.optuna_study import load_existing_study
    from bertctl.study.storage import opened_storage

    TrainRequest(cpg="studies/params/x.toml")  # accepted as a file
    with pytest.raises(ConfigError, match="or a parameter file"):
        TrainRequest(cpg="x.json")
    path = tmp_path / "t3.toml"
    path.write_text(param_set_toml(export_param_set(str(fake_db), "trot", 3)))
    with opened_storage(str(fake_db), must_exist=True, heartbeat=False, create=False) as storage:
        study = load_existing_study(storage, "trot")
        candidate, params, trial, label = cpg_choice(study, load_gait("trot"), str(path))
        assert (candidate, trial, label) == ("params-trot-trot-trial3", 3, "cpg+rl-params-trot-trot-trial3")
        assert params.as_dict() == _stored_trials(fake_db)[3].user_attrs["all_params"]
        pronk_file = tmp_path / "pronk.toml"
        pronk_params = load_gait("pronk").hand_tuned
        pronk_file.write_text(param_set_toml(ParamSet("pronk", "p", pronk_params)))
        with pytest.raises(ConfigError, match="of the pronk gait, not of trot"):
            cpg_choice(study, load_gait("trot"), str(pronk_file))


# -- bad input: one line, exit 2 ------------------------------------------------------------------------
@pytest.fixture
def files(tmp_path: Path) -> dict[str, str]:
    pronk = tmp_path / "pronk-set.toml"
    pronk.write_text(param_set_toml(ParamSet("pronk", "p", load_gait("pronk").hand_tuned)))
    broken = tmp_path / "broken.toml"
    broken.write_text("[param_set\n")
    return {"PRONK": str(pronk), "BROKEN": str(broken), "MISSING_DB": str(tmp_path / "none.db")}


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["simulate", "--study", "nope", "--trial", "1"], "no study 'nope'"),
        (["simulate", "--trial", "17"], "has no trial 17; its trials are 0-4"),
        (["simulate", "--trial", "4"], "trial 4 of study 'trot' did not finish (fail)"),
        (["simulate", "pronk", "--trial", "1"], "study 'trot' optimizes trot, not pronk"),
        (["simulate", "--candidate", "best"], "has no evaluated candidates"),
        (["simulate", "--candidate", "worst"], "--candidate takes best"),
        (["simulate", "--trial", "1", "--candidate", "best"], "not both"),
        (["simulate", "--trial", "1", "--params", "hand-tuned"], "both choose the parameters"),
        (["simulate", "trot", "--params", "PRONK"], "holds parameters of the pronk gait, not of trot"),
        (["simulate", "--params", "BROKEN"], "not a readable TOML file"),
        (["simulate", "trot", "--params", "fastest"], "has no parameter set 'fastest'"),
        (["simulate", "--params", "paper-optimized"], "Missing argument 'GAIT'"),
        (["simulate", "--run", "1", "--trial", "1"], "--trial does not apply to --run"),
        (["simulate", "--run", "1", "--seconds", "2"], "--seconds does not apply to --run"),
        (["simulate", "--run", "99"], "no RL run 99"),
        (["simulate", "--trial", "1", "--video", "x.avi"], "written as .mp4 or .gif"),
        (["export", "--trial", "17"], "has no trial 17"),
        (["export", "--trial", "4"], "did not finish"),
        (["export", "--trial", "x"], "--trial takes a trial number or best"),
        (["export", "--trial", "1", "--name", "../up"], "parameter set name '../up'"),
        (["export", "--trial", "1", "--out", "x.json"], "ends in .toml"),
    ],
)
def test_bad_replay_input_is_one_line_and_exit_code_2(
    fake_db: Path, files: dict[str, str], capfd: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    args = [files.get(a, a) for a in args]
    if "--params" not in args or "--trial" in args:
        args += ["--storage", str(fake_db)]
    code, out, err = run_cli(capfd, *args)
    assert code == 2, err
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert message in lines[0]


def test_a_missing_storage_is_one_line(files: dict[str, str], capfd: pytest.CaptureFixture[str]) -> None:
    for command in (["simulate", "--trial", "1"], ["export", "--trial", "1"]):
        code, _, err = run_cli(capfd, *command, "--storage", files["MISSING_DB"])
        assert code == 2 and len(err.strip().splitlines()) == 1 and "no study database" in err


def test_the_study_layer_refuses_a_failed_trial(fake_db: Path) -> None:
    from bertctl.study.replay import trial_replay

    assert trial_replay(str(fake_db), None, 1).params == _stored_trials(fake_db)[1].user_attrs["all_params"]
    with pytest.raises(StudyError, match="did not finish"):
        trial_replay(str(fake_db), None, 4)


# -- exactness on the PyBullet model ----------------------------------------------------------------------
@pytest.mark.sim
def test_a_replayed_trial_measures_its_stored_value_exactly(sim_db: Path, capfd: pytest.CaptureFixture[str]) -> None:
    stored = _stored_trials(sim_db)
    for number in (1, 2):
        code, out, err = run_cli(capfd, "simulate", "--storage", str(sim_db), "--trial", str(number), "--json")
        assert code == 0, err
        data = json.loads(out)
        assert data["objective"] == stored[number].value  # exactly, not approximately
        assert data["seed"] == stored[number].user_attrs["sim_seed"]
        assert data["params"] == stored[number].user_attrs["all_params"]
        assert data["replay"]["same_value"] is True and data["replay"]["robot_changes"] == []
    code, _, err = run_cli(capfd, "simulate", "trot", "--storage", str(sim_db), "--trial", "2")
    assert code == 0 and "the stored value, exactly" in err
    code, out, _ = run_cli(capfd, "simulate", "--storage", str(sim_db), "--trial", "2", "--seed", "5", "--json")
    assert json.loads(out)["seed"] == 5  # --seed overrides the stored one


@pytest.mark.sim
def test_an_exported_file_replays_the_trial_with_its_seed(
    sim_db: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "t1.toml"
    assert run_cli(capfd, "export", "--storage", str(sim_db), "--trial", "1", "--out", str(out))[0] == 0
    seed = load_param_set(out).provenance["sim_seed"]
    code, stdout, err = run_cli(capfd, "simulate", "--params", str(out), "--seed", str(seed), "--json")
    assert code == 0, err
    assert json.loads(stdout)["objective"] == _stored_trials(sim_db)[1].value
    code, stdout, _ = run_cli(capfd, "simulate", "--params", str(out), "-p", "step_length_m=0.02", "--json")
    assert json.loads(stdout)["params"]["step_length_m"] == 0.02  # --param on top of the file


@pytest.mark.sim
def test_a_parameter_file_is_read_once_where_it_is_parsed(
    sim_db: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Parse once: ``--params FILE.toml`` names its own gait and parameters; the file is read
    where the option is parsed, not again by the simulation."""
    import bertctl.core.param_set as param_set

    out = tmp_path / "t1.toml"
    assert run_cli(capfd, "export", "--storage", str(sim_db), "--trial", "1", "--out", str(out))[0] == 0
    reads: list[Path | None] = []
    real = param_set.parse_param_set
    monkeypatch.setattr(param_set, "parse_param_set", lambda data, source: reads.append(source) or real(data, source))
    code, stdout, err = run_cli(capfd, "simulate", "--params", str(out), "--seconds", "0.5", "--json")
    assert code == 0, err
    assert reads == [out]
    assert json.loads(stdout)["params"] == load_param_set(out).params.as_dict()


@pytest.mark.sim
def test_a_changed_robot_description_is_said(sim_db: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    from bertctl.study.metadata import record_invocation, study_config
    from bertctl.study.storage import opened_storage

    db = tmp_path / "changed.db"
    db.write_bytes(sim_db.read_bytes())
    with opened_storage(str(db), must_exist=True, create=False) as storage:
        study = optuna.load_study(study_name="trot", storage=storage)
        config = study_config(study)
        config["robot"]["actuator"]["stiffness_nm_per_rad"] = 1.0
        record_invocation(study, "test", config, {})
    code, out, err = run_cli(capfd, "simulate", "--storage", str(db), "--trial", "1", "--json")
    assert code == 0, err
    assert json.loads(out)["replay"]["robot_changes"] == ["actuator.stiffness_nm_per_rad"]
    assert "robot description differs" in err and "actuator.stiffness_nm_per_rad" in err


@pytest.mark.sim
def test_the_most_reliable_candidate_replays_its_first_evaluation_episode(
    sim_db: Path, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    from bertctl.study.episodes import EVAL_SEED_BASE

    db = tmp_path / "evaluated.db"
    db.write_bytes(sim_db.read_bytes())
    evaluate(EvaluateRequest(storage=str(db), top=1, episodes=1))
    code, out, err = run_cli(capfd, "simulate", "--storage", str(db), "--candidate", "best", "--json")
    assert code == 0, err
    data = json.loads(out)
    assert data["seed"] == EVAL_SEED_BASE and data["replay"]["same_value"] is True


@pytest.mark.sim
def test_a_fake_trial_replayed_on_the_model_says_so(fake_db: Path, capfd: pytest.CaptureFixture[str]) -> None:
    code, _, err = run_cli(capfd, "simulate", "--storage", str(fake_db), "--trial", "1", "--seconds", "0.5")
    assert code == 0, err
    assert "ran on the fake backend" in err


@pytest.mark.sim
def test_simulate_films_a_trial(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    from PIL import Image

    video = tmp_path / "trot.gif"
    code, _, err = run_cli(capfd, "simulate", "trot", "--seconds", "0.5", "--video", str(video))
    assert code == 0, err
    assert f"video written to {video}" in err
    with Image.open(video) as image:
        assert image.n_frames == 15  # 0.5 s at 30 fps


@pytest.mark.sim
def test_simulate_run_replays_the_policys_first_evaluation_episode(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    from bertctl.rl import train

    db = tmp_path / "rl.db"
    optimize(OptimizeRequest(gait="trot", trials=1, storage=str(db), backend="fake", study="trot"))
    result = train(TrainRequest(storage=str(db), cpg="hand-tuned", steps=64, preset="smoke", eval_episodes=1))
    video = tmp_path / "policy.gif"
    args = ("simulate", "--run", str(result.run_id), "--storage", str(db))
    code, out, err = run_cli(capfd, *args, "--video", str(video), "--json")
    assert code == 0, err
    data = json.loads(out)
    assert data["speed_mps"] == result.evaluation.episodes[0]["speed_mps"]  # the stored episode, exactly
    assert data["replay"]["run"] == f"run-{result.run_id}" and data["episode_steps"] > 0
    assert video.stat().st_size > 0
    code, out, err = run_cli(capfd, *args)
    assert code == 0 and "speed (m/s)" in out and "deterministic policy" in err
