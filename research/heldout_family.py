"""Analysis (issue 27, "Where a held-out number is missed"): over a calibration's searched family,
which fitted feature pulls against a held-out number?

From the calibration study STUDY in STORAGE_URL (read only), ``--trials`` N complete trials: the
N/2 with the lowest error and N/2 drawn at random (``--select-seed``) from the rest, so the
figure spans the family and not only its optimum. Each trial's model is the base model of
``--targets`` (``load_model(targets.model)``) with the model parameters the trial stored
(``bertctl.calibrate.fit_trial.MODEL_ATTR``); the held-out quantity ``--measure`` is measured
on it over seeds 0..S-1 (``--seeds``), default trial noise, no pushes, 5 s trials, one
simulation per (trial, parameter set) in a worker of a process pool (``--n-jobs``).

Measures (``MEASURES``, a registry: a third is one more ``Measure``):
- ``pronk-falls``: the open-loop hand-tuned pronk's falls of S (the robot: 1 in 5; issue 27's
  band 2-8 of 20, scaled to S), with two parameter sets: studies/pronk.toml's hand-tuned set as
  the paper gives it (``paper``, the figure's y) and the trial's own drawn ``pronk/hand-tuned``
  values (``bertctl.calibrate.fit_trial.GAITS_ATTR``, ``drawn``); beside each, the median over
  the seeds of the largest |trunk roll| of the trial (from the recorded tracking samples).
- ``optimized-pronk-height``: the pronk's ``paper-optimized`` set against its hand-tuned one
  (the paper's: "the optimized pronk jumps higher"): the median height gain of each and their
  difference (the figure's y; the held-out band: above 0).

The target file gives only the targets' labels, values and scales (``Target.error``): each
trial's features are the ones the study stored (``feature:<label>``), so a target file whose
nuisance ranges differ from the study's is fine. The JSON holds per trial its number, error,
each target's normalised error and the held-out numbers, and the Spearman rank correlation of
each held-out number with each target's signed and squared normalised error (and the trial's
error). The figure: one scatter panel per fitted target (x: its signed normalised error, y: the
held-out number), the best trial marked, the held-out band shaded, each panel titled with its
rank correlations; the suptitle names the targets whose squared error correlates most with it.

Run: .venv/bin/python research/heldout_family.py sqlite:////tmp/fit/paper.db --study calibration-paper \
        --targets studies/calibration/paper.toml --measure pronk-falls --trials 40 --seeds 20 --n-jobs 2 \
        --out research/results/heldout-family-pronk-falls.json --figure docs/figures/heldout-pronk-falls.png
Run: .venv/bin/python research/heldout_family.py - --from-json research/results/heldout-family-pronk-falls.json \
        --y median_max_abs_roll_rad_paper --figure docs/figures/heldout-pronk-roll.png   (and --y falls_drawn)
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
FEATURE_PREFIX = "feature:"  # bertctl.calibrate stores each target's simulated feature as feature:<label>
PRONK_FAIL_SHARE = (0.1, 0.4)  # issue 27: the open-loop hand-tuned pronk fails in 2-8 of 20 seeds


class Job(NamedTuple):
    """One parameter set's seeds on one trial's model: ``params`` is a set's name or a mapping of
    the five CPG parameters."""

    trial: int
    key: str
    base_model: str
    model_values: dict[str, float]
    gait: str
    params: str | dict[str, float]
    seeds: tuple[int, ...]
    record: bool


def run_job(job: Job) -> dict[str, Any]:
    """The job's trials on one simulation (in a worker): per seed, the fall, the termination,
    the height gain and (recorded) the largest |trunk roll|."""
    from bertctl.core.config import load_gait
    from bertctl.core.cpg import CpgParams
    from bertctl.core.model import load_model
    from bertctl.core.param_set import resolve_params
    from bertctl.robot.factory import sim_backend
    from bertctl.robot.trial import TrialSettings, run_trial

    gait = load_gait(job.gait)
    params = resolve_params(gait, job.params) if isinstance(job.params, str) else CpgParams.from_mapping(job.params)
    sim = sim_backend(model=load_model(job.base_model).with_parameters(job.model_values))
    rows = []
    try:
        for seed in job.seeds:
            result = run_trial(gait, params, sim, seed=seed, settings=TrialSettings(duration_s=5.0), record=job.record)
            row = {
                "seed": seed,
                "fell": bool(result.fell),
                "termination": result.termination,
                "max_height_gain_m": float(result.max_height_gain_m),
            }
            if job.record:
                row["max_abs_roll_rad"] = float(np.abs(result.trajectory["tracking_rpy_rad"][:, 0]).max())
            rows.append(row)
    finally:
        sim.close()
    return {"trial": job.trial, "key": job.key, "params": params.as_dict(), "per_seed": rows}


# --- the measures ------------------------------------------------------------------------------


class Measure(NamedTuple):
    """A held-out quantity: its parameter sets (``sets(trial attrs)`` -> key -> (gait, set name or
    values)), whether its trials are recorded, how a trial's jobs become its numbers
    (``numbers(key -> per-seed rows)``), the number the figure plots and its band."""

    description: str
    sets: Callable[[dict[str, Any]], dict[str, tuple[str, str | dict[str, float]]]]
    record: bool
    numbers: Callable[[dict[str, list[dict[str, Any]]]], dict[str, float]]
    primary: str
    band: Callable[[int], tuple[float, float]]
    ylabel: str


def _median(rows: list[dict[str, Any]], key: str) -> float:
    values = [r[key] for r in rows if key in r and math.isfinite(r[key])]
    return float(np.median(values)) if values else math.nan


def _pronk_sets(attrs: dict[str, Any]) -> dict[str, tuple[str, str | dict[str, float]]]:
    from bertctl.calibrate.fit_trial import GAITS_ATTR

    sets: dict[str, tuple[str, str | dict[str, float]]] = {"paper": ("pronk", "hand-tuned")}
    drawn = attrs.get(GAITS_ATTR, {}).get("pronk/hand-tuned")
    return sets | ({"drawn": ("pronk", dict(drawn))} if drawn is not None else {})


def _pronk_falls(done: dict[str, list[dict[str, Any]]]) -> dict[str, float]:
    numbers: dict[str, float] = {}
    for key, rows in done.items():
        numbers[f"falls_{key}"] = float(sum(r["fell"] for r in rows))
        numbers[f"median_max_abs_roll_rad_{key}"] = _median(rows, "max_abs_roll_rad")
    return numbers


def _pronk_height(done: dict[str, list[dict[str, Any]]]) -> dict[str, float]:
    median = {key.replace("-", "_"): _median(rows, "max_height_gain_m") for key, rows in done.items()}
    falls = {f"falls_{key.replace('-', '_')}": float(sum(r["fell"] for r in rows)) for key, rows in done.items()}
    heights = {f"median_height_gain_{key}_m": value for key, value in median.items()}
    return {"height_gain_difference_m": median["optimized"] - median["hand_tuned"], **heights, **falls}


MEASURES: dict[str, Measure] = {
    "pronk-falls": Measure(
        "open-loop hand-tuned pronk, no pushes",
        _pronk_sets,
        True,
        _pronk_falls,
        "falls_paper",
        lambda seeds: (PRONK_FAIL_SHARE[0] * seeds, PRONK_FAIL_SHARE[1] * seeds),
        "falls (paper's hand-tuned pronk)",
    ),
    "optimized-pronk-height": Measure(
        "pronk, paper-optimized against hand-tuned",
        lambda attrs: {"hand-tuned": ("pronk", "hand-tuned"), "optimized": ("pronk", "paper-optimized")},
        False,
        _pronk_height,
        "height_gain_difference_m",
        lambda seeds: (0.0, math.inf),
        "optimized - hand-tuned height gain (m)",
    ),
}


# --- the family --------------------------------------------------------------------------------


def pick_trials(trials: list[Any], count: int, select_seed: int) -> list[tuple[Any, str]]:
    """``count`` complete trials with a finite error: the count/2 best, and the rest drawn at
    random (seeded) from the others, each with how it was chosen, best first."""
    complete = sorted((t for t in trials if t.value is not None and math.isfinite(t.value)), key=lambda t: t.value)
    best = count // 2
    rest = complete[best:]
    drawn = np.random.default_rng(select_seed).choice(len(rest), size=min(count - best, len(rest)), replace=False)
    return [(t, "best") for t in complete[:best]] + [(rest[i], "random") for i in sorted(drawn)]


def trial_errors(attrs: dict[str, Any], targets: Any) -> tuple[dict[str, float], dict[str, float]]:
    """A trial's stored feature of each target, and its normalised error (NaN where not stored)."""
    stored = {t.label: attrs.get(FEATURE_PREFIX + t.label) for t in targets.targets}
    features = {label: math.nan if value is None else float(value) for label, value in stored.items()}
    return features, {t.label: t.error(features[t.label]) for t in targets.targets}


