"""Analysis: which of issue 11's bands the models of one calibration study meet, alone and together.

Every complete trial of a ``bertctl calibrate`` study is one model of the searched family, and
stores each target's simulated value (a mean over the study's seeds) as a user attribute
``feature:GAIT/PARAMS NAME``. For a study whose target file holds both the hand-tuned and the
paper-optimized gaits (``research/calibration/diagnostic-all-gaits.toml``), this counts the models
inside each band of the issue ("a bert that moves like the robot"): the fitted ones (hand-tuned
trot speed +/-20% of 0.15 m/s and R +/-0.25 of 1.4; pronk height +/-25% of 7.3 cm and R +/-0.5 of
2.9), the held-out ones (paper-optimized trot without a fall, speed +/-30% of 0.26 m/s, R +/-0.4
of 1.9; the paper-optimized pronk higher than the hand-tuned one, with a higher R), and all of
them at once; among the models inside a gait's fitted bands, the held-out bands of that gait;
and per model the two trots' R ratio (the robot's: 1.9 / 1.4 = 1.36). The base model's trial
counts as a model where it lies inside the ranges. Read-only.
Prints a table and writes ``--out``.

Run: .venv/bin/python research/model_family.py studies/calibration-diag.db calibration-diagnostic-v1 \
        --out research/results/model-family-diagnostic.json
"""

from __future__ import annotations

import argparse
import json
import sqlite3
from collections.abc import Callable
from pathlib import Path

import numpy as np

Features = dict[str, float]
TROT_H, TROT_O = "trot/hand-tuned", "trot/paper-optimized"
PRONK_H, PRONK_O = "pronk/hand-tuned", "pronk/paper-optimized"


def _within(value: float, centre: float, half: float) -> bool:
    return abs(value - centre) <= half


BANDS: dict[str, Callable[[Features], bool]] = {
    "fitted: trot speed 0.15 +/- 20%": lambda f: _within(f[f"{TROT_H} speed_mps"], 0.15, 0.03),
    "fitted: trot R 1.4 +/- 0.25": lambda f: _within(f[f"{TROT_H} mean_ratio"], 1.4, 0.25),
    "fitted: pronk height 7.3 cm +/- 25%": lambda f: _within(f[f"{PRONK_H} max_height_gain_m"], 0.073, 0.01825),
    "fitted: pronk R 2.9 +/- 0.5": lambda f: _within(f[f"{PRONK_H} mean_ratio"], 2.9, 0.5),
    "held out: trot no fall": lambda f: f[f"{TROT_O} fell_share"] == 0.0,
    "held out: trot speed 0.26 +/- 30%": lambda f: _within(f[f"{TROT_O} speed_mps"], 0.26, 0.078),
    "held out: trot R 1.9 +/- 0.4": lambda f: _within(f[f"{TROT_O} mean_ratio"], 1.9, 0.4),
    "held out: pronk jumps higher": lambda f: f[f"{PRONK_O} max_height_gain_m"] > f[f"{PRONK_H} max_height_gain_m"],
    "held out: pronk R higher": lambda f: f[f"{PRONK_O} mean_ratio"] > f[f"{PRONK_H} mean_ratio"],
}


