"""Benchmark report: the residual-scale sweep (4/10/20 mm) from the runs of one storage.

Reads every RL run of an SQLite storage trained with ``train-residual --residual-scale S --seed N``
(docs/results.md, "A larger residual does worse"), their final-evaluation episodes, and the
evaluation episodes of the CPG they sit on; writes one JSON: per run and per scale (mean over
seeds) the speed, beside the CPG alone on its own evaluation episodes.

Run: .venv/bin/python bench/residual_sweep.py studies/rl-sweep.db --out docs/results/residual-sweep-trot.json
"""

from __future__ import annotations

import argparse
import json
import sqlite3
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("storage", type=Path, help="the SQLite file of the sweep's runs")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    db = sqlite3.connect(f"file:{args.storage}?mode=ro", uri=True)
    runs, cpgs = [], set()
    query = "select id, config_json, wall_s, bertctl_version, curve_json, status, cpg_candidate from bertctl_rl_runs"
    for rid, cfg_json, wall, version, curve_json, status, cpg in db.execute(query + " order by id"):
        cfg, curve = json.loads(cfg_json), json.loads(curve_json)
        episodes = db.execute(
            "select speed_mps, mean_ratio, fell from bertctl_episodes where run_id = ? and condition = 'nominal'",
            (rid,),
        ).fetchall()
        cpgs.add(cpg)
        runs.append(
            {
                "run": f"run-{rid}",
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
    (cpg,) = cpgs  # a sweep varies the scale on one CPG
    cpg_speeds = [
        row[0]
        for row in db.execute(
            "select speed_mps from bertctl_episodes where candidate = ? and run_id is null and condition = 'nominal'",
            (cpg,),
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
        "storage": str(args.storage),
        "cpg": cpg,
        "cpg_alone_speed_mps": sum(cpg_speeds) / len(cpg_speeds) if cpg_speeds else None,
        "cpg_alone_episodes": len(cpg_speeds),
        "by_scale": by_scale,
        "runs": runs,
    }
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    for r in runs:
        print(r["run"], r["seed"], r["residual_scale_m"], r["status"], r["episodes"], r["speed_mps_mean"], r["falls"])
    print(json.dumps({"cpg": cpg, "cpg_alone_speed_mps": out["cpg_alone_speed_mps"], "by_scale": by_scale}))


if __name__ == "__main__":
    main()