def spearman(x: list[float], y: list[float]) -> dict[str, float]:
    """Spearman's rho of the pairs where both are finite (NaN with fewer than 3, or a constant)."""
    from scipy.stats import spearmanr

    pairs = [(a, b) for a, b in zip(x, y, strict=True) if math.isfinite(a) and math.isfinite(b)]
    if len(pairs) < 3 or len({a for a, _ in pairs}) < 2 or len({b for _, b in pairs}) < 2:
        return {"rho": math.nan, "p": math.nan, "n": len(pairs)}
    result = spearmanr([a for a, _ in pairs], [b for _, b in pairs])
    return {"rho": float(result.statistic), "p": float(result.pvalue), "n": len(pairs)}


def correlations(rows: list[dict[str, Any]], labels: list[str]) -> dict[str, dict[str, Any]]:
    """Each held-out number -> each target (and ``error``, the trial's) -> rho with the signed
    and the squared normalised error."""
    out: dict[str, dict[str, Any]] = {}
    for number in rows[0]["held_out"]:
        held = [r["held_out"][number] for r in rows]
        table = {"error": {"value": spearman([r["error"] for r in rows], held)}}
        for label in labels:
            signed = [r["errors"][label] for r in rows]
            table[label] = {"signed": spearman(signed, held), "squared": spearman([e * e for e in signed], held)}
        out[number] = table
    return out


