"""Analysis: the stiffness sweep of issue 11 (paper: good gaits match the natural dynamics).

Optimizes one gait on the default model with its spring stiffness replaced (``optimize
--stiffness K``) for each K, and on the rigid ablation, each in its own study of one storage;
then ``bertctl report --sweep`` draws the best swing and stance durations and speed against k
and writes ``sweep.json``. Prints each study's best trial and the fitted exponents (a natural
period scales as k^-0.5).

Run: .venv/bin/python research/stiffness_sweep.py --gait trot --trials 150 --out /tmp/sweep
     (the recipe by hand: bertctl optimize trot --stiffness 5.5 --study trot-k5.5 ...;
      bertctl report --sweep-prefix trot-k)
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from bertctl.optimize.optimizer import OptimizeRequest, optimize

STIFFNESSES = ("1.4", "2.75", "5.5", "11", "rigid")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gait", default="trot")
    parser.add_argument("--trials", type=int, default=150)
    parser.add_argument("--n-jobs", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--stiffness", nargs="*", default=list(STIFFNESSES), help="Nm/rad values, or rigid")
    parser.add_argument("--out", type=Path, required=True, help="folder: the storage, sweep.png/svg/json")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    storage = str(args.out / "sweep.db")
    names = []
    for k in args.stiffness:
        name = f"{args.gait}-k{k}"
        rigid = k == "rigid"
        start = time.perf_counter()
        optimize(
            OptimizeRequest(
                gait=args.gait,
                trials=args.trials,
                storage=storage,
                study=name,
                seed=args.seed,
                n_jobs=args.n_jobs,
                stiffness_nm_per_rad=None if rigid else float(k),
                rigid=rigid,
                command_line=f"stiffness_sweep --stiffness {k}",
            )
        )
        print(f"{name}: {args.trials} trials in {time.perf_counter() - start:.0f} s", flush=True)
        names.append(name)
    command = [sys.executable, "-m", "bertctl", "report", "--storage", storage, "--sweep", ",".join(names)]
    command += ["--out", str(args.out)]
    subprocess.run(command, check=True)
    result = json.loads((args.out / "sweep.json").read_text())
    print(f"{'study':14s} {'k (Nm/rad)':>10s} {'best':>8s} {'swing (s)':>9s} {'stance (s)':>10s}")
    for row in result["rows"]:
        k = "rigid" if row["rigid"] else f"{row['stiffness_nm_per_rad']:g}"
        print(f"{row['study']:14s} {k:>10s} {row['best_value']:8.3f} {row['swing_s']:9.3f} {row['stance_s']:10.3f}")
    swing, stance = result["swing_exponent"], result["stance_exponent"]
    print(f"fitted exponents: swing {swing}, stance {stance} (natural period: -0.5)")


if __name__ == "__main__":
    main()
