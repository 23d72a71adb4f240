"""The listing tables: ``trials``, ``studies``, ``runs``, ``presets``, ``gaits`` and ``models``.

Each listing names its columns once (``Column``: the ``--json`` field, its header, whether it
shows by default). The default columns fit 80 characters; ``--wide`` shows all of them and
``--columns a,b,c`` the ones asked for, in that order.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

from rich.table import Table

from bertctl.cli.render import (
    LONG_CELL_CHARS,
    Column,
    add_column,
    fmt,
    label,
    listing_table,
    new_table,
    pick_columns,
    short_path,
)

if TYPE_CHECKING:
    from bertctl.core import GaitConfig
    from bertctl.core.model import RobotModel
    from bertctl.rl import RlPreset

__all__ = [
    "comparison_rows",
    "comparison_table",
    "gait_rows",
    "gaits_table",
    "model_rows",
    "models_table",
    "presets_table",
    "runs_table",
    "studies_table",
    "trials_table",
]


def _field(key: str) -> Any:
    return lambda row: row.get(key)


TRIAL_COLUMNS = (
    Column("number", "#", _field("number")),
    Column("state", "state", _field("state"), justify="left"),
    Column("value", "value", _field("value")),
    Column("speed_mps", "speed (m/s)", _field("speed_mps")),
    Column("mean_ratio", "R", _field("mean_ratio")),
    Column("steady_mean_ratio", "steady R", _field("steady_mean_ratio"), default=False),  # "—": stored before it
    Column("termination", "end", _field("termination"), justify="left"),
    Column("note", "note", lambda row: row.get("note") or "", justify="left"),
    Column("max_motor_velocity_radps", "max motor (rad/s)", _field("max_motor_velocity_radps"), default=False),
    Column("wall_s", "wall (s)", _field("wall_s"), default=False),
)


def trials_table(rows: list[dict[str, Any]], wide: bool = False, columns: str | None = None) -> Table:
    """One row per trial (``list_trials``): its number, state, value, speed, ratio R (``--wide``
    adds the steady state's), how it ended and its note (the best and the most reliable
    trial, explained in the caption); ``wide`` adds the CPG parameters, ``columns`` may name any metric or parameter."""
    from bertctl.study import BEST_VS_RELIABLE

    params = list(rows[0]["params"]) if rows else []
    everything = [*TRIAL_COLUMNS, *(_param_column(name) for name in params)]

    def extra(name: str) -> Column | None:
        known = not rows or any(name in row or name in row["params"] for row in rows)
        return _param_column(name) if known else None

    picked = pick_columns(everything, wide, columns, extra)
    table = listing_table("Trials", picked, rows)
    if any(c.key == "note" for c in picked) and any(row.get("note") for row in rows):
        table.caption, table.caption_justify = BEST_VS_RELIABLE, "left"
    return table


def _param_column(name: str) -> Column:
    """A trial's parameter (or any other field of ``trials --json``), shown with ``--wide``."""
    return Column(name, label(name), lambda row: row["params"].get(name, row.get(name)), default=False)


STUDY_COLUMNS = (
    Column("study", "study", _field("study"), justify="left"),
    Column("gait", "gait", _field("gait"), justify="left"),
    Column("complete", "finished", _field("complete")),
    Column("failed", "failed", _field("failed")),
    Column("running", "running", _field("running"), default=False),
    Column("best_value", "best value", _field("best_value")),
    Column("episodes", "episodes", _field("episodes")),
    Column("optimized", "optimized CPG", _field("optimized"), justify="left"),
    Column("unreadable", "bad\nrows", _field("unreadable"), default=False),  # trials it cannot read
)


def studies_table(rows: list[dict[str, Any]], wide: bool = False, columns: str | None = None) -> Table:
    """One row per study (``list_studies``); a count of unreadable trials where a study has some."""
    picked = pick_columns(STUDY_COLUMNS, wide, columns)
    if columns is None and not wide and any(row.get("unreadable") for row in rows):
        picked.append(STUDY_COLUMNS[-1])
    return listing_table("Studies", picked, rows)


RUN_COLUMNS = (
    Column("run", "run", _field("run"), justify="left"),
    Column("study", "study", _field("study"), justify="left"),
    Column("kind", "kind", _field("kind"), justify="left"),
    Column("cpg", "CPG", _field("cpg"), default=False, justify="left"),
    Column("preset", "preset", _field("preset"), default=False, justify="left"),
    Column("seed", "seed", _field("seed"), default=False),
    Column("status", "status", _field("status"), justify="left"),
    Column("steps", "steps", lambda r: f"{r['steps_done']}/{r['steps_target']}"),
    Column("wall_s", "wall (s)", _field("wall_s"), default=False),
    Column("last_return", "last return", _field("last_return")),
    Column(
        "run_dir",
        "folder",
        lambda r: short_path(r["run_dir"]),
        default=False,
        justify="left",
        max_chars=LONG_CELL_CHARS,
    ),
)