def family(args: argparse.Namespace) -> dict[str, Any]:
    """Pick the trials, measure each in the pool, correlate."""
    import optuna

    from bertctl.calibrate.fit_trial import MODEL_ATTR
    from bertctl.core.calibration_targets import load_targets

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    targets = load_targets(args.targets)
    study = optuna.load_study(study_name=args.study, storage=args.storage)
    trials = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    chosen = pick_trials(trials, args.trials, args.select_seed)
    measure, seeds = MEASURES[args.measure], tuple(range(args.seeds))
    jobs = [
        Job(t.number, key, targets.model, dict(t.user_attrs[MODEL_ATTR]), gait, params, seeds, measure.record)
        for t, _ in chosen
        for key, (gait, params) in measure.sets(t.user_attrs).items()
    ]
    start = time.perf_counter()
    with ProcessPoolExecutor(args.n_jobs) as pool:
        done = list(pool.map(run_job, jobs))
    wall_s = time.perf_counter() - start
    rows = []
    for trial, how in chosen:
        mine = {d["key"]: d for d in done if d["trial"] == trial.number}
        features, errors = trial_errors(trial.user_attrs, targets)
        rows.append(
            {
                "number": trial.number,
                "chosen_as": how,
                "error": float(trial.value),
                "errors": errors,
                "features": features,
                "held_out": measure.numbers({k: d["per_seed"] for k, d in mine.items()}),
                "sets": {k: d["params"] for k, d in mine.items()},
                "per_seed": {k: d["per_seed"] for k, d in mine.items()},
            }
        )
    return {
        "storage": args.storage,
        "study": args.study,
        "targets": str(args.targets),
        "base_model": targets.model,
        "measure": args.measure,
        "description": measure.description,
        "primary": measure.primary,
        "ylabel": measure.ylabel,
        "band": list(measure.band(args.seeds)),
        "seeds": list(seeds),
        "select_seed": args.select_seed,
        "complete_trials": len(trials),
        "n_jobs": args.n_jobs,
        "simulated_trials": len(jobs) * args.seeds,
        "wall_s": wall_s,
        "targets_table": [
            {"label": t.label, "value": t.value, "scale": t.scale, "weight": t.weight} for t in targets.targets
        ],
        "trials": rows,
    }


def summarise(result: dict[str, Any]) -> dict[str, Any]:
    """``result`` with the correlations and, for the primary number, how many trials lie in its
    band (derived from ``trials`` alone, so an earlier result can be re-derived)."""
    labels = [t["label"] for t in result["targets_table"]]
    low, high = result["band"]
    held = [r["held_out"][result["primary"]] for r in result["trials"]]
    return {
        **result,
        "in_band": {"trials": sum(low <= h <= high for h in held), "of": len(held)},
        "correlations": correlations(result["trials"], labels),
    }


# --- the figure --------------------------------------------------------------------------------


def strongest(result: dict[str, Any], number: str, count: int = 3) -> list[tuple[str, float]]:
    """The targets whose squared error correlates most (|rho|) with the held-out ``number``."""
    table = result["correlations"][number]
    rhos = [(label, c["squared"]["rho"]) for label, c in table.items() if "squared" in c]
    return sorted((r for r in rhos if math.isfinite(r[1])), key=lambda r: -abs(r[1]))[:count]


