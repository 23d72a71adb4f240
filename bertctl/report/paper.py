"""The paper's numbers beside ours: ``studies/paper/results.toml`` read and checked, its values set
beside the cells of Tables I/II with the ratio simulation / paper, and a side-by-side table.

The file is data, one ``[[result]]`` per number the paper reports (its table, row and column in
our report's names, the value, and the .tex line it is read from), plus ``[robot]``: the
paper's spring stiffness. Where one of our cells has no counterpart in the paper (a table with
pushes, a gait the paper did not run) the paper's cell stays empty, never 0. The paper measured
on the real robot; every number of ours is simulated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bertctl.core.paths import studies_dir
from bertctl.core.stats import significant
from bertctl.core.toml_fields import read_toml
from bertctl.errors import ConfigError
from bertctl.report.candidates import SummaryTable
from bertctl.report.history import Match
from bertctl.report.paper_tables import PRONK_ROWS, TROT_ROWS, Cell, ReportTable, column_names

__all__ = [
    "HISTORY_COLUMN",
    "TRIALS_TO_MATCH",
    "PaperResults",
    "PaperValue",
    "attach_paper",
    "comparison_table",
    "load_paper_results",
    "paper_results_path",
    "sim_over_paper",
]

TRIALS_TO_MATCH = "Trials to match hand-tuned"
HISTORY_COLUMN = "optimization"
PAPER_DIGITS = 2  # the paper's tables give two significant digits
# where the paper reports a number -> the gait it is about
_TABLES = {"Table I": "trot", "Table II": "pronk", "Fig. optim_hist_trot": "trot"}
_REQUIRED = {"table": str, "gait": str, "row": str, "column": str, "value": (int, float), "tex_line": int,
             "tex_text": str}  # fmt: skip
_OPTIONAL = {"plus_minus": (int, float), "episodes": int, "note": str, "no_ratio": str}
# a row of ours beside another row's paper value: the paper gives one R per cell, over its robot
# trials; our steady-state R (after the first gait cycle) is set beside it as our whole-trial R is
PAPER_ROW_OF = {"Steady R": "Mean R"}


@dataclass(frozen=True)
class PaperValue:
    """One number the paper reports, placed beside one cell of our report.

    Attributes:
        table: ``Table I``, ``Table II`` or ``Fig. optim_hist_trot`` (a number in the text).
        gait, row, column: the gait and our table's row and column it sits beside.
        value: the number, in our row's unit (Table II's reward row is in 10^3 in the paper).
        tex_line, tex_text: the .tex line it is read from, and the text there.
        plus_minus: the paper's +/- where it gives one.
        episodes: for a count (failures), out of how many episodes.
        note: what a reader must know to compare.
        no_ratio: why our cell and this value are on different scales, so that sim / paper would
            measure our choices, not the model (the report then gives no ratio); "" where they
            are comparable.
    """

    table: str
    gait: str
    row: str
    column: str
    value: float
    tex_line: int
    tex_text: str
    plus_minus: float | None = None
    episodes: int | None = None
    note: str = ""
    no_ratio: str = ""

    @property
    def source(self) -> str:
        """``Table I, tex line 469``."""
        return f"{self.table}, tex line {self.tex_line}"


@dataclass(frozen=True)
class PaperResults:
    """The paper's numbers keyed by (gait, row, column), and its spring stiffness."""

    values: dict[tuple[str, str, str], PaperValue]
    stiffness_nm_per_rad: float
    stiffness_tex_line: int
    path: Path = field(default=Path())

    def get(self, gait: str, row: str, column: str) -> PaperValue | None:
        """The paper's value beside that cell, None where the paper has none (our steady R sits
        beside the paper's one R, as our whole-trial R does: ``PAPER_ROW_OF``)."""
        return self.values.get((gait, PAPER_ROW_OF.get(row, row), column))


def paper_results_path() -> Path:
    """``studies/paper/results.toml`` of the project."""
    return studies_dir() / "paper" / "results.toml"


