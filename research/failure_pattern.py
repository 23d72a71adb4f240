"""Analysis: does any model of a calibration study fail the way the robot does?

The robot's hand-tuned pronk fails about 1 time in 5 without any push (paper, Table II), while
its paper-optimized trot runs without a fall (Table I). A calibration study whose target file
holds both fall shares beside paper.toml's four hand-tuned targets
(``research/calibration/diagnostic-roll.toml`` and ``diagnostic-roll-narrow.toml``) stores, per
complete trial, each target's simulated value as ``feature:GAIT/PARAMS NAME`` (a mean over the
study's seeds, so a fall share steps by 1 / seeds). This counts, over the study's models:

- the robot's failure pattern: the hand-tuned pronk falling in 10-30% of the seeds, and that
  together with the paper-optimized trot upright in every seed;
- the same inside the issue's four fitted bands (hand-tuned trot speed +/-20% of 0.15 m/s and R
  +/-0.25 of 1.4; pronk height +/-25% of 7.3 cm and R +/-0.5 of 2.9);
- per width of the hips (``hip_half_width_m``, 1 cm bins), how many models let the pronk fall at
  all and how many keep the trot up;
- what the pronk looks like where it falls (height and R).

Read-only. Prints a table and writes ``--out``.

Run: .venv/bin/python research/failure_pattern.py studies/calibration-roll.db calibration-diagnostic-roll \
        calibration-diagnostic-roll-narrow --out research/results/failure-pattern.json
"""

from __future__ import annotations

import argparse
import json
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np

TROT_SPEED, TROT_R = "trot/hand-tuned speed_mps", "trot/hand-tuned mean_ratio"
PRONK_HEIGHT, PRONK_R = "pronk/hand-tuned max_height_gain_m", "pronk/hand-tuned mean_ratio"
PRONK_FELL, TROT_O_FELL = "pronk/hand-tuned fell_share", "trot/paper-optimized fell_share"
WIDTH = "hip_half_width_m"
ROBOT_FALL_SHARE = (0.1, 0.3)  # about 1 in 5 (Table II), +/- one fall in 10 seeds
PATTERN_KEYS = ("trial", "error", WIDTH, PRONK_FELL, TROT_O_FELL, TROT_SPEED, TROT_R, PRONK_HEIGHT, PRONK_R)


def fitted(model: dict[str, float]) -> bool:
    """Inside all four of the issue's fitted bands."""
    return (
        abs(model[TROT_SPEED] - 0.15) <= 0.03
        and abs(model[TROT_R] - 1.4) <= 0.25
        and abs(model[PRONK_HEIGHT] - 0.073) <= 0.01825
        and abs(model[PRONK_R] - 2.9) <= 0.5
    )


def robot_pronk(model: dict[str, float]) -> bool:
    """The hand-tuned pronk falls about 1 time in 5."""
    low, high = ROBOT_FALL_SHARE
    return low - 1e-9 <= model[PRONK_FELL] <= high + 1e-9


def robot_pattern(model: dict[str, float]) -> bool:
    """The hand-tuned pronk falls about 1 time in 5 and the paper-optimized trot never."""
    return robot_pronk(model) and model[TROT_O_FELL] == 0.0


def load_models(db: sqlite3.Connection, study: str) -> list[dict[str, float]]:
    """Each complete trial's features, its width and its error."""
    trials = db.execute(
        "select t.trial_id, t.number, v.value from trials t join studies s on s.study_id = t.study_id "
        "join trial_values v on v.trial_id = t.trial_id where s.study_name = ? and t.state = 'COMPLETE'",
        (study,),
    ).fetchall()
    models: dict[int, dict[str, float]] = {tid: {"trial": number, "error": value} for tid, number, value in trials}
    for tid, key, value in db.execute(
        "select a.trial_id, a.key, a.value_json from trial_user_attributes a join trials t on t.trial_id = a.trial_id "
        "join studies s on s.study_id = t.study_id where s.study_name = ? and a.key like 'feature:%'",
        (study,),
    ):
        if tid in models:
            models[tid][key.removeprefix("feature:")] = float(json.loads(value))
    for tid, value in db.execute(
        "select p.trial_id, p.param_value from trial_params p join trials t on t.trial_id = p.trial_id "
        "join studies s on s.study_id = t.study_id where s.study_name = ? and p.param_name = ?",
        (study, WIDTH),
    ):
        if tid in models:
            models[tid][WIDTH] = float(value)
    needed = {TROT_SPEED, TROT_R, PRONK_HEIGHT, PRONK_R, PRONK_FELL, TROT_O_FELL}
    # The base model's trial has no sampled width where it sat outside the range; it is the URDF's.
    return [m | {WIDTH: m.get(WIDTH, 0.09)} for m in models.values() if needed <= set(m)]


