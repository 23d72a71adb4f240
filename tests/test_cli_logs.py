"""Logs that work without a terminal: under nohup, CI or a notebook, long commands write plain
progress lines while they run, flushed at once, in order, and nothing of the live display
(issue 13)."""

from __future__ import annotations

import io
import re
import subprocess
import time
from pathlib import Path

import pytest
from rich.console import Console

from bertctl.cli import progress
from bertctl.cli.progress import ProgressDisplay, is_live, progress_display
from bertctl.optimize import Progress
from tests.conftest import bertctl_command

LINE = re.compile(r"^optimize trot: (\d+)/(\d+) trials \(\d+%\)")


def _progress_lines(log: Path) -> list[str]:
    return [line for line in log.read_text().splitlines() if LINE.match(line)]


def test_optimize_writes_progress_lines_to_a_log_file_while_it_runs(tmp_path: Path) -> None:
    log = tmp_path / "optimize.log"
    command = bertctl_command(
        "optimize", "trot", "--trials", "40", "--storage", str(tmp_path / "s.db"), "--backend", "fake", "--n-jobs", "1"
    )
    with log.open("w") as sink:
        proc = subprocess.Popen(command, stdout=sink, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 120
        while len(_progress_lines(log)) < 2 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        seen_while_running = _progress_lines(log)
        still_running = proc.poll() is None
    finally:
        proc.terminate()  # SIGTERM: stops like Ctrl-C (exit 130), with a summary
        proc.wait(timeout=60)
    assert still_running, log.read_text()
    assert len(seen_while_running) >= 2, log.read_text()
    text = log.read_text()
    assert "\x1b" not in text and "\r" not in text  # no live display: no escapes, no redraws
    done = [int(LINE.match(line).group(1)) for line in _progress_lines(log)]  # type: ignore[union-attr]
    assert done == sorted(done) and done[-1] > done[0]
    later = seen_while_running[1]
    assert re.search(r"trials/min, elapsed \d+:\d\d:\d\d, ETA \d+:\d\d:\d\d; best \S+ \(hand-tuned \S+\)$", later)


class _Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_plain_lines_come_every_tenth_of_the_total_or_every_10_s(monkeypatch: pytest.MonkeyPatch) -> None:
    clock = _Clock()
    monkeypatch.setattr(progress.time, "perf_counter", clock)
    sink = io.StringIO()
    with progress_display(Console(file=sink), live=False) as display:
        update = display.counter("evaluate", "episodes")
        for done in range(1, 51):  # 50 episodes, one per second: a line at 1, then every 5 (a tenth)
            clock.now = float(done)
            update(done, 50, "")
        slow = display.counter("train", "steps")
        for steps in range(0, 1000, 50):  # 20 updates 3 s apart: a line every 10 s
            clock.now += 3.0
            slow(steps, 100_000, "return 1.0")
    lines = sink.getvalue().splitlines()
    evaluate = [line for line in lines if line.startswith("evaluate")]
    assert [int(line.split()[1].split("/")[0]) for line in evaluate] == [1, 6, 11, 16, 21, 26, 31, 36, 41, 46, 50]
    assert evaluate[-1] == "evaluate: 50/50 episodes (100%), 60.0 episodes/min, elapsed 0:00:49"
    assert "ETA" not in evaluate[-1] and "ETA 0:00:44" in evaluate[1]
    train = [line for line in lines if line.startswith("train")]
    assert len(train) == 6  # updates at 53, 56, ..., 110 s: lines at 53, 65, 77, 89, 101, and 110 at close
    assert train[1].endswith("; return 1.0") and "steps/s" in train[1]


def test_a_stage_ends_with_its_last_state_before_the_next_begins(monkeypatch: pytest.MonkeyPatch) -> None:
    clock = _Clock()
    monkeypatch.setattr(progress.time, "perf_counter", clock)
    sink = io.StringIO()
    with progress_display(Console(file=sink), live=False) as display:
        optimize = display.trials("optimize trot")
        evaluate = display.episodes("evaluate")
        for complete in (1, 2, 3):  # interrupted at 3 of 40: the line at 1 does not show it
            clock.now += 1
            optimize(Progress(complete=complete, target=40, best_value=0.3, baseline_value=0.2))
        evaluate(1, 6)
        display.note("report: writing the tables and figures to report/")
    heads = [line.split(",")[0] for line in sink.getvalue().splitlines()]
    assert heads == [
        "optimize trot: 1/40 trials (2%)",
        "optimize trot: 3/40 trials (7%)",
        "evaluate: 1/6 episodes (16%)",
        "report: writing the tables and figures to report/",
    ]


def test_the_choice_is_made_in_one_place() -> None:
    assert not is_live(Console(file=io.StringIO()))
    assert is_live(Console(file=io.StringIO(), force_terminal=True))
    display = ProgressDisplay(Console(file=io.StringIO()), live=False)
    display.close()  # nothing was shown: nothing is written
    assert display.console.file.getvalue() == ""  # type: ignore[attr-defined]
