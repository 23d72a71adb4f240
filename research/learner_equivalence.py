"""Analysis: does a faster learner learn the same? Two seed groups of one arm, side by side.

Each group is one arm's seeds (the same study, CPG, preset and seeds; only the learner differs,
e.g. sb3-contrib's TQC against SBX's TQC with the ``authors`` preset). For each group:
- the learning curve: each seed's training return (SB3's mean over its last 10 episodes, as the
  run stores it) at ``--at`` steps, and the IQM over the seeds with its stratified-bootstrap 95%
  interval (``bertctl.core.stats``);
- the deterministic policy's evaluation at the end: each seed's mean speed, R and falls over its
  stored evaluation episodes, and the IQM of the speeds with its interval;
- the env steps per second each seed trained at (wall clock: what the machine was doing then is
  part of it, so the bench's figures, not these, are the throughput comparison).

Intervals that overlap at every step are the check "learns the same"; they say nothing finer.
A figure draws each group's IQM curve with its band.

Run: .venv/bin/python research/learner_equivalence.py \
         --group sb3-tqc=STUDY.db:seeds-A --group sbx-tqc=STUDY.db:seeds-B \
         --study trot --at 25000 50000 75000 100000 \
         --out research/results/learner-equivalence-trot --figure docs/figures/learner-equivalence-trot.png
"""

from __future__ import annotations

import argparse
import json
import platform
from pathlib import Path
from typing import Any

import numpy as np
import sqlalchemy as sa
from sqlalchemy.orm import Session

from bertctl import __version__
from bertctl.core.stats import stratified_bootstrap
from bertctl.study.schema import Episode, RlRun


def _group_runs(db: Path, study: str, group: str) -> list[RlRun]:
    engine = sa.create_engine(f"sqlite:///{db}")
    with Session(engine) as session:
        runs = [
            r
            for r in session.scalars(sa.select(RlRun).where(RlRun.study_name == study).order_by(RlRun.id))
            if (r.config.get("seed_group") or {}).get("name") == group
        ]
        session.expunge_all()
    newest = {r.seed: r for r in runs}  # a seed trained again: its newest run
    return [newest[s] for s in sorted(newest)]


def _episodes(db: Path, study: str, run: RlRun) -> list[Episode]:
    engine = sa.create_engine(f"sqlite:///{db}")
    with Session(engine) as session:
        rows = list(
            session.scalars(
                sa.select(Episode).where(
                    Episode.study_name == study, Episode.run_id == run.id, Episode.condition == "nominal"
                )
            )
        )
        session.expunge_all()
    return rows


def _at(curve: list[list[float]], step: int) -> float:
    """The curve's last return at or before ``step`` (NaN before its first). A point is
    ``[step, mean return of the last 10 episodes, mean episode length, wall s]``."""
    before = [point[1] for point in curve if point[0] <= step]
    return float(before[-1]) if before else float("nan")


def _estimate(values: list[float]) -> dict[str, float]:
    e = stratified_bootstrap(values, "iqm")
    return {"iqm": e.mean, "low": e.low, "high": e.high, "n": e.n}


def group_summary(label: str, db: Path, study: str, group: str, steps: list[int]) -> dict[str, Any]:
    runs = _group_runs(db, study, group)
    seeds = []
    for run in runs:
        episodes = _episodes(db, study, run)
        seeds.append(
            {
                "seed": run.seed,
                "run": f"run-{run.id}",
                "status": run.status,
                "steps_done": run.steps_done,
                "learner": run.config.get("learner"),
                "preset": run.preset,
                "cpg": run.cpg_candidate,
                "wall_s": run.wall_s,
                "env_steps_per_s": run.steps_done / run.wall_s if run.wall_s else None,
                # a step the run has not reached yet: NaN, not its latest point
                "curve_at": {str(s): _at(run.curve, s) if s <= run.steps_done else float("nan") for s in steps},
                "eval_episodes": len(episodes),
                "eval_speed_mps": float(np.mean([e.speed_mps for e in episodes])) if episodes else None,
                "eval_mean_ratio": float(np.mean([e.mean_ratio for e in episodes if e.mean_ratio is not None]))
                if episodes
                else None,
                "eval_falls": sum(e.fell for e in episodes),
                "devices": sorted({str(seg.get("device")) for seg in run.segments if seg.get("device")}),
            }
        )
    finished = [s for s in seeds if s["status"] == "finished"]
    return {
        "label": label,
        "storage": str(db),
        "group": group,
        "seeds": seeds,
        "curve_iqm": {
            str(step): _estimate([s["curve_at"][str(step)] for s in seeds if np.isfinite(s["curve_at"][str(step)])])
            for step in steps
        },
        "eval_speed_iqm": _estimate([s["eval_speed_mps"] for s in finished if s["eval_speed_mps"] is not None]),
        "curves": {f"run-{r.id}": (r.curve, r.steps_done) for r in runs},
    }


