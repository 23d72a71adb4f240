"""Hardening of the study database (issue 14, items 4-7, 9 and 10; issue 13, item 7): orphan
trials, concurrent writers, files that are not study databases, empty names, damaged, locked
and read-only files, and what a study keeps outside Optuna's attributes.

Everything runs on the fake robot: these tests are about the tooling, not the robot. Each
break the issue lists has a test here; docs/reliability.md ("Storage and studies") points back.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import logging
import os
import shutil
import sqlite3
import subprocess
import sys
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import closing, contextmanager
from pathlib import Path

import optuna
import pytest
from optuna.trial import FrozenTrial, TrialState

from bertctl.errors import ConfigError, StorageError
from bertctl.hardware.protocol import ProtocolError
from bertctl.optimize import EvaluateRequest, OptimizeRequest, evaluate, optimize
from bertctl.study import sqlite_file
from bertctl.study.episodes import EVAL_SEED_BASE, candidate_stats, claim_episode
from bertctl.study.metadata import optimized_cpg, study_config, study_invocations
from bertctl.study.optuna_study import reap_dead_trials
from bertctl.study.storage import opened_storage, resolve_storage_url, session_scope
from tests.conftest import bertctl_command

FAKE = ("--backend", "fake")


def _run(
    *args: str, timeout: float = 120, env: dict[str, str] | None = None, **kw: object
) -> subprocess.CompletedProcess:
    return subprocess.run(
        bertctl_command(*args), capture_output=True, text=True, timeout=timeout, env=env or dict(os.environ), **kw
    )


def _one_line(proc: subprocess.CompletedProcess) -> str:
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    return lines[0]


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _siblings(path: Path) -> list[str]:
    return sorted(p.name for p in path.parent.iterdir() if p.name.startswith(path.name) and p != path)


def _study(db: Path, name: str = "trot") -> optuna.Study:
    return optuna.load_study(study_name=name, storage=f"sqlite:///{db}")


@pytest.fixture(scope="module")
def base_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A trot study with 4 finished trials (read-only: tests copy it)."""
    db = tmp_path_factory.mktemp("base") / "base.db"
    optimize(OptimizeRequest(gait="trot", trials=4, storage=str(db), backend="fake", command_line="bertctl optimize"))
    return db


