"""Analysis: a CPG optimized, or a policy trained, on one engine, replayed on both (sim-to-sim).

Replays a stored trial of a study (``simulate --study S --trial N``), or each of several RL runs'
deterministic policies (``simulate --run RUN``), on PyBullet and on MuJoCo for the same noise
seeds, and writes each engine's per-seed speed, R (whole trial and steady) and falls, and the
ratio MuJoCo / PyBullet of the mean speeds with a bootstrap interval over the episodes. Both
engines run the robot model the CPG or policy was made on; only ``engine`` differs.

Run: .venv/bin/python research/sim_to_sim.py --storage STUDY.db --study trot --trial 249 \
         --seeds 10 --out research/results/sim-to-sim-trot-cpg.json
     .venv/bin/python research/sim_to_sim.py --storage STUDY.db --runs 1,2,3,4,5 \
         --seeds 10 --out research/results/sim-to-sim-trot-rl.json
"""

from __future__ import annotations

import argparse
import json
import platform
from pathlib import Path

import numpy as np

from bertctl import __version__
from bertctl.rl.replay import PolicyReplayRequest, replay_policy
from bertctl.study.episodes import EVAL_SEED_BASE
from bertctl.study.replay import ReplayRequest, replay_trial

ENGINES = ("pybullet", "mujoco")


def _row(source: str, seed: int, result: object) -> dict[str, object]:
    return {
        "source": source,
        "seed": seed,
        "speed_mps": result.speed_mps,  # type: ignore[attr-defined]
        "ratio": result.mean_ratio,  # type: ignore[attr-defined]
        "steady_ratio": result.steady_mean_ratio,  # type: ignore[attr-defined]
        "fell": result.fell,  # type: ignore[attr-defined]
    }


def replays(args: argparse.Namespace, engine: str) -> list[dict[str, object]]:
    """One replay per seed on ``engine``: of the stored trial, or of each run's policy (on the
    seeds its final evaluation used)."""
    rows = []
    if args.runs is None:
        for seed in range(args.seeds):
            request = ReplayRequest(trial=args.trial, study=args.study, storage=args.storage, seed=seed, engine=engine)
            rows.append(_row(f"trial {args.trial}", seed, replay_trial(request).trial))
        return rows
    for run_id in (int(r) for r in args.runs.split(",")):
        for seed in range(EVAL_SEED_BASE, EVAL_SEED_BASE + args.seeds):
            request = PolicyReplayRequest(run_id, storage=args.storage, seed=seed, engine=engine)
            rows.append(_row(f"run {run_id}", seed, replay_policy(request).episode))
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
    parser.add_argument("--study", help="with --trial: the study")
    parser.add_argument("--trial", type=int, help="a stored trial (a CPG)")
    parser.add_argument("--runs", help="RL run ids, comma-separated (their policies)")
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    if (args.trial is None) == (args.runs is None):
        parser.error("give --trial N (with --study) or --runs IDS")
    per_engine = {e: replays(args, e) for e in ENGINES}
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
        "runs": args.runs,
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