def overlaps(a: dict[str, float], b: dict[str, float]) -> bool | None:
    if not (np.isfinite(a["low"]) and np.isfinite(b["low"])):
        return None
    return bool(a["low"] <= b["high"] and b["low"] <= a["high"])


def figure(groups: list[dict[str, Any]], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid = np.arange(2_000, 100_001, 2_000)
    fig, ax = plt.subplots(figsize=(7, 4))
    for g in groups:
        # a run not yet at a step has no point there (a running seed does not hold its last value)
        values = np.array(
            [[_at(curve, s) if s <= done else np.nan for s in grid] for curve, done in g["curves"].values()]
        )
        iqm, low, high = [], [], []
        for column in values.T:
            e = _estimate([v for v in column if np.isfinite(v)]) if np.isfinite(column).any() else None
            iqm.append(e["iqm"] if e else np.nan)
            low.append(e["low"] if e else np.nan)
            high.append(e["high"] if e else np.nan)
        finished = sum(seed["status"] == "finished" for seed in g["seeds"])
        ax.plot(grid, iqm, label=f"{g['label']} ({len(values)} seeds, {finished} at 100k)")
        ax.fill_between(grid, low, high, alpha=0.25)
    ax.set_xlabel("env steps")
    ax.set_ylabel("training return (last 10 episodes), IQM over seeds")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--group", action="append", required=True, help="LABEL=DB:SEED_GROUP")
    parser.add_argument("--study", default="trot")
    parser.add_argument("--at", type=int, nargs="+", default=[25_000, 50_000, 75_000, 100_000])
    parser.add_argument("--out", type=Path, required=True, help="writes OUT.json and OUT.md")
    parser.add_argument("--figure", type=Path)
    args = parser.parse_args()
    groups = []
    for spec in args.group:
        label, rest = spec.split("=", 1)
        db, group = rest.rsplit(":", 1)
        groups.append(group_summary(label, Path(db), args.study, group, args.at))
    a, b = groups[0], groups[1] if len(groups) > 1 else groups[0]
    result = {
        "bertctl_version": __version__,
        "machine": f"{platform.machine()}, {platform.python_version()}",
        "study": args.study,
        "groups": [{k: v for k, v in g.items() if k != "curves"} for g in groups],
        "overlap": {
            **{str(s): overlaps(a["curve_iqm"][str(s)], b["curve_iqm"][str(s)]) for s in args.at},
            "eval_speed": overlaps(a["eval_speed_iqm"], b["eval_speed_iqm"]),
        },
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps(result, indent=2) + "\n")
    lines = [
        f"| group | seeds finished | {' | '.join(f'return at {s // 1000}k' for s in args.at)} | eval speed (m/s) | "
        "env steps/s per seed |",
        "|---|---|" + "---|" * len(args.at) + "---|---|",
    ]
    for g in groups:
        cells = [
            f"{g['curve_iqm'][str(s)]['iqm']:.2f} [{g['curve_iqm'][str(s)]['low']:.2f}, "
            f"{g['curve_iqm'][str(s)]['high']:.2f}]"
            for s in args.at
        ]
        speed = g["eval_speed_iqm"]
        rates = [s["env_steps_per_s"] for s in g["seeds"] if s["env_steps_per_s"]]
        finished = sum(s["status"] == "finished" for s in g["seeds"])
        lines.append(
            f"| {g['label']} | {finished} of {len(g['seeds'])} | {' | '.join(cells)} | "
            f"{speed['iqm']:.3f} [{speed['low']:.3f}, {speed['high']:.3f}] | "
            f"{min(rates):.1f}–{max(rates):.1f} |"
        )
    lines.append("")
    lines.append("Overlap of the 95% intervals: " + ", ".join(f"{k}: {v}" for k, v in result["overlap"].items()))
    args.out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    if args.figure:
        figure(groups, args.figure)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