@pytest.fixture
def db(base_db: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "study.db"
    shutil.copy(base_db, copy)
    return copy


# -- 4. a kill between Optuna's trial creation and its first heartbeat -------------------------
def _orphan(db: Path, age_s: float, *, heartbeat: bool = False) -> int:
    """A RUNNING trial as a process killed right after Optuna created it leaves it: no
    attributes, no heartbeat row; started ``age_s`` ago. Returns its number."""
    storage = optuna.storages.RDBStorage(f"sqlite:///{db}")
    template = FrozenTrial(
        number=-1,
        state=TrialState.RUNNING,
        value=None,
        datetime_start=dt.datetime.now() - dt.timedelta(seconds=age_s),
        datetime_complete=None,
        params={},
        distributions={},
        user_attrs={},
        system_attrs={},
        intermediate_values={},
        trial_id=-1,
    )
    trial_id = storage.create_new_trial(storage.get_study_id_from_name("trot"), template_trial=template)
    if heartbeat:
        storage.record_heartbeat(trial_id)
    number = storage.get_trial(trial_id).number
    storage.engine.dispose()
    return number


def test_an_orphan_trial_is_reaped_and_optimize_finishes(db: Path) -> None:
    orphan = _orphan(db, age_s=60)
    proc = _run("optimize", "trot", "--trials", "5", "--storage", str(db), *FAKE, "--json", timeout=60)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["reaped_trials"] == [orphan]
    assert summary["complete"] == 5 and summary["running"] == 0
    assert _study(db).trials[orphan].state == TrialState.FAIL


def test_the_orphan_rule_leaves_live_trials_alone(db: Path) -> None:
    young = _orphan(db, age_s=0)  # a trial Optuna has just created, its heartbeat due any moment
    beating = _orphan(db, age_s=60, heartbeat=True)  # a live worker's, before it set ``worker``
    with opened_storage(str(db)) as storage:
        study = optuna.load_study(study_name="trot", storage=storage)
        assert reap_dead_trials(study) == []
        states = {t.number: t.state for t in study.get_trials()}
    assert states[young] == states[beating] == TrialState.RUNNING


def test_on_postgresql_an_orphan_is_reaped_by_how_long_it_was_seen(
    postgres_url: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    from bertctl.study import optuna_study

    name = f"orphan-{os.getpid()}"
    optimize(OptimizeRequest(gait="trot", trials=1, storage=postgres_url, study=name, backend="fake"))
    with opened_storage(postgres_url) as storage:
        study = optuna.load_study(study_name=name, storage=storage)
        with warnings.catch_warnings():  # "heartbeats are for Study.optimize": this trial never beats
            warnings.simplefilter("ignore", UserWarning)
            orphan = study.ask().number  # no worker attribute, no heartbeat; other hosts' clocks may differ
        assert reap_dead_trials(study) == []  # first seen now
        monkeypatch.setattr(optuna_study, "GRACE_PERIOD_S", 0.2)
        time.sleep(0.3)
        assert reap_dead_trials(study) == [orphan]


# -- 5. two evaluate runs at once ---------------------------------------------------------------
def test_two_evaluate_runs_at_once_store_distinct_seeds(db: Path) -> None:
    args = ("evaluate", "--top", "1", "--episodes", "8", "--storage", str(db), *FAKE)
    procs = [subprocess.Popen(bertctl_command(*args), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE) for _ in "ab"]
    errors = [p.communicate(timeout=180)[1] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], errors
    with closing(sqlite3.connect(db)) as connection:
        rows = connection.execute("SELECT candidate, episode_index, seed FROM bertctl_episodes").fetchall()
        claims = connection.execute("SELECT count(*) FROM bertctl_episode_claims").fetchone()[0]
    by_candidate: dict[str, list[tuple[int, int]]] = {}
    for candidate, index, seed in rows:
        by_candidate.setdefault(candidate, []).append((index, seed))
    assert len(by_candidate) == 2
    for episodes in by_candidate.values():
        assert len(episodes) == 16 and len({seed for _, seed in episodes}) == 16
        assert all(seed == EVAL_SEED_BASE + index for index, seed in episodes)
    assert claims == 0


def test_a_claim_left_by_a_dead_process_is_skipped_and_never_counted(db: Path) -> None:
    with opened_storage(str(db)) as storage:
        engine = storage.engine
        assert claim_episode(engine, "trot", "hand-tuned").index == 0  # and then the process died
        evaluate(EvaluateRequest(storage=str(db), top=1, episodes=2, backend="fake"))
        with session_scope(engine) as session:
            stats = candidate_stats(session, "trot", "hand-tuned", None, {}, None)
        assert stats.objective.n == 2  # the claim is no episode
        with closing(sqlite3.connect(db)) as connection:
            seeds = connection.execute("SELECT seed FROM bertctl_episodes WHERE candidate = 'hand-tuned'").fetchall()
        assert sorted(s for (s,) in seeds) == [EVAL_SEED_BASE + 1, EVAL_SEED_BASE + 2]


# -- 6. files that are not bertctl/Optuna databases ---------------------------------------------
def _foreign(path: Path, *tables: str) -> Path:
    with closing(sqlite3.connect(path)) as connection:
        for table in tables:
            connection.execute(f"CREATE TABLE {table}")
        connection.commit()
    return path


@pytest.mark.parametrize(
    "tables",
    [("studies(id INTEGER PRIMARY KEY, title TEXT)", "authors(name TEXT)"), ("studies(id INTEGER, title TEXT)",)],
    ids=["studies-and-more", "only-studies"],
)
def test_a_foreign_database_with_a_studies_table_is_left_alone(tmp_path: Path, tables: tuple[str, ...]) -> None:
    foreign = _foreign(tmp_path / "lab.db", *tables)
    before = _digest(foreign)
    proc = _run("optimize", "trot", "--trials", "1", "--storage", str(foreign), *FAKE)
    assert proc.returncode == 2, proc.stderr
    assert "of something else" in _one_line(proc)
    assert _digest(foreign) == before and _siblings(foreign) == []


def test_an_optuna_database_with_a_table_of_ones_own_is_used(db: Path) -> None:
    _foreign(db, "my_notes(text TEXT)")
    assert resolve_storage_url(str(db)).endswith(str(db))


@pytest.mark.parametrize("command", ["optimize", "trials"])
def test_a_zero_byte_file_is_bad_input(tmp_path: Path, command: str) -> None:
    empty = tmp_path / "empty.db"
    empty.touch()
    args = ["optimize", "trot", "--trials", "1", *FAKE] if command == "optimize" else ["trials"]
    proc = _run(*args, "--storage", str(empty))
    assert proc.returncode == 2, proc.stderr
    line = _one_line(proc)
    assert "empty file (0 bytes)" in line and "delete it" in line
    assert empty.stat().st_size == 0 and _siblings(empty) == []


# -- 7. empty names ------------------------------------------------------------------------------
@pytest.fixture
def home(tmp_path: Path) -> dict[str, str]:
    """An environment whose project (``BERTCTL_HOME``) is a copy: a regression writes there."""
    project = tmp_path / "project"
    shutil.copytree(Path(__file__).parents[1] / "studies", project / "studies", ignore=shutil.ignore_patterns("*.db*"))
    return {**os.environ, "BERTCTL_HOME": str(project)}


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["optimize", "trot", "--trials", "1", *FAKE, "--storage", ""], "--storage is empty"),
        (["trials", "--storage", ""], "--storage is empty"),
        (["optimize", "trot", "--trials", "1", *FAKE, "--study", ""], "--study is empty"),
        (["trials", "--study", ""], "--study is empty"),
        (["evaluate", *FAKE, "--study", ""], "--study is empty"),
    ],
    ids=["optimize-storage", "trials-storage", "optimize-study", "trials-study", "evaluate-study"],
)
def test_empty_names_are_bad_input(home: dict[str, str], args: list[str], message: str) -> None:
    proc = _run(*args, env=home)
    assert proc.returncode == 2, proc.stderr
    assert message in _one_line(proc)
    assert list((Path(home["BERTCTL_HOME"]) / "studies").glob("*.db*")) == []