def figure(result: dict[str, Any], path: Path, number: str | None = None) -> None:
    """One scatter panel per target: its signed normalised error against the held-out ``number``
    (None: the measure's primary, whose band is shaded), the best trial starred, |error| <= 1
    (one scale) in grey."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows, primary = result["trials"], number or result["primary"]
    low, high = result["band"] if primary == result["primary"] else (math.nan, math.nan)
    labels = [t["label"] for t in result["targets_table"]]
    top = {label for label, _ in strongest(result, primary)}
    columns = 4
    fig, axes = plt.subplots(math.ceil(len(labels) / columns), columns, figsize=(16, 3.1 * math.ceil(len(labels) / 4)))
    held = np.array([r["held_out"][primary] for r in rows])
    best = min(range(len(rows)), key=lambda i: rows[i]["error"])
    colours = ["#dd5a2b" if r["chosen_as"] == "best" else "#4c72b0" for r in rows]
    for ax, label in zip(axes.flat, labels, strict=False):
        x = np.array([r["errors"][label] for r in rows])
        ax.axvspan(-1, 1, color="#bbbbbb", alpha=0.3, lw=0, zorder=0.5)
        ax.scatter(x, held, c=colours, s=18, alpha=0.7)
        ax.scatter([x[best]], [held[best]], marker="*", s=160, c="black", zorder=3)
        if math.isfinite(low):  # the whole band in view (an open one up to the data's top)
            y0, y1 = ax.get_ylim()
            ax.set_ylim(min(y0, low - 0.05 * (y1 - y0)), max(y1, high if math.isfinite(high) else y1))
            ax.axhspan(low, min(high, ax.get_ylim()[1]), color="#d9ead3", lw=0, zorder=0)
        c = result["correlations"][primary][label]
        ax.set_title(
            f"{label}\nrho signed {c['signed']['rho']:+.2f}, squared {c['squared']['rho']:+.2f}",
            fontsize=8,
            color="#b00020" if label in top else "black",
        )
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    for ax in axes.flat[len(labels) :]:
        ax.axis("off")
    for ax in axes[:, 0]:
        ax.set_ylabel(result["ylabel"] if primary == result["primary"] else primary, fontsize=8)
    names = ", ".join(f"{label} ({rho:+.2f})" for label, rho in strongest(result, primary)) or "none (a constant)"
    if primary == result["primary"]:
        names += f"; in the band: {result['in_band']['trials']} of {result['in_band']['of']} trials"
    fig.suptitle(
        f"{result['description']}: {primary} over {len(rows)} trials of {result['study']} "
        f"({len(result['seeds'])} seeds each); x: the target's signed normalised error (grey: within one scale)\n"
        f"red: the {sum(r['chosen_as'] == 'best' for r in rows)} best, blue: drawn at random, star: the best; "
        f"green: the held-out band\nsquared error most rank-correlated with it: {names}",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0, 1, 0.94))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100, metadata={"Title": f"{result['study']}: {primary} over the family"})
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("storage", help="the calibration study's storage URL (read only)")
    parser.add_argument("--study", default="calibration-paper")
    parser.add_argument("--targets", type=Path, default=ROOT / "studies" / "calibration" / "paper.toml")
    parser.add_argument("--measure", choices=sorted(MEASURES), default="pronk-falls")
    parser.add_argument("--trials", type=int, default=40)
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--select-seed", type=int, default=0, help="seeds the random half of the trials")
    parser.add_argument("--n-jobs", type=int, default=2)
    parser.add_argument("--out", type=Path)
    parser.add_argument("--figure", type=Path)
    parser.add_argument("--y", help="the held-out number the figure plots (default: the measure's primary)")
    parser.add_argument("--from-json", type=Path, help="re-draw the figure of an earlier --out, simulating nothing")
    args = parser.parse_args()
    if min(args.trials, args.seeds, args.n_jobs) < 1:
        parser.error("--trials, --seeds and --n-jobs must be at least 1")
    result = summarise(json.loads(args.from_json.read_text()) if args.from_json else family(args))
    if args.y is not None and args.y not in result["correlations"]:
        parser.error(f"--y: one of {', '.join(result['correlations'])}")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=1) + "\n")
    if args.figure:
        figure(result, args.figure, args.y)
    print_table(result)


def print_table(result: dict[str, Any]) -> None:
    """Each held-out number's correlations, the strongest (|rho| of the squared error) first."""
    for number, table in result["correlations"].items():
        print(f"{number} against each target's normalised error (Spearman rho; n, p of the squared):")
        rows = sorted(
            (c for c in table.items() if "signed" in c[1]),
            key=lambda c: -np.nan_to_num(abs(c[1]["squared"]["rho"]), nan=-1),
        )
        for label, c in rows:
            sq = c["squared"]
            rho = f"signed {c['signed']['rho']:+.2f}  squared {sq['rho']:+.2f}"
            print(f"  {label:60s} {rho} (n {sq['n']}, p {sq['p']:.2g})")
        print(f"  {'error (the trial)':60s} {table['error']['value']['rho']:+.2f}")
    band = result["in_band"]
    print(f"{result['primary']} in {result['band']}: {band['trials']} of {band['of']} trials")
    print(f"{result['simulated_trials']} trials in {result['wall_s']:.0f} s on {result['n_jobs']} workers")


if __name__ == "__main__":
    main()
