"""Database sessions, and what a database error means: bad input or a fault while running.

``session_scope`` is the one way bertctl writes its own tables; ``translate_errors`` wraps
whatever else touches a storage (Optuna's calls). Both sort a database error by its message:
a storage that cannot be used as given (a read-only, corrupt or foreign file) is a
``StorageError`` (exit 2); a key another process took meanwhile a ``DuplicateKeyError``; anything
else (a lock held past the timeout, a full disk, a connection lost) a ``StorageFault`` (exit 1).
``bertctl.study.storage`` re-exports all of it; this module sits below ``bertctl.study.schema``,
which writes through ``session_scope`` too.
"""

from __future__ import annotations

import contextlib
import os
import sqlite3
from collections.abc import Iterator

import sqlalchemy as sa
from sqlalchemy.exc import IntegrityError, SQLAlchemyError
from sqlalchemy.orm import Session

from bertctl.errors import BertctlError, ConfigError, DuplicateKeyError, StorageError, StorageFault

__all__ = [
    "DEFAULT_SQLITE_TIMEOUT_S",
    "SQLITE_TIMEOUT_ENV",
    "database_reason",
    "fault_reason",
    "is_fault",
    "session_scope",
    "sqlite_timeout_s",
    "storage_fault",
    "translate_errors",
]

SQLITE_TIMEOUT_ENV = "BERTCTL_SQLITE_TIMEOUT_S"
DEFAULT_SQLITE_TIMEOUT_S = 60.0
# Database messages (SQLite's, PostgreSQL's) of a fault while running: the storage was usable,
# but another process held a lock past the timeout, the disk filled up, the I/O failed.
_FAULT_MESSAGES = (
    "database is locked",
    "database table is locked",
    "database or disk is full",
    "disk i/o error",
    "deadlock detected",
    "lock timeout",
    "could not serialize access",
    "no space left on device",
)
# ... and those of a storage that cannot be used as given, even in the middle of a command.
_BAD_INPUT_MESSAGES = (
    "readonly database",
    "read-only",
    "file is not a database",
    "database disk image is malformed",
    "unable to open database file",
)


def sqlite_timeout_s() -> float:
    """How long an SQLite connection waits for another process's lock before it gives up:
    ``BERTCTL_SQLITE_TIMEOUT_S``, 60 s by default.

    Raises:
        ConfigError: the variable is not a non-negative number.
    """
    text = os.environ.get(SQLITE_TIMEOUT_ENV, "").strip()
    if not text:
        return DEFAULT_SQLITE_TIMEOUT_S
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not value >= 0:  # also NaN
        raise ConfigError(f"{SQLITE_TIMEOUT_ENV} must be a number of seconds, got {text!r}")
    return value


def database_reason(exc: BaseException) -> str:
    """The database's own words about an error: the first line of the driver's message."""
    cause = _database_cause(exc)
    text = str(getattr(cause, "orig", None) or cause).strip().splitlines()
    return text[0] if text else type(exc).__name__


def _database_cause(exc: BaseException) -> BaseException:
    """The SQLAlchemy error behind ``exc``: Optuna wraps it in ``StorageInternalError``."""
    return exc.__cause__ if isinstance(exc.__cause__, SQLAlchemyError) else exc


def fault_reason(exc: BaseException) -> str:
    """The reason, with what a lock held past the timeout means for SQLite."""
    reason = database_reason(exc)
    if "database is locked" in reason.lower():
        reason += f" (another process held it past the {sqlite_timeout_s():g} s timeout, {SQLITE_TIMEOUT_ENV})"
    return reason


def _matches(exc: BaseException, messages: tuple[str, ...]) -> bool:
    reason = database_reason(exc).lower()
    return any(message in reason for message in messages)


def is_fault(exc: BaseException) -> bool:
    """Whether a database error is a fault of the moment (a lock held past the timeout, a full
    disk, failing I/O) rather than a storage that cannot be used as given."""
    return _matches(exc, _FAULT_MESSAGES)


def storage_fault(exc: BaseException) -> BertctlError:
    """What a database error met while running becomes: ``DuplicateKeyError`` for a key taken
    meanwhile, ``StorageError`` for a storage that cannot be used at all (a read-only, corrupt or
    foreign file), else ``StorageFault``."""
    cause = _database_cause(exc)
    if isinstance(cause, IntegrityError):
        return DuplicateKeyError(f"a row's key was taken meanwhile: {database_reason(cause)}")
    if not is_fault(cause) and _matches(cause, _BAD_INPUT_MESSAGES):
        return StorageError(f"cannot use the storage: {database_reason(cause)}")
    return StorageFault(f"the storage failed while running: {fault_reason(cause)}")


@contextlib.contextmanager
def translate_errors() -> Iterator[None]:
    """Turn database errors raised inside the block (by SQLAlchemy or Optuna's storage) into
    bertctl's (``storage_fault``): ``StorageFault`` (exit 1) mostly."""
    import optuna

    try:
        yield
    except (SQLAlchemyError, sqlite3.Error, optuna.exceptions.StorageInternalError) as exc:
        raise storage_fault(exc) from None


@contextlib.contextmanager
def session_scope(engine: sa.Engine) -> Iterator[Session]:
    """One database session that commits on success and rolls back on error.

    Raises:
        DuplicateKeyError: an insert met a key another process took meanwhile (the caller may
            pick another key and try again).
        StorageFault: any other database error (locked past the timeout, disk full, connection
            lost): a fault while running, not bad input.
        StorageError: the storage cannot be written at all (a read-only or corrupt file).
    """
    session = Session(engine)
    try:
        yield session
        session.commit()
    except (SQLAlchemyError, sqlite3.Error) as exc:
        session.rollback()
        raise storage_fault(exc) from None
    except BaseException:
        session.rollback()
        raise
    finally:
        session.close()
