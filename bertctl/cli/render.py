"""Rich rendering for the CLI: every table and summary line. The library returns data; this shows it."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

from rich.table import Table

if TYPE_CHECKING:
    from bertctl.cli.pipeline import PipelineResult
    from bertctl.core import GaitConfig
    from bertctl.rl import RlPreset

__all__ = [
    "evaluation_table",
    "fmt",
    "gait_rows",
    "gaits_table",
    "metrics_table",
    "optimize_table",
    "pipeline_lines",
    "presets_table",
    "run_evaluation_table",
    "runs_table",
    "studies_table",
    "training_table",
    "trials_table",
]


def fmt(value: Any, digits: int = 4) -> str:
    """A number with ``digits`` significant digits; missing or NaN values as an em dash."""
    if value is None:
        return "—"
    if isinstance(value, float):
        return "—" if not math.isfinite(value) else f"{value:.{digits}g}"
    return str(value)


def metrics_table(results: list[dict[str, Any]]) -> Table:
    """One column per trial result (``TrialResult.as_dict``)."""
    table = Table(title="Trial metrics")
    table.add_column("metric")
    for result in results:
        table.add_column(f"{result['gait']} (seed {result['seed']})", justify="right")
    rows = [
        ("termination", "termination"),
        ("duration (s)", "duration_s"),
        ("speed (m/s)", "speed_mps"),
        ("mean ratio R", "mean_ratio"),
        ("max motor velocity (rad/s)", "max_motor_velocity_radps"),
        ("max joint velocity (rad/s)", "max_joint_velocity_radps"),
        ("max height gain (m)", "max_height_gain_m"),
        ("reward", "reward"),
        ("objective", "objective"),
        ("wall time (s)", "wall_s"),
    ]
    for label, key in rows:
        table.add_row(label, *(fmt(r[key]) for r in results))
    terms = dict.fromkeys(t for r in results for t in r["reward_terms"])
    for term in terms:
        table.add_row(f"  reward term {term}", *(fmt(r["reward_terms"].get(term)) for r in results))
    return table


def optimize_table(summary: dict[str, Any]) -> Table:
    """The state of a study after ``optimize``."""
    table = Table(title=f"Study {summary['study']} ({summary['gait']}, {summary['objective']})", show_header=False)
    table.add_column("key")
    table.add_column("value", justify="right")
    ratio = None
    if summary["best_value"] is not None and summary["baseline_value"]:
        ratio = summary["best_value"] / summary["baseline_value"]
    rows = [
        ("storage", summary["storage"]),
        ("finished trials", f"{summary['complete']} of {summary['target']} ({summary['run_now']} run now)"),
        ("failed / running / waiting", f"{summary['failed']} / {summary['running']} / {summary['waiting']}"),
        ("hand-tuned trial value", fmt(summary["baseline_value"])),
        (
            "best trial",
            f"#{summary['best_trial']}: {fmt(summary['best_value'])}" if summary["best_trial"] is not None else "—",
        ),
        ("best / hand-tuned (single trials)", fmt(ratio, 3) + "x" if ratio is not None else "—"),
        ("wall time (s)", fmt(summary["wall_s"], 3)),
    ]
    for name, value in summary["best_params"].items():
        rows.append((f"  best {name}", fmt(value)))
    if summary["reaped_trials"]:
        rows.append(("trials of dead workers failed and retried", ", ".join(map(str, summary["reaped_trials"]))))
    for key, value in rows:
        table.add_row(key, value)
    return table


def _interval(estimate: dict[str, Any]) -> str:
    if estimate["mean"] is None:
        return "—"
    return f"{fmt(estimate['mean'])} [{fmt(estimate['low'])}, {fmt(estimate['high'])}]"


def evaluation_table(summary: dict[str, Any]) -> Table:
    """Each candidate's mean and 95% bootstrap interval over its stored episodes."""
    table = Table(title=f"Evaluation of study {summary['study']}: mean [95% bootstrap CI]")
    show_objective = summary["objective"] != "forward_speed"  # the trot's objective is its speed
    columns = [
        "candidate",
        "episodes",
        "trial value",
        *(["objective"] if show_objective else []),
        "speed (m/s)",
        "mean ratio R",
        "falls",
    ]
    for column in columns:
        table.add_column(column, justify="left" if column == "candidate" else "right")
    for candidate in [summary["hand_tuned"], *summary["candidates"]]:
        name = candidate["candidate"]
        if name == summary["most_reliable"]:
            name = f"[bold green]{name} (most reliable)[/bold green]"
        cells = [name, str(candidate["objective"]["n"]), fmt(candidate["trial_value"])]
        if show_objective:
            cells.append(_interval(candidate["objective"]))
        cells += [_interval(candidate["speed_mps"]), _interval(candidate["mean_ratio"]), str(candidate["falls"])]
        table.add_row(*cells)
    return table


def training_table(result: dict[str, Any]) -> Table:
    """How an RL run ended, and its evaluation (``TrainResult.as_dict``)."""
    table = Table(title=f"RL {result['run']} ({result['status']})")
    table.add_column("")
    table.add_column("value", justify="right")
    table.add_row("study", result["study"])
    table.add_row("steps", f"{result['steps_done']} of {result['steps_target']}")
    table.add_row("wall time (s)", fmt(result["wall_s"]))
    table.add_row("env steps/s (this process)", fmt(result["steps_per_s"], 3))
    table.add_row("run folder", result["run_dir"])
    evaluation = result.get("evaluation")
    if evaluation:
        _evaluation_rows(table, evaluation)
    return table


