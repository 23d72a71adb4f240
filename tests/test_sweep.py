"""``bertctl report --sweep``: studies optimized on other springs, their best phases against k.

The studies run on the fake robot; each one's stiffness is written into its provenance through
the study metadata API, as ``bertctl optimize`` would store a model's."""

from __future__ import annotations

import copy
import json
import math
import shutil
import subprocess
from pathlib import Path
from typing import Any

import optuna
import pytest

from bertctl.errors import ConfigError, StudyError
from bertctl.optimize.optimizer import OptimizeRequest, optimize
from bertctl.report.sweep import SweepRequest, build_sweep, fitted_exponent, render_sweep, stiffness_of
from bertctl.study.metadata import record_invocation, study_config
from bertctl.study.storage import opened_storage
from tests.conftest import bertctl_command

SPRINGS: dict[str, dict[str, Any]] = {
    "trot-k1.5": {"model": {"stiffness_nm_per_rad": 1.5}},
    "trot-k6": {"actuator": {"stiffness_nm_per_rad": 6.0, "rigid": False}},
    "trot-k-rigid": {"actuator": {"stiffness_nm_per_rad": 2.75, "rigid": True}},
}


def _set_robot(url: str, name: str, robot: dict[str, Any]) -> None:
    with opened_storage(url, create=False) as storage:  # closed after: the file can be copied
        study = optuna.load_study(study_name=name, storage=storage)
        config = copy.deepcopy(study_config(study))
        config["robot"] = robot
        record_invocation(study, "test: provenance of another robot", config, {})


@pytest.fixture(scope="module")
def sweep_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    db = tmp_path_factory.mktemp("sweep") / "bertctl.db"
    url = f"sqlite:///{db}"
    for seed, (name, robot) in enumerate(SPRINGS.items()):
        optimize(OptimizeRequest(gait="trot", trials=3, storage=str(db), study=name, seed=seed, backend="fake"))
        _set_robot(url, name, robot)
    optimize(OptimizeRequest(gait="pronk", trials=2, storage=str(db), study="pronk-k3", seed=1, backend="fake"))
    _set_robot(url, "pronk-k3", {"model": {"stiffness_nm_per_rad": 3.0}})
    optimize(OptimizeRequest(gait="trot", trials=2, storage=str(db), study="bare", seed=1, backend="fake"))
    _set_robot(url, "bare", {"geometry": {}})
    return db


@pytest.fixture
def db(sweep_db: Path, tmp_path: Path) -> Path:
    copy_ = tmp_path / "bertctl.db"
    shutil.copy(sweep_db, copy_)
    return copy_


def test_the_sweep_plots_each_studys_best_trial_against_its_stiffness(db: Path, tmp_path: Path) -> None:
    out = tmp_path / "r"
    result = build_sweep(SweepRequest(prefix="trot-k", storage=str(db), out=out))
    assert {p.name for p in result.files} == {"sweep.png", "sweep.svg", "sweep.json"}
    assert all(p.stat().st_size > 0 for p in result.files)
    saved = json.loads((out / "sweep.json").read_text())
    rows = saved["rows"]
    assert [(r["study"], r["stiffness_nm_per_rad"], r["rigid"]) for r in rows] == [
        ("trot-k1.5", 1.5, False),
        ("trot-k6", 6.0, False),
        ("trot-k-rigid", None, True),  # rigid last, whatever its unused k
    ]
    for row in rows:
        study = optuna.load_study(study_name=row["study"], storage=f"sqlite:///{db}")
        best = study.best_trial
        params = best.user_attrs["all_params"]
        assert row["best_trial"] == best.number and row["best_value"] == pytest.approx(best.value)
        assert row["swing_s"] == pytest.approx(math.pi / params["omega_swing_radps"])
        assert row["stance_s"] == pytest.approx(math.pi / params["omega_stance_radps"])
        assert row["speed_mps"] == pytest.approx(best.user_attrs["speed_mps"])
        assert row["trials"] == len([t for t in study.trials if t.state.name == "COMPLETE"])
    springs = [r for r in rows if not r["rigid"]]
    expected = math.log(springs[1]["swing_s"] / springs[0]["swing_s"]) / math.log(6.0 / 1.5)
    assert saved["swing_exponent"] == pytest.approx(expected)  # two points: the slope through them
    assert saved["paper_stiffness_nm_per_rad"] == 2.75
    text = render_sweep(result)
    assert "| trot-k-rigid" in text and "rigid" in text and "k^-0.5" in text


