"""Storage errors keep their exit codes apart: a storage that cannot be used as given is a
``StorageError`` (exit 2, the file untouched), a fault while running a ``StorageFault`` (exit 1);
either is one line on stderr, and no command leaves its storage open when it raises."""

from __future__ import annotations

import contextlib
import os
import sqlite3
import subprocess
from collections.abc import Iterator
from pathlib import Path

import optuna
import pytest
from sqlalchemy.exc import IntegrityError, OperationalError

from bertctl.errors import ConfigError, DuplicateKeyError, StorageError, StorageFault, StudyError
from bertctl.study.storage import opened_storage, sqlite_timeout_s, storage_fault
from tests.conftest import bertctl_command

# Every command that opens a storage, with what it needs besides ``--storage``.
COMMANDS = {
    "optimize": ["optimize", "trot", "--trials", "1"],
    "evaluate": ["evaluate", "--top", "1", "--episodes", "1"],
    "trials": ["trials"],
    "studies": ["studies"],
    "report": ["report", "--format", "md"],
}


def _run(args: list[str], tmp_path: Path, timeout_s: str = "60") -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "BERTCTL_SQLITE_TIMEOUT_S": timeout_s}
    command = bertctl_command(*args)
    if args[0] == "report":
        command += ["--out", str(tmp_path / "report")]
    return subprocess.run(command, capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path)


def _one_line(proc: subprocess.CompletedProcess[str]) -> str:
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    return lines[0]


@contextlib.contextmanager
def _locked(db: Path) -> Iterator[None]:
    """Another process's write transaction on ``db``, held until the block ends."""
    holder = sqlite3.connect(db, isolation_level=None, timeout=0.1)
    try:
        holder.execute("BEGIN EXCLUSIVE")
        yield
    finally:
        holder.rollback()
        holder.close()


def _study_db(db: Path, *, wal: bool) -> None:
    """A storage with one study "s" for the trot gait: made by bertctl (WAL) or by Optuna alone
    (rollback journal, where a writer also locks readers out)."""
    if wal:
        with opened_storage(str(db)) as storage:
            optuna.create_study(study_name="s", storage=storage).set_user_attr("bertctl_gait", "trot")
        return
    storage = optuna.storages.RDBStorage(f"sqlite:///{db}")
    optuna.create_study(study_name="s", storage=storage).set_user_attr("bertctl_gait", "trot")
    storage.engine.dispose()


# -- a fault while running: exit 1 ----------------------------------------------------------------
@pytest.mark.parametrize(
    ("command", "wal"),
    [("optimize", True), ("optimize", False), ("trials", False), ("studies", False), ("evaluate", False)],
)
def test_a_database_locked_past_the_timeout_exits_1_with_one_line(tmp_path: Path, command: str, wal: bool) -> None:
    db = tmp_path / "s.db"
    _study_db(db, wal=wal)
    with _locked(db):
        proc = _run([*COMMANDS[command], "--storage", str(db)], tmp_path, timeout_s="0.3")
    assert proc.returncode == 1, proc.stderr
    line = _one_line(proc)
    assert "database is locked" in line and "0.3 s timeout" in line, line


def test_the_lock_lifted_the_same_command_works(tmp_path: Path) -> None:
    db = tmp_path / "s.db"
    _study_db(db, wal=False)
    proc = _run([*COMMANDS["trials"], "--storage", str(db), "--json"], tmp_path, timeout_s="0.3")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def test_a_database_error_while_running_is_a_fault_and_the_storage_is_closed(tmp_path: Path) -> None:
    db = tmp_path / "s.db"
    _study_db(db, wal=True)
    with pytest.raises(StorageFault, match="database is locked"), opened_storage(str(db)) as storage:
        storage.get_all_studies()  # a connection in use, as in a command
        raise OperationalError("INSERT ...", {}, sqlite3.OperationalError("database is locked"))
    assert not (tmp_path / "s.db-wal").exists()  # closed: the write-ahead log is folded back


