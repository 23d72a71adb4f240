"""Storage that refuses what it cannot trust (issue 30, item 4): a path that is no regular file,
a name too long for the filesystem, hostile rows in a valid Optuna schema, rich markup and
huge values in what a listing prints, a study on a read-only filesystem.

Every command runs on the fake robot; each test names the case it reproduces.
"""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import subprocess
from contextlib import closing
from pathlib import Path

import pytest

from tests.conftest import bertctl_command, run_cli
from tests.test_study_hardening import _without_root_powers

FAKE = ("--backend", "fake")


@pytest.fixture(scope="module")
def made(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A study "trot" with three finished trials, made once for the module."""
    from bertctl.optimize import OptimizeRequest, optimize

    db = tmp_path_factory.mktemp("made") / "s.db"
    optimize(OptimizeRequest(gait="trot", trials=3, storage=str(db), backend="fake"))
    return db


@pytest.fixture
def db(made: Path, tmp_path: Path) -> Path:
    """A copy of the module's study in this test's folder."""
    copy = tmp_path / "s.db"
    shutil.copy(made, copy)
    return copy


def _sql(db: Path, statement: str, *args: object) -> None:
    with closing(sqlite3.connect(db)) as connection:
        connection.execute(statement, args)
        connection.commit()


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def _digest(path: Path) -> bytes:
    import hashlib

    return hashlib.sha256(path.read_bytes()).digest()


# -- paths that are no study file ----------------------------------------------------------------
@pytest.mark.parametrize(
    "command", [["trials"], ["optimize", "trot", "--trials", "1", *FAKE]], ids=["trials", "optimize"]
)
def test_a_fifo_as_storage_is_refused_in_one_line(tmp_path: Path, command: list[str]) -> None:
    fifo = tmp_path / "s.db"
    os.mkfifo(fifo)  # opening it for reading blocked every command until Ctrl-C
    proc = subprocess.run(bertctl_command(*command, "--storage", str(fifo)), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert "is a FIFO, not an SQLite database" in _one_line(proc.stderr)


def test_a_device_as_storage_is_refused_in_one_line(capfd: pytest.CaptureFixture[str]) -> None:
    code, _, err = run_cli(capfd, "studies", "--storage", "/dev/null")
    assert code == 2
    assert "/dev/null is a character device" in _one_line(err)


def test_a_storage_name_over_255_bytes_is_one_line(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    long_name = tmp_path / ("a" * 300 + ".db")  # OSError: File name too long, as a traceback
    code, _, err = run_cli(capfd, "optimize", "trot", "--trials", "1", *FAKE, "--storage", str(long_name))
    assert code == 2
    line = _one_line(err)
    assert "is 303 bytes long" in line and len(line) < 200
    assert list(tmp_path.iterdir()) == []


# -- what a listing prints ------------------------------------------------------------------------
def test_rich_markup_in_names_and_attributes_is_shown_as_it_is(db: Path, capfd: pytest.CaptureFixture[str]) -> None:
    import optuna

    storage = optuna.storages.RDBStorage(f"sqlite:///{db}")
    optuna.create_study(study_name="loss[/]", storage=storage).set_user_attr("bertctl_gait", "[bold]gait")
    storage.engine.dispose()
    _sql(db, "UPDATE trial_user_attributes SET value_json=? WHERE key='termination'", json.dumps("[/red]"))
    code, out, err = run_cli(capfd, "studies", "--storage", str(db))  # rich.errors.MarkupError before
    assert (code, err) == (0, "")
    assert "loss[/]" in out and "[bold]gait" in out
    code, out, err = run_cli(capfd, "trials", "--study", "trot", "--storage", str(db))
    assert (code, err) == (0, "")
    assert "[/red]" in out


def test_a_study_named_with_markup_is_evaluated_and_shown(db: Path, capfd: pytest.CaptureFixture[str]) -> None:
    for table in ("studies", "bertctl_study_meta", "bertctl_invocations"):
        _sql(db, f"UPDATE {table} SET study_name='loss[/]'")  # the evaluation table's title raised MarkupError
    code, out, err = run_cli(
        capfd, "evaluate", "--study", "loss[/]", "--top", "1", "--episodes", "1", *FAKE, "--storage", str(db)
    )
    assert code == 0, err
    assert "Evaluation of study loss[/]: mean [95% bootstrap CI]" in out


def test_a_10_mb_attribute_is_cut_in_the_table_and_whole_in_json(db: Path, capfd: pytest.CaptureFixture[str]) -> None:
    huge = "x" * 10_000_000  # trials took 4 min and printed 69 MB
    _sql(db, "UPDATE trial_user_attributes SET value_json=? WHERE key='termination' AND trial_id=2", json.dumps(huge))
    code, out, err = run_cli(capfd, "trials", "--storage", str(db))
    assert (code, err) == (0, "")
    assert len(out) < 10_000
    assert out.count("x") == 79 and "…" in out  # folded over a few lines of its column
    code, out, _ = run_cli(capfd, "trials", "--storage", str(db), "--json")
    assert code == 0
    assert json.loads(out)[1]["termination"] == huge


# -- a study on a read-only filesystem ----------------------------------------------------------------
@pytest.mark.parametrize(
    ("args", "code"),
    [
        (["trials"], 0),
        (["studies"], 0),
        (["report", "--format", "md", "--no-figures"], 0),
        (["optimize", "trot", "--trials", "4", *FAKE], 2),
    ],
    ids=["trials", "studies", "report", "optimize"],
)
def test_readers_read_a_study_in_a_read_only_folder(db: Path, tmp_path: Path, args: list[str], code: int) -> None:
    folder = db.parent
    if args[0] == "report":
        args = [*args, "--out", str(tmp_path.parent / f"{tmp_path.name}-report")]
    before = _digest(db)
    folder.chmod(0o555)  # WAL needs its -shm side file even to read: "attempt to write a readonly database"
    try:
        command = [*_without_root_powers(), *bertctl_command(*args, "--storage", str(db))]
        proc = subprocess.run(command, capture_output=True, text=True, timeout=120)
    finally:
        folder.chmod(0o755)
    assert proc.returncode == code, proc.stderr
    if code:
        assert "readonly database" in _one_line(proc.stderr)
    else:
        assert "error" not in proc.stderr
    assert sorted(p.name for p in folder.iterdir()) == ["s.db"]
    assert _digest(db) == before


# -- hostile rows in a valid Optuna schema ------------------------------------------------------------
_DEEP = "[" * 100_000 + "]" * 100_000  # RecursionError in json.loads
HOSTILE_ROWS = {
    "bad_json_attribute": "UPDATE trial_user_attributes SET value_json='{no' WHERE key='speed_mps' AND trial_id=2",
    "unknown_state": "UPDATE trials SET state='EXPLODED' WHERE trial_id=2",
    "date_yesterday": "UPDATE trials SET datetime_start='yesterday' WHERE trial_id=2",
    "unknown_distribution": 'UPDATE trial_params SET distribution_json=\'{"name": "Bogus", "attributes": {}}\' '
    "WHERE trial_id=2",
    "nan_value": "UPDATE trial_values SET value=NULL WHERE trial_id=2",  # SQLite stores NaN as NULL
    "text_value": "UPDATE trial_values SET value='abc' WHERE trial_id=2",
    "deep_attribute": f"UPDATE trial_user_attributes SET value_json='{_DEEP}' WHERE key='speed_mps' AND trial_id=2",
}
STUDY_ROWS = {
    "bad_json_study_attribute": "UPDATE study_user_attributes SET value_json='{bad' WHERE key='bertctl_gait'",
    "deep_config": f"UPDATE bertctl_study_meta SET value_json='{_DEEP}' WHERE key='config'",
}
WRITERS = {
    "export": ["export", "--out", "x.toml"],
    "evaluate": ["evaluate", "--top", "1", "--episodes", "1", *FAKE],
    "optimize": ["optimize", "trot", "--trials", "5", *FAKE],
}


@pytest.mark.parametrize("case", HOSTILE_ROWS)
def test_listings_show_an_unreadable_trial_and_go_on(db: Path, case: str, capfd: pytest.CaptureFixture[str]) -> None:
    _sql(db, HOSTILE_ROWS[case])
    code, out, err = run_cli(capfd, "trials", "--storage", str(db), "--json")
    assert (code, err) == (0, ""), err
    rows = json.loads(out)
    assert [r["state"] for r in rows] == ["COMPLETE", "unreadable", "COMPLETE"]
    assert rows[1]["number"] == 1 and rows[1]["note"]
    code, out, err = run_cli(capfd, "trials", "--storage", str(db))
    assert (code, err) == (0, "") and "unreadable" in out
    code, out, err = run_cli(capfd, "studies", "--storage", str(db), "--json")
    assert (code, err) == (0, "")
    assert [(r["study"], r["complete"], r["unreadable"]) for r in json.loads(out)] == [("trot", 2, 1)]


def test_a_study_attribute_that_is_not_json_is_an_unreadable_study(db: Path, capfd: pytest.CaptureFixture[str]) -> None:
    _sql(db, STUDY_ROWS["bad_json_study_attribute"])
    code, out, err = run_cli(capfd, "studies", "--storage", str(db), "--json")
    assert (code, err) == (0, "")
    assert [(r["study"], r["gait"]) for r in json.loads(out)] == [("trot", "unreadable")]
    code, out, err = run_cli(capfd, "trials", "--storage", str(db), "--json")
    assert (code, err) == (0, "") and len(json.loads(out)) == 3


@pytest.mark.parametrize(
    ("case", "command"),
    # export reads no configuration: a deep one does not stop it
    [(c, w) for c in [*HOSTILE_ROWS, *STUDY_ROWS] for w in WRITERS if (c, w) != ("deep_config", "export")],
)
def test_a_study_with_an_unreadable_row_is_refused_in_one_line(
    db: Path,
    tmp_path: Path,
    case: str,
    command: str,
    capfd: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)
    _sql(db, {**HOSTILE_ROWS, **STUDY_ROWS}[case])
    before = _digest(db)
    code, _, err = run_cli(capfd, *WRITERS[command], "--storage", str(db))
    assert code == 2, err
    assert "the study 'trot' holds an unreadable row: " in _one_line(err)
    assert _digest(db) == before
    assert not (tmp_path / "x.toml").exists()
