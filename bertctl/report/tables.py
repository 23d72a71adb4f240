"""The paper's tables, computed only from stored evaluation episodes.

Table I (trot): speed and mean ratio R for RL, CPG hand-tuned, CPG optimized, CPG+RL hand-tuned,
CPG+RL optimized. Table II (pronk): mean reward, drift cost, angular-velocity cost, max height,
failures and mean R for the four CPG columns. Each cell is a mean with its 95% bootstrap
interval and its episode count; a column with no episodes says why, and is never filled in
from anywhere else.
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
from bertctl.study.tables import (
    CONDITION_NOMINAL,
    CONDITION_PUSH,
    LABEL_CPG_RL_HAND_TUNED,
    LABEL_CPG_RL_OPTIMIZED,
    LABEL_HAND_TUNED,
    LABEL_RL_SCRATCH,
    Episode,
)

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
    """One table cell: an estimate over ``estimate.n`` episodes, or a count (failures)."""

    estimate: Estimate | None = None
    count: int | None = None
    episodes: int = 0

    def text(self, digits: int = 3) -> str:
        """``mean [low, high] (n=N)`` with ``digits`` significant digits (``significant``), ``K of
        N`` for counts, ``—`` when empty."""
        if self.count is not None:
            return f"{self.count} of {self.episodes}"
        if self.estimate is None or self.estimate.n == 0:
            return "—"
        e = self.estimate
        low, high = significant(e.low, digits), significant(e.high, digits)
        return f"{significant(e.mean, digits)} [{low}, {high}] (n={e.n})"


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

    def as_dict(self) -> dict[str, Any]:
        """Plain data: every cell's mean, interval and count, and the paper's values (None
        where the paper has no counterpart)."""

        def cell(c: Cell) -> dict[str, Any]:
            if c.count is not None:
                return {"count": c.count, "episodes": c.episodes}
            return c.estimate.as_dict() if c.estimate else {"mean": None, "low": None, "high": None, "n": 0}

        return {
            "study": self.study,
            "gait": self.gait,
            "title": self.title,
            "columns": self.columns,
            "rows": self.rows,
            "cells": {row: {col: cell(self.cells[row, col]) for col in self.columns} for row in self.rows},
            "missing": self.missing,
            "sources": self.sources,
            "paper": {row: {col: self.paper.get((row, col)) for col in self.columns} for row in self.rows},
        }


_Metric = Callable[[Episode], float | None]


def _terms(episode: Episode) -> dict[str, float]:
    return json.loads(episode.metrics_json).get("reward_terms", {})


TROT_ROWS: dict[str, _Metric] = {
    "Speed (m/s)": lambda e: e.speed_mps,
    "Mean R": lambda e: e.mean_ratio,
}
PRONK_ROWS: dict[str, _Metric | None] = {
    "Mean reward": lambda e: e.reward,
    "Drift cost": lambda e: _terms(e).get("drift_cost"),
    "Angular vel. cost": lambda e: _terms(e).get("angular_velocity_cost"),
    "Max height (cm)": lambda e: 100.0 * e.max_height_gain_m,
    "Failures": None,  # a count, not a mean
    "Mean R": lambda e: e.mean_ratio,
}


def _columns(gait: str, optimized: str | None, suffix: str) -> list[tuple[str, Callable[[Episode], bool], str]]:
    """(column, which episodes belong to it, why it may be empty) in the paper's order."""

    def label(name: str) -> Callable[[Episode], bool]:
        return lambda e: e.label == name

    optimized_note = "no optimized candidate yet (bertctl evaluate)"
    columns = [
        ("CPG hand-tuned", label(LABEL_HAND_TUNED), "hand-tuned gait not evaluated yet (bertctl evaluate)"),
        ("CPG optimized", (lambda e: optimized is not None and e.candidate == optimized + suffix), optimized_note),
        ("CPG+RL hand-tuned", label(LABEL_CPG_RL_HAND_TUNED), _NO_RL),
        ("CPG+RL optimized", label(LABEL_CPG_RL_OPTIMIZED), _NO_RL),
    ]
    if gait == "trot":
        columns.insert(0, ("RL", label(LABEL_RL_SCRATCH), _NO_RL))
    return columns


