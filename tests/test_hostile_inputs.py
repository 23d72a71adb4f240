"""Hostile input files and output paths, and a Ctrl-C while the command line starts: each is one
line on stderr and an exit code (2 for bad input, 130 for Ctrl-C), never a traceback.

- TOML files (every one bertctl reads goes through ``bertctl.core.toml_fields.read_toml``): a
  50,000-deep array (tomllib's ``RecursionError``), a 40-deep one, a 5,000-digit integer (past
  Python's int conversion limit), a hexadecimal one (no limit), a 10,000-part dotted key
  (tomllib's time grows with its square) and a 3 GB sparse file under ``ulimit -v``.
- ``simulate --save-trajectory`` and ``--video`` into a folder no file can be created in are
  refused before the trial runs; a temporary file whose removal fails too (a read-only
  filesystem) leaves the write's own error, one line.
- ``bertctl`` and ``python -m bertctl`` exit 130 without a traceback whenever a SIGINT comes
  while typer, rich and the command modules import (or later).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import resource
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from bertctl.errors import ConfigError
from tests.conftest import bertctl_command, run_cli


def _one_line_exit_2(code: int, err: str, *needles: str) -> None:
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in err, err


# -- TOML files ---------------------------------------------------------------------------

HOSTILE_TOML: dict[str, tuple[str, str]] = {
    "50,000-deep array": ("a = " + "[" * 50_000 + "]" * 50_000, "nested deeper than 32 levels"),
    "40-deep array": ("a = " + "[" * 40 + "]" * 40, "nested deeper than 32 levels"),
    "5,000-digit integer": ("a = " + "1" * 5_000, "an integer longer than 30 digits"),
    "1,000-digit hex integer": ("a = 0x" + "f" * 1_000, "an integer longer than 30 digits"),
    "10,000-part dotted key": (".".join(["a"] * 10_000) + " = 1", "a dotted key of more than 32 parts"),
    "10,000-part table header": ("[" + ".".join(['"a"'] * 10_000) + "]", "a dotted key of more than 32 parts"),
}


@pytest.mark.parametrize("case", list(HOSTILE_TOML))
def test_a_hostile_model_file_is_one_line(tmp_path: Path, capfd: pytest.CaptureFixture[str], case: str) -> None:
    text, message = HOSTILE_TOML[case]
    path = tmp_path / "hostile.toml"
    path.write_text(text)
    code, _, err = run_cli(capfd, "simulate", "trot", "--model", str(path))
    _one_line_exit_2(code, err, "cannot read model file", message)


@pytest.mark.parametrize(
    ("args", "prefix"),
    [
        (["simulate", "--params"], "not a readable TOML file"),
        (["calibrate"], "not a readable TOML file"),
    ],
)
def test_every_toml_reader_keeps_the_limits(
    tmp_path: Path, capfd: pytest.CaptureFixture[str], args: list[str], prefix: str
) -> None:
    path = tmp_path / "hostile.toml"
    path.write_text(HOSTILE_TOML["50,000-deep array"][0])
    code, _, err = run_cli(capfd, *args, str(path))
    _one_line_exit_2(code, err, prefix, "nested deeper than 32 levels")


def _limit_memory() -> None:
    limit = 2 << 30  # 2 GiB: bertctl starts in far less, a 3 GB file does not fit
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))


def test_a_3_gb_sparse_model_file_under_ulimit_v_is_refused_unread(tmp_path: Path) -> None:
    path = tmp_path / "huge.toml"
    with open(path, "wb") as handle:
        handle.truncate(3 * 10**9)  # sparse: no disk used
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        bertctl_command("simulate", "trot", "--model", str(path)),
        capture_output=True, text=True, timeout=300, preexec_fn=_limit_memory, env=env,
    )  # fmt: skip
    _one_line_exit_2(proc.returncode, proc.stderr, "3,000,000,000 bytes", "(1 MiB)")


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_a_fifo_read_as_toml_is_refused_not_waited_on(tmp_path: Path) -> None:
    from bertctl.core.toml_fields import read_toml

    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    outcome: list[BaseException] = []
    reader = threading.Thread(target=lambda: outcome.append(_raised(lambda: read_toml(fifo, "x"))), daemon=True)
    reader.start()
    reader.join(timeout=60)
    if reader.is_alive():  # blocked in open(): a writer lets it go
        os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
        pytest.fail("read_toml waited for a writer on a FIFO")
    assert isinstance(outcome[0], ConfigError) and "not a regular file" in str(outcome[0])


def _raised(call: Callable[[], object]) -> BaseException:
    try:
        call()
    except BaseException as exc:  # the test inspects it
        return exc
    raise AssertionError("no exception")


# -- output paths -------------------------------------------------------------------------


def _can_create_in(folder: Path) -> bool:
    try:
        (folder / ".probe").touch()
    except OSError:
        return False
    (folder / ".probe").unlink()
    return True


@pytest.fixture
def unwritable_folder(tmp_path: Path) -> Iterator[Path]:
    """A folder no file can be created in: a 0o555 one; where that does not stop this user (root),
    /proc, whose root takes no new file; else the test is skipped."""
    folder = tmp_path / "read-only"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        if not _can_create_in(folder):
            yield folder
        elif Path("/proc").is_dir() and not _can_create_in(Path("/proc")):
            yield Path("/proc")
        else:
            pytest.skip("this user writes in a 0o555 folder and no unwritable folder was found")
    finally:
        folder.chmod(0o755)


@pytest.mark.parametrize("flag", ["--save-trajectory", "--video"])
def test_an_output_file_in_an_unwritable_folder_is_refused_before_the_trial(
    unwritable_folder: Path, capfd: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, flag: str
) -> None:
    def no_trial(*args: object, **kwargs: object) -> None:
        raise AssertionError("the trial ran")

    monkeypatch.setattr("bertctl.robot.simulate_trial", no_trial)
    target = unwritable_folder / "trot.gif"
    code, _, err = run_cli(capfd, "simulate", "trot", flag, str(target))
    _one_line_exit_2(code, err, flag, "cannot write in")


def _read_only_folder(monkeypatch: pytest.MonkeyPatch, folder: Path) -> None:
    """Renames into ``folder`` and removals in it fail as on a read-only filesystem (which
    unlinks nothing, not even a missing file: EROFS, not ENOENT)."""
    real_replace, real_unlink = os.replace, os.unlink

    def inside(path: object) -> bool:
        return Path(os.fsdecode(path)).parent == folder  # type: ignore[arg-type]

    def refused() -> OSError:
        return OSError(errno.EROFS, os.strerror(errno.EROFS))

    def replace(src: object, dst: object, **kwargs: object) -> None:
        if inside(dst):
            raise refused()
        real_replace(src, dst, **kwargs)  # type: ignore[arg-type]

    def unlink(path: object, **kwargs: object) -> None:
        if inside(path) and kwargs.get("dir_fd") is None:
            raise refused()
        real_unlink(path, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(os, "replace", replace)
    monkeypatch.setattr(os, "unlink", unlink)


@pytest.mark.sim
@pytest.mark.parametrize("what", ["trajectory", "video"])
def test_a_temporary_file_that_cannot_be_removed_leaves_the_writes_own_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, what: str
) -> None:
    from bertctl.robot.simulation import SimulationRequest, simulate_trial
    from bertctl.robot.trial import save_trajectory

    video = tmp_path / "trot.gif" if what == "video" else None
    request = SimulationRequest(gait="trot", seconds=0.2, record=True, video=video)
    write: Callable[[], object]
    if what == "trajectory":
        result = simulate_trial(request)
        write = lambda: save_trajectory(result, tmp_path / "trot.npz")  # noqa: E731
    else:
        write = lambda: simulate_trial(request)  # noqa: E731
    _read_only_folder(monkeypatch, tmp_path)
    with pytest.raises(ConfigError, match=f"cannot write {what} .*: Read-only file system"):
        write()


# -- Ctrl-C while the command line starts -------------------------------------------------


def _entries() -> list[list[str]]:
    """``python -m bertctl`` and the ``bertctl`` script pip wrote beside this interpreter, each
    telling on stderr which module it has imported (``-X importtime``)."""
    script = Path(sys.executable).parent / "bertctl"
    entries = [[sys.executable, "-X", "importtime", "-m", "bertctl"]]
    if script.is_file():
        entries.append([sys.executable, "-X", "importtime", str(script)])
    return entries


ENTRY_IDS = ["python -m bertctl", "bertctl"][: len(_entries())]


def _is_typer(line: bytes) -> bool:
    """An ``-X importtime`` line of a typer module: imported only by the app, after
    ``bertctl.cli`` (so after its Ctrl-C handler)."""
    return line.split(b"|")[-1].strip().startswith(b"typer")


class _Startup:
    """``bertctl --help`` with its stderr on a pipe of one page (where Linux lets a pipe be that
    small): the CLI can import no further than a page of ``-X importtime`` lines beyond what the
    test has read, so a SIGINT sent after line N comes while it imports (no timing in it)."""

    def __init__(self, entry: list[str]) -> None:
        read_fd, write_fd = os.pipe()
        with contextlib.suppress(AttributeError, OSError):
            fcntl.fcntl(read_fd, fcntl.F_SETPIPE_SZ, 4096)  # type: ignore[attr-defined]
        self.proc = subprocess.Popen([*entry, "--help"], stdout=subprocess.DEVNULL, stderr=write_fd)
        os.close(write_fd)
        self.fd, self.pending, self.seen = read_fd, b"", b""

    def lines(self) -> Iterator[bytes]:
        """stderr's lines as they come, read a little at a time."""
        while chunk := os.read(self.fd, 256):
            self.seen += chunk
            self.pending += chunk
            *complete, self.pending = self.pending.split(b"\n")
            yield from complete

    def interrupt_and_finish(self) -> tuple[int, str]:
        """SIGINT now; then (exit code, all of stderr)."""
        self.proc.send_signal(signal.SIGINT)
        for _ in self.lines():
            pass
        os.close(self.fd)
        return self.proc.wait(timeout=120), self.seen.decode(errors="replace")


