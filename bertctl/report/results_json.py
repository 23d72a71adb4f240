"""The figures as data: each study's Table I/II arms as ``<study>-rl.json`` (``report
--results-json DIR``), and every RL arm's per-seed rows as ``seeds.csv``.

Each arm (``bertctl.report.arms``) under its report label (``cpg-hand-tuned``,
``cpg-optimized``, ``cpg+rl-hand-tuned``, ``cpg+rl-optimized``, ``rl-scratch``)::

    {"over": "seeds", "speed_mps": {"iqm", "ci_low", "ci_high", "mean", "mean_ci_low",
     "mean_ci_high", "n"}, "mean_ratio": {...}, "steady_mean_ratio": {...}, "falls", "episodes", "n_seeds",
     "n_seeds_started", "n_seeds_asked", "partial", "env_steps", "group", "preset", "learner",
     "seeds": [per-seed rows], ...}

with ``angular_cost``, ``drift_cost`` and ``reward`` besides for gaits scored by the pronk
reward (``mean_ratio`` is R over the whole trial, ``steady_mean_ratio`` after the gait's first
cycle, with ``n`` 0 in a study stored before it existed), and for a trot's CPG+RL arm
``speed_vs_cpg``: ``{"ratio", "ci_low", "ci_high", "n", "of"}``, its speed over the speed of the
CPG it started from (``bertctl.report.arms.speed_over_cpg``). An arm of several seeds is
aggregated over its seeds (``over: seeds``: each seed's score is its mean over its evaluation
episodes); a CPG arm, and a run trained alone, over episodes (``over: episodes``). ``n_seeds``
counts the finished seeds (None for a CPG arm); ``partial`` is true while fewer finished than
started. The nominal table's arms are ``arms``; where the study has episodes with lateral pushes,
their table's arms are under ``push``; where it has episodes on another engine (``evaluate
--engine``), the sim-to-sim table's rows (``bertctl.report.engines``) are under ``sim_to_sim``:
``{"title", "rows": [{"candidate", "label", "trained_on", "evaluated_on", "pairs", "unpaired",
"own_speed_mps", "other_speed_mps", "speed_ratio", "own_mean_ratio", "other_mean_ratio",
"mean_ratio_ratio" (each {"mean", "low", "high", "n"}), "own_falls", "other_falls"}]}``.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from bertctl import __version__
from bertctl.core.stats import Estimate
from bertctl.errors import ConfigError
from bertctl.report.arms import ARM_LABELS, Arm, arm_metrics
from bertctl.report.candidates import SummaryTable
from bertctl.report.paper_tables import ReportTable
from bertctl.study.schema import CONDITION_PUSH

__all__ = ["RESULTS_SUFFIX", "SEED_COLUMNS", "render_seed_rows", "study_results", "table_arms", "write_results_json"]

RESULTS_SUFFIX = "-rl.json"
SEED_COLUMNS = (
    "study", "gait", "condition", "column", "label", "group", "over", "run", "run_id", "seed", "status",
    "steps_done", "steps_target", "wall_s", "episodes", "falls",
)  # fmt: skip


_ARM_FACTS = ("n_seeds", "n_seeds_started", "n_seeds_asked", "partial", "env_steps", "group", "preset", "learner")


def _interval(iqm: Estimate, mean: Estimate) -> dict[str, Any]:
    a, b = iqm.as_dict(), mean.as_dict()
    return {"iqm": a["mean"], "ci_low": a["low"], "ci_high": a["high"], "mean": b["mean"],
            "mean_ci_low": b["low"], "mean_ci_high": b["high"], "n": a["n"]}  # fmt: skip


def _arm(arm: Arm | None, column: str, gait: str, why: str | None, source: str | None) -> dict[str, Any]:
    """One arm as the results JSON holds it (an empty one, with ``missing``, where no episode is)."""
    metrics = arm_metrics(gait)
    shown = arm or Arm(column, ARM_LABELS[column], [])
    facts = shown.as_dict(metrics)
    return {
        "column": column,
        "over": shown.over,
        **{key: _interval(*shown.estimates(metric)) for key, metric in metrics.items()},
        "falls": sum(e.fell for e in shown.episodes),
        "episodes": len(shown.episodes),
        **{k: facts[k] for k in _ARM_FACTS},
        "checkpoint_step": shown.checkpoint_step,
        "source": source,
        "missing": why,
        "seeds": facts["seeds"],
    }


def table_arms(table: ReportTable) -> dict[str, dict[str, Any]]:
    """Every column's arm of ``table`` under its report label, in the table's order; a trot's
    CPG+RL arm also holds ``speed_vs_cpg``, its speed over its CPG's (``ReportTable.speed_vs_cpg``)."""
    arms = {}
    for col in table.columns:
        arm = _arm(table.arms.get(col), col, table.gait, table.missing.get(col), table.sources.get(col))
        if col in table.speed_vs_cpg:
            arm["speed_vs_cpg"] = table.speed_vs_cpg[col]
        arms[ARM_LABELS[col]] = arm
    return arms


