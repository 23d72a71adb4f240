"""Benchmark: wall time of ``bertctl optimize trot --trials 250 --n-jobs 2`` on a fresh study,
on one engine or on each of several side by side (``--engines pybullet,mujoco``).

Runs the real command (a new process, a new SQLite file in a temporary folder) per engine, on
the same model (``--model``, default the default model, run on each engine with ``--engine``)
and seed, and prints each one's wall time, the trials it finished, trials per second, and the
engines' ratio. The machine line says what else shared it.

Run: .venv/bin/python bench/bench_optimize_speed.py [--trials 250] [--n-jobs 2] [--engines pybullet,mujoco]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine import machine_line  # bench/machine.py: the same line in every bench


def run_once(args: argparse.Namespace, engine: str | None) -> dict:
    """One ``bertctl optimize`` in a fresh study; its summary with ``wall_s``."""
    db = Path(tempfile.mkdtemp(prefix="bertctl-speed-")) / "speed.db"
    command = [sys.executable, "-m", "bertctl", "optimize", args.gait, "--trials", str(args.trials)]
    command += ["--n-jobs", str(args.n_jobs), "--seed", str(args.seed), "--storage", str(db), "--json"]
    if args.model is not None:
        command += ["--model", args.model]
    if engine is not None:
        command += ["--engine", engine]
    start = time.perf_counter()
    proc = subprocess.run(command, capture_output=True, text=True, check=True)
    summary = json.loads(proc.stdout)
    summary["wall_s"] = time.perf_counter() - start
    summary["command"] = "bertctl " + " ".join(c for c in command[3:] if c not in (str(db), "--storage"))
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gait", default="trot")
    parser.add_argument("--trials", type=int, default=250)
    parser.add_argument("--n-jobs", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--model", help="a model name or file (default: the default model)")
    parser.add_argument("--engines", help="comma-separated engines to run in turn (default: the model's own)")
    args = parser.parse_args()
    print(machine_line())
    engines = args.engines.split(",") if args.engines else [None]
    results = {}
    for engine in engines:
        summary = run_once(args, engine)
        results[engine] = summary
        print(f"command: {summary['command']}")
        print(
            f"  wall time: {summary['wall_s']:.1f} s for {summary['complete']} finished trials "
            f"({summary['complete'] / summary['wall_s']:.2f} trials/s), {summary['failed']} failed; "
            f"best trial {summary['best_trial']}: {summary['best_value']:.4f}; "
            f"hand-tuned trial {summary['baseline_value']:.4f}",
            flush=True,
        )
    if len(engines) > 1:
        first = results[engines[0]]["wall_s"]
        for engine in engines[1:]:
            print(f"{engine} runs {first / results[engine]['wall_s']:.2f}x as fast as {engines[0]} (wall time)")


if __name__ == "__main__":
    main()
