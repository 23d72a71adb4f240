"""Analysis: what the hips' lateral spacing does to the open-loop gaits (``hip_half_width_m``).

bert's width is not published: the URDF's hips at y = +-0.09 m are an estimate. The paper's
open-loop pronk "rapidly fails when the robot roll angle increases" (1 failure in 5 episodes,
Table II); the calibrated model's never does. This analysis runs, for each width, on a copy of the
model with only ``hip_half_width_m`` changed and the default trial noise:
- the hand-tuned and paper-optimized pronk, ``--pronk-seeds`` seeds each;
- the hand-tuned and paper-optimized trot, ``--trot-seeds`` seeds each;
and prints, per gait, how trials ended (``fell``: rolled or pitched past 0.7 rad or touched
the ground; ``left_area``: left the tracked treadmill), the median and largest |roll| of a
trial, height gain, speed and R.

Run: .venv/bin/python research/hip_width.py --out research/results/hip-width.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

GAITS = (("pronk", "hand-tuned"), ("pronk", "paper-optimized"), ("trot", "hand-tuned"), ("trot", "paper-optimized"))


def _trials(job: tuple[str | None, float, str, str, list[int]]) -> list[dict[str, Any]]:
    model_name, width_m, gait_name, params, seeds = job
    from bertctl.core.config import load_gait
    from bertctl.core.model import load_model
    from bertctl.core.param_set import resolve_params
    from bertctl.robot.factory import sim_backend
    from bertctl.robot.trial import run_trial

    model = load_model(model_name).with_parameters({"hip_half_width_m": width_m})
    sim = sim_backend(model=model)
    gait = load_gait(gait_name)
    try:
        rows = []
        for seed in seeds:
            result = run_trial(gait, resolve_params(gait, params), sim, seed=seed, record=True)
            roll = np.abs(np.asarray(result.trajectory["base_rpy_rad"])[:, 0])  # every control period
            rows.append(
                {
                    "seed": seed,
                    "termination": result.termination,
                    "duration_s": result.duration_s,
                    "max_abs_roll_rad": float(roll.max()),
                    "max_height_gain_m": result.max_height_gain_m,
                    "speed_mps": result.speed_mps,
                    "mean_ratio": result.mean_ratio,
                }
            )
        return rows
    finally:
        sim.close()


def _summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    def mean(key: str) -> float:
        return float(np.mean([r[key] for r in rows]))

    roll = [r["max_abs_roll_rad"] for r in rows]
    return {
        "episodes": len(rows),
        "fell": sum(r["termination"] == "fell" for r in rows),
        "left_area": sum(r["termination"] == "left_area" for r in rows),
        "median_max_abs_roll_rad": float(np.median(roll)),
        "max_abs_roll_rad": float(np.max(roll)),
        "max_height_gain_m": mean("max_height_gain_m"),
        "speed_mps": mean("speed_mps"),
        "mean_ratio": mean("mean_ratio"),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=None, help="model name or file (default: the default model)")
    parser.add_argument(
        "--widths",
        type=float,
        nargs="+",
        default=[0.12, 0.11, 0.1, 0.09, 0.08, 0.07, 0.065, 0.0625, 0.06, 0.055, 0.05],  # hip-width.json's
    )
    parser.add_argument("--pronk-seeds", type=int, default=20)
    parser.add_argument("--trot-seeds", type=int, default=10)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    from bertctl.core.model import MODEL_PARAMETERS, load_model
    from bertctl.errors import BertctlError

    low, high = MODEL_PARAMETERS["hip_half_width_m"]
    if min(args.pronk_seeds, args.trot_seeds, args.jobs) < 1 or not all(low <= w <= high for w in args.widths):
        print(f"hip_width.py: seeds and jobs must be >= 1 and every width in [{low:g}, {high:g}] m", file=sys.stderr)
        sys.exit(2)
    try:
        model = load_model(args.model)
    except BertctlError as exc:
        print(f"hip_width.py: {exc}", file=sys.stderr)
        sys.exit(2)
    start = time.perf_counter()
    jobs: dict[tuple[float, str, str, int], tuple[str | None, float, str, str, list[int]]] = {}
    for width in args.widths:
        for gait, params in GAITS:
            seeds = list(range(args.pronk_seeds if gait == "pronk" else args.trot_seeds))
            for part in range(args.jobs):  # each gait's seeds over the workers
                if seeds[part :: args.jobs]:
                    jobs[(width, gait, params, part)] = (args.model, width, gait, params, seeds[part :: args.jobs])
    with ProcessPoolExecutor(args.jobs) as pool:
        done = dict(zip(jobs, pool.map(_trials, jobs.values()), strict=True))
    rows: dict[tuple[float, str, str], list[dict[str, Any]]] = {}
    for (width, gait, params, _), part_rows in done.items():
        rows.setdefault((width, gait, params), []).extend(part_rows)
    print(
        f"{'width (m)':>9s} {'gait/params':22s} {'fell':>5s} {'left':>5s} {'med|roll|':>9s} {'max|roll|':>9s}"
        f" {'height (cm)':>11s} {'speed':>6s} {'R':>5s}"
    )
    results: dict[str, dict[str, Any]] = {}
    for (width, gait, params), gait_rows in rows.items():
        s = _summary(gait_rows)
        trials = sorted(gait_rows, key=lambda r: r["seed"])
        results.setdefault(f"{width:g}", {})[f"{gait}/{params}"] = {**s, "trials": trials}
        print(
            f"{width:9.3f} {gait + '/' + params:22s} {s['fell']:2d}/{s['episodes']:<2d}"
            f" {s['left_area']:2d}/{s['episodes']:<2d}"
            f" {s['median_max_abs_roll_rad']:9.3f} {s['max_abs_roll_rad']:9.3f} {100 * s['max_height_gain_m']:11.1f}"
            f" {s['speed_mps']:6.3f} {s['mean_ratio']:5.2f}"
        )
    if args.out:
        data = {"model": model.as_dict(), "widths_m": args.widths, "results": results}
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(data, indent=2) + "\n")
    print(f"wall time {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