# -- a storage that cannot be used as given: exit 2, the file untouched ---------------------------
@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_a_missing_folder_exits_2_with_one_line(tmp_path: Path, command: str) -> None:
    db = tmp_path / "nowhere" / "s.db"
    proc = _run([*COMMANDS[command], "--storage", str(db)], tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert "does not exist" in _one_line(proc)
    assert not db.parent.exists()


@pytest.mark.parametrize("command", sorted(COMMANDS))
@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"my lab notes\n", "is not an SQLite database"),
        (b"SQLite format 3\x00" + bytes(range(256)) * 8, "cannot read"),  # the header, then garbage
    ],
    ids=["text", "corrupt"],
)
def test_a_file_that_is_not_a_usable_database_exits_2_and_is_left_alone(
    tmp_path: Path, command: str, content: bytes, message: str
) -> None:
    db = tmp_path / "notes.db"
    db.write_bytes(content)
    proc = _run([*COMMANDS[command], "--storage", str(db)], tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert message in _one_line(proc)
    assert db.read_bytes() == content
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.db"]


# -- the sorting itself -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("message", "kind"),
    [
        ("database is locked", StorageFault),
        ("database or disk is full", StorageFault),
        ("disk I/O error", StorageFault),
        ("attempt to write a readonly database", StorageError),
        ("file is not a database", StorageError),
        ("database disk image is malformed", StorageError),
    ],
)
def test_database_errors_while_running_are_sorted_by_what_they_mean(message: str, kind: type) -> None:
    error = storage_fault(OperationalError("SELECT 1", {}, sqlite3.OperationalError(message)))
    assert type(error) is kind and message in str(error)
    assert "\n" not in str(error)


def test_a_key_taken_meanwhile_is_a_duplicate_key_error() -> None:
    error = storage_fault(IntegrityError("INSERT ...", {}, sqlite3.IntegrityError("UNIQUE constraint failed")))
    assert isinstance(error, DuplicateKeyError) and error.exit_code == 1


def test_exit_codes_of_the_two_kinds() -> None:
    assert StorageError.exit_code == 2 and StorageFault.exit_code == 1


def test_the_sqlite_timeout_is_configurable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("BERTCTL_SQLITE_TIMEOUT_S", raising=False)
    assert sqlite_timeout_s() == 60
    monkeypatch.setenv("BERTCTL_SQLITE_TIMEOUT_S", "0.5")
    assert sqlite_timeout_s() == 0.5
    for bad in ("soon", "-1", "nan"):
        monkeypatch.setenv("BERTCTL_SQLITE_TIMEOUT_S", bad)
        with pytest.raises(ConfigError, match="BERTCTL_SQLITE_TIMEOUT_S"):
            sqlite_timeout_s()


# -- no storage left open when a command raises ---------------------------------------------------
def test_commands_that_raise_close_their_storage(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from bertctl.optimize import EvaluateRequest, OptimizeRequest, evaluate, optimize
    from bertctl.report import ReportRequest, build_report
    from bertctl.study import list_trials
    from bertctl.study import storage as storage_module

    db = tmp_path / "s.db"
    _study_db(db, wal=True)
    opened: list[object] = []
    closed: list[object] = []
    open_storage, close_storage = storage_module.open_storage, storage_module.close_storage

    def counted_open(*args: object, **kwargs: object) -> object:
        opened.append(open_storage(*args, **kwargs))
        return opened[-1]

    def counted_close(storage: object) -> None:
        closed.append(storage)
        close_storage(storage)

    monkeypatch.setattr(storage_module, "open_storage", counted_open)
    monkeypatch.setattr(storage_module, "close_storage", counted_close)
    failing = [
        lambda: list_trials(str(db), "missing", None),
        lambda: evaluate(EvaluateRequest(study="missing", storage=str(db))),
        lambda: build_report(ReportRequest(studies=("missing",), storage=str(db), out=tmp_path / "r")),
        lambda: optimize(OptimizeRequest(gait="pronk", trials=1, storage=str(db), study="s")),  # a trot study
    ]
    for call in failing:
        with pytest.raises(StudyError):
            call()
    assert len(opened) == len(failing) and closed == opened
