"""The study database: Optuna's RDB storage, used as it is, plus bertctl's own tables beside it.

Optuna's tables hold every optimization trial, so ``optuna-dashboard sqlite:///studies/bertctl.db``
opens a bertctl study unchanged. bertctl adds only what Optuna has no place for (evaluation
episodes; later RL runs), in tables prefixed ``bertctl_`` and versioned on their own.

SQLite files are opened with a 60 s busy timeout (``BERTCTL_SQLITE_TIMEOUT_S`` overrides it)
and in WAL mode, so that several local processes can write one study; PostgreSQL is the storage
for studies that span machines.

Errors come in two kinds, kept apart by exit code: a storage that cannot be used as given (a
bad URL, a missing folder, a corrupt, foreign or read-only file, an unreachable server) is a
``StorageError`` (exit 2, nothing written); a storage that fails while a command runs (a lock
held past the timeout, a full disk, a connection lost) is a ``StorageFault`` (exit 1). The
sorting, and ``session_scope``, live in ``bertctl.study.sessions`` and are re-exported here;
what an SQLite file must be before bertctl writes to it, in ``bertctl.study.sqlite_file``.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import sqlite3
import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sqlalchemy.engine import make_url
from sqlalchemy.exc import ArgumentError, SQLAlchemyError

from bertctl.core.paths import studies_dir
from bertctl.errors import StorageError, StorageFault
from bertctl.study.optuna_study import GRACE_PERIOD_S, HEARTBEAT_INTERVAL_S, retry_trial
from bertctl.study.sessions import (
    database_reason,
    fault_reason,
    is_fault,
    session_scope,
    sqlite_timeout_s,
    storage_fault,
    translate_errors,
)
from bertctl.study.sqlite_file import (
    check_integrity,
    check_path_names,
    check_regular_file,
    check_sqlite_file,
    create_sqlite_file,
    prepare_for_writes,
    read_only_url,
    watch_identity,
)

if TYPE_CHECKING:
    from optuna.storages import RDBStorage

__all__ = [
    "DEFAULT_DB_NAME",
    "GRACE_PERIOD_S",
    "HEARTBEAT_INTERVAL_S",
    "close_storage",
    "database_reason",
    "default_storage_url",
    "display_url",
    "is_fault",
    "open_storage",
    "opened_storage",
    "resolve_storage_url",
    "session_scope",
    "sqlite_timeout_s",
    "storage_fault",
    "translate_errors",
]

log = logging.getLogger(__name__)
DEFAULT_DB_NAME = "bertctl.db"
# Processes creating the schema of a new file at once collide on a table or alembic's version
# row; the loser tries again (the schema is then there, or almost).
_CREATE_TRIES = 5


def default_storage_url() -> str:
    """``sqlite:///studies/bertctl.db`` of the project: embedded, nothing to start."""
    return f"sqlite:///{studies_dir() / DEFAULT_DB_NAME}"


def display_url(url: str) -> str:
    """The URL with any password hidden."""
    try:
        return make_url(url).render_as_string(hide_password=True)
    except ArgumentError:
        return url


def resolve_storage_url(url: str | None, *, must_exist: bool = False) -> str:
    """Check a storage URL before anything touches it.

    None means the project's ``studies/bertctl.db``; an empty string is a mistake, not a
    request for the default. A bare path is taken as an SQLite file. For SQLite, the folder
    must exist, and an existing file must be a bertctl/Optuna database
    (``bertctl.study.sqlite_file``); with ``must_exist`` the file must exist too.

    Raises:
        StorageError: empty or malformed URL, missing folder or file, or a file that is not a
            study database (zero bytes, not SQLite, another program's).
    """
    if url is None:
        url = default_storage_url()
    if not url.strip():
        raise StorageError("--storage is empty: give a URL or an SQLite file, or leave it out for studies/bertctl.db")
    if "://" not in url:
        url = f"sqlite:///{Path(url).resolve()}"
    try:
        parsed = make_url(url)
    except (ArgumentError, ValueError):  # ValueError: a port that is not a number
        raise StorageError(f"not a storage URL: {url!r}") from None
    if (
        parsed.get_backend_name() == "postgresql"
        and parsed.get_driver_name() in ("psycopg", "psycopg2")
        and "+" not in parsed.drivername
    ):
        # SQLAlchemy 2.1 maps a bare postgresql:// to psycopg 3; bertctl ships psycopg2.
        return parsed.set(drivername="postgresql+psycopg2").render_as_string(hide_password=False)
    if parsed.get_backend_name() != "sqlite":
        return url
    path = Path(parsed.database or "")
    if not parsed.database or parsed.database == ":memory:":
        raise StorageError("an in-memory SQLite storage would lose every trial; give a file")
    check_path_names(path)
    if not path.parent.is_dir():
        raise StorageError(f"cannot open storage {display_url(url)}: folder {path.parent} does not exist")
    if path.exists():
        check_regular_file(path)  # before anything opens it: a FIFO would block every reader
        check_sqlite_file(path)
    elif must_exist:
        raise StorageError(f"no study database at {path}")
    return url


