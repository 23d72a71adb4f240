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


@pytest.fixture
def clock(monkeypatch: pytest.MonkeyPatch) -> _Clock:
    """The display's clock, set by hand."""
    fake = _Clock()
    monkeypatch.setattr(progress.time, "perf_counter", fake)
    return fake


def test_plain_lines_come_every_tenth_of_the_total_or_every_10_s(clock: _Clock) -> None:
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


def test_work_that_joins_a_stage_done_already_does_not_count_in_its_rate(clock: _Clock) -> None:
    sink = io.StringIO()
    with progress_display(Console(file=sink), live=False) as display:
        update = display.counter("train RL arms", "steps")
        update(60_000, 300_000, "")  # one arm's seeds, resumed at their checkpoints
        update(90_000, 600_000, "")  # the second arm joins, with a resumed seed of its own
        for second in range(1, 11):  # then 100 steps/s of training, inside one rate window
            clock.now = float(second)
            update(90_000 + 100 * second, 600_000, "")
    last = sink.getvalue().splitlines()[-1]
    assert last.startswith("train RL arms: 91000/600000 steps (15%), 100 steps/s, elapsed 0:00:10")
    assert last.endswith("ETA 1:24:50")  # 509 000 steps at 100 steps/s, not at the jumps' 3100


def test_the_live_bars_show_the_same_eta_as_the_plain_lines(clock: _Clock) -> None:
    sink = io.StringIO()
    display = ProgressDisplay(Console(file=sink, force_terminal=True, width=200), live=True)
    update = display.counter("train RL arms", "steps")
    update(30_000, 100_000, "")  # 30 000 steps resumed from checkpoints: done before this call
    for second in range(1, 11):
        clock.now = float(second)
        update(30_000 + 100 * second, 100_000, "")
    (stage,) = display._stages
    assert display._bars is not None
    task = display._bars.tasks[0]
    display.close()
    assert task.completed == 31_000 and task.fields["eta"] == "ETA 0:11:30"  # 69 000 steps at 100/s
    assert stage.eta_s(clock.now) == pytest.approx(690.0)


def test_a_stage_ends_with_its_last_state_before_the_next_begins(clock: _Clock) -> None:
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