def summarize(models: list[dict[str, float]]) -> dict[str, Any]:
    """The counts this analysis reports, for one study's models."""
    falling = [m for m in models if m[PRONK_FELL] > 0]
    pattern = [m for m in models if robot_pattern(m)]
    bins: dict[str, dict[str, int]] = {}
    for m in models:
        low = np.floor(m[WIDTH] * 100) / 100
        empty = {"models": 0, "pronk_falls": 0, "trot_upright": 0, "both": 0}
        row = bins.setdefault(f"{low:.2f}-{low + 0.01:.2f}", empty)
        row["models"] += 1
        row["pronk_falls"] += m[PRONK_FELL] > 0
        row["trot_upright"] += m[TROT_O_FELL] == 0.0
        row["both"] += m[PRONK_FELL] > 0 and m[TROT_O_FELL] == 0.0
    best = min(models, key=lambda m: m["error"])
    return {
        "models": len(models),
        "pronk_falls_at_all": len(falling),
        "pronk_falls_10_to_30_percent": sum(robot_pronk(m) for m in models),
        "robot_pattern": len(pattern),
        "robot_pattern_and_fitted_bands": sum(fitted(m) for m in pattern),
        "fitted_bands": sum(fitted(m) for m in models),
        "fitted_bands_and_pronk_falls": sum(fitted(m) and m[PRONK_FELL] > 0 for m in models),
        "fitted_bands_and_trot_upright": sum(fitted(m) and m[TROT_O_FELL] == 0.0 for m in models),
        "where_the_pronk_falls": {
            "height_m": _spread([m[PRONK_HEIGHT] for m in falling]),
            "mean_ratio": _spread([m[PRONK_R] for m in falling]),
            "paper_optimized_trot_fell_share": _spread([m[TROT_O_FELL] for m in falling]),
        },
        "robot_pattern_models": sorted(
            ({k: m[k] for k in PATTERN_KEYS} for m in pattern),
            key=lambda m: m["error"],
        ),
        "by_width_m": dict(sorted(bins.items())),
        "best": best,
    }


def _spread(values: list[float]) -> dict[str, float] | None:
    if not values:
        return None
    return {"min": float(np.min(values)), "median": float(np.median(values)), "max": float(np.max(values))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("storage", type=Path, help="the calibration studies' SQLite file")
    parser.add_argument("studies", nargs="+", help="calibration study names")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    if not args.storage.is_file():
        parser.error(f"no SQLite file {args.storage}")
    db = sqlite3.connect(f"file:{args.storage}?mode=ro", uri=True)
    result: dict[str, Any] = {"storage": str(args.storage), "studies": {}}
    for study in args.studies:
        models = load_models(db, study)
        if not models:
            parser.error(f"{study}: no complete trial with the roll targets' features in {args.storage}")
        summary = summarize(models)
        result["studies"][study] = summary
        print(f"{study}: {summary['models']} models")
        for key in (
            "pronk_falls_at_all",
            "pronk_falls_10_to_30_percent",
            "robot_pattern",
            "robot_pattern_and_fitted_bands",
            "fitted_bands",
            "fitted_bands_and_pronk_falls",
            "fitted_bands_and_trot_upright",
        ):
            print(f"  {key:34s} {summary[key]:5d}")
        where = summary["where_the_pronk_falls"]
        if where["height_m"]:
            height, ratio = where["height_m"], where["mean_ratio"]
            print(
                f"  where the pronk falls: height {100 * height['min']:.1f}-{100 * height['max']:.1f} cm"
                f" (median {100 * height['median']:.1f}), R {ratio['min']:.2f}-{ratio['max']:.2f}"
            )
        print("  width (m)     models  pronk falls  trot upright  both")
        for width, row in summary["by_width_m"].items():
            counts = f"{row['models']:6d} {row['pronk_falls']:12d} {row['trot_upright']:13d} {row['both']:5d}"
            print(f"  {width:12s} {counts}")
        best = summary["best"]
        print(
            f"  best: trial {best['trial']}, error {best['error']:.2f}, hips {best[WIDTH]:.3f} m, pronk fell "
            f"{best[PRONK_FELL]:.1f}, trot fell {best[TROT_O_FELL]:.1f}"
        )
    if args.out:
        args.out.write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
