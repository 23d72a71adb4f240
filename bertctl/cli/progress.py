"""How long commands show their progress: live bars on a terminal, plain lines anywhere else.

``progress_display(console)`` is the one place that chooses (``is_live``). On a terminal it
draws one rich live display on stderr, a bar per stage (optimize, evaluate, train), redrawn in
place. Anywhere else (``nohup``, CI, a notebook, ``bertctl demo > log 2>&1``) it writes plain
lines and nothing else: one per stage every tenth of its total or every ``LINE_EVERY_S``
seconds, whichever comes first, one when the stage ends, each flushed at once and written in
the order things happened, e.g.::

    optimize trot: 12/40 trials (30%), 31 trials/min, elapsed 0:00:23, ETA 0:00:54; best 0.372 (hand-tuned 0.243)

Each stage appears with its first update, so that input errors found before any work starts
stay the only line on stderr.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn
from rich.progress import Progress as LiveBars

from bertctl.cli.render import fmt

if TYPE_CHECKING:
    from bertctl.optimize import Progress

__all__ = ["LINE_EVERY_S", "ProgressDisplay", "is_live", "progress_display"]

LINE_EVERY_S = 10.0
"""Without a terminal, the longest a running stage goes without a line (while it reports)."""

LINES_PER_STAGE = 10
"""Without a terminal, a stage writes a line at least every 1/LINES_PER_STAGE of its total."""

RATE_WINDOW_S = 30.0
"""Rates and ETAs are measured over about the last half minute (training slows down once
gradient steps start)."""

_PER_SECOND = {"steps"}  # rates of other units (trials, episodes) are per minute

Update = Callable[[int, int, str], None]
"""``update(done, total, note)``: a stage's progress; ``note`` is shown after it."""


def is_live(console: Console) -> bool:
    """Whether ``console`` is a terminal that can redraw live bars (else: plain lines)."""
    return console.is_terminal and not console.is_dumb_terminal


@dataclass
class _Stage:
    """One stage's progress, and what its plain lines say."""

    description: str
    unit: str
    done: int = 0
    total: int = 0
    note: str = ""
    first: tuple[float, int] | None = None  # (time, done) of the first update
    recent: deque[tuple[float, int]] = field(default_factory=deque)  # (time, done) of the last RATE_WINDOW_S
    printed: tuple[float, int] | None = None  # (time, done) of the last line written
    task: object = field(default=None)  # the live display's task

    def update(self, done: int, total: int, note: str, now: float) -> None:
        if self.first is not None and total != self.total:
            # work joined the stage (another arm's seeds, resumed at their checkpoints): what it
            # brings was not done at this rate, so the rate is measured again from here
            self.recent.clear()
        self.done, self.total, self.note = done, total, note
        if self.first is None:
            self.first = (now, done)
        self.recent.append((now, done))
        while len(self.recent) > 2 and now - self.recent[1][0] >= RATE_WINDOW_S:
            self.recent.popleft()

    def rate_per_s(self, now: float) -> float | None:
        """Items per second over the last ``RATE_WINDOW_S`` (None until something was done)."""
        t0, done0 = self.recent[0] if self.recent else (now, self.done)
        if self.first is None or now <= t0 or self.done <= self.first[1]:
            return None
        return max(0, self.done - done0) / (now - t0)

    def eta_s(self, now: float) -> float | None:
        """Seconds left at ``rate_per_s`` (None without a rate, or at the end)."""
        rate = self.rate_per_s(now)
        return (self.total - self.done) / rate if rate and self.total > self.done else None

    def line_due(self, now: float) -> bool:
        """A line is due at the first update, at the end, every tenth of the total and every
        ``LINE_EVERY_S`` seconds."""
        if self.printed is None:
            return True
        if self.done >= self.total:  # the end: once
            return self.printed[1] < self.done
        step = max(1, math.ceil(self.total / LINES_PER_STAGE))
        return self.done - self.printed[1] >= step or now - self.printed[0] >= LINE_EVERY_S

    def line(self, now: float) -> str:
        """``optimize trot: 12/40 trials (30%), 31 trials/min, elapsed 0:00:23, ETA 0:00:54; note``."""
        percent = f" ({100 * self.done // self.total}%)" if self.total else ""
        parts = [f"{self.description}: {self.done}/{self.total} {self.unit}{percent}"]
        rate = self.rate_per_s(now)
        if rate is not None:
            per_s = self.unit in _PER_SECOND
            parts.append(f"{fmt(rate)} {self.unit}/s" if per_s else f"{fmt(60 * rate)} {self.unit}/min")
        parts.append(f"elapsed {_clock(now - self.first[0] if self.first else 0.0)}")
        eta_s = self.eta_s(now)
        if eta_s is not None:
            parts.append(f"ETA {_clock(eta_s)}")
        return ", ".join(parts) + (f"; {self.note}" if self.note else "")