def study_results(tables: Sequence[ReportTable], sim_to_sim: SummaryTable | None = None) -> dict[str, Any]:
    """One study's results: its main table's arms, its pushed table's under ``push``, and its
    sim-to-sim table's rows under ``sim_to_sim`` (where given).

    Raises:
        ConfigError: no table, or tables of several studies.
    """
    if not tables or len({t.study for t in tables}) != 1:
        raise ConfigError("study_results takes the tables of one study")
    main = next((t for t in tables if t.condition != CONDITION_PUSH), tables[0])
    data: dict[str, Any] = {
        "study": main.study,
        "gait": main.gait,
        "condition": main.condition,
        "bertctl_version": __version__,
        "over": "seeds for an arm of several seeds (each seed's score: its mean over its evaluation episodes); "
        "episodes for a CPG arm and a run trained alone; IQM and mean with percentile 95% intervals of a "
        "(stratified) bootstrap, 10000 resamples, seeded",
        "arms": table_arms(main),
    }
    pushed = [t for t in tables if t.condition == CONDITION_PUSH]
    if pushed:
        data["push"] = {"condition": CONDITION_PUSH, "title": pushed[0].title, "arms": table_arms(pushed[0])}
    if sim_to_sim is not None:
        data["sim_to_sim"] = {"title": sim_to_sim.title, "rows": sim_to_sim.data["rows"]}
    return data


def write_results_json(
    tables: Sequence[ReportTable], folder: Path, sim_to_sim: Sequence[SummaryTable] = ()
) -> list[Path]:
    """Write ``<study>-rl.json`` for each study of ``tables`` into ``folder`` (created), with the
    study's sim-to-sim table where ``sim_to_sim`` has one.

    Raises:
        ConfigError: the folder cannot be written.
    """
    by_study: dict[str, list[ReportTable]] = {}
    for table in tables:
        by_study.setdefault(table.study, []).append(table)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        paths = []
        for study, mine in by_study.items():
            path = folder / f"{study}{RESULTS_SUFFIX}"
            engines = next((t for t in sim_to_sim if t.study == study), None)
            text = json.dumps(study_results(mine, engines), indent=1, allow_nan=False)
            path.write_text(text + "\n", encoding="utf-8")
            paths.append(path)
    except OSError as exc:
        raise ConfigError(f"cannot write the results to {folder}: {exc.strerror or exc}") from None
    return paths


def render_seed_rows(tables: Sequence[ReportTable]) -> str:
    """``seeds.csv``: one row per seed of every RL arm of ``tables``, with each metric's mean
    over that seed's evaluation episodes (the score its arm aggregates)."""
    records = []
    keys: dict[str, None] = {}
    for table in tables:
        metrics = arm_metrics(table.gait)
        keys.update(dict.fromkeys(metrics))
        for col, arm in table.arms.items():
            for seed in arm.seeds:
                base = {"study": table.study, "gait": table.gait, "condition": table.condition, "column": col,
                        "label": arm.label, "group": arm.group, "over": arm.over}  # fmt: skip
                records.append({**base, **seed.as_dict(metrics)})
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=[*SEED_COLUMNS, *keys], extrasaction="ignore")
    writer.writeheader()
    writer.writerows(records)
    return buffer.getvalue()
