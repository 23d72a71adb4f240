"""Analysis: what black-box optimization buys, over several optimizer seeds.

For each seed, a fresh study optimizes the gait with the paper's budget, then ``evaluate``
re-runs the top candidates and the hand-tuned gait. Prints, per seed and as medians:
- the number of trials until the best trial so far reached the hand-tuned gait's evaluated
  mean objective (and its own single baseline trial);
- the optimized candidate's mean objective, speed and ratio R over the hand-tuned gait's;
- with ``--compare-random``, the best value after ``--compare-at`` trials for TPE and for
  random search (random runs only that many trials).

Run: .venv/bin/python research/optimization_gain.py --gait trot --seeds 5 --compare-random
     .venv/bin/python research/optimization_gain.py --gait pronk --seeds 5
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import optuna
from optuna.trial import TrialState

from bertctl.core.config import load_gait
from bertctl.optimize.evaluation import EvaluateRequest, evaluate
from bertctl.optimize.optimizer import OptimizeRequest, optimize


def _best_so_far(study: optuna.Study, *, without_baseline: bool = False) -> list[float]:
    """Best value after each finished trial; ``without_baseline`` leaves the hand-tuned trial out
    (it counts as a trial, but matching the hand-tuned gait with it proves nothing)."""
    best, curve = float("-inf"), []
    for trial in sorted(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)), key=lambda t: t.number):
        if not (without_baseline and trial.user_attrs.get("baseline")):
            best = max(best, trial.value)
        curve.append(best)
    return curve


def _first_reaching(curve: list[float], level: float) -> int | None:
    return next((i + 1 for i, v in enumerate(curve) if v >= level), None)


def motor_cap_share(gait_name: str, params: dict, seeds: range, model_spec: str | None = None) -> dict[str, float]:
    """Over ``seeds`` trials of ``params``: the share of control samples with |motor velocity| at
    >= 97.5% of the model's cap, over all eight motors and over the FR hip alone (the trace's)."""
    import numpy as np

    from bertctl.core.cpg import CpgParams
    from bertctl.core.model import load_model
    from bertctl.robot.factory import sim_backend
    from bertctl.robot.trial import run_trial

    model = load_model(model_spec)
    backend = sim_backend(model=model)
    level = 0.975 * model.max_motor_velocity_radps
    every, fr_hip = [], []
    try:
        for seed in seeds:
            result = run_trial(load_gait(gait_name), CpgParams.from_mapping(params), backend, seed=seed, record=True)
            velocity = np.abs(np.asarray(result.trajectory["motor_velocity_radps"]))
            every.append(float(np.mean(velocity >= level)))
            fr_hip.append(float(np.mean(velocity[:, 0] >= level)))
    finally:
        backend.close()
    return {"all_motors": float(np.mean(every)), "fr_hip": float(np.mean(fr_hip)), "seeds": len(every)}


def run_seed(
    gait: str, seed: int, trials: int, n_jobs: int, top: int, episodes: int, folder: Path, model: str | None = None
) -> dict:
    from bertctl.core.model import load_model

    url = f"sqlite:///{folder / f'{gait}-tpe-{seed}.db'}"
    start = time.perf_counter()
    robot = load_model(model) if model is not None else None
    optimize(OptimizeRequest(gait=gait, trials=trials, storage=url, seed=seed, n_jobs=n_jobs, model=robot))
    optimize_s = time.perf_counter() - start
    result = evaluate(EvaluateRequest(study=gait, storage=url, top=top, episodes=episodes))
    study = optuna.load_study(study_name=gait, storage=url)
    curve = _best_so_far(study)
    searched = _best_so_far(study, without_baseline=True)
    best = next(c for c in result.candidates if c.candidate == result.most_reliable)
    hand = result.hand_tuned
    baseline_trial = next(t.value for t in study.trials if t.user_attrs.get("baseline"))
    return {
        "seed": seed,
        "optimize_s": optimize_s,
        "trials_to_hand_tuned_mean": _first_reaching(searched, hand.objective.mean),
        "trials_to_baseline_trial": _first_reaching(searched, baseline_trial),
        "best_trial_value": curve[-1],
        "best_at": {n: curve[n - 1] for n in (30, 60, 100, len(curve)) if n <= len(curve)},
        "hand_objective": hand.objective.mean,
        "opt_objective": best.objective.mean,
        "objective_ratio": best.objective.mean / hand.objective.mean,
        "hand_speed": hand.speed_mps.mean,
        "opt_speed": best.speed_mps.mean,
        "hand_ratio_R": hand.mean_ratio.mean,
        "opt_ratio_R": best.mean_ratio.mean,
        "opt_falls": best.falls,
        "most_reliable": result.most_reliable,
        "opt_params": best.params,
        "opt_motor_cap_share": motor_cap_share(gait, best.params, range(episodes), model),
        "hand_motor_cap_share": motor_cap_share(gait, load_gait(gait).hand_tuned.as_dict(), range(episodes), model),
        "storage": url,
    }


def random_best(gait: str, seed: int, trials: int, n_jobs: int, folder: Path) -> float:
    url = f"sqlite:///{folder / f'{gait}-random-{seed}.db'}"
    summary = optimize(
        OptimizeRequest(gait=gait, trials=trials, storage=url, seed=seed, sampler="random", n_jobs=n_jobs)
    )
    study = optuna.load_study(study_name=gait, storage=url)
    return _best_so_far(study)[trials - 1] if summary.complete >= trials else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gait", default="trot")
    parser.add_argument("--model", help="a model name or file (default: the default model); its engine runs it")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--trials", type=int, help="default: the paper's budget for the gait")
    parser.add_argument("--n-jobs", type=int, default=2)
    parser.add_argument("--top", type=int, default=5)
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--compare-random", action="store_true")
    parser.add_argument("--compare-at", type=int, default=100)
    parser.add_argument("--out", type=Path, help="also write the results as JSON here")
    parser.add_argument("--keep", type=Path, help="keep the studies in this (new or empty) folder, for RL on them")
    args = parser.parse_args()
    trials = args.trials or load_gait(args.gait).paper_trials
    if args.keep is not None:
        args.keep.mkdir(parents=True, exist_ok=True)
    folder = args.keep.resolve() if args.keep is not None else Path(tempfile.mkdtemp(prefix="bertctl-research-"))
    rows = []
    for seed in range(args.seeds):
        rows.append(run_seed(args.gait, seed, trials, args.n_jobs, args.top, args.episodes, folder, args.model))
        print(json.dumps(rows[-1]), flush=True)
    med = statistics.median

    def median_of(key: str) -> float:
        values = [r[key] for r in rows if r[key] is not None]
        return med(values) if values else float("nan")

    print(
        f"\n{args.gait}: {args.seeds} seeds x {trials} trials (TPE, --n-jobs {args.n_jobs}), "
        f"evaluate --top {args.top} --episodes {args.episodes}"
    )
    print(f"median optimize wall time: {median_of('optimize_s'):.0f} s")
    print("median trials (counting the hand-tuned first trial, not letting it count as a match) until the best")
    print(f"  reached the hand-tuned evaluated mean: {median_of('trials_to_hand_tuned_mean')}")
    print(f"  reached the hand-tuned single trial: {median_of('trials_to_baseline_trial')}")
    print(f"median optimized / hand-tuned objective: {median_of('objective_ratio'):.2f}x")
    print(f"median speed hand-tuned {median_of('hand_speed'):.3f} m/s, optimized {median_of('opt_speed'):.3f} m/s")
    print(f"median ratio R hand-tuned {median_of('hand_ratio_R'):.2f}, optimized {median_of('opt_ratio_R'):.2f}")
    result = {"gait": args.gait, "trials": trials, "rows": rows}
    if args.compare_random:
        at = args.compare_at
        tpe = [r["best_at"][at] for r in rows if at in r["best_at"]]
        rnd = [random_best(args.gait, seed, at, args.n_jobs, folder) for seed in range(args.seeds)]
        print(
            f"best after {at} trials, per seed: TPE {[round(v, 4) for v in tpe]}, random {[round(v, 4) for v in rnd]}"
        )
        print(f"median best after {at} trials: TPE {med(tpe):.4f}, random {med(rnd):.4f}")
        result.update(tpe_at=tpe, random_at=rnd)
    if args.out:
        args.out.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