def _models(db: sqlite3.Connection, study: str) -> list[Features]:
    rows = db.execute(
        "select t.trial_id, a.key, a.value_json from trials t join studies s on s.study_id = t.study_id "
        "join trial_user_attributes a on a.trial_id = t.trial_id "
        "where s.study_name = ? and t.state = 'COMPLETE' and a.key like 'feature:%'",
        (study,),
    ).fetchall()
    models: dict[int, Features] = {}
    for trial_id, key, value in rows:
        models.setdefault(trial_id, {})[key.removeprefix("feature:")] = float(json.loads(value))
    needed = {
        f"{gait} {name}"
        for gait, names in (
            (TROT_H, ("speed_mps", "mean_ratio")),
            (TROT_O, ("speed_mps", "mean_ratio", "fell_share")),
            (PRONK_H, ("max_height_gain_m", "mean_ratio")),
            (PRONK_O, ("max_height_gain_m", "mean_ratio")),
        )
        for name in names
    }
    return [f for f in models.values() if needed <= set(f)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("storage", type=Path, help="the calibration study's SQLite file")
    parser.add_argument("study", help="the calibration study's name")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    missing = [str(path) for path in [args.storage] if not path.is_file()]
    if missing:
        parser.error(f"no SQLite file {missing[0]}")
    db = sqlite3.connect(f"file:{args.storage}?mode=ro", uri=True)
    models = _models(db, args.study)
    if not models:
        parser.error(f"{args.study}: no complete trial with both gaits' features in {args.storage}")
    counts = {name: sum(band(f) for f in models) for name, band in BANDS.items()}
    fitted = [f for f in models if all(b(f) for n, b in BANDS.items() if n.startswith("fitted"))]
    every = [f for f in fitted if all(b(f) for b in BANDS.values())]
    upright = [f for f in models if f[f"{TROT_O} fell_share"] == 0.0 and f[f"{TROT_H} mean_ratio"] > 0]
    ratios = sorted(f[f"{TROT_O} mean_ratio"] / f[f"{TROT_H} mean_ratio"] for f in upright)
    held_in_fitted = {name: sum(band(f) for f in fitted) for name, band in BANDS.items() if name.startswith("held")}
    same_gait = {}  # each held-out band among the models inside its own gait's two fitted bands
    for gait in ("trot", "pronk"):
        fitted_gait = [f for f in models if all(b(f) for n, b in BANDS.items() if n.startswith(f"fitted: {gait}"))]
        for name, band in BANDS.items():
            if name.startswith(f"held out: {gait}"):
                same_gait[name] = {"models": sum(band(f) for f in fitted_gait), "of": len(fitted_gait)}
    trot_fitted = [f for f in models if all(b(f) for n, b in BANDS.items() if n.startswith("fitted: trot"))]
    held_r = sorted(f[f"{TROT_O} mean_ratio"] for f in trot_fitted)
    higher = sorted(f[f"{PRONK_H} max_height_gain_m"] for f in models if BANDS["held out: pronk jumps higher"](f))
    below, above = [h for h in higher if h < 0.073], [h for h in higher if h >= 0.073]
    result = {
        "storage": str(args.storage),
        "study": args.study,
        "models": len(models),
        "in_band": counts,
        "all_fitted_bands": len(fitted),
        "held_out_bands_among_those": held_in_fitted,
        "held_out_bands_among_the_same_gaits_fitted_bands": same_gait,
        "all_bands": len(every),
        "paper_optimized_trot_r_where_the_hand_tuned_trot_is_fitted": {
            "models": len(held_r),
            "min": held_r[0] if held_r else None,
            "band": [1.5, 2.3],
        },
        "hand_tuned_pronk_height_where_the_optimized_jumps_higher_m": {
            "models": len(higher),
            "largest_below_7.3_cm": below[-1] if below else None,
            "smallest_above_7.3_cm": above[0] if above else None,
            "fitted_band": [0.073 - 0.01825, 0.073 + 0.01825],
        },
        "trot_r_ratio_paper_optimized_over_hand_tuned": {
            "models_without_a_fall": len(upright),
            "min": ratios[0] if ratios else None,
            "median": float(np.median(ratios)) if ratios else None,
            "robot": 1.9 / 1.4,
        },
    }
    print(f"{len(models)} models of {args.study}")
    for name, n in counts.items():
        print(f"  {name:40s} {n:5d}")
    print(f"  {'all four fitted bands':40s} {len(fitted):5d}")
    for name, n in held_in_fitted.items():
        print(f"    and {name:36s} {n:5d}")
    for name, count in same_gait.items():
        print(f"  {name:40s} {count['models']:5d} of the {count['of']} inside its gait's fitted bands")
    print(f"  {'every band':40s} {len(every):5d}")
    if held_r:
        print(f"  paper-optimized trot R where the hand-tuned trot is fitted ({len(held_r)}): min {held_r[0]:.2f}")
    if higher:
        low = f"{100 * below[-1]:.2f}" if below else "-"
        high = f"{100 * above[0]:.2f}" if above else "-"
        print(f"  hand-tuned pronk height where the optimized one jumps higher: at most {low} cm or at least {high} cm")
    if ratios:
        print(
            f"  trot R(paper-optimized) / R(hand-tuned), {len(upright)} models without a fall: "
            f"min {ratios[0]:.2f}, median {np.median(ratios):.2f} (robot 1.36)"
        )
    if args.out:
        args.out.write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