def runs_table(rows: list[dict[str, Any]], wide: bool = False, columns: str | None = None) -> Table:
    """One row per RL run (``list_runs``)."""
    return listing_table("RL runs", pick_columns(RUN_COLUMNS, wide, columns), rows)


PRESET_COLUMNS = (
    Column("preset", "preset", lambda p: p.name, justify="left"),
    Column("net", "net", lambda p: str(list(p.net_arch)), justify="left"),
    Column("updates_per_step", "updates\nper step", lambda p: p.updates_per_step),
    Column("learning_starts", "learning starts", lambda p: p.learning_starts, default=False),
    Column("batch", "batch", lambda p: p.batch_size, default=False),
    Column("buffer", "buffer", lambda p: p.buffer_size, default=False),
    Column("about", "about", lambda p: p.description, justify="left", ratio=1, max_chars=LONG_CELL_CHARS),
)


def presets_table(presets: Iterable[RlPreset], wide: bool = False, columns: str | None = None) -> Table:
    """One row per TQC preset (gradient steps per environment step, when learning starts, ...)."""
    return listing_table("TQC presets", pick_columns(PRESET_COLUMNS, wide, columns), presets)  # type: ignore[arg-type]


def gait_rows(configs: list[GaitConfig]) -> list[dict[str, Any]]:
    """What ``gaits --json`` prints: each gait's pattern, objective, hand-tuned parameters and
    the names of its parameter sets (``simulate --params NAME``)."""
    return [
        {
            "gait": c.name,
            "pattern": c.pattern,
            "objective": c.objective,
            "hand_tuned": c.hand_tuned.as_dict(),
            "param_sets": c.param_set_names,
        }
        for c in configs
    ]


def gaits_table(configs: list[GaitConfig]) -> Table:
    """One column per gait, one row per fact: its pattern, objective, trial budget, its named
    parameter sets and each hand-tuned parameter (so that it fits 80 characters however long
    the names are)."""
    table = new_table("Gaits (studies/*.toml), hand-tuned")
    add_column(table, "")
    for c in configs:
        add_column(table, c.name, "right")
    table.add_row("pattern", *(c.pattern for c in configs))
    table.add_row("objective", *(c.objective for c in configs))
    table.add_row("trials (paper)", *(fmt(c.paper_trials) for c in configs))
    table.add_row("parameter sets", *(", ".join(c.param_set_names) for c in configs))
    for name in configs[0].hand_tuned.names() if configs else ():
        table.add_row(label(name), *(fmt(c.hand_tuned.as_dict()[name]) for c in configs))
    return table


MODEL_COLUMNS = (
    Column("model", "model", _field("model"), justify="left"),
    Column("description", "description", _field("description"), justify="left", ratio=1, max_chars=LONG_CELL_CHARS),
    Column("path", "file", lambda row: short_path(row["path"]), justify="left", max_chars=LONG_CELL_CHARS),
)


def model_rows(models: list[RobotModel]) -> list[dict[str, Any]]:
    """What ``models --json`` prints: each model's name, description, file and parameters."""
    return [
        {"model": m.name, "description": m.description, "path": m.source, "parameters": m.parameters()} for m in models
    ]


def models_table(rows: list[dict[str, Any]], wide: bool = False, columns: str | None = None) -> Table:
    """One row per robot model (``model_rows``): its name, description and file; ``wide`` adds
    every parameter, ``columns`` may name any of them."""
    params = list(rows[0]["parameters"]) if rows else []
    everything = [*MODEL_COLUMNS, *(_model_parameter(name) for name in params)]

    def extra(name: str) -> Column | None:
        return _model_parameter(name) if any(name in row["parameters"] for row in rows) else None

    return listing_table("Robot models (models/*.toml)", pick_columns(everything, wide, columns, extra), rows)


def _model_parameter(name: str) -> Column:
    return Column(name, label(name), lambda row: row["parameters"].get(name), default=False)


def comparison_rows(a: RobotModel, b: RobotModel) -> list[dict[str, Any]]:
    """What ``models --compare A,B --json`` prints: each parameter the two models set apart."""
    from bertctl.core.model_comparison import compare_models

    return [
        {
            "parameter": row.name,
            a.name: row.a,
            b.name: row.b,
            "relative_difference": row.relative_difference,
            "verdict": row.verdict,
        }
        for row in compare_models(a, b)
    ]


def comparison_table(rows: list[dict[str, Any]], a: str, b: str) -> Table:
    """``comparison_rows`` as a table: a parameter per row, both values, how far apart."""
    from bertctl.core.model_comparison import AGREEMENT

    table = new_table(f"{a} against {b}: the parameters they set apart (agree: within {AGREEMENT:.0%})")
    add_column(table, "parameter", no_wrap=True)  # the longest name, 30 characters, fits 80 columns
    for name in (a, b, "difference"):
        add_column(table, name, justify="right")
    add_column(table, "")
    for row in rows:
        table.add_row(row["parameter"], fmt(row[a]), fmt(row[b]), f"{row['relative_difference']:.0%}", row["verdict"])
    return table