def _interrupted_lines_after_typer(entry: list[str], lines_after: int) -> tuple[int, str]:
    startup = _Startup(entry)
    count = None
    for line in startup.lines():
        count = 0 if count is None and _is_typer(line) else count if count is None else count + 1
        if count == lines_after:
            break
    return startup.interrupt_and_finish()


def _interrupted_seconds_after_typer(entry: list[str], after_s: float) -> tuple[int, str]:
    """As above, but stderr is drained meanwhile: the SIGINT comes ``after_s`` later, wherever the
    command is then (importing, printing its help, exiting, or gone)."""
    startup = _Startup(entry)
    reached = threading.Event()

    def drain() -> None:
        for line in startup.lines():
            if _is_typer(line):
                reached.set()
        reached.set()

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    reached.wait(timeout=120)
    with contextlib.suppress(subprocess.TimeoutExpired):  # it may finish first: fine
        startup.proc.wait(timeout=after_s)
    startup.proc.send_signal(signal.SIGINT)
    code = startup.proc.wait(timeout=120)
    reader.join(timeout=120)
    os.close(startup.fd)
    return code, startup.seen.decode(errors="replace")


def _quiet(code: int, err: str, *codes: int) -> None:
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err[-2000:]
    assert code in codes, (code, err[-500:])


@pytest.mark.parametrize("entry", _entries(), ids=ENTRY_IDS)
def test_ctrl_c_while_the_cli_imports_exits_130_without_a_traceback(entry: list[str]) -> None:
    """SIGINT right after typer's first module, and 50, 100 and 150 modules later (of some 250):
    the CLI is importing each time (its stderr pipe holds it back), and exits 130."""
    code, err = _interrupted_lines_after_typer(entry, 0)
    _quiet(code, err, 130)
    for lines_after in (50, 100, 150):
        _quiet(*_interrupted_lines_after_typer(entry, lines_after), 0, 130)


@pytest.mark.parametrize("entry", _entries(), ids=ENTRY_IDS)
def test_ctrl_c_at_any_later_moment_exits_130_or_lets_the_command_finish(entry: list[str]) -> None:
    for after_s in (0.05, 0.2, 0.5):
        _quiet(*_interrupted_seconds_after_typer(entry, after_s), 0, 130)
