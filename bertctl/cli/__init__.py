"""The command line: parses, calls one library function, renders.

``main`` is the entry point of ``bertctl`` and ``python -m bertctl``. This module imports nothing
but the standard library; the app (``bertctl.cli.app``: typer, rich, the commands) loads when
``main`` runs, or ``app`` is first read. Run as the entry point, from this module's first line
until Python has exited, a Ctrl-C outside a command exits 130 at once without a traceback
(``quiet_interrupt``): while typer, rich and the command modules import, it used to print a
KeyboardInterrupt traceback and exit -2. During a command, Ctrl-C raises ``KeyboardInterrupt``
as always, and the command stores what it finished (``bertctl.cli.app.main``). Once the last
exit handler has run, Python's own teardown would put SIGINT back to the system's default
(killed, -2): it is ignored there instead, and the command ends with its own exit code.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import signal
import sys
import threading
from pathlib import Path
from typing import Any

__all__ = ["app", "main", "quiet_interrupt"]


def quiet_interrupt(signum: int, frame: object) -> None:
    """SIGINT outside a command (modules importing, Python shutting down): exit 130 now, with
    one line and no traceback; nothing was started that a stop would have to save."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):  # a stream cut mid-write cannot flush: let it go
            stream.flush()
    with contextlib.suppress(OSError):
        os.write(2, b"interrupted\n")
    os._exit(130)


def _entry_point() -> bool:
    """Whether this process runs bertctl's command line (``bertctl`` or ``python -m bertctl``),
    not a program that imports it (a test, a notebook)."""
    program = Path(sys.argv[0]) if sys.argv and sys.argv[0] else Path()
    return program.stem == "bertctl" or program == Path(__file__).parent.parent / "__main__.py"


def _quiet_ctrl_c() -> None:
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, quiet_interrupt)


def _ignore_ctrl_c() -> None:
    """The last exit handler (registered first): what is left is Python's teardown."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


if _entry_point():
    _quiet_ctrl_c()


def main(argv: list[str] | None = None) -> None:
    """Run ``bertctl`` (``argv``: its arguments; None: the process's own, as the entry point)."""
    if argv is None:
        _quiet_ctrl_c()
        atexit.register(_ignore_ctrl_c)  # before any library registers its own: it runs last
    try:
        from bertctl.cli.app import main as run_app

        run_app(argv)
    except KeyboardInterrupt:  # one that came before the quiet handler, or from SIGTERM's
        sys.exit(130)


def __getattr__(name: str) -> Any:
    if name != "app":
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from bertctl.cli.app import app

    return app
