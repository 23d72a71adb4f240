"""The SQLite file behind a storage URL: what bertctl checks before it writes a byte, and how
it creates a new one.

A file is used only if it is a bertctl/Optuna database: empty of tables (new), holding only
Optuna's and bertctl's tables (perhaps half created by another process right now), or a whole
Optuna schema (a ``version_info`` and an ``alembic_version`` row) beside tables of its own.
Anything else (a zero-byte file, text, another program's database, even one with a table
called ``studies``) is refused before anything is written, and so is a damaged file (SQLite's
``quick_check``). A new file is created whole, in WAL mode, under a temporary name and linked
into place, so that another process never meets it empty.

Only a regular file is opened (a FIFO would block every command until Ctrl-C, a device is no
study), and a path with a name over ``NAME_MAX_BYTES`` is bad input, refused in one line. A file
in a folder this process cannot write (a read-only filesystem, a shared folder) is read through
an immutable, read-only connection: SQLite in WAL mode otherwise needs to create its ``-shm``
side file even to read. Such a reader sees the file as its last checkpoint left it (a writer
with more rights may have a ``-wal`` beside it that an immutable connection does not read).

A file is one file for as long as bertctl has it open: ``watch_identity`` records its device and
inode when a storage opens it and checks them whenever a connection opens, begins or commits,
so a file replaced underneath a run (``mv other.db study.db``) stops it with one line instead of
writing on into the old inode, or laying its write-ahead log onto the new file (which left it
"malformed"). The size is no identity: it grows as trials are stored.

A lock held by another process is waited for up to the SQLite timeout; a wait longer than
``LOCK_NOTICE_S`` is announced once (a warning on bertctl's log, which the CLI shows on stderr).
"""

from __future__ import annotations

import contextlib
import logging
import os
import sqlite3
import stat
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

from bertctl.errors import StorageError, StorageFault
from bertctl.study.sessions import SQLITE_TIMEOUT_ENV, fault_reason, is_fault, sqlite_timeout_s

__all__ = [
    "LOCK_NOTICE_S",
    "NAME_MAX_BYTES",
    "OPTUNA_TABLES",
    "check_integrity",
    "check_path_names",
    "check_regular_file",
    "check_sqlite_file",
    "create_sqlite_file",
    "prepare_for_writes",
    "read_only_url",
    "watch_identity",
]

if TYPE_CHECKING:
    import sqlalchemy as sa

log = logging.getLogger(__name__)
_T = TypeVar("_T")

SQLITE_MAGIC = b"SQLite format 3\x00"
LOCK_NOTICE_S = 3.0
NAME_MAX_BYTES = 255  # the longest file or folder name Linux, macOS and Windows filesystems take
_FILE_KINDS = ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"))
_FILE_KINDS += ((stat.S_ISSOCK, "a socket"), (stat.S_ISDIR, "a folder"))
# Optuna's tables (its RDB schema, 4.x and 5.x), alembic's version table among them.
OPTUNA_TABLES = frozenset(
    {
        "alembic_version",
        "studies",
        "study_directions",
        "study_system_attributes",
        "study_user_attributes",
        "trial_heartbeats",
        "trial_intermediate_values",
        "trial_params",
        "trial_system_attributes",
        "trial_user_attributes",
        "trial_values",
        "trials",
        "version_info",
    }
)
# Columns that only Optuna's tables of these names have (a table called ``studies`` is common).
_KEY_COLUMNS = {
    "studies": {"study_id", "study_name"},
    "trials": {"trial_id", "number", "study_id", "state"},
    "version_info": {"version_info_id", "schema_version", "library_version"},
    "alembic_version": {"version_num"},
}
_REPAIR = "Restore it from a backup, or try `sqlite3 {path} .recover`"
_told_waiting = False


def _bertctl_tables() -> frozenset[str]:
    from bertctl.study.schema import Base

    return frozenset(Base.metadata.tables)


def check_path_names(path: Path) -> None:
    """Refuse a path with a file or folder name longer than the filesystem takes.

    Raises:
        StorageError: a name over ``NAME_MAX_BYTES`` bytes (shown cut).
    """
    for name in path.parts:
        size = len(os.fsencode(name))
        if size > NAME_MAX_BYTES:
            raise StorageError(
                f"--storage: the name {name[:40]!r}... is {size} bytes long; a file or folder name takes at most "
                f"{NAME_MAX_BYTES}"
            )


def check_regular_file(path: Path) -> None:
    """Refuse an existing path that is not a regular file, before anything opens it.

    Raises:
        StorageError: a FIFO, a device, a socket or a folder.
    """
    try:
        mode = path.stat().st_mode
    except OSError as exc:
        raise StorageError(f"cannot read storage file {path}: {exc.strerror}") from None
    for is_kind, kind in _FILE_KINDS:
        if is_kind(mode):
            raise StorageError(f"{path} is {kind}, not an SQLite database: give a study file")


def _folder_writable(path: Path) -> bool:
    return os.access(path.parent, os.W_OK | os.X_OK)


