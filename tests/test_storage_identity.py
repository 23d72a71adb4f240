"""A storage that fails under a running ``optimize`` (issue 30, item 4): the disk fills up (a file
size limit, ``ulimit -f``), or the study file is replaced underneath it (``mv``). Either is one
line (exit 1) and no traceback; nothing is claimed as stored that is not, and no trial stays
RUNNING for good.

CPython ignores SIGXFSZ, so under ``ulimit -f`` a write past the limit fails (EFBIG: SQLite's
"disk I/O error") rather than killing the process.
"""

from __future__ import annotations

import hashlib
import os
import resource
import shutil
import sqlite3
import subprocess
import time
from contextlib import closing
from pathlib import Path

import pytest

from tests.conftest import bertctl_command
from tests.test_storage_hostile import db, made  # noqa: F401 - the fixtures

FAKE = ("--backend", "fake")


def _states(path: Path) -> list[str]:
    with closing(sqlite3.connect(f"file:{path}?mode=ro", uri=True)) as connection:
        return [state for (state,) in connection.execute("SELECT state FROM trials ORDER BY number")]


def _error_line(stderr: str) -> str:
    """The one error line; every other line on stderr is optimize's progress."""
    assert "Traceback" not in stderr, stderr
    errors = [line for line in stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, stderr
    assert all(line.startswith(("error:", "optimize trot:")) for line in stderr.splitlines()), stderr
    return errors[0]


@pytest.mark.parametrize("n_jobs", ["1", "2"])  # 2: each spawned worker printed its traceback
def test_a_full_disk_during_optimize_is_one_line_and_no_trial_stays_running(db: Path, n_jobs: str) -> None:  # noqa: F811
    limit = db.stat().st_size + 100_000  # the write-ahead log reaches it within a few trials

    def file_size_limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    command = bertctl_command("optimize", "trot", "--trials", "200", "--n-jobs", n_jobs, *FAKE, "--storage", str(db))
    # before: a heartbeat thread's traceback, "AssertionError: Should not reach.", a RUNNING trial
    proc = subprocess.run(command, capture_output=True, text=True, timeout=300, preexec_fn=file_size_limit)
    assert proc.returncode == 1, proc.stderr
    line = _error_line(proc.stderr)
    assert "disk I/O error" in line and "runs again next time" in line
    complete = _states(db).count("COMPLETE")
    again = bertctl_command("optimize", "trot", "--trials", str(complete + 1), *FAKE, "--storage", str(db))
    assert subprocess.run(again, capture_output=True, text=True, timeout=300).returncode == 0
    assert "RUNNING" not in _states(db)


def test_a_study_file_replaced_during_optimize_stops_it_in_one_line(db: Path, tmp_path: Path) -> None:  # noqa: F811
    other = tmp_path / "other.db"
    shutil.copy(db, other)
    digest = hashlib.sha256(other.read_bytes()).digest()
    command = bertctl_command("optimize", "trot", "--trials", "200", *FAKE, "--storage", str(db))
    proc = subprocess.Popen(command, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 240
        while _states(db).count("COMPLETE") < 5 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        os.replace(other, db)  # mv other.db s.db: before, exit 0, "200/200 trials", a malformed file
        _, stderr = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 1, stderr
    line = _error_line(stderr)
    assert f"the study file {db} was replaced or removed while this command ran" in line
    assert "nothing more written" in line
    assert hashlib.sha256(db.read_bytes()).digest() == digest  # the new file untouched...
    with closing(sqlite3.connect(db)) as connection:  # ... and no write-ahead log of the old one laid on it
        assert connection.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
    assert _states(db) == ["COMPLETE"] * 3


def test_a_heartbeat_the_storage_refuses_is_skipped_without_a_traceback(
    db: Path,  # noqa: F811
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import optuna
    from sqlalchemy.exc import OperationalError

    from bertctl.study.storage import opened_storage

    def disk_full(self: object, trial_id: int) -> None:
        raise OperationalError("UPDATE trial_heartbeats", {}, sqlite3.OperationalError("database or disk is full"))

    with opened_storage(str(db), heartbeat=False) as storage:  # ask() warns of heartbeats outside optimize
        trial = optuna.load_study(study_name="trot", storage=storage).ask()
        monkeypatch.setattr(optuna.storages.RDBStorage, "record_heartbeat", disk_full)
        storage.record_heartbeat(trial._trial_id)  # Optuna's heartbeat thread died with a traceback
