"""The tables a researcher reads first: the CPG parameters in human units, and the candidates
``bertctl evaluate`` re-ran (its top-5 table), both from what the study stores.

The parameter table shows the hand-tuned, the optimized and (where the gait's file has one) the
paper's optimized parameter set as swing and stance durations (s, ``pi / omega``), step length,
ground clearance and penetration (cm), with the optimized/hand-tuned ratio of the mean objective
and its bootstrap interval (``bertctl.core.stats.bootstrap_ratio``) below it. The candidate
table is ``evaluate``'s: objective, speed and R as mean [95% CI], episodes and falls, the five
best candidates by their mean objective over their stored episodes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from html import escape
from typing import Any

from bertctl.core.config import GaitConfig
from bertctl.core.stats import Estimate, bootstrap_ratio, significant
from bertctl.errors import UnknownNameError
from bertctl.report.paper_tables import latex_escape
from bertctl.study.episodes import HAND_TUNED, CandidateStats
from bertctl.study.schema import LABEL_OPTIMIZED_CANDIDATE, Episode

__all__ = ["PAPER_SET", "SummaryTable", "candidate_table", "interval_text", "parameter_table", "render_summaries"]

PAPER_SET = "paper-optimized"  # the gait file's named set of the paper's optimized values
TOP = 5  # candidates shown, as ``bertctl evaluate --top 5``

# (row, parameter, how a value in SI units becomes the shown one)
_PARAM_ROWS: tuple[tuple[str, str, Any], ...] = (
    ("Swing duration (s)", "omega_swing_radps", lambda v: math.pi / v),
    ("Stance duration (s)", "omega_stance_radps", lambda v: math.pi / v),
    ("Step length (cm)", "step_length_m", lambda v: 100.0 * v),
    ("Ground clearance (cm)", "ground_clearance_m", lambda v: 100.0 * v),
    ("Ground penetration (cm)", "ground_penetration_m", lambda v: 100.0 * v),
)


@dataclass
class SummaryTable:
    """A small table of cell texts, with notes under it and its plain data for JSON."""

    study: str
    title: str
    headers: list[str]
    rows: list[list[str]]
    notes: list[str] = field(default_factory=list)
    data: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-able data: title, headers, cell texts, notes and the numbers behind them."""
        return {"study": self.study, "title": self.title, "headers": self.headers, "rows": self.rows,
                "notes": self.notes, "data": self.data}  # fmt: skip


def interval_text(estimate: Estimate) -> str:
    """``mean [low, high]`` with three significant digits, ``—`` without values."""
    if estimate.n == 0:
        return "—"
    return f"{significant(estimate.mean)} [{significant(estimate.low)}, {significant(estimate.high)}]"


def parameter_table(
    study: str,
    gait: GaitConfig,
    optimized: dict[str, Any] | None,
    episodes: Sequence[Episode],
) -> SummaryTable:
    """Hand-tuned, optimized and paper-optimized CPG parameters in human units.

    Args:
        study: the study's name.
        gait: its gait (the hand-tuned and named parameter sets).
        optimized: ``optimized_cpg``'s record (``candidate``, ``params``), None before evaluate.
        episodes: the study's nominal episodes (for the objective ratio).
    """
    columns: list[tuple[str, dict[str, float]]] = [("hand-tuned", gait.hand_tuned.as_dict())]
    if optimized:
        columns.append((f"optimized ({optimized['candidate']})", optimized["params"]))
    if PAPER_SET in gait.param_sets:
        columns.append(("paper optimized", gait.named_params(PAPER_SET).as_dict()))
    rows = [[name, *(significant(convert(params[key])) for _, params in columns)] for name, key, convert in _PARAM_ROWS]
    table = SummaryTable(
        study=study,
        title="CPG parameters: hand-tuned against optimized",
        headers=["parameter", *(name for name, _ in columns)],
        rows=rows,
        data={"columns": {name: params for name, params in columns}},
    )
    if PAPER_SET in gait.param_sets:
        table.notes.append(f"paper optimized: the gait file's [param_sets.{PAPER_SET}] (studies/{gait.name}.toml)")
    table.notes.append(
        "durations in the CPG's time (pi / omega); on the robot's clock each lasts that over the model's "
        "cpg_clock_scale (0.9 on the authors' loop)"
    )
    _add_ratio(table, gait, optimized, episodes)
    return table