def test_empty_names_are_refused_by_the_library() -> None:
    with pytest.raises(StorageError, match="--storage is empty"):
        resolve_storage_url(" ")
    with pytest.raises(ConfigError, match="--study is empty"):
        OptimizeRequest(gait="trot", trials=1, study="")
    with pytest.raises(ConfigError, match="--study is empty"):
        EvaluateRequest(study="")


# -- 9. one line instead of a traceback ----------------------------------------------------------
def _without_root_powers() -> list[str]:
    """argv prefix that makes root obey file permissions (no CAP_DAC_OVERRIDE)."""
    if os.geteuid() != 0:
        return []
    if shutil.which("setpriv") is None:
        pytest.skip("running as root without setpriv: a read-only file would be writable")
    return ["setpriv", "--bounding-set", "-dac_override,-dac_read_search,-fowner", "--"]


@pytest.mark.parametrize(
    ("args", "code"),
    [
        (["optimize", "trot", "--trials", "5", *FAKE], 2),
        (["evaluate", "--top", "1", "--episodes", "1", *FAKE], 2),
        (["trials"], 0),
        (["report", "--format", "md", "--no-figures"], 0),
    ],
    ids=["optimize", "evaluate", "trials", "report"],
)
def test_a_read_only_file_is_read_or_refused_in_one_line(db: Path, tmp_path: Path, args: list[str], code: int) -> None:
    db.chmod(0o444)
    before = _digest(db)
    if args[0] == "report":
        args = [*args, "--out", str(tmp_path / "report")]
    command = [*_without_root_powers(), *bertctl_command(*args, "--storage", str(db))]
    proc = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert proc.returncode == code, proc.stderr
    if code:
        assert "readonly database" in _one_line(proc)
    assert _digest(db) == before


def _damage(db: Path, page: int) -> None:
    with closing(sqlite3.connect(db)) as connection:
        size = connection.execute("PRAGMA page_size").fetchone()[0]
    with open(db, "r+b") as handle:
        handle.seek((page - 1) * size)
        handle.write(b"\x5a" * size)


