"""Analysis: the residual-scale sweep (4/10/20 mm) from the runs of one or more storages.

Reads every RL run of the SQLite storages trained on one study's CPG (``--study``, default
``trot``; ``--cpg``, default: the only CPG the runs sit on) with ``train-residual
--residual-scale S --seed N`` (docs/results.md, "A larger residual does worse"), their
final-evaluation episodes, and the evaluation episodes of the CPG they sit on (from the first
storage; its episode count is in the JSON); writes one JSON: per run and per scale (mean
over seeds) the speed, beside the CPG alone on its own evaluation episodes. Several storages:
a sweep whose scales ran in copies of the study (e.g. 4 mm in one, 10 and 20 mm in another);
``--learner`` and ``--steps`` keep only the runs of one learner and budget.

Run: .venv/bin/python research/residual_sweep.py studies/rl-sweep.db --out research/results/residual-sweep-trot.json
     .venv/bin/python research/residual_sweep.py studies/rl-trot-crossq.db studies/rl-sweep-crossq.db --cpg trial-142 \
         --learner sbx-crossq --steps 100000 --out research/results/residual-sweep-trot-crossq.json
"""

from __future__ import annotations

import argparse
import json
import sqlite3
from pathlib import Path
from typing import Any

RUNS = (
    "select id, config_json, wall_s, bertctl_version, curve_json, status, cpg_candidate from bertctl_rl_runs"
    " where study_name = ? and kind = 'residual' order by id"
)


def _runs(storage: Path, study: str) -> list[dict[str, Any]]:
    db = sqlite3.connect(f"file:{storage}?mode=ro", uri=True)
    runs = []
    for rid, cfg_json, wall, version, curve_json, status, cpg in db.execute(RUNS, (study,)):
        cfg, curve = json.loads(cfg_json), json.loads(curve_json)
        episodes = db.execute(
            "select speed_mps, mean_ratio, fell from bertctl_episodes where run_id = ? and condition = 'nominal'",
            (rid,),
        ).fetchall()
        runs.append(
            {
                "storage": str(storage),
                "run": f"run-{rid}",
                "cpg": cpg,
                "seed": cfg["seed"],
                "status": status,
                "residual_scale_m": cfg["residual_scale_m"],
                "learner": cfg.get("learner"),
                "preset": cfg.get("preset"),
                "steps": cfg.get("steps"),
                "episodes": len(episodes),
                "speed_mps_mean": sum(e[0] for e in episodes) / len(episodes) if episodes else None,
                "mean_ratio_mean": sum(e[1] for e in episodes) / len(episodes) if episodes else None,
                "falls": sum(bool(e[2]) for e in episodes),
                "training_return_last": curve[-1][1] if curve else None,
                "wall_s": wall,
                "bertctl_version": version,
            }
        )
    return runs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("storage", type=Path, nargs="+", help="the SQLite files of the sweep's runs")
    parser.add_argument("--study", default="trot")
    parser.add_argument("--cpg", help="the CPG candidate the runs sit on (default: the only one)")
    parser.add_argument("--learner", help="keep only this learner's runs")
    parser.add_argument("--steps", type=int, help="keep only runs of this budget")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    missing = [str(path) for path in args.storage if not path.is_file()]
    if missing:
        parser.error(f"no SQLite file {missing[0]}")
    runs = [r for storage in args.storage for r in _runs(storage, args.study)]
    runs = [r for r in runs if args.learner in (None, r["learner"]) and args.steps in (None, r["steps"])]
    runs = [r for r in runs if args.cpg in (None, r["cpg"])]
    if not runs:
        parser.error(f"no {args.study} residual run of {', '.join(map(str, args.storage))} passes the filters")
    for key in ("learner", "steps"):
        values = sorted({str(r[key]) for r in runs})
        if len(values) > 1:
            parser.error(f"the runs mix {key}s ({', '.join(values)}): keep one with --{key}")
    cpgs = sorted({r["cpg"] for r in runs})
    if len(cpgs) != 1:
        parser.error(f"the runs sit on {len(cpgs)} CPGs ({', '.join(map(str, cpgs))}): name one with --cpg")
    (cpg,) = cpgs  # a sweep varies the scale on one CPG
    first = sqlite3.connect(f"file:{args.storage[0]}?mode=ro", uri=True)
    cpg_speeds = [
        row[0]
        for row in first.execute(
            "select speed_mps from bertctl_episodes where study_name = ? and candidate = ? and run_id is null"
            " and condition = 'nominal'",
            (args.study, cpg),
        )
    ]
    by_scale = {}
    for scale in sorted({r["residual_scale_m"] for r in runs}):
        done = [r for r in runs if r["residual_scale_m"] == scale and r["episodes"]]
        by_scale[f"{scale:g}"] = {
            "seeds": [r["seed"] for r in done],
            "speed_mps_mean_over_seeds": sum(r["speed_mps_mean"] for r in done) / len(done) if done else None,
        }
    out = {
        "storage": [str(s) for s in args.storage] if len(args.storage) > 1 else str(args.storage[0]),
        "study": args.study,
        "cpg": cpg,
        "cpg_alone_speed_mps": sum(cpg_speeds) / len(cpg_speeds) if cpg_speeds else None,
        "cpg_alone_episodes": len(cpg_speeds),
        "by_scale": by_scale,
        "runs": runs,
    }
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    for r in runs:
        print(r["storage"], r["run"], r["seed"], r["residual_scale_m"], r["status"], r["episodes"], r["speed_mps_mean"])
    print(json.dumps({"cpg": cpg, "cpg_alone_speed_mps": out["cpg_alone_speed_mps"], "by_scale": by_scale}))


if __name__ == "__main__":
    main()