def _read_only_uri(path: Path) -> str:
    """SQLite's URI for reading ``path``; immutable where its folder cannot take side files."""
    return f"file:{path}?mode=ro" + ("" if _folder_writable(path) else "&immutable=1")


def read_only_url(url: str) -> str:
    """The SQLAlchemy URL to open an existing SQLite file in a folder this process cannot write:
    read-only and immutable (no ``-wal`` or ``-shm`` file needed); any other URL as it is."""
    from sqlalchemy.engine import make_url

    parsed = make_url(url)
    path = Path(parsed.database or "")
    if parsed.get_backend_name() != "sqlite" or not path.is_file() or _folder_writable(path):
        return url
    return parsed.set(database=_read_only_uri(path), query={**parsed.query, "uri": "true"}).render_as_string(
        hide_password=False
    )


def _identity(path: Path) -> tuple[int, int] | None:
    try:
        info = path.stat()
    except OSError:
        return None
    return info.st_dev, info.st_ino


def watch_identity(engine: sa.Engine, path: Path) -> None:
    """Refuse every connection, transaction and commit of ``engine`` once ``path`` is no longer
    the file it was now (replaced, or removed).

    Raises (from the engine's calls):
        StorageFault: the file was replaced or removed; nothing more is written.
    """
    from sqlalchemy import event

    opened = _identity(path)
    moved: list[str] = []  # what was said about the side files, the first time (any thread)

    def check(*_: object) -> None:
        if _identity(path) != opened:
            if not moved:
                moved.append(_move_own_side_files(path))
            raise StorageFault(
                f"the study file {path} was replaced or removed while this command ran: what it stored "
                f"since then is not in the file there now; stopped, nothing more written{moved[0]}"
            )

    for name in ("connect", "begin", "commit"):
        event.listen(engine.pool if name == "connect" else engine, name, check)


def _move_own_side_files(path: Path) -> str:
    """Rename the ``-wal`` and ``-shm`` files beside ``path`` that this process holds open: they
    belong to the file that was replaced, and SQLite would lay them onto the new one. Returns
    what the error line says about them."""
    fds = Path("/proc/self/fd")  # Linux; elsewhere they stay, and the line says so
    held = set()
    with contextlib.suppress(OSError):
        held = {_identity(fd) for fd in fds.iterdir()}
    moved = []
    for side in (path.with_name(path.name + "-wal"), path.with_name(path.name + "-shm")):
        identity = _identity(side)
        if identity is None:
            continue
        if identity not in held:
            return f"; {side.name} beside it may be the old file's: move it away before opening the file"
        with contextlib.suppress(OSError):
            side.rename(side.with_name(f"{side.name}.replaced-{os.getpid()}"))
            moved.append(side.name)
    return f"; its {' and '.join(moved)} moved aside (.replaced-{os.getpid()})" if moved else ""


def check_sqlite_file(path: Path) -> None:
    """Refuse an existing file that is not a bertctl/Optuna SQLite database; read only.

    Raises:
        StorageError: a zero-byte file, not SQLite, another program's database, unreadable.
        StorageFault: locked by another process past the timeout.
    """
    try:
        with open(path, "rb") as handle:
            header = handle.read(len(SQLITE_MAGIC))
    except OSError as exc:
        raise StorageError(f"cannot read storage file {path}: {exc.strerror}") from None
    if not header:
        raise StorageError(
            f"{path} is an empty file (0 bytes), not a study database: delete it to start a new study there, "
            "or give another --storage"
        )
    if header != SQLITE_MAGIC:
        raise StorageError(f"{path} is not an SQLite database")
    reason = _read_only(path, _foreign_reason)
    if reason:
        raise StorageError(f"{path} is an SQLite database of something else ({reason}); left alone")


def check_integrity(path: Path) -> None:
    """SQLite's ``quick_check`` of an existing file (0.1 s for 50 MB), before anything writes to it.

    Raises:
        StorageError: the file is damaged.
        StorageFault: locked by another process past the timeout.
    """
    rows = _read_only(path, lambda connection: [r[0] for r in connection.execute("PRAGMA quick_check")])
    if rows != ["ok"]:
        first = " ".join(str(rows[0]).replace("*** in database main ***", "").split()) if rows else "no answer"
        raise StorageError(
            f"{path} is damaged (SQLite's quick_check: {first}); nothing was written. {_REPAIR.format(path=path)}"
        )