_RL_LABELS = {
    "RL": LABEL_RL_SCRATCH,
    "CPG+RL hand-tuned": LABEL_CPG_RL_HAND_TUNED,
    "CPG+RL optimized": LABEL_CPG_RL_OPTIMIZED,
}


def _rl_episodes(
    episodes: Sequence[Episode], column: str, chosen: list[Episode], finished: set[int] | None
) -> tuple[list[Episode], int | None]:
    """The episodes an RL column shows, and the checkpoint step when they are a checkpoint's."""
    if finished is None:
        return _newest_run(chosen), None
    final = _newest_run([e for e in chosen if e.run_id in finished])
    if final:
        return final, None
    checkpoint_label = f"{_RL_LABELS[column]}@checkpoint"
    checkpoints = _newest_run([e for e in episodes if e.label == checkpoint_label])
    if not checkpoints:
        return [], None
    steps = [int(e.candidate.split("@step")[1].split("@")[0]) for e in checkpoints]
    newest = max(steps)
    return [e for e, k in zip(checkpoints, steps, strict=True) if k == newest], newest


def _newest_run(chosen: list[Episode]) -> list[Episode]:
    """An RL column shows one run: the newest one with episodes (runs with other presets or
    budgets are never pooled)."""
    runs = [e.run_id for e in chosen if e.run_id is not None]
    if not runs:
        return chosen
    newest = max(runs)
    return [e for e in chosen if e.run_id == newest]


def column_names(gait: str) -> list[str]:
    """The columns of ``gait``'s table, in the paper's order (Table I for trot, else Table II)."""
    return [name for name, _, _ in _columns(gait, None, "")]


def build_table(
    study: str,
    gait: str,
    episodes: Sequence[Episode],
    optimized_candidate: str | None,
    condition: str = CONDITION_NOMINAL,
    run_notes: dict[int, str] | None = None,
    finished_runs: set[int] | None = None,
    best_trial: int | None = None,
) -> ReportTable:
    """Table I (trot) or Table II (pronk and other gaits scored by the pronk reward).

    Args:
        study: the study's name.
        gait: its gait; ``trot`` gets Table I, every other gait Table II.
        episodes: the study's stored episodes (those of other conditions are left out).
        optimized_candidate: the candidate ``evaluate`` named most reliable, if any.
        condition: ``nominal``, or ``push`` for the episodes with a lateral push.
        run_notes: a description of each RL run (preset, steps), for the columns' sources.
        finished_runs: the finished runs; where given, an RL column shows the newest finished
            run's final evaluation, and only if there is none, the newest evaluated checkpoint
            of an unfinished run (labelled so in its source).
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
    table = ReportTable(study=study, gait=gait, title=title, columns=[], rows=list(rows), cells={})
    for name, belongs, why in _columns(gait, optimized_candidate, suffix):
        chosen = [e for e in episodes if belongs(e)]
        if name.startswith(("RL", "CPG+RL")):
            chosen, checkpoint = _rl_episodes(episodes, name, chosen, finished_runs)
            if chosen and chosen[0].run_id is not None:
                run_id = chosen[0].run_id
                note = f" ({run_notes[run_id]})" if run_notes and run_id in run_notes else ""
                table.sources[name] = f"run-{run_id}{note}" + (
                    f"; the checkpoint at step {checkpoint} of an unfinished run" if checkpoint else ""
                )
        table.columns.append(name)
        if name == "CPG optimized" and chosen:
            table.sources[name] = most_reliable_note(optimized_candidate or "", best_trial)
        if not chosen:
            table.missing[name] = why
        for row, metric in rows.items():
            if metric is None:
                table.cells[row, name] = (
                    Cell(count=sum(e.fell for e in chosen), episodes=len(chosen)) if chosen else Cell()
                )
                continue
            values = [v for v in (metric(e) for e in chosen) if v is not None and math.isfinite(v)]
            table.cells[row, name] = Cell(estimate=bootstrap_mean(values), episodes=len(chosen))
    return table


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
            rows.append(
                {
                    "study": table.study,
                    "gait": table.gait,
                    "row": row,
                    "column": col,
                    "mean": e.mean if e and e.n else None,
                    "low": e.low if e and e.n else None,
                    "high": e.high if e and e.n else None,
                    "count": cell.count if cell.count is not None else (e.n if e else 0),
                    "episodes": cell.episodes,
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
