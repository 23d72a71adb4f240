"""Interrupt a fake-backend `bertctl optimize` at random moments and count the runs that do not
exit 130 within 20 s (a hang: before core.interrupt, about 1 in 40 waited forever for Optuna's
heartbeat thread).

Run: .venv/bin/python bench/bench_interrupts.py [--runs 40] [--signal int|term]
"""

from __future__ import annotations

import argparse
import random
import signal
import subprocess
import sys
import tempfile
from collections import Counter
from pathlib import Path


def _one(sig: signal.Signals, rng: random.Random) -> str:
    with tempfile.TemporaryDirectory() as folder:
        command = [sys.executable, "-m", "bertctl", "optimize", "trot", "--trials", "50"]
        command += ["--storage", str(Path(folder) / "s.db"), "--backend", "fake"]
        proc = subprocess.Popen(
            command,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        )
        try:
            proc.wait(timeout=rng.uniform(2.5, 5.0))
            return f"finished first (exit {proc.returncode})"
        except subprocess.TimeoutExpired:
            proc.send_signal(sig)
        try:
            return f"exit {proc.wait(timeout=20)}"
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            return "hang"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=40)
    parser.add_argument("--signal", choices=("int", "term"), default="int")
    args = parser.parse_args()
    sig = signal.SIGINT if args.signal == "int" else signal.SIGTERM
    rng = random.Random(0)
    outcomes = Counter(_one(sig, rng) for _ in range(args.runs))
    print(f"{args.runs} runs interrupted by SIG{args.signal.upper()}:")
    for outcome, count in sorted(outcomes.items()):
        print(f"  {outcome}: {count}")


if __name__ == "__main__":
    main()