def _engine_kwargs(url: str) -> dict[str, Any]:
    if make_url(url).get_backend_name() == "sqlite":
        return {"connect_args": {"timeout": sqlite_timeout_s()}}
    return {"pool_pre_ping": True, "connect_args": {"connect_timeout": 10}}


def open_storage(
    url: str,
    *,
    heartbeat: bool = True,
    create: bool = True,
    check_schema: bool = True,
    check_file: bool = True,
) -> RDBStorage:
    """Open Optuna's RDB storage (and bertctl's tables) at a checked URL.

    Args:
        url: from ``resolve_storage_url``.
        heartbeat: send heartbeats for the trials this process runs, and fail and retry the
            trials of writers that died (``RetryFailedTrialCallback``).
        create: create the schema if the database is new (a new SQLite file is created whole,
            in WAL mode); processes creating it at once take turns. Pass False in workers,
            which find it created by their parent.
        check_schema: compare the schema's version with Optuna's (0.5 s: alembic loads its
            scripts). Read-only commands skip it; a schema they cannot read then fails with a
            ``StorageError`` at the first query instead.
        check_file: run SQLite's ``quick_check`` on an existing file before anything writes
            to it (0.1 s for 50 MB). Workers skip it: their parent has just checked.

    Raises:
        StorageError: the database cannot be used as given (unreachable server, corrupt,
            foreign or read-only file, missing driver, schema of another Optuna version).
        StorageFault: it is usable but failed while opening (locked past the timeout, disk full).
    """
    import optuna

    if optuna.logging.get_verbosity() < optuna.logging.WARNING:
        optuna.logging.set_verbosity(optuna.logging.WARNING)
    options = {"heartbeat": heartbeat, "create": create, "check_schema": check_schema, "check_file": check_file}
    try:
        for attempt in range(_CREATE_TRIES - 1 if create else 0):
            try:
                return _open_rdb(url, **options)
            except (SQLAlchemyError, optuna.exceptions.StorageInternalError) as exc:
                if not _lost_creation_race(exc):
                    raise
                time.sleep(0.1 * (attempt + 1))  # another process is creating the schema
        return _open_rdb(url, **options)
    except (SQLAlchemyError, sqlite3.Error, optuna.exceptions.StorageInternalError) as exc:
        if is_fault(exc):  # usable, but busy or failing right now: nothing to fix in the command
            raise StorageFault(f"storage {display_url(url)} failed while opening: {fault_reason(exc)}") from None
        raise StorageError(f"cannot open storage {display_url(url)}: {database_reason(exc)}") from None
    except ImportError as exc:  # the URL names a database driver that is not installed
        raise StorageError(f"cannot open storage {display_url(url)}: {database_reason(exc)}") from None
    except RuntimeError as exc:  # optuna: schema of an older/newer version
        raise StorageError(f"cannot use storage {display_url(url)}: {exc}") from None


def _lost_creation_race(exc: BaseException) -> bool:
    """Whether creating the schema failed because another process was creating it too."""
    reason = database_reason(exc).lower()
    return any(m in reason for m in ("unique constraint", "duplicate key", "already exists", "duplicate column"))


def _prepare_file(url: str, *, create: bool, check_file: bool) -> None:
    """For SQLite: a damaged file is refused before anything writes to it; a writer waits for
    other writers' locks and switches the file to WAL; a new file is created whole."""
    parsed = make_url(url)
    if parsed.get_backend_name() != "sqlite":
        return
    path = Path(parsed.database or "")
    if path.exists():
        if check_file:
            check_integrity(path)
        if create:
            prepare_for_writes(path)
    elif create:
        create_sqlite_file(path)


