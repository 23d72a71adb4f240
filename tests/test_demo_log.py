"""`bertctl demo > log 2>&1` writes progress lines while it runs (issue 13: under nohup or CI the
demo used to print nothing for minutes, then its progress bars in reverse order)."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import pytest

from tests.conftest import bertctl_command

pytestmark = pytest.mark.sim


def test_a_piped_demo_writes_progress_lines_before_it_ends(tmp_path: Path) -> None:
    log = tmp_path / "demo.log"
    command = bertctl_command(
        "demo",
        "--trials", "30",
        "--episodes", "1",
        "--rl-steps", "0",
        "--storage", str(tmp_path / "demo.db"),
        "--out", str(tmp_path / "report"),
    )  # fmt: skip
    with log.open("w") as sink:
        proc = subprocess.Popen(command, stdout=sink, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 240
        while "trials" not in log.read_text() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        seen_while_running = log.read_text()
        still_running = proc.poll() is None
    finally:
        proc.terminate()
        proc.wait(timeout=120)
    assert still_running, log.read_text()
    first = [line for line in seen_while_running.splitlines() if "trials" in line]
    assert first and first[0].startswith("optimize demo-trot: "), seen_while_running
    assert "\x1b" not in log.read_text() and "\r" not in log.read_text()