def test_named_studies_are_swept_in_stiffness_order(db: Path, tmp_path: Path) -> None:
    result = build_sweep(SweepRequest(studies=("trot-k6", "trot-k1.5"), storage=str(db), out=tmp_path / "r"))
    assert [r.study for r in result.rows] == ["trot-k1.5", "trot-k6"]


def test_stiffness_comes_from_the_model_then_the_actuator() -> None:
    assert stiffness_of(
        {"robot": {"model": {"stiffness_nm_per_rad": 4.0}, "actuator": {"stiffness_nm_per_rad": 2.75}}}
    ) == (4.0, False)
    assert stiffness_of({"robot": {"actuator": {"stiffness_nm_per_rad": 2.75, "rigid": False}}}) == (2.75, False)
    assert stiffness_of({"robot": {"actuator": {"stiffness_nm_per_rad": 2.75, "rigid": True}}}) == (None, True)
    assert stiffness_of({"robot": {"actuator": {"stiffness_nm_per_rad": True}}}) is None
    assert stiffness_of({}) is None


def test_the_fitted_exponent_recovers_a_power_law() -> None:
    ks = [1.0, 2.0, 4.0, 8.0]
    assert fitted_exponent(ks, [0.3 / math.sqrt(k) for k in ks]) == pytest.approx(-0.5)
    assert fitted_exponent([2.0, 2.0], [0.1, 0.2]) is None  # one stiffness: no slope
    assert fitted_exponent([1.0, 2.0], [0.1, 0.0]) is None


@pytest.mark.parametrize(
    ("request_args", "error", "message"),
    [
        ({"studies": ("trot-k1.5", "pronk-k3")}, StudyError, "of one gait"),
        ({"studies": ("trot-k1.5",)}, StudyError, "at least two studies"),
        ({"studies": ("trot-k1.5", "walk")}, StudyError, "no study 'walk'"),
        ({"studies": ("trot-k1.5", "bare")}, StudyError, "no spring stiffness in its provenance"),
        ({"prefix": "hop"}, StudyError, "no study name starts with 'hop'"),
    ],
)
def test_a_bad_sweep_is_refused_and_writes_nothing(
    db: Path, tmp_path: Path, request_args: dict[str, Any], error: type, message: str
) -> None:
    out = tmp_path / "r"
    with pytest.raises(error, match=message):
        build_sweep(SweepRequest(storage=str(db), out=out, **request_args))
    assert not out.exists()


def test_a_sweep_request_names_its_studies_one_way() -> None:
    for kwargs, message in (
        ({}, "one of the two"),
        ({"studies": ("a", "b"), "prefix": "a"}, "one of the two"),
        ({"prefix": " "}, "--sweep-prefix is empty"),
        ({"studies": ("a", "")}, "empty study name"),
        ({"studies": ("a", "a")}, "names a study twice"),
    ):
        with pytest.raises(ConfigError, match=message):
            SweepRequest(**kwargs)


def test_the_cli_writes_the_sweep(db: Path, tmp_path: Path) -> None:
    out = tmp_path / "r"
    args = ("report", "--sweep", "trot-k1.5, trot-k6", "--storage", str(db), "--out", str(out), "--json")
    proc = subprocess.run(bertctl_command(*args), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert [r["study"] for r in data["rows"]] == ["trot-k1.5", "trot-k6"]
    assert (out / "sweep.png").is_file() and not (out / "tables.md").exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--sweep", "trot-k1.5,,trot-k6"], "empty study name"),
        (["--sweep", "trot-k1.5,trot-k6", "--study", "trot-k6"], "--sweep writes only the sweep"),
        (["--sweep", "trot-k1.5,trot-k6", "--sweep-prefix", "trot"], "one of the two"),
        (["--sweep-prefix", "trot-k1"], "at least two studies"),
    ],
)
def test_bad_sweep_input_exits_2_with_one_line(db: Path, args: list[str], message: str) -> None:
    proc = subprocess.run(
        bertctl_command("report", *args, "--storage", str(db)), capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], proc.stderr