@pytest.mark.parametrize("where", ["middle", "last"])
def test_a_damaged_page_is_found_before_anything_writes(db: Path, where: str) -> None:
    with closing(sqlite3.connect(db)) as connection:
        pages = connection.execute("PRAGMA page_count").fetchone()[0]
    _damage(db, pages // 2 if where == "middle" else pages)
    before = _digest(db)
    proc = _run("optimize", "trot", "--trials", "6", "--storage", str(db), *FAKE)
    assert proc.returncode == 2, proc.stderr
    assert "is damaged" in _one_line(proc)
    assert _digest(db) == before


@pytest.mark.parametrize("side_file", [True, False])
def test_a_read_only_failure_on_a_study_with_a_wal_is_read_again_read_write(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, side_file: bool
) -> None:
    path = tmp_path / "killed.db"
    sqlite_file.create_sqlite_file(path)
    with closing(sqlite3.connect(path)) as connection:
        connection.execute("CREATE TABLE trials (trial_id INTEGER, number INTEGER, study_id INTEGER, state TEXT)")
        connection.commit()
    wal = path.with_name(path.name + "-wal")
    if side_file:
        wal.write_bytes(b"")  # an empty -wal: SQLite reads the file as it is
    else:
        wal.unlink(missing_ok=True)
    real_connect, uris = sqlite3.connect, []

    def connect(database: str, *args: object, **kwargs: object) -> sqlite3.Connection:
        uris.append(database)
        if "mode=ro" in database:  # as a read-only connection on a stale -shm index answers
            raise sqlite3.DatabaseError("database disk image is malformed")
        return real_connect(database, *args, **kwargs)

    monkeypatch.setattr(sqlite_file.sqlite3, "connect", connect)
    if side_file:
        sqlite_file.check_integrity(path)  # the read-write read says ok: the study is usable
        assert [u.split("?")[1] for u in uris] == ["mode=ro", "mode=rw"]
    else:
        with pytest.raises(StorageError, match="is damaged"):  # no -wal: nothing a writer would rebuild
            sqlite_file.check_integrity(path)
        assert [u.split("?")[1] for u in uris] == ["mode=ro"]


@contextmanager
def _exclusive(db: Path) -> Iterator[Callable[[], None]]:
    """Another connection's ``BEGIN EXCLUSIVE`` on ``db``, held until the function it yields
    is called (at the latest on leaving): the test releases it once the wait was announced, so
    no margin of time decides the outcome."""
    holder = sqlite3.connect(db, isolation_level=None, timeout=0.1, check_same_thread=False)
    holder.execute("BEGIN EXCLUSIVE")
    guard = threading.Lock()

    def release() -> None:
        with guard:
            if holder.in_transaction:
                holder.rollback()

    try:
        yield release
    finally:
        release()
        holder.close()


def _stderr_until(proc: subprocess.Popen, needle: str, seen: threading.Event) -> tuple[list[str], list[float]]:
    """Read ``proc``'s stderr on a thread; ``seen`` is set when a line holds ``needle``. The lines,
    and the monotonic times at which such lines arrived, both filled as they come."""
    lines: list[str] = []
    arrivals: list[float] = []

    def read() -> None:
        for line in proc.stderr:
            lines.append(line)
            if needle in line:
                arrivals.append(time.monotonic())
                seen.set()

    threading.Thread(target=read, daemon=True).start()
    return lines, arrivals


def test_a_long_wait_for_a_lock_is_announced_once(db: Path) -> None:
    """optimize on a WAL file (readers pass, writers wait): the wait is said on stderr, once,
    ``LOCK_NOTICE_S`` into the wait (so no sooner after the command started), and the command
    finishes when the lock goes."""
    command = bertctl_command("optimize", "trot", "--trials", "4", "--storage", str(db), *FAKE, "--json")
    announced = threading.Event()
    with _exclusive(db) as release:
        started = time.monotonic()
        proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            lines, arrivals = _stderr_until(proc, "waiting for", announced)
            announced.wait(timeout=120)  # a loaded machine takes longer to start: held until said
            release()
            proc.wait(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    stderr = "".join(lines)
    assert proc.returncode == 0, stderr
    waiting = [line for line in lines if "waiting for" in line]
    assert len(waiting) == 1 and "another process holds a lock" in waiting[0], stderr
    assert arrivals[0] - started >= sqlite_file.LOCK_NOTICE_S


class _OnNotice(logging.Handler):
    """The lock-wait notices logged, each calling ``then`` as it is logged."""

    def __init__(self, then: Callable[[], None]) -> None:
        super().__init__(logging.WARNING)
        self.then, self.notices = then, []

    def emit(self, record: logging.LogRecord) -> None:
        if "waiting for" in record.getMessage():
            self.notices.append(record.created)
            self.then()


def test_a_reader_announces_its_wait_too(db: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The notice comes ``LOCK_NOTICE_S`` after the read began to wait (the lock is let go at the
    notice, so none is missed however slow the machine)."""
    from bertctl.study import list_trials

    with closing(sqlite3.connect(db)) as connection:
        connection.execute("PRAGMA journal_mode=DELETE")  # a rollback journal: a writer locks readers out
    monkeypatch.setattr(sqlite_file, "LOCK_NOTICE_S", 0.2)
    monkeypatch.setattr(sqlite_file, "_told_waiting", False)
    logger = logging.getLogger(sqlite_file.__name__)
    with _exclusive(db) as release:
        notice = _OnNotice(release)
        logger.addHandler(notice)
        try:
            asked = time.time()
            rows = list_trials(str(db), None, None)
        finally:
            logger.removeHandler(notice)
    assert len(rows) == 4
    assert len(notice.notices) == 1 and notice.notices[0] - asked >= 0.2


def test_a_5000_character_gait_name_is_one_short_line() -> None:
    proc = _run("optimize", "a" * 5000, *FAKE)
    assert proc.returncode == 2, proc.stderr
    line = _one_line(proc)
    assert "unknown gait" in line and len(line) < 200


# -- 10. several optimize runs starting together -------------------------------------------------
def test_optimize_runs_starting_together_on_a_new_file_all_finish_and_all_are_recorded(tmp_path: Path) -> None:
    db = tmp_path / "new.db"
    args = ("optimize", "trot", "--trials", "2", "--storage", str(db), *FAKE)
    procs = [
        subprocess.Popen(bertctl_command(*args, "--seed", str(seed)), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        for seed in range(5)
    ]
    errors = [p.communicate(timeout=180)[1].decode() for p in procs]
    assert [p.returncode for p in procs] == [0] * 5, errors
    study = _study(db)
    assert len(study_invocations(study)) == 5  # one row each: none overwrote another's entry
    assert sum(t.state == TrialState.COMPLETE for t in study.trials) >= 2


def test_a_malformed_robot_is_refused_before_anything_is_written(db: Path) -> None:
    with pytest.raises(ProtocolError, match="HOST:PORT"):
        OptimizeRequest(gait="trot", trials=5, backend="hardware", robot="robot:port")
    before = _digest(db)
    proc = _run("optimize", "trot", "--trials", "5", "--backend", "hardware", "--robot", "x:y", "--storage", str(db))
    assert proc.returncode == 2, proc.stderr
    assert "HOST:PORT" in _one_line(proc)
    assert _digest(db) == before


# -- issue 13, item 7: the Optuna ecosystem ----------------------------------------------------
def test_optuna_studies_prints_a_short_line_per_study(db: Path) -> None:
    optimize(OptimizeRequest(gait="pronk", trials=2, storage=str(db), backend="fake"))
    evaluate(EvaluateRequest(storage=str(db), study="trot", top=1, episodes=1, backend="fake"))
    optuna_cli = Path(sys.executable).with_name("optuna")
    proc = subprocess.run(
        [str(optuna_cli), "studies", "--storage", f"sqlite:///{db}"], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0, proc.stderr
    rows = [line for line in proc.stdout.splitlines() if "trot" in line or "pronk" in line]
    assert len(rows) == 2 and all(len(row) < 300 for row in rows), proc.stdout
    assert _study(db, "pronk").metric_names == ["pronk_reward"]
    assert _study(db).metric_names == ["speed_mps"]


def _make_schema_2(db: Path) -> dict[str, object]:
    """Turn a study into what bertctl wrote before schema 3: everything in study attributes."""
    storage = optuna.storages.RDBStorage(f"sqlite:///{db}")
    study = optuna.load_study(study_name="trot", storage=storage)
    legacy = {
        "bertctl_invocations": study_invocations(study),
        "bertctl_config": study_config(study),
        "bertctl_version": "0.9",
        "bertctl_optimized_cpg": {"candidate": "trial-1", "trial_number": 1, "params": {}, "episodes": 5},
    }
    for key, value in legacy.items():
        study.set_user_attr(key, value)
    storage.engine.dispose()  # its last connection: the write-ahead log goes into the file
    with closing(sqlite3.connect(db)) as connection:
        connection.execute("DELETE FROM bertctl_invocations")
        connection.execute("DELETE FROM bertctl_study_meta")
        connection.execute("UPDATE bertctl_meta SET value = '2' WHERE key = 'schema_version'")
        connection.commit()
    return legacy


def test_an_older_file_is_read_as_it_is_and_migrated_on_the_first_write(db: Path) -> None:
    from bertctl.study import list_studies

    legacy = _make_schema_2(db)
    before = _digest(db)
    assert list_studies(str(db))[0]["optimized"] == "trial-1"  # readers accept the attributes
    assert study_invocations(_study(db)) == legacy["bertctl_invocations"]
    assert _digest(db) == before  # and write nothing
    optimize(OptimizeRequest(gait="trot", trials=5, storage=str(db), backend="fake", command_line="again"))
    study = _study(db)
    assert study.user_attrs == {"bertctl_gait": "trot"}
    history = study_invocations(study)
    assert [h["command_line"] for h in history] == ["bertctl optimize", "again"]
    assert study_config(study) == legacy["bertctl_config"]
    assert optimized_cpg(study) == legacy["bertctl_optimized_cpg"]
    with closing(sqlite3.connect(db)) as connection:
        assert connection.execute("SELECT value FROM bertctl_meta").fetchone()[0] == "3"


def test_trials_and_the_report_tell_the_best_trial_from_the_most_reliable(db: Path, tmp_path: Path) -> None:
    from bertctl.report import ReportRequest, build_report
    from bertctl.study import BEST_VS_RELIABLE, list_trials

    summary = evaluate(EvaluateRequest(storage=str(db), top=2, episodes=2, backend="fake"))
    rows = {r["number"]: r for r in list_trials(str(db), None, None)}
    best = max((r for r in rows.values() if r["state"] == "COMPLETE"), key=lambda r: r["value"])
    assert "best trial" in best["note"]
    reliable = int(summary.most_reliable.split("-")[1])
    assert "most reliable (mean of 2 episodes)" in rows[reliable]["note"]
    assert sum(r["note"] is not None for r in rows.values()) in (1, 2)
    assert "noisy" in BEST_VS_RELIABLE
    result = build_report(ReportRequest(storage=str(db), out=tmp_path / "r", formats=("md",), figures=False))
    (table,) = result.tables
    assert table.sources["CPG optimized"].startswith(f"{summary.most_reliable}, the most reliable candidate")
    assert "most reliable candidate" in (tmp_path / "r" / "tables.md").read_text()


def test_a_run_id_is_never_reused_after_its_row_is_deleted(db: Path) -> None:
    """A run's episodes (``run-<id>``) and folder are named by its id: a newer run must not
    inherit them when the newest run's row is deleted by hand (SQLite reuses a plain key)."""
    from bertctl.rl.run_table import RlRun, create_run

    url = resolve_storage_url(str(db))

    def new_run() -> int:
        run = RlRun(
            study_name="trot", kind="residual", gait="trot", label="cpg+rl-optimized", cpg_candidate="trial-1",
            preset="smoke", seed=0, steps_target=100,
        )  # fmt: skip
        with opened_storage(url) as storage:
            return create_run(storage.engine, url, run, {"cpg_choice": "best"})

    first, second = new_run(), new_run()
    with closing(sqlite3.connect(db)) as connection, connection:
        connection.execute("DELETE FROM bertctl_rl_runs WHERE id = ?", (second,))
    third = new_run()
    assert first < second < third
