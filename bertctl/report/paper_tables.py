"""The paper's tables, computed only from stored evaluation episodes.

Table I (trot): speed, mean ratio R over the whole trial and in steady state ("Steady R", after
the gait's first cycle; ``TrialResult.steady_mean_ratio``) for RL, CPG hand-tuned, CPG optimized, CPG+RL hand-tuned,
CPG+RL optimized. Table II (pronk): mean reward, drift cost, angular-velocity cost, max height,
failures, mean R and steady R for the four CPG columns. Each cell is a mean with its 95% bootstrap
interval and its episode count; a column with no episodes says why, and is never filled in
from anywhere else. An RL column with a seed group of several seeds (``bertctl.report.arms``)
shows the IQM over its seeds with a stratified-bootstrap interval and how many seeds finished.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from html import escape
from typing import Any

from bertctl.core.stats import Estimate, bootstrap_mean, significant
from bertctl.errors import UnknownNameError
from bertctl.report.arms import (
    ARM_LABELS,
    CPG_OF_COLUMN,
    RL_COLUMNS,
    Arm,
    arm_metrics,
    reward_term,
    rl_arm,
    speed_over_cpg,
)
from bertctl.study.episodes import steady_ratio
from bertctl.study.schema import CONDITION_NOMINAL, CONDITION_PUSH, LABEL_HAND_TUNED, Episode, RlRun

__all__ = [
    "FORMATS",
    "Cell",
    "ReportTable",
    "build_table",
    "column_names",
    "latex_escape",
    "most_reliable_note",
    "render_tables",
]

FORMATS: tuple[str, ...] = ("md", "csv", "latex", "html", "json")
_NO_RL = "no RL run stored yet (bertctl train-residual / train-scratch)"


@dataclass(frozen=True)
class Cell:
    """One table cell: an estimate over ``estimate.n`` episodes, or a count (failures).

    A cell of a seed arm (``seeds_started`` > 0) holds in ``estimate`` the IQM over its
    ``seeds`` finished seeds (each seed's score its mean over its episodes) and in ``mean`` their
    mean, each with its stratified-bootstrap interval; ``episodes`` counts every episode behind it.
    """

    estimate: Estimate | None = None
    count: int | None = None
    episodes: int = 0
    mean: Estimate | None = None
    seeds: int = 0
    seeds_started: int = 0

    @property
    def over(self) -> str:
        """``seeds`` or ``episodes``: what the estimate aggregates."""
        return "seeds" if self.seeds_started else "episodes"

    def text(self, digits: int = 3) -> str:
        """``mean [low, high] (n=N)`` with ``digits`` significant digits (``significant``),
        ``iqm [low, high] (IQM, 5 seeds)`` over seeds (``3 of 5 seeds: partial``), ``K of N`` for
        counts, ``—`` when empty."""
        if self.count is not None:
            return f"{self.count} of {self.episodes}"
        if self.estimate is None or self.estimate.n == 0:
            return "—"
        e = self.estimate
        low, high = significant(e.low, digits), significant(e.high, digits)
        if self.over == "seeds":
            seeds = f"{self.seeds} seeds" if self.seeds == self.seeds_started else (
                f"{self.seeds} of {self.seeds_started} seeds: partial")  # fmt: skip
            if e.n < self.seeds:  # a finished seed whose episodes give no finite value here
                seeds += f"; {self.seeds - e.n} without a value"
            return f"{significant(e.mean, digits)} [{low}, {high}] (IQM, {seeds})"
        return f"{significant(e.mean, digits)} [{low}, {high}] (n={e.n})"

    def as_dict(self) -> dict[str, Any]:
        """Plain data: ``{mean, low, high, n}`` over episodes, ``{count, episodes}`` for counts;
        over seeds also ``iqm``, ``iqm_low``, ``iqm_high``, ``over``, ``seeds_started``, ``episodes``."""
        if self.count is not None:
            return {"count": self.count, "episodes": self.episodes}
        if self.estimate is None:
            return {"mean": None, "low": None, "high": None, "n": 0}
        if self.over == "episodes":
            return self.estimate.as_dict()
        iqm = self.estimate.as_dict()
        mean = self.mean.as_dict() if self.mean else {"mean": None, "low": None, "high": None}
        return {"mean": mean["mean"], "low": mean["low"], "high": mean["high"], "n": self.seeds,
                "iqm": iqm["mean"], "iqm_low": iqm["low"], "iqm_high": iqm["high"], "over": "seeds",
                "seeds_started": self.seeds_started, "episodes": self.episodes}  # fmt: skip


@dataclass
class ReportTable:
    """A paper-style table of one study."""

    study: str
    gait: str
    title: str
    columns: list[str]
    rows: list[str]
    cells: dict[tuple[str, str], Cell]
    missing: dict[str, str] = field(default_factory=dict)  # column -> why it is empty
    sources: dict[str, str] = field(default_factory=dict)  # column -> which run or candidate filled it
    # (row, column) -> the paper's value beside the cell and the ratio (``bertctl.report.paper``);
    # a cell the paper has no counterpart of has no entry
    paper: dict[tuple[str, str], dict[str, Any]] = field(default_factory=dict)
    condition: str = CONDITION_NOMINAL
    arms: dict[str, Arm] = field(default_factory=dict)  # column -> what fills it (``bertctl.report.arms``)
    # a trot's CPG+RL column -> its speed over its CPG's (``bertctl.report.arms.speed_over_cpg``)
    speed_vs_cpg: dict[str, dict[str, Any] | None] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """Plain data: every cell's mean, interval and count, the paper's values (None where
        the paper has no counterpart), and each column's arm with its per-seed rows."""
        metrics = arm_metrics(self.gait)
        return {
            "study": self.study,
            "gait": self.gait,
            "title": self.title,
            "columns": self.columns,
            "rows": self.rows,
            "cells": {row: {col: self.cells[row, col].as_dict() for col in self.columns} for row in self.rows},
            "missing": self.missing,
            "sources": self.sources,
            "paper": {row: {col: self.paper.get((row, col)) for col in self.columns} for row in self.rows},
            "condition": self.condition,
            "arms": {col: arm.as_dict(metrics) for col, arm in self.arms.items()},
        }


_Metric = Callable[[Episode], float | None]


TROT_ROWS: dict[str, _Metric] = {
    "Speed (m/s)": lambda e: e.speed_mps,
    "Mean R": lambda e: e.mean_ratio,
    "Steady R": steady_ratio,  # a study stored before it existed: "—"
}
PRONK_ROWS: dict[str, _Metric | None] = {
    "Mean reward": lambda e: e.reward,
    "Drift cost": lambda e: reward_term(e, "drift_cost"),
    "Angular vel. cost": lambda e: reward_term(e, "angular_velocity_cost"),
    "Max height (cm)": lambda e: 100.0 * e.max_height_gain_m,
    "Failures": None,  # a count, not a mean
    "Mean R": lambda e: e.mean_ratio,
    "Steady R": steady_ratio,
}


def _columns(gait: str, optimized: str | None, suffix: str) -> list[tuple[str, Callable[[Episode], bool], str]]:
    """(column, which episodes belong to it, why it may be empty) in the paper's order."""

    def label(name: str) -> Callable[[Episode], bool]:
        return lambda e: e.label == name

    optimized_note = "no optimized candidate yet (bertctl evaluate)"
    columns = [
        ("CPG hand-tuned", label(LABEL_HAND_TUNED), "hand-tuned gait not evaluated yet (bertctl evaluate)"),
        ("CPG optimized", (lambda e: optimized is not None and e.candidate == optimized + suffix), optimized_note),
        ("CPG+RL hand-tuned", label(ARM_LABELS["CPG+RL hand-tuned"]), _NO_RL),
        ("CPG+RL optimized", label(ARM_LABELS["CPG+RL optimized"]), _NO_RL),
    ]
    if gait == "trot":
        columns.insert(0, ("RL", label(ARM_LABELS["RL"]), _NO_RL))
    return columns


def column_names(gait: str) -> list[str]:
    """The columns of ``gait``'s table, in the paper's order (Table I for trot, else Table II)."""
    return [name for name, _, _ in _columns(gait, None, "")]


def build_table(
    study: str,
    gait: str,
    episodes: Sequence[Episode],
    optimized_candidate: str | None,
    condition: str = CONDITION_NOMINAL,
    runs: Sequence[RlRun] | None = None,
    best_trial: int | None = None,
) -> ReportTable:
    """Table I (trot) or Table II (pronk and other gaits scored by the pronk reward).

    Args:
        study: the study's name.
        gait: its gait; ``trot`` gets Table I, every other gait Table II.
        episodes: the study's stored episodes (those of other conditions are left out).
        optimized_candidate: the candidate ``evaluate`` named most reliable, if any.
        condition: ``nominal``, or ``push`` for the episodes with a lateral push.
        runs: the study's RL runs; where given, an RL column shows the newest seed group with a
            finished seed (``bertctl.report.arms.rl_arm``), over its seeds where it has several,
            and only if there is none, the newest evaluated checkpoint of an unfinished run
            (labelled so in its source); None: the newest run among the episodes.
        best_trial: Optuna's best trial; the optimized column's source then says why the
            table shows the most reliable candidate instead.
    """
    rows = TROT_ROWS if gait == "trot" else PRONK_ROWS
    title = (
        "Table I: trot, speed and joint/motor velocity ratio"
        if gait == "trot"
        else f"Table II: {gait}, reward terms, height, failures and joint/motor velocity ratio"
    )
    suffix = ""
    if condition == CONDITION_PUSH:
        title += ", with one lateral push per episode"
        suffix = "@push"
        rows = {**rows, "Failures": None} if "Failures" not in rows else rows
    episodes = [e for e in episodes if e.condition == condition]
    table = ReportTable(study=study, gait=gait, title=title, columns=[], rows=list(rows), cells={}, condition=condition)
    for name, belongs, why in _columns(gait, optimized_candidate, suffix):
        if name in RL_COLUMNS:
            arm = rl_arm(name, episodes, runs)
        else:
            chosen = [e for e in episodes if belongs(e)]
            arm = Arm(name, ARM_LABELS[name], chosen) if chosen else None
        table.columns.append(name)
        if arm is not None:
            table.arms[name] = arm
            if arm.source():
                table.sources[name] = arm.source()
        if name == "CPG optimized" and arm is not None:
            table.sources[name] = most_reliable_note(optimized_candidate or "", best_trial)
        if arm is None or not arm.episodes:
            table.missing[name] = why
        for row, metric in rows.items():
            table.cells[row, name] = _cell(arm, metric)
    for name, cpg in CPG_OF_COLUMN.items() if gait == "trot" else ():  # the pronk's speed is drift
        ratio = table.speed_vs_cpg[name] = speed_over_cpg(table.arms.get(name), table.arms.get(cpg))
        if ratio is not None and ratio["ratio"] is not None and name in table.sources:
            table.sources[name] += (
                f"; speed {significant(ratio['ratio'])}x {cpg}'s "
                f"[{significant(ratio['ci_low'])}, {significant(ratio['ci_high'])}]"
            )
    return table


def _cell(arm: Arm | None, metric: Callable[[Episode], float | None] | None) -> Cell:
    """The cell of one row in one arm: a count of falls, a mean over episodes or an IQM over seeds."""
    episodes = arm.episodes if arm is not None else []
    if metric is None:
        return Cell(count=sum(e.fell for e in episodes), episodes=len(episodes)) if episodes else Cell()
    if arm is not None and arm.over == "seeds":
        iqm, mean = arm.estimates(metric)
        return Cell(iqm, None, len(episodes), mean, len(arm.finished_seeds), arm.seeds_total)
    values = [v for v in (metric(e) for e in episodes) if v is not None and math.isfinite(v)]
    return Cell(estimate=bootstrap_mean(values), episodes=len(episodes))


def most_reliable_note(candidate: str, best_trial: int | None) -> str:
    """Why the optimized column is ``candidate`` and not, perhaps, Optuna's best trial."""
    note = f"{candidate}, the most reliable candidate: best mean over its re-evaluation episodes (bertctl evaluate)"
    if best_trial is None:
        return note
    if candidate == f"trial-{best_trial}":
        return note + "; it is also Optuna's best trial"
    return note + f"; Optuna's best trial, trial-{best_trial}, was ranked on one noisy episode"


def _grid(table: ReportTable) -> tuple[list[str], list[list[str]]]:
    """Headers and rows of cell texts, the study's name above the row labels."""
    headers = [table.study, *table.columns]
    return headers, [[row, *(table.cells[row, col].text() for col in table.columns)] for row in table.rows]


def _notes(table: ReportTable) -> list[str]:
    notes = [f"{col}: {source}" for col, source in table.sources.items()]
    return notes + [f"{col}: — because {why}" for col, why in table.missing.items()]


def _long_rows(table: ReportTable) -> list[dict[str, Any]]:
    rows = []
    for row in table.rows:
        for col in table.columns:
            cell = table.cells[row, col]
            e = cell.estimate
            paper = table.paper.get((row, col)) or {}
            ratio = paper.get("sim_over_paper") or {}
            plain = cell.as_dict()
            rows.append(
                {
                    "study": table.study,
                    "gait": table.gait,
                    "row": row,
                    "column": col,
                    "mean": plain.get("mean") if e and e.n else None,
                    "low": plain.get("low") if e and e.n else None,
                    "high": plain.get("high") if e and e.n else None,
                    "count": cell.count if cell.count is not None else (cell.seeds or (e.n if e else 0)),
                    "episodes": cell.episodes,
                    "over": cell.over,
                    "iqm": plain.get("iqm"),
                    "iqm_low": plain.get("iqm_low"),
                    "iqm_high": plain.get("iqm_high"),
                    "seeds": cell.seeds if cell.over == "seeds" else None,
                    "seeds_started": cell.seeds_started if cell.over == "seeds" else None,
                    "note": table.missing.get(col, ""),
                    "paper": paper.get("value"),
                    "paper_plus_minus": paper.get("plus_minus"),
                    "paper_source": paper.get("source"),
                    "sim_over_paper": ratio.get("mean"),
                    "sim_over_paper_low": ratio.get("low"),
                    "sim_over_paper_high": ratio.get("high"),
                }
            )
    return rows


def render_tables(tables: Sequence[ReportTable], fmt: str) -> str:
    """All tables in one text format: md, csv, latex (booktabs), html or json.

    Raises:
        UnknownNameError: an unknown format.
    """
    if fmt not in FORMATS:
        raise UnknownNameError(f"unknown format {fmt!r}; known: {', '.join(FORMATS)}")
    if fmt == "json":
        return json.dumps([t.as_dict() for t in tables], indent=1, allow_nan=False)
    if fmt == "csv":
        records = [r for t in tables for r in _long_rows(t)]
        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, fieldnames=list(records[0]) if records else ["study"])
        writer.writeheader()
        writer.writerows(records)
        return buffer.getvalue()
    from tabulate import tabulate

    parts = []
    for table in tables:
        headers, rows = _grid(table)
        caption = f"{table.title} (study {table.study})"
        notes = _notes(table)
        if fmt == "md":
            parts.append(f"### {caption}\n\n{tabulate(rows, headers=headers, tablefmt='pipe')}\n")
            parts += [f"- {n}" for n in notes]
        elif fmt == "latex":
            body = tabulate(rows, headers=headers, tablefmt="latex_booktabs")
            parts.append(f"\\begin{{table}}\n\\caption{{{latex_escape(caption)}}}\n{body}\n\\end{{table}}")
            parts += [f"% {n}" for n in notes]
        else:
            html = tabulate(rows, headers=headers, tablefmt="html").replace("<table>", '<table class="results">', 1)
            parts.append(f"<h3>{escape(caption)}</h3>\n{html}")
            parts += [f"<p class='note'>{escape(n)}</p>" for n in notes]
        parts.append("")
    return "\n".join(parts)


def latex_escape(text: str) -> str:
    """``text`` with LaTeX's special characters escaped."""
    for char in ("\\", "&", "%", "$", "#", "_", "{", "}"):
        text = text.replace(char, "\\" + char)
    return text
