"""Hostile rows in a valid Optuna schema, met by the commands that read a study beside the
listings and the writers of ``tests/test_storage_hostile.py``: ``calibrate --resume`` and
``report``. Each gives one line and exit 2, and leaves the file as it was."""

from __future__ import annotations

import hashlib
import shutil
import sqlite3
from contextlib import closing
from pathlib import Path

import pytest

from tests.conftest import run_cli
from tests.test_calibrate import TINY
from tests.test_storage_hostile import db, made  # noqa: F401 - the fixtures: a copy of a study "trot" of 3 trials

BAD_TRIAL_ATTRIBUTE = (
    "UPDATE trial_user_attributes SET value_json='{no' WHERE trial_id=(SELECT MAX(trial_id) FROM trials)"
)
BAD_STUDY_ATTRIBUTE = "UPDATE study_user_attributes SET value_json='{bad'"


def _sql(path: Path, statement: str) -> None:
    with closing(sqlite3.connect(path)) as connection:
        assert connection.execute(statement).rowcount > 0
        connection.commit()


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def calibration_db(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A calibration study of 2 trials (1 s trials on PyBullet), and its target file."""
    from bertctl.calibrate import CalibrateRequest, calibrate

    folder = tmp_path_factory.mktemp("calibration")
    targets = folder / "tiny.toml"
    targets.write_text(TINY, encoding="utf-8")
    study = folder / "c.db"
    calibrate(CalibrateRequest(targets=targets, trials=2, storage=str(study)))
    return study, targets


@pytest.mark.parametrize("statement", [BAD_TRIAL_ATTRIBUTE, BAD_STUDY_ATTRIBUTE], ids=["trial", "study"])
def test_calibrate_resume_refuses_a_study_with_an_unreadable_row(
    calibration_db: tuple[Path, Path], statement: str, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    source, targets = calibration_db
    study = tmp_path / "c.db"
    shutil.copy(source, study)
    _sql(study, statement)
    before = _digest(study)
    code, _, err = run_cli(capfd, "calibrate", str(targets), "--storage", str(study), "--resume", "--trials", "3")
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "unreadable" in err, err
    assert _digest(study) == before


@pytest.mark.parametrize("statement", [BAD_TRIAL_ATTRIBUTE, BAD_STUDY_ATTRIBUTE], ids=["trial", "study"])
@pytest.mark.parametrize("options", [(), ("--study", "trot"), ("--sweep", "trot"), ("--sweep-prefix", "tr")], ids=str)
def test_report_refuses_a_study_with_an_unreadable_row(
    db: Path,  # noqa: F811
    statement: str,
    options: tuple[str, ...],
    tmp_path: Path,
    capfd: pytest.CaptureFixture[str],
) -> None:
    """The report skipped a trial whose attribute was no JSON (a table that misstates the study),
    and one bad study attribute was a traceback."""
    _sql(db, statement)
    before = _digest(db)
    out = tmp_path / "report"
    code, _, err = run_cli(capfd, "report", "--storage", str(db), "--out", str(out), *options)
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "unreadable row" in err, err
    assert _digest(db) == before
    assert not out.exists() or not any(out.iterdir())
