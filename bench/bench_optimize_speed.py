"""Benchmark: wall time of ``bertctl optimize trot --trials 250 --n-jobs 2`` on a fresh study.

Runs the real command (a new process, a new SQLite file in a temporary folder), and prints its
wall time, the trials it finished and the trials per second.

Run: .venv/bin/python bench/bench_optimize_speed.py [--trials 250] [--n-jobs 2]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gait", default="trot")
    parser.add_argument("--trials", type=int, default=250)
    parser.add_argument("--n-jobs", type=int, default=2)
    args = parser.parse_args()
    db = Path(tempfile.mkdtemp(prefix="bertctl-speed-")) / "speed.db"
    command = [
        sys.executable,
        "-m",
        "bertctl",
        "optimize",
        args.gait,
        "--trials",
        str(args.trials),
        "--n-jobs",
        str(args.n_jobs),
        "--storage",
        str(db),
        "--json",
    ]
    start = time.perf_counter()
    proc = subprocess.run(command, capture_output=True, text=True, check=True)
    wall_s = time.perf_counter() - start
    summary = json.loads(proc.stdout)
    print(f"command: bertctl {' '.join(command[3:-3])}")
    print(
        f"wall time: {wall_s:.1f} s for {summary['complete']} finished trials "
        f"({summary['complete'] / wall_s:.2f} trials/s), {summary['failed']} failed"
    )
    print(
        f"best trial {summary['best_trial']}: {summary['best_value']:.4f}; "
        f"hand-tuned trial {summary['baseline_value']:.4f}"
    )


if __name__ == "__main__":
    main()
