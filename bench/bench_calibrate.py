"""Benchmark: a calibration against the paper, as ``bertctl calibrate studies/calibration/paper.toml
--trials 200 --n-jobs 2`` runs it, on a temporary storage.

Prints the wall time, finished trials per second, the wall time per trial, and the simulation's
real-time factor: simulated trial time (settling excluded) over wall time, for the whole run
(all workers together) and per process (each trial's simulated time over its own simulation
time). Then the targets against the best trial, and the best trial's parameters.

Run: .venv/bin/python bench/bench_calibrate.py                 # 200 trials, 2 workers
     .venv/bin/python bench/bench_calibrate.py --trials 10     # a quick check
     .venv/bin/python bench/bench_calibrate.py --storage /tmp/fit.db   # keep the study (resume it later)
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import optuna
from optuna.trial import TrialState

from bertctl.calibrate import CalibrateRequest, calibrate

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--targets", default=str(ROOT / "studies" / "calibration" / "paper.toml"))
    parser.add_argument("--trials", type=int, default=200)
    parser.add_argument("--n-jobs", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", help="also write the best trial's model here (models/NAME.toml)")
    parser.add_argument("--json", action="store_true", help="print the measurements as JSON")
    parser.add_argument("--storage", help="a new SQLite file to keep the study in (default: a temporary one)")
    parser.add_argument("--start-from", help="a model file whose values are the first trial queued")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-calibrate-") as folder:
        url = f"sqlite:///{Path(args.storage).resolve() if args.storage else Path(folder) / 'calibrate.db'}"
        request = CalibrateRequest(
            targets=args.targets,
            trials=args.trials,
            storage=url,
            seed=args.seed,
            n_jobs=args.n_jobs,
            out=args.out,
            start_from=args.start_from,
        )
        start = time.perf_counter()
        summary = calibrate(request)
        wall_s = time.perf_counter() - start
        study = optuna.load_study(study_name=request.study_name, storage=url)
        trials = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    sim_s = sum(t.user_attrs.get("sim_s", 0.0) for t in trials)
    sim_wall_s = sum(t.user_attrs.get("sim_wall_s", 0.0) for t in trials)
    result = {
        "trials": summary.finished,
        "complete": summary.complete,
        "pruned": summary.pruned,
        "n_jobs": args.n_jobs,
        "wall_s": wall_s,
        "trials_per_s": summary.run_now / wall_s,
        "wall_s_per_trial": wall_s / max(summary.run_now, 1),
        "sim_s_per_trial": sim_s / max(len(trials), 1),
        "realtime_factor_total": sim_s / wall_s,
        "realtime_factor_per_process": sim_s / sim_wall_s if sim_wall_s else None,
        "base_error": summary.base_value,
        "best_error": summary.best_value,
        "best_trial": summary.best_trial,
    }
    if args.json:
        print(json.dumps({**result, "targets": summary.targets, "parameters": summary.parameters}))
        return
    for key, value in result.items():
        print(f"{key:28s} {value:.4g}" if isinstance(value, float) else f"{key:28s} {value}")
    print("\ntarget                                   value   base model  best trial  error (scales)")
    for row in summary.targets:
        cells = [row["value"], row["base"], row["best"], row["error"]]
        print(f"{row['label']:38s}" + "".join(f"{c:12.4g}" if c is not None else f"{'-':>12s}" for c in cells))
    print("\nparameter                        best trial   range")
    for row in summary.parameters:
        span = f"fixed {row['fixed']:g}" if row["fixed"] is not None else f"[{row['low']:g}, {row['high']:g}]"
        best = f"{row['best']:12.4g}" if row["best"] is not None else f"{'-':>12s}"
        print(f"{row['name']:30s} {best}   {span}")


if __name__ == "__main__":
    main()
