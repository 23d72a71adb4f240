"""Analysis: a CPG optimized on one engine, replayed on both (a sim-to-sim check of the CPG arm).

Replays a stored trial of a study (``simulate --study S --trial N``) on PyBullet and on MuJoCo
for the same noise seeds, and writes each engine's per-seed speed, R (whole trial and steady)
and falls, and the ratio MuJoCo / PyBullet of the mean speeds with a bootstrap interval over
the seeds. Both engines run the study's robot model; only ``engine`` differs.

Run: .venv/bin/python research/sim_to_sim_cpg.py --storage STUDY.db --study trot --trial 249 \
         --seeds 10 --out research/results/sim-to-sim-trot-cpg.json
"""

from __future__ import annotations

import argparse
import json
import platform
from pathlib import Path

import numpy as np

from bertctl import __version__
from bertctl.study.replay import ReplayRequest, replay_trial

ENGINES = ("pybullet", "mujoco")


def replays(storage: str, study: str, trial: int, engine: str, seeds: int) -> list[dict[str, float | bool | None]]:
    """One replay of the stored trial per seed on ``engine``."""
    rows = []
    for seed in range(seeds):
        replayed = replay_trial(ReplayRequest(trial=trial, study=study, storage=storage, seed=seed, engine=engine))
        result = replayed.trial
        rows.append(
            {
                "seed": seed,
                "speed_mps": result.speed_mps,
                "ratio": result.mean_ratio,
                "steady_ratio": result.steady_mean_ratio,
                "fell": result.fell,
            }
        )
    return rows


def ratio_interval(top: np.ndarray, bottom: np.ndarray, rng: np.random.Generator) -> list[float]:
    """A 95% bootstrap interval of mean(top) / mean(bottom), seeds resampled in pairs."""
    n = len(top)
    picks = rng.integers(0, n, size=(10_000, n))
    ratios = top[picks].mean(axis=1) / bottom[picks].mean(axis=1)
    return [float(np.percentile(ratios, 2.5)), float(np.percentile(ratios, 97.5))]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--storage", required=True)
    parser.add_argument("--study", required=True)
    parser.add_argument("--trial", type=int, required=True)
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    per_engine = {e: replays(args.storage, args.study, args.trial, e, args.seeds) for e in ENGINES}
    speed = {e: np.array([r["speed_mps"] for r in rows]) for e, rows in per_engine.items()}
    summary = {
        e: {
            "mean_speed_mps": float(speed[e].mean()),
            "mean_ratio": float(np.mean([r["ratio"] for r in rows])),
            "mean_steady_ratio": float(np.mean([r["steady_ratio"] for r in rows])),
            "falls": sum(bool(r["fell"]) for r in rows),
        }
        for e, rows in per_engine.items()
    }
    out = {
        "study": args.study,
        "trial": args.trial,
        "seeds": args.seeds,
        "speed_ratio_mujoco_over_pybullet": float(speed["mujoco"].mean() / speed["pybullet"].mean()),
        "speed_ratio_interval_95": ratio_interval(speed["mujoco"], speed["pybullet"], np.random.default_rng(0)),
        "summary": summary,
        "episodes": per_engine,
        "bertctl_version": __version__,
        "machine": f"{platform.processor() or platform.machine()}, Python {platform.python_version()}",
    }
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps({k: out[k] for k in ("speed_ratio_mujoco_over_pybullet", "speed_ratio_interval_95")}))
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