def load_paper_results(path: Path | None = None) -> PaperResults:
    """Read and check the paper's results file.

    Raises:
        ConfigError: the file is missing or not TOML, a key is unknown or missing, a value has
            the wrong type or is not finite, a table, gait, row or column is not one of ours,
            or a cell is given twice.
    """
    path = path or paper_results_path()
    data = read_toml(path, f"cannot read the paper's results {path}")
    unknown = set(data) - {"result", "robot"}
    if unknown:
        raise ConfigError(f"{path}: unknown key {sorted(unknown)[0]!r}; known: result, robot")
    robot = _checked(path, "[robot]", data.get("robot"), {"stiffness_nm_per_rad": (int, float), "tex_line": int}, {})
    values: dict[tuple[str, str, str], PaperValue] = {}
    entries = data.get("result")
    if not isinstance(entries, list) or not entries:
        raise ConfigError(f"{path}: no [[result]] entry")
    for index, entry in enumerate(entries, start=1):
        value = PaperValue(**_checked(path, f"[[result]] {index}", entry, _REQUIRED, _OPTIONAL))
        _check_place(path, index, value)
        key = (value.gait, value.row, value.column)
        if key in values:
            raise ConfigError(f"{path}: [[result]] {index}: {value.gait} {value.row!r} / {value.column!r} given twice")
        values[key] = value
    return PaperResults(values, float(robot["stiffness_nm_per_rad"]), robot["tex_line"], path)


def _checked(path: Path, where: str, entry: Any, required: dict[str, Any], optional: dict[str, Any]) -> dict[str, Any]:
    """``entry`` with its keys and types checked (an int is a float; a bool is neither)."""
    if not isinstance(entry, dict):
        raise ConfigError(f"{path}: {where} must be a table")
    unknown = set(entry) - set(required) - set(optional)
    if unknown:
        raise ConfigError(f"{path}: {where}: unknown key {sorted(unknown)[0]!r}")
    missing = set(required) - set(entry)
    if missing:
        raise ConfigError(f"{path}: {where}: missing key {sorted(missing)[0]!r}")
    types = {**required, **optional}
    for key, value in entry.items():
        if isinstance(value, bool) or not isinstance(value, types[key]):
            raise ConfigError(f"{path}: {where}: {key} has the wrong type ({type(value).__name__})")
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"{path}: {where}: {key} must be finite")
        if key in ("tex_line", "episodes", "stiffness_nm_per_rad") and value <= 0:
            raise ConfigError(f"{path}: {where}: {key} must be positive")
        if key in ("plus_minus", "value") and value < 0:
            raise ConfigError(f"{path}: {where}: {key} must not be negative")
    return dict(entry)


def _check_place(path: Path, index: int, value: PaperValue) -> None:
    """The table, gait, row and column must be ones our report has."""
    where = f"{path}: [[result]] {index}"
    if value.table not in _TABLES:
        raise ConfigError(f"{where}: unknown table {value.table!r}; known: {', '.join(_TABLES)}")
    if value.gait != _TABLES[value.table]:
        raise ConfigError(f"{where}: {value.table} is about {_TABLES[value.table]}, not {value.gait}")
    if value.table.startswith("Fig."):
        rows, columns = [TRIALS_TO_MATCH], [HISTORY_COLUMN]
    else:
        rows, columns = list(TROT_ROWS if value.gait == "trot" else PRONK_ROWS), column_names(value.gait)
    if value.row not in rows:
        raise ConfigError(f"{where}: unknown row {value.row!r}; known: {', '.join(rows)}")
    if value.column not in columns:
        raise ConfigError(f"{where}: unknown column {value.column!r}; known: {', '.join(columns)}")
    if (value.row == "Failures") != (value.episodes is not None):
        raise ConfigError(f"{where}: a failures count needs episodes, and only a count has them")


def sim_over_paper(cell: Cell, paper: PaperValue) -> dict[str, float | None] | None:
    """Our cell over the paper's value: the ratio of the means, and our interval's ends over the
    paper's value (the paper's value taken as exact); for a count, the ratio of failure rates
    (no interval). None where either side is empty, the paper's value is 0 or the two are on
    different scales (``paper.no_ratio``)."""
    if paper.value == 0 or paper.no_ratio:
        return None
    if paper.episodes is not None:
        if cell.count is None or cell.episodes == 0:
            return None
        return {"mean": (cell.count / cell.episodes) / (paper.value / paper.episodes), "low": None, "high": None}
    e = cell.estimate
    if e is None or e.n == 0 or not math.isfinite(e.mean):
        return None
    return {"mean": e.mean / paper.value, "low": e.low / paper.value, "high": e.high / paper.value}


def attach_paper(table: ReportTable, results: PaperResults) -> None:
    """Set the paper's value and the ratio beside every cell of ``table`` the paper reports
    (``table.paper``; the JSON and CSV outputs carry them)."""
    for (row, column), cell in table.cells.items():
        paper = results.get(table.gait, row, column)
        if paper is None:
            continue
        table.paper[row, column] = {
            "table": paper.table,
            "value": paper.value,
            "plus_minus": paper.plus_minus,
            "episodes": paper.episodes,
            "source": paper.source,
            "tex_line": paper.tex_line,
            "note": paper.note,
            "no_ratio": paper.no_ratio,
            "sim_over_paper": sim_over_paper(cell, paper),
        }


