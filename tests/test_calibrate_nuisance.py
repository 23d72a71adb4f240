"""``bertctl calibrate`` with nuisance parameters: gait values the paper does not give, searched
with the model within ranges that name their source, run by every seed of their gait, and
written out as a labelled parameter set; a target file without them calibrates as before.

As in tests/test_calibrate.py, the calibrations run on PyBullet with short trials.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bertctl.calibrate import CalibrateRequest, calibrate, sample_parameters
from bertctl.calibrate.fit_trial import GAITS_ATTR, MODEL_ATTR, base_values, sample_nuisance
from bertctl.core.calibration_targets import load_targets
from bertctl.core.config import load_gait
from bertctl.core.model import load_model
from bertctl.core.param_set import load_param_set
from bertctl.errors import ConfigError
from tests.conftest import run_cli
from tests.test_calibrate import TINY, _study, _write

CLEARANCE = "trot/hand-tuned:ground_clearance_m"
STANCE = "trot/hand-tuned:omega_stance_radps"
NUISANCE = """
[nuisance.trot.hand-tuned]
ground_clearance_m = { low = 0.015, high = 0.03, source = "the slides' foot ellipse" }
omega_stance_radps = { low = 12.0, high = 20.0, source = "the footfall figure" }
"""
# two seeds of noisy 0.5 s trials: each seed of a trial must run the trial's drawn values
NOISY = TINY.replace("noise = false\nduration_s = 1.0", "noise = true\nseeds = 2\nduration_s = 0.5")


def test_nuisance_values_are_drawn_in_their_ranges_and_run_by_every_seed_of_their_gait(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import bertctl.robot.trial as trial_module

    ran: list[tuple[dict[str, float], int]] = []
    real = trial_module.run_trial

    def recording_run_trial(gait, params, *args, **kwargs):  # type: ignore[no-untyped-def]
        ran.append((params.as_dict(), kwargs["seed"]))
        return real(gait, params, *args, **kwargs)

    monkeypatch.setattr(trial_module, "run_trial", recording_run_trial)
    path = _write(tmp_path, NOISY + NUISANCE)
    summary = calibrate(CalibrateRequest(targets=str(path), trials=4, storage=str(tmp_path / "s.db")))
    trials = _study(tmp_path / "s.db").get_trials()
    assert [t.state.name for t in trials] == ["COMPLETE"] * 4
    hand_tuned = load_gait("trot").hand_tuned.as_dict()
    # the base model's score (before the study) runs the set as it stands; its clearance lies outside
    # [0.015, 0.03], so it is no trial and each of the 4 trials drew its own values
    assert not 0.015 <= hand_tuned["ground_clearance_m"] <= 0.03
    assert [params for params, _ in ran[:2]] == [hand_tuned, hand_tuned]
    per_trial = [ran[2 + 2 * i : 4 + 2 * i] for i in range(len(trials))]
    assert len(ran) == 2 + 2 * len(trials)
    for trial, runs in zip(trials, per_trial, strict=True):
        assert 0.015 <= trial.params[CLEARANCE] <= 0.03 and 12.0 <= trial.params[STANCE] <= 20.0
        expected = {
            **hand_tuned,
            "ground_clearance_m": trial.params[CLEARANCE],
            "omega_stance_radps": trial.params[STANCE],
        }
        assert trial.user_attrs[GAITS_ATTR] == {"trot/hand-tuned": expected}
        assert [params for params, _ in runs] == [expected, expected]  # both seeds, the trial's values
        assert len({seed for _, seed in runs}) == 2
        assert set(trial.user_attrs[MODEL_ATTR]) >= {"servo_kp_nm_per_rad", "command_hz"}
    assert len({t.params[CLEARANCE] for t in trials}) == len(trials)  # a new draw each trial
    rows = {row["parameter"]: row for row in summary.nuisance}
    assert rows["ground_clearance_m"]["source"] == "the slides' foot ellipse"
    assert rows["omega_stance_radps"]["base"] == hand_tuned["omega_stance_radps"]  # the set's own value
    best = min(trials, key=lambda t: t.value)
    assert rows["ground_clearance_m"]["best"] == best.params[CLEARANCE]


def test_the_base_trial_is_the_set_as_it_stands_and_sampling_is_a_plain_function(tmp_path: Path) -> None:
    import optuna

    wide = NUISANCE.replace("low = 0.015, high = 0.03", "low = 0.01, high = 0.05")
    targets = load_targets(_write(tmp_path, TINY + wide.replace("low = 12.0, high = 20.0", "low = 8.0, high = 25.0")))
    base = base_values(targets, load_model("nominal"))
    hand_tuned = load_gait("trot").hand_tuned
    assert base is not None
    assert (base[CLEARANCE], base[STANCE]) == (hand_tuned.ground_clearance_m, hand_tuned.omega_stance_radps)
    # the hand-tuned clearance outside [0.015, 0.03]: the base model is no trial (it lies outside)
    assert base_values(load_targets(_write(tmp_path, TINY + NUISANCE, "narrow.toml")), load_model("nominal")) is None
    fixed = optuna.trial.FixedTrial(
        {
            "spring_damping_nms_per_rad": 0.01,
            "servo_kp_nm_per_rad": 90.0,
            "friction": 0.7,
            CLEARANCE: 0.02,
            STANCE: 15.0,
        }
    )
    assert sample_nuisance(fixed, targets) == {CLEARANCE: 0.02, STANCE: 15.0}
    assert CLEARANCE not in sample_parameters(fixed, targets)  # the model's draw holds model parameters only
    (run,) = targets.runs()
    assert targets.run_params(run, {CLEARANCE: 0.02}).ground_clearance_m == 0.02
    assert targets.run_params(run, {}) is run.params


def test_identified_values_are_written_as_a_parameter_set_with_their_source(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    path = _write(tmp_path, TINY + NUISANCE)
    baseline = load_gait("trot").hand_tuned
    db, folder, model_path = tmp_path / "s.db", tmp_path / "params", tmp_path / "fit.toml"
    folder.mkdir()
    args = ["calibrate", str(path), "--storage", str(db), "--trials", "3", "--out", str(model_path)]
    code, out, err = run_cli(capfd, *args, "--params-out", str(folder))
    assert code == 0, err
    assert "Gait parameters searched with the model" in out and "footfall" in out
    best = min(_study(db).get_trials(), key=lambda t: t.value)
    name = f"trot-hand-tuned-calibration-tiny-trial{best.number}"
    written = load_param_set(folder / f"{name}.toml")
    assert (written.gait, written.name) == ("trot", name)
    assert (
        written.provenance["source"]
        == f"identified by calibration study calibration-tiny (sqlite:///{db}), trial {best.number}"
    )
    assert written.provenance["base_set"] == "hand-tuned"
    assert written.provenance["identified"] == {
        "ground_clearance_m": "searched in [0.015, 0.03]: the slides' foot ellipse",
        "omega_stance_radps": "searched in [12.0, 20.0]: the footfall figure",
    }
    assert written.params.ground_clearance_m == best.params[CLEARANCE]
    assert written.params.omega_stance_radps == best.params[STANCE]
    assert written.params.step_length_m == load_gait("trot").hand_tuned.step_length_m  # stated: kept
    assert f"{CLEARANCE} = {best.params[CLEARANCE]:.6g}" in load_model(model_path).description
    assert load_gait("trot").hand_tuned == baseline  # the study file's baseline untouched

    again = tmp_path / "again"
    again.mkdir()
    args = ["calibrate", str(path), "--storage", str(db), "--export-only", "--params-out", str(again), "--json"]
    code, out, err = run_cli(capfd, *args)
    assert code == 0, err
    assert json.loads(out)["param_paths"] == [str(again / f"{name}.toml")]
    assert load_param_set(again / f"{name}.toml").params == written.params
    code, out, err = run_cli(capfd, "simulate", "--params", str(folder / f"{name}.toml"), "--seconds", "0.3", "--json")
    assert code == 0, err
    assert json.loads(out)["params"]["ground_clearance_m"] == best.params[CLEARANCE]


def test_a_target_file_without_nuisance_calibrates_as_before(tmp_path: Path) -> None:
    targets = load_targets(_write(tmp_path, TINY))
    assert targets.nuisance == () and "nuisance" not in targets.as_dict()
    summary = calibrate(CalibrateRequest(targets=str(tmp_path / "tiny.toml"), trials=2, storage=str(tmp_path / "s.db")))
    assert summary.nuisance == [] and summary.param_paths == []
    for trial in _study(tmp_path / "s.db").get_trials():
        assert set(trial.params) == {"spring_damping_nms_per_rad", "servo_kp_nm_per_rad", "friction"}
        assert GAITS_ATTR not in trial.user_attrs


def test_the_paper_nuisance_example_holds_the_hand_tuned_gaits_unknowns() -> None:
    from bertctl.core.paths import project_root

    folder = project_root() / "studies" / "calibration"
    example, tables = load_targets(folder / "paper-nuisance.toml"), load_targets(folder / "paper-tables.toml")
    assert {(p.gait, p.name) for p in example.nuisance} == {
        ("trot", "ground_clearance_m"),
        ("trot", "ground_penetration_m"),
        ("trot", "omega_stance_radps"),  # the paper states the trot's swing and step, not its stance
        ("pronk", "ground_clearance_m"),
        ("pronk", "ground_penetration_m"),
    }
    assert all(p.params == "hand-tuned" and p.source for p in example.nuisance)
    for p in example.nuisance:  # each range holds the hand-tuned guess: the base trial is the baseline
        assert p.low <= getattr(load_gait(p.gait).hand_tuned, p.name) <= p.high
    assert (example.search, example.targets) == (tables.search, tables.targets)  # the first fit's, unchanged
    assert tables.nuisance == ()
    default = load_targets(folder / "paper.toml").nuisance  # the default fit searches them too
    assert [(p.gait, p.params, p.name) for p in default] == [(p.gait, p.params, p.name) for p in example.nuisance]


BAD = [
    ("[nuisance.trot.hand-tuned]\nground_clearance_m = { source = 'x' }\n", "needs a range: low and high"),
    ("[nuisance.trot.hand-tuned]\nground_clearance_m = { low = 0.02, high = 0.03 }\n", "needs a source"),
    ("[nuisance.trot.hand-tuned]\nground_clearance_m = { low = 0.0, high = 0.03, source = 'x' }\n", "leaves the trot"),
    ("[nuisance.trot.hand-tuned]\nclearance = { low = 0.02, high = 0.03, source = 'x' }\n", "unknown gait parameter"),
    ("[nuisance.trot.paper-optimized]\nground_clearance_m = { low = 0.02, high = 0.03, source = 'x' }\n", "no target"),
    ("[nuisance.pronk.hand-tuned]\nground_clearance_m = { low = 0.02, high = 0.03, source = 'x' }\n", "no target"),
    ("[nuisance.trot.hand-tuned]\nground_clearance_m = { low = 0.03, high = 0.02, source = 'x' }\n", "low < high"),
    (
        "[nuisance.trot.hand-tuned]\nground_clearance_m = { low = 0.02, high = 0.03, source = 'x', log = true }\n",
        "'log'",
    ),
    ("[nuisance.trot.hand-tuned]\nground_clearance_m = 0.02\n", "must be a table"),
]


@pytest.mark.parametrize(("table", "message"), BAD, ids=[m for _, m in BAD])
def test_a_bad_nuisance_table_exits_2_with_one_line_and_stores_nothing(
    tmp_path: Path, capfd: pytest.CaptureFixture[str], table: str, message: str
) -> None:
    path = _write(tmp_path, TINY + table)
    db = tmp_path / "s.db"
    code, out, err = run_cli(capfd, "calibrate", str(path), "--storage", str(db), "--trials", "1")
    assert (code, len(err.strip().splitlines()), out) == (2, 1, ""), err
    assert message in err and str(path) in err
    assert not db.exists()


def test_params_out_needs_a_folder_and_a_nuisance_table(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    db = tmp_path / "s.db"
    for text, folder, message in (
        (TINY + NUISANCE, tmp_path / "none", "no such folder"),
        (TINY, tmp_path, "has no [nuisance] table"),
    ):
        path = _write(tmp_path, text)
        code, _, err = run_cli(capfd, "calibrate", str(path), "--storage", str(db), "--params-out", str(folder))
        assert (code, len(err.strip().splitlines())) == (2, 1), err
        assert message in err
        assert not db.exists()
    calibrate(CalibrateRequest(targets=str(tmp_path / "tiny.toml"), trials=1, storage=str(db)))
    with pytest.raises(ConfigError, match="identified no gait parameters"):
        from bertctl.calibrate.calibrator import export_model

        export_model(CalibrateRequest(targets=str(tmp_path / "tiny.toml"), storage=str(db), params_out=str(tmp_path)))