def _evaluation_rows(table: Table, evaluation: dict[str, Any]) -> None:
    table.add_row("evaluation episodes", f"{evaluation['episodes']} ({evaluation['condition']})")
    for key, name in (
        ("speed_mps", "speed (m/s)"),
        ("reward", "reward"),
        ("mean_ratio", "R (joint/motor velocity)"),
        ("angular_velocity_cost", "angular velocity cost"),
    ):
        if evaluation[key]["n"]:
            table.add_row(name, _interval(evaluation[key]))
    table.add_row("falls", str(evaluation["falls"]))


def run_evaluation_table(evaluation: dict[str, Any]) -> Table:
    """The episodes of ``evaluate --run`` (``RunEvaluation.summary``)."""
    table = Table(title=f"Evaluation of {evaluation['run']}")
    table.add_column("")
    table.add_column("value", justify="right")
    _evaluation_rows(table, evaluation)
    return table


def runs_table(runs: list[dict[str, Any]]) -> Table:
    """One row per RL run."""
    table = Table(title="RL runs")
    for column in ("run", "study", "kind", "cpg", "preset", "seed", "status", "steps", "wall (s)", "last return"):
        table.add_column(column)
    for r in runs:
        table.add_row(
            r["run"],
            r["study"],
            r["kind"],
            r["cpg"] or "—",
            r["preset"],
            str(r["seed"]),
            r["status"],
            f"{r['steps_done']}/{r['steps_target']}",
            fmt(r["wall_s"], 4),
            fmt(r["last_return"], 4),
        )
    return table


def presets_table(presets: Iterable[RlPreset]) -> Table:
    """One row per TQC preset."""
    table = Table(title="TQC presets")
    for column in ("preset", "net", "grad steps / env step", "learning starts", "batch", "buffer", "about"):
        table.add_column(column)
    for p in presets:
        table.add_row(
            p.name,
            str(list(p.net_arch)),
            f"{p.updates_per_step:g}",
            str(p.learning_starts),
            str(p.batch_size),
            str(p.buffer_size),
            p.description,
        )
    return table


def studies_table(rows: list[dict[str, Any]]) -> Table:
    """One row per study (``list_studies``)."""
    table = Table(title="Studies")
    for column in ("study", "gait", "finished", "failed", "running", "best value", "episodes", "optimized CPG"):
        table.add_column(column)
    for row in rows:
        table.add_row(
            row["study"],
            str(row["gait"]),
            str(row["complete"]),
            str(row["failed"]),
            str(row["running"]),
            fmt(row["best_value"]),
            str(row["episodes"]),
            str(row["optimized"] or "—"),
        )
    return table


def trials_table(rows: list[dict[str, Any]]) -> Table:
    """One row per trial (``list_trials``), its parameters in the last columns."""
    columns = [
        "number",
        "state",
        "value",
        "speed_mps",
        "mean_ratio",
        "termination",
        *(rows[0]["params"] if rows else []),
    ]
    table = Table(title="Trials")
    for column in columns:
        table.add_column(column, justify="right")
    for row in rows:
        table.add_row(*(fmt(row.get(c, row["params"].get(c))) for c in columns))
    return table


def gait_rows(configs: list[GaitConfig]) -> list[dict[str, Any]]:
    """What ``gaits --json`` prints: each gait's pattern, objective and hand-tuned parameters."""
    return [
        {"gait": c.name, "pattern": c.pattern, "objective": c.objective, "hand_tuned": c.hand_tuned.as_dict()}
        for c in configs
    ]


def gaits_table(configs: list[GaitConfig]) -> Table:
    """One row per gait with its hand-tuned parameters."""
    table = Table(title="Gaits (studies/*.toml)")
    for column in ("gait", "pattern", "objective", *configs[0].hand_tuned.names()) if configs else ():
        table.add_column(column)
    for c in configs:
        table.add_row(c.name, c.pattern, c.objective, *(f"{v:.4g}" for v in c.hand_tuned.as_dict().values()))
    return table


def pipeline_lines(result: PipelineResult) -> list[str]:
    """The lines under demo's and reproduce's evaluation table: the optimized CPG against the
    hand-tuned gait, the RL policy's main cell per table, and where the study and report are."""
    lines = [_comparison(result.evaluation.as_dict())]
    for table in result.report.tables:
        rl = table.cells.get((table.rows[0], "CPG+RL optimized"))
        if rl is not None and rl.episodes and "push" not in table.title:
            source = table.sources.get("CPG+RL optimized", "")
            lines.append(f"CPG+RL optimized ({source}): {table.rows[0]} {rl.text()}")
    lines.append(
        f"study {result.optimization.study} in {result.optimization.storage}; "
        f"report: {result.report.out / 'report.html'}"
    )
    return lines


def _comparison(evaluation: dict[str, Any]) -> str:
    """One line: the optimized CPG against the hand-tuned gait (speed, ratio R, objective)."""
    best = next(c for c in evaluation["candidates"] if c["candidate"] == evaluation["most_reliable"])
    hand = evaluation["hand_tuned"]

    def mean(c: dict[str, Any], key: str) -> float:
        return c[key]["mean"]

    gain = mean(best, "objective") / mean(hand, "objective") if mean(hand, "objective") else float("nan")
    return (
        f"optimized CPG ({best['candidate']}): {mean(best, 'speed_mps'):.3f} m/s, R {mean(best, 'mean_ratio'):.2f}, "
        f"objective {mean(best, 'objective'):.4g}  vs  hand-tuned: {mean(hand, 'speed_mps'):.3f} m/s, "
        f"R {mean(hand, 'mean_ratio'):.2f}, objective {mean(hand, 'objective'):.4g}  ->  {gain:.2f}x"
    )
