"""Progress bars for the CLI: trials, episodes and RL steps, with ETAs, drawn on stderr."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator
from typing import Any

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskProgressColumn,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from bertctl.cli.render import fmt

__all__ = ["progress_bar", "progress_bars", "training_progress"]


@contextlib.contextmanager
def progress_bars(console: Console, tasks: list[tuple[str, int]]) -> Iterator[list[Callable[..., None]]]:
    """Progress bars with ETAs, one per ``(description, total)``, in one live display; yields
    one ``update(completed, best=None, baseline=None)`` per bar.

    The display appears with the first update, so that input errors found before any work
    starts stay the only line on stderr.
    """
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[status]}"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    )
    progress = Progress(*columns, console=console, transient=False)
    started = False

    def updater(description: str, total: int) -> Callable[..., None]:
        task = None

        def update(completed: int, best: float | None = None, baseline: float | None = None) -> None:
            nonlocal started, task
            if not started:
                progress.start()
                started = True
            if task is None:
                task = progress.add_task(description, total=total, status="")
            status = ""
            if best is not None:
                status = f"best {fmt(best)}" + (f" (hand-tuned {fmt(baseline)})" if baseline is not None else "")
            progress.update(task, completed=min(completed, total), status=status)

        return update

    try:
        yield [updater(description, total) for description, total in tasks]
    finally:
        if started:
            progress.stop()


@contextlib.contextmanager
def progress_bar(console: Console, description: str, total: int) -> Iterator[Callable[..., None]]:
    """One bar of ``progress_bars``."""
    with progress_bars(console, [(description, total)]) as (update,):
        yield update


@contextlib.contextmanager
def training_progress(console: Console, description: str) -> Iterator[Callable[[int, int, float | None], None]]:
    """A bar for RL training: steps done of the target, steps/s, the recent episode return and
    the ETA; yields ``update(steps_done, steps_target, recent_return)``. Appears with the first
    update, like ``progress_bars``."""
    progress = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TaskProgressColumn(),
        TextColumn("{task.fields[rate]} steps/s"),
        TextColumn("return {task.fields[ret]}"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=console,
    )
    state: dict[str, Any] = {"task": None, "first": None}

    def update(steps: int, total: int, recent_return: float | None) -> None:
        now = time.perf_counter()
        if state["task"] == "stopped":
            return
        if state["task"] is None:
            progress.start()
            state["task"] = progress.add_task(description, total=total, completed=steps, rate="—", ret="—")
            state["first"] = (now, steps)
        t0, s0 = state["first"]
        rate = (steps - s0) / (now - t0) if now > t0 and steps > s0 else None
        progress.update(state["task"], completed=steps, rate=fmt(rate, 3), ret=fmt(recent_return, 3))

    def stop() -> None:
        if state["task"] is not None:
            progress.stop()
            state["task"] = "stopped"

    update.stop = stop  # type: ignore[attr-defined]
    try:
        yield update
    finally:
        stop()