def _open_rdb(url: str, *, heartbeat: bool, create: bool, check_schema: bool, check_file: bool) -> RDBStorage:
    """``RDBStorage`` at ``url`` (and bertctl's tables, with ``create``), closed again if
    creating the tables fails. A writer to an SQLite file holds the file's start-up lock meanwhile."""
    with _startup_lock(url, create=create):
        return _open_rdb_unlocked(
            url, heartbeat=heartbeat, create=create, check_schema=check_schema, check_file=check_file
        )


@contextlib.contextmanager
def _startup_lock(url: str, *, create: bool) -> Iterator[None]:
    """Processes that open one SQLite file for writing at the same moment check, create and
    migrate it one at a time (several optimize runs starting together on a new file otherwise
    raced on the schema). An ``flock`` on the file's folder (the file may not exist yet), held for
    the second or so of opening: nothing is written, no lock file is left, and SQLite's own
    ``fcntl`` locks are not involved."""
    parsed = make_url(url)
    path = Path(parsed.database or "")
    if not create or parsed.get_backend_name() != "sqlite" or not path.parent.is_dir():
        yield
        return
    import fcntl
    import os

    fd = os.open(path.parent, os.O_RDONLY)  # the folder: the file itself may not exist yet
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def _open_rdb_unlocked(url: str, *, heartbeat: bool, create: bool, check_schema: bool, check_file: bool) -> RDBStorage:
    import optuna

    from bertctl.study.schema import create_tables

    _prepare_file(url, create=create, check_file=check_file)
    kwargs: dict[str, Any] = {
        "engine_kwargs": _engine_kwargs(url),
        "skip_table_creation": not create,
        "skip_compatibility_check": not check_schema,
    }
    if heartbeat:
        kwargs.update(
            heartbeat_interval=HEARTBEAT_INTERVAL_S,
            grace_period=GRACE_PERIOD_S,
            heartbeat_stale_trial_callback=retry_trial,
        )
    with warnings.catch_warnings():  # heartbeats are "experimental" since Optuna 2.9; we rely on them
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        storage = _storage_class()(url if create else read_only_url(url), **kwargs)
    if make_url(url).get_backend_name() == "sqlite":
        watch_identity(storage.engine, Path(make_url(url).database or ""))
    if create:
        try:
            create_tables(storage.engine)
        except BaseException:
            close_storage(storage)
            raise
    return storage


@functools.cache
def _storage_class() -> type[RDBStorage]:
    """Optuna's ``RDBStorage`` whose heartbeat thread never dies with a traceback."""
    import optuna

    class StudyStorage(optuna.storages.RDBStorage):
        """A heartbeat that fails (a full disk, a lock, a replaced file) is skipped: the thread
        that runs the trial meets the same fault at its next write, and says so in one line;
        Optuna's heartbeat thread printed a traceback and went on."""

        def record_heartbeat(self, trial_id: int) -> None:
            try:
                super().record_heartbeat(trial_id)
            except (SQLAlchemyError, sqlite3.Error, optuna.exceptions.StorageInternalError, StorageFault) as exc:
                log.debug("heartbeat of trial %d not recorded: %s", trial_id, exc)

    return StudyStorage


@contextlib.contextmanager
def opened_storage(
    url: str | None,
    *,
    must_exist: bool = False,
    heartbeat: bool = True,
    create: bool = True,
    check_schema: bool = True,
    check_file: bool = True,
) -> Iterator[RDBStorage]:
    """Optuna's RDB storage at ``url`` (resolved with ``resolve_storage_url``), closed on every
    path out of the block; database errors inside it become bertctl's (``storage_fault``).

    ``with opened_storage(request.storage, must_exist=True, create=False) as storage: ...``

    Raises:
        StorageError: the storage cannot be used as given (bad input; nothing written).
        StorageFault: it failed while the block ran.
    """
    storage = open_storage(
        resolve_storage_url(url, must_exist=must_exist),
        heartbeat=heartbeat,
        create=create,
        check_schema=check_schema,
        check_file=check_file,
    )
    try:
        with translate_errors():
            yield storage
    finally:
        close_storage(storage)


def close_storage(storage: RDBStorage) -> None:
    """Close the storage's connections; for SQLite in WAL mode this also folds the write-ahead
    log back into the database file, so that the ``.db`` file alone holds the whole study."""
    with contextlib.suppress(SQLAlchemyError):
        storage.remove_session()
        storage.engine.dispose()