def _clock(seconds: float) -> str:
    """``H:MM:SS``."""
    whole = int(seconds)
    return f"{whole // 3600}:{whole // 60 % 60:02d}:{whole % 60:02d}"


class ProgressDisplay:
    """A command's stages, shown live (``live``) or as plain lines on ``console``; its methods
    build the callbacks the library takes (``on_trial``, ``on_episode``, ``on_step``)."""

    def __init__(self, console: Console, live: bool) -> None:
        self.console, self.live = console, live
        self._stages: list[_Stage] = []
        self._lock = threading.Lock()  # callbacks may come from other threads
        self._bars: LiveBars | None = None

    def counter(self, description: str, unit: str) -> Update:
        """A stage counting ``unit`` (trials, episodes, steps)."""
        stage = _Stage(description, unit)
        self._stages.append(stage)

        def update(done: int, total: int, note: str = "") -> None:
            with self._lock:
                now = time.perf_counter()
                stage.update(done, total, note, now)
                self._show(stage, now)

        return update

    def trials(self, description: str) -> Callable[[Progress], None]:
        """``optimize``'s ``on_progress``: trials finished, with the best value so far."""
        update = self.counter(description, "trials")

        def on_trial(p: Progress) -> None:
            note = ""
            if p.best_value is not None:
                baseline = f" (hand-tuned {fmt(p.baseline_value)})" if p.baseline_value is not None else ""
                note = f"best {fmt(p.best_value)}{baseline}"
            update(p.complete, p.target, note)

        return on_trial

    def episodes(self, description: str) -> Callable[[int, int], None]:
        """An ``on_episode(done, total)`` for evaluations."""
        update = self.counter(description, "episodes")
        return lambda done, total: update(done, total, "")

    def steps(self, description: str) -> Callable[[int, int, float | None], None]:
        """Training's ``on_step(steps, target, recent_return)``: steps/s and the recent return."""
        update = self.counter(description, "steps")
        return lambda steps, total, recent: update(steps, total, f"return {fmt(recent)}")

    def note(self, text: str) -> None:
        """One line about a stage with no count (``report: writing ...``), in its place."""
        with self._lock:
            if self.live:
                self.console.print(text, highlight=False, markup=False)
                return
            self._finish_others(None, time.perf_counter())
            self.console.file.write(text + "\n")
            self.console.file.flush()

    def close(self) -> None:
        """End the display: stop the live bars, or write each stage's last unwritten state."""
        with self._lock:
            if self._bars is not None:
                self._bars.stop()
                return
            self._finish_others(None, time.perf_counter())

    def _finish_others(self, current: _Stage | None, now: float) -> None:
        """Write the last state of the stages before ``current`` where a line did not show it,
        so that a stage's last line comes before the next stage's first."""
        for stage in self._stages:
            if stage is not current and stage.printed is not None and stage.printed[1] != stage.done:
                self._write(stage, now)

    def _show(self, stage: _Stage, now: float) -> None:
        if not self.live:
            if stage.printed is None:  # a new stage: the others have ended
                self._finish_others(stage, now)
            if stage.line_due(now):
                self._write(stage, now)
            return
        if self._bars is None:
            self._bars = _live_bars(self.console)
            self._bars.start()
        if stage.task is None:
            stage.task = self._bars.add_task(stage.description, total=stage.total, info="", eta="")
        rate = stage.rate_per_s(now) if stage.unit in _PER_SECOND else None
        info = ", ".join(p for p in (f"{fmt(rate)} steps/s" if rate else "", stage.note) if p)
        eta_s = stage.eta_s(now)
        eta = f"ETA {_clock(eta_s)}" if eta_s is not None else ""
        completed = min(stage.done, stage.total)
        self._bars.update(stage.task, completed=completed, total=stage.total, info=info, eta=eta)  # type: ignore[arg-type]

    def _write(self, stage: _Stage, now: float) -> None:
        """One plain line, flushed at once (never wrapped, never markup)."""
        stage.printed = (now, stage.done)
        self.console.file.write(stage.line(now) + "\n")
        self.console.file.flush()


def _live_bars(console: Console) -> LiveBars:
    """The live display of a terminal: a bar per stage with its count, note, elapsed time and ETA."""
    return LiveBars(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[info]}", markup=False),
        TimeElapsedColumn(),
        TextColumn("{task.fields[eta]}", markup=False),  # the plain lines' ETA: one rate, measured here
        console=console,
        transient=False,
    )


@contextlib.contextmanager
def progress_display(console: Console, live: bool | None = None) -> Iterator[ProgressDisplay]:
    """The progress of a command's stages on ``console``: live bars where it is a terminal,
    plain lines elsewhere (``live`` forces one or the other)."""
    display = ProgressDisplay(console, is_live(console) if live is None else live)
    try:
        yield display
    finally:
        display.close()
