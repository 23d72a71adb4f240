"""The ``bertctl`` command line: the typer app, its commands, and ``main``, the error boundary.

Each command lives in a module of its group (``simulate_commands``, ``study_commands``, ...) and
parses, calls one library function, renders. Library errors (``BertctlError``) become one red
line on stderr and the error's exit code (2 for bad input); usage errors exit 2 the same way;
Ctrl-C and SIGTERM exit 130. No command module imports the library's heavy parts (numpy,
SQLAlchemy, PyBullet, torch) before it runs: option defaults come from ``bertctl.defaults``, so
``bertctl --help`` stays light (tests/test_cli_startup.py).

Help reads as sentences: each docstring paragraph is joined into one line before typer's rich
help wraps it to the terminal, and flags show no ``<bool>`` type (``_Command``).
"""

from __future__ import annotations

import inspect
import signal
import sys
import threading
from collections.abc import Callable
from typing import Annotated, Any

import typer
from rich.markup import escape
from typer.core import TyperCommand, TyperGroup

from bertctl.cli import (
    calibrate_commands,
    gait_commands,
    hardware_commands,
    pipeline_commands,
    report_commands,
    rl_commands,
    simulate_commands,
    study_commands,
)
from bertctl.cli.output import stderr
from bertctl.errors import BertctlError

__all__ = ["app", "main"]


def _plain_flags(params: list[Any]) -> list[Any]:
    """Flags take no value: show no type for them (typer's rich help shows ``<bool>``)."""
    for param in params:
        if getattr(param, "is_flag", False) and param.metavar is None:
            param.metavar = ""
    return params


class _Command(TyperCommand):
    """A command whose help shows flags without a type."""

    def get_params(self, ctx: Any) -> list[Any]:
        return _plain_flags(super().get_params(ctx))


class _Group(TyperGroup):
    """The ``bertctl`` group, its flags shown without a type."""

    def get_params(self, ctx: Any) -> list[Any]:
        return _plain_flags(super().get_params(ctx))


def _sentences(function: Callable[..., Any]) -> str:
    """The docstring's paragraphs, each on one line: the help wraps them to the terminal."""
    doc = inspect.getdoc(function) or ""
    return "\n\n".join(" ".join(paragraph.split()) for paragraph in doc.split("\n\n"))


app = typer.Typer(
    cls=_Group,
    help="Learn legged locomotion on DLR's elastic quadruped bert (simulated or real).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _print_version(value: bool) -> None:
    if value:
        from bertctl import __version__

        print(f"bertctl {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option("--version", help="Print bertctl's version and exit.", is_eager=True, callback=_print_version),
    ] = False,
) -> None:
    """Learn legged locomotion on DLR's elastic quadruped bert (simulated or real)."""


# In the order ``bertctl --help`` lists them: the main jobs first, then each stage, then the rest.
COMMANDS = {
    "simulate": simulate_commands.simulate,
    "demo": pipeline_commands.demo,
    "reproduce": pipeline_commands.reproduce,
    "optimize": study_commands.optimize,
    "evaluate": study_commands.evaluate,
    "calibrate": calibrate_commands.calibrate,
    "train-residual": rl_commands.train_residual,
    "train-scratch": rl_commands.train_scratch,
    "runs": rl_commands.runs,
    "presets": rl_commands.presets,
    "report": report_commands.report,
    "studies": study_commands.studies,
    "trials": study_commands.trials,
    "export": study_commands.export,
    "driver-stub": hardware_commands.driver_stub,
    "gaits": gait_commands.gaits,
    "models": gait_commands.models,
}
for _name, _command in COMMANDS.items():
    app.command(_name, cls=_Command, help=_sentences(_command))(_command)


def main(argv: list[str] | None = None) -> None:
    """Run the app and map errors to exit codes. SIGTERM stops a command like Ctrl-C does, so
    that what it finished is stored and it exits 130. Ctrl-C raises ``KeyboardInterrupt`` only
    while the command runs; before and after it, SIGINT keeps the handler it had (for the entry
    point, ``bertctl.cli.quiet_interrupt``), so that rendering the outcome cannot be cut into a
    traceback."""
    command = typer.main.get_command(app)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _interrupt)
    code, message = _outcome(command, argv)
    if message:
        _error(message)
    elif code == 130:
        stderr.print("interrupted; what was finished is stored")
    sys.exit(code)


def _outcome(command: Any, argv: list[str] | None) -> tuple[int, str]:
    """Run the command: its exit code and the error line to show ("" for none)."""
    outside = _interruptible()
    try:
        # standalone_mode=False: typer returns, not raises, the Exit(130) of a Ctrl-C it caught
        code = command.main(args=argv, prog_name="bertctl", standalone_mode=False)
        return (code if isinstance(code, int) else 0), ""
    except BertctlError as exc:
        return exc.exit_code, str(exc)
    except typer.TyperException as exc:  # usage errors: unknown option, missing argument, ...
        if not exc.format_message():  # bare ``bertctl``: the help was printed
            return 0, ""
        return exc.exit_code or 2, exc.format_message()
    except (KeyboardInterrupt, typer.Abort):
        return 130, ""
    except typer.Exit as exc:
        return (exc.exit_code if isinstance(exc.exit_code, int) else 0), ""
    finally:
        if outside is not None:
            signal.signal(signal.SIGINT, outside)


def _interruptible() -> Any:
    """Let Ctrl-C raise ``KeyboardInterrupt`` (in the main thread); returns the SIGINT handler
    it replaced (None off the main thread)."""
    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGINT, signal.default_int_handler)


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def _error(message: str) -> None:
    """One red line on stderr; the message itself is never read as markup."""
    stderr.print(f"[red]error:[/red] {escape(message)}", highlight=False, soft_wrap=True)