def _read_only(path: Path, read: Callable[[sqlite3.Connection], _T]) -> _T:
    """``read`` on a read-only connection, waiting for another process's lock (announced once).

    A file whose last writer was killed (kill -9, a power loss) can have every row in its
    ``-wal`` and a stale ``-shm`` index; a read-only connection may not rebuild that index, and
    then calls the intact file "malformed" or fails with "disk I/O error". Where the folder can
    be written and a ``-wal`` is there, the read is tried once more on a read-write connection,
    which rebuilds the index as any writer's first open does: it reads the same rows and changes
    none (``read`` only reads)."""

    def attempt(timeout_s: float, uri: str = _read_only_uri(path)) -> _T:
        with contextlib.closing(sqlite3.connect(uri, uri=True, timeout=timeout_s)) as connection:
            return read(connection)

    try:
        try:
            return _waiting(path, attempt)
        except sqlite3.DatabaseError as exc:
            if not _stale_wal_index(path, exc):
                raise
            log.info("%s: a read-only read failed (%s); reading it again read-write", path, exc)
            return _waiting(path, lambda timeout_s: attempt(timeout_s, f"file:{path}?mode=rw"))
    except sqlite3.Error as exc:
        if is_fault(exc):
            raise StorageFault(f"cannot read {path} now: {fault_reason(exc)}") from None
        if "malformed" in str(exc):
            raise StorageError(f"{path} is damaged ({exc}); nothing was written. {_REPAIR.format(path=path)}") from None
        raise StorageError(f"cannot read {path}: {exc}") from None


def _stale_wal_index(path: Path, exc: sqlite3.DatabaseError) -> bool:
    """Whether a read-only read's failure may be a stale WAL index that a read-write connection
    would rebuild: "malformed" or "disk I/O error", a ``-wal`` beside the file, a writable folder."""
    text = str(exc).lower()
    if "malformed" not in text and "disk i/o error" not in text:
        return False
    return path.with_name(path.name + "-wal").exists() and _folder_writable(path)


def _foreign_reason(connection: sqlite3.Connection) -> str | None:
    """Why the database is not bertctl's or Optuna's, or None if it is (or is new)."""
    names = connection.execute("SELECT name FROM sqlite_master WHERE type='table'").fetchall()
    tables = {n for (n,) in names if not n.startswith("sqlite_")}
    for table, needed in _KEY_COLUMNS.items():
        if table in tables:
            columns = {row[1] for row in connection.execute(f'PRAGMA table_info("{table}")')}
            if not needed <= columns:
                return f"its table {table!r} is not Optuna's"
    unknown = sorted(tables - OPTUNA_TABLES - _bertctl_tables())
    if not unknown:
        return None  # new, ours, or being created by another process
    if {"version_info", "alembic_version", "studies", "trials"} <= tables and all(
        connection.execute(f"SELECT count(*) FROM {t}").fetchone()[0] for t in ("version_info", "alembic_version")
    ):
        return None  # a whole Optuna schema, with tables of someone's own beside it
    shown = ", ".join(unknown[:3]) + (", ..." if len(unknown) > 3 else "")
    return f"no Optuna schema; tables {shown}"


def create_sqlite_file(path: Path) -> None:
    """A new, empty database in WAL mode at ``path``, unless another process made one first.

    Raises:
        StorageError: the folder cannot be written.
    """
    temporary = path.with_name(f".{path.name}.{os.getpid()}.new")
    try:
        _new_wal_database(temporary)
        try:
            os.link(temporary, path)
        except FileExistsError:
            pass  # another process created it meanwhile: the same kind of file
        except OSError:  # a filesystem without hard links: create it in place
            _new_wal_database(path)
    except sqlite3.Error as exc:
        raise StorageError(f"cannot create {path}: {exc}") from None
    finally:
        with contextlib.suppress(OSError):
            temporary.unlink()


def _new_wal_database(path: Path) -> None:
    with contextlib.closing(sqlite3.connect(path, timeout=sqlite_timeout_s())) as connection:
        connection.execute("PRAGMA journal_mode=WAL")  # writes the header: the file is never empty


def prepare_for_writes(path: Path) -> None:
    """Wait for another process's write lock (announced once), then switch the file to WAL,
    which lets readers and one writer work at once; the mode is stored in the file.

    Raises:
        sqlite3.Error: a lock held past the timeout, a read-only file (the caller sorts them).
    """

    def attempt(timeout_s: float) -> None:
        with contextlib.closing(sqlite3.connect(path, timeout=timeout_s, isolation_level=None)) as connection:
            connection.execute("BEGIN IMMEDIATE")  # waits for any other writer; writes nothing
            connection.execute("ROLLBACK")
            connection.execute("PRAGMA journal_mode=WAL")

    _waiting(path, attempt)


def _waiting(path: Path, attempt: Callable[[float], _T]) -> _T:
    """``attempt(timeout_s)`` within the SQLite timeout; the first ``LOCK_NOTICE_S`` seconds
    quietly, then, if another process still holds its lock, once more after saying so."""
    global _told_waiting
    total_s = sqlite_timeout_s()
    first_s = min(total_s, LOCK_NOTICE_S)
    try:
        return attempt(first_s)
    except sqlite3.OperationalError as exc:
        if "locked" not in str(exc).lower() or total_s <= first_s:
            raise
    if not _told_waiting:
        _told_waiting = True
        log.warning(
            "waiting for %s: another process holds a lock on it (up to %g s more; %s sets the timeout)",
            path,
            total_s - first_s,
            SQLITE_TIMEOUT_ENV,
        )
    return attempt(total_s - first_s)