def _ratio_text(ratio: dict[str, float | None] | None) -> str:
    if ratio is None:
        return "—"
    if ratio["low"] is None:
        return significant(ratio["mean"])
    return f"{significant(ratio['mean'])} [{significant(ratio['low'])}, {significant(ratio['high'])}]"


def comparison_table(table: ReportTable, results: PaperResults, match: Match | None = None) -> SummaryTable | None:
    """Table I or II with the paper beside it: per row, our cell, the paper's, and sim / paper;
    under it the trials the optimization took to reach the hand-tuned level, beside the
    paper's. None where the paper reports nothing for the table's gait."""
    if not table.paper:
        return None
    paper_table = next(iter(table.paper.values()))["table"]
    rows = []
    for row in table.rows:
        cells = [(table.cells[row, col], table.paper.get((row, col))) for col in table.columns]
        rows.append([f"{row}: simulation", *(cell.text() for cell, _ in cells)])
        rows.append([f"{row}: paper", *(_paper_text(p) for _, p in cells)])
        rows.append([f"{row}: sim / paper", *(_ratio_text(p["sim_over_paper"]) if p else "" for _, p in cells)])
    comparison = SummaryTable(
        study=table.study,
        title=f"Simulation against the paper's {paper_table}, measured on the real robot",
        headers=[table.study, *table.columns],
        rows=rows,
        data={"paper": paper_table, "source": str(results.path.name), "cells": table.as_dict()["paper"]},
    )
    lines = sorted({p["tex_line"] for p in table.paper.values()})
    comparison.notes += [
        f"paper: the paper's {paper_table} (tex lines {lines[0]}-{lines[-1]}; studies/paper/results.toml), measured "
        "on the real robot, ± as the paper gives it; an empty cell: the paper has no counterpart",
        "sim / paper: our mean (for an RL arm of several seeds, its IQM over seeds) over the paper's value, and "
        "our 95% interval's ends over it (the paper's value taken as exact); for failures the ratio of failure "
        "rates, each over its own episodes",
    ]
    if any(p["note"] for p in table.paper.values()):
        comparison.notes += sorted({f"{r}: {p['note']}" for (r, _), p in table.paper.items() if p["note"]})
    if any(p["no_ratio"] for p in table.paper.values()):
        comparison.notes += sorted(
            {f"{r}: no sim / paper: {p['no_ratio']}" for (r, _), p in table.paper.items() if p["no_ratio"]}
        )
    if match is not None:
        _add_match(comparison, table.gait, results, match)
    return comparison


def _paper_text(paper: dict[str, Any] | None) -> str:
    """As the paper states it, two significant digits: ``0.26``, ``2.0 ± 0.3``, ``1 of 5``; empty
    without a counterpart."""
    if paper is None:
        return ""
    if paper["episodes"] is not None:
        return f"{paper['value']:g} of {paper['episodes']}"
    shown = significant(float(paper["value"]), PAPER_DIGITS)
    return shown + (f" ± {paper['plus_minus']:g}" if paper["plus_minus"] is not None else "")


def _add_match(table: SummaryTable, gait: str, results: PaperResults, match: Match) -> None:
    """The trials to reach the hand-tuned level, beside the paper's (trot), as a note and data."""
    paper = results.get(gait, TRIALS_TO_MATCH, HISTORY_COLUMN)
    ratio = match.trials / paper.value if paper and match.trials is not None and paper.value else None
    table.data["trials_to_match"] = {
        **match.as_dict(),
        "paper": paper.value if paper else None,
        "paper_source": paper.source if paper else None,
        "sim_over_paper": ratio,
    }
    what = "evaluated mean" if match.level_source == "evaluated" else "baseline trial"
    if match.level is None:
        text = f"{TRIALS_TO_MATCH}: — (no hand-tuned level: neither evaluation episodes nor a baseline trial)"
    elif match.trials is None:
        text = f"{TRIALS_TO_MATCH}: none of {match.finished} trials reached the hand-tuned {what}"
    else:
        text = (
            f"{TRIALS_TO_MATCH}: {match.trials}, trial-{match.trial_number} the first to reach the hand-tuned "
            f"{what} ({significant(match.level)}; the baseline not counted)"
        )
    if paper is not None:
        text += f"; paper: about {paper.value:g} ({paper.source}); sim / paper: {significant(ratio)}"
    table.notes.append(text)