def _add_ratio(
    table: SummaryTable, gait: GaitConfig, optimized: dict[str, Any] | None, episodes: Sequence[Episode]
) -> None:
    """The optimized/hand-tuned ratio of the mean objective, as a note and in the data."""
    what = "mean speed" if gait.objective == "forward_speed" else f"mean objective ({gait.objective})"
    hand = [e.objective for e in episodes if e.candidate == HAND_TUNED]
    chosen = [e.objective for e in episodes if optimized and e.candidate == optimized["candidate"]]
    if not hand or not chosen:
        table.notes.append(f"optimized / hand-tuned {what}: — (both need evaluation episodes: bertctl evaluate)")
        return
    ratio = bootstrap_ratio(chosen, hand)
    table.data["ratio"] = {"of": what, **ratio.as_dict(), "n_optimized": len(chosen), "n_hand_tuned": len(hand)}
    table.notes.append(
        f"optimized / hand-tuned {what}: {interval_text(ratio)}, the ratio of the two means with its 95% "
        f"bootstrap interval (each candidate's episodes resampled on their own; n = {len(chosen)} and {len(hand)})"
    )


def candidate_table(
    study: str,
    gait: GaitConfig,
    candidates: Sequence[CandidateStats],
    hand_tuned: CandidateStats | None,
    most_reliable: str | None,
) -> SummaryTable:
    """``bertctl evaluate``'s table: the hand-tuned gait and the ``TOP`` candidates with the best
    mean objective over their stored episodes."""
    ranked = sorted(candidates, key=lambda c: -c.objective.mean if c.objective.n else math.inf)[:TOP]
    show_objective = gait.objective != "forward_speed"  # the trot's objective is its speed
    headers = ["candidate", "episodes", "trial value", *(["objective"] if show_objective else [])]
    headers += ["speed (m/s)", "mean R", "falls"]
    rows = []
    for stats in [*([hand_tuned] if hand_tuned else []), *ranked]:
        name = stats.candidate + (" (most reliable)" if stats.candidate == most_reliable else "")
        cells = [name, str(stats.objective.n), significant(stats.trial_value)]
        cells += [interval_text(stats.objective)] if show_objective else []
        rows.append([*cells, interval_text(stats.speed_mps), interval_text(stats.mean_ratio), str(stats.falls)])
    table = SummaryTable(
        study=study,
        title=f"Evaluated candidates: the {TOP} best by mean objective, mean [95% bootstrap CI]",
        headers=headers,
        rows=rows,
        data={"candidates": [s.as_dict() for s in ([hand_tuned] if hand_tuned else []) + ranked]},
    )
    table.notes.append(
        f"{len(candidates)} candidate(s) evaluated; trial value: the one optimization trial that proposed it"
        if candidates
        else "no candidate evaluated yet (bertctl evaluate)"
    )
    return table


def evaluated_names(episodes: Sequence[Episode]) -> list[str]:
    """The optimized-CPG candidates that have nominal episodes, in order of their first one."""
    return list(dict.fromkeys(e.candidate for e in episodes if e.label == LABEL_OPTIMIZED_CANDIDATE))


def render_summaries(tables: Sequence[SummaryTable], fmt: str) -> str:
    """The tables in ``md``, ``latex`` or ``html`` (as ``render_tables`` renders the paper's).

    Raises:
        UnknownNameError: another format.
    """
    from tabulate import tabulate

    if fmt not in ("md", "latex", "html"):
        raise UnknownNameError(f"summary tables render as md, latex or html, not {fmt!r}")
    parts = []
    for table in tables:
        grid = {"headers": table.headers, "disable_numparse": True}  # "0.140" stays 0.140
        caption = f"{table.title} (study {table.study})"
        if fmt == "md":
            parts.append(f"### {caption}\n\n{tabulate(table.rows, tablefmt='pipe', **grid)}\n")
            parts += [f"- {n}" for n in table.notes]
        elif fmt == "latex":
            body = tabulate(table.rows, tablefmt="latex_booktabs", **grid)
            parts.append(f"\\begin{{table}}\n\\caption{{{latex_escape(caption)}}}\n{body}\n\\end{{table}}")
            parts += [f"% {n}" for n in table.notes]
        else:
            html = tabulate(table.rows, tablefmt="html", **grid)
            parts.append(f"<h3>{escape(caption)}</h3>\n" + html.replace("<table>", '<table class="results">', 1))
            parts += [f"<p class='note'>{escape(n)}</p>" for n in table.notes]
        parts.append("")
    return "\n".join(parts)
