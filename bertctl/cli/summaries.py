"""The summary tables: what ``simulate``, ``optimize``, ``evaluate``, the training commands and
the pipeline print when they end. Numbers through ``fmt``, paths through ``short_path``, and no
cell is ever cut (``bertctl.cli.render``); names a storage or the user gave (studies, sets,
candidates, paths) are escaped, never read as rich markup."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from rich.markup import escape
from rich.table import Table

from bertctl.cli.render import add_column, fmt, label, new_table, short_path
from bertctl.core.model_fields import ENGINES

if TYPE_CHECKING:
    from bertctl.pipeline import PipelineResult
    from bertctl.study.replay import TrialReplay

__all__ = [
    "evaluation_table",
    "metrics_table",
    "optimize_table",
    "param_set_table",
    "pipeline_lines",
    "replay_lines",
    "run_evaluation_table",
    "training_table",
]


def _key_value(title: str, show_header: bool = False) -> Table:
    """A two-column table of facts: a name, then its value."""
    table = new_table(title, show_header=show_header)
    add_column(table, "")
    add_column(table, "value", "right")
    return table


def metrics_table(results: list[dict[str, Any]]) -> Table:
    """One column per trial result (``TrialResult.as_dict``)."""
    table = new_table("Trial metrics")
    add_column(table, "metric")
    for result in results:
        add_column(table, f"{result['gait']} (seed {result['seed']})", "right")
    if all("model" in r for r in results):  # the robot model it ran on (a policy's replay names none)
        table.add_row("robot model", *(_model_text(r) for r in results))
    rows = [
        ("termination", "termination"),
        ("duration (s)", "duration_s"),
        ("speed (m/s)", "speed_mps"),
        ("mean ratio R", "mean_ratio"),
        ("steady ratio R (after cycle 1)", "steady_mean_ratio"),
        ("max motor velocity (rad/s)", "max_motor_velocity_radps"),
        ("max joint velocity (rad/s)", "max_joint_velocity_radps"),
        ("max height gain (m)", "max_height_gain_m"),
        ("reward", "reward"),
        ("objective", "objective"),
        ("wall time (s)", "wall_s"),
    ]
    for name, key in rows:  # a stored result from before the steady R lacks it: "—"
        table.add_row(name, *(fmt(r.get(key)) for r in results))
    terms = dict.fromkeys(t for r in results for t in r["reward_terms"])
    for term in terms:
        table.add_row(f"  reward term {term}", *(fmt(r["reward_terms"].get(term)) for r in results))
    return table


def _model_text(result: dict[str, Any]) -> str:
    """The model's name, and ``rigid joints`` for the no-spring ablation."""
    return f"{result['model']}, rigid joints" if result.get("rigid") else str(result["model"])


def optimize_table(summary: dict[str, Any]) -> Table:
    """The state of a study after ``optimize``."""
    table = _key_value(escape(f"Study {summary['study']} ({summary['gait']}, {summary['objective']})"))
    ratio = None
    if summary["best_value"] is not None and summary["baseline_value"]:
        ratio = summary["best_value"] / summary["baseline_value"]
    best = summary["best_trial"]
    rows = [
        ("storage", escape(short_path(summary["storage"]))),
        ("finished trials", f"{summary['complete']} of {summary['target']} ({summary['run_now']} run now)"),
        ("failed / running / waiting", f"{summary['failed']} / {summary['running']} / {summary['waiting']}"),
        ("hand-tuned trial value", fmt(summary["baseline_value"])),
        ("best trial", f"#{best}: {fmt(summary['best_value'])}" if best is not None else "—"),
        ("best / hand-tuned (single trials)", fmt(ratio) + "x" if ratio is not None else "—"),
        ("wall time (s)", fmt(summary["wall_s"])),
    ]
    rows += [(f"  best {label(name)}", fmt(value)) for name, value in summary["best_params"].items()]
    if summary["reaped_trials"]:
        rows.append(("trials of dead workers failed and retried", ", ".join(map(str, summary["reaped_trials"]))))
    for key, value in rows:
        table.add_row(key, value)
    return table


def param_set_table(written: dict[str, Any]) -> Table:
    """What ``export`` wrote: the file, the five parameters and where they came from."""
    provenance = written["provenance"]
    table = _key_value(escape(f"Parameter set {written['name']} ({written['gait']})"))
    table.add_row("file", escape(short_path(written["path"])))
    table.add_row(
        "from", escape(f"study {provenance['study']}, trial {provenance['trial']} ({provenance['chosen_by']})")
    )
    table.add_row(f"trial value ({provenance['metric']})", fmt(provenance["value"]))
    evaluation = provenance.get("evaluation")
    if evaluation:
        estimate = {k: evaluation[f"objective_{k}"] for k in ("mean", "low", "high")}
        table.add_row(f"evaluated: {evaluation['episodes']} episodes", _interval(estimate))
    for name, value in written["params"].items():
        table.add_row(f"  {label(name)}", fmt(value))
    return table


def _interval(estimate: dict[str, Any], stacked: bool = False) -> str:
    """``mean [low, high]``; ``stacked``: the interval under the mean (narrow columns)."""
    if estimate["mean"] is None:
        return "—"
    return f"{fmt(estimate['mean'])}{chr(10) if stacked else ' '}[{fmt(estimate['low'])}, {fmt(estimate['high'])}]"


def evaluation_table(summary: dict[str, Any]) -> Table:
    """Each candidate's mean and 95% bootstrap interval over its stored episodes."""
    table = new_table(f"Evaluation of study {escape(summary['study'])}: mean \\[95% bootstrap CI]")
    show_objective = summary["objective"] != "forward_speed"  # the trot's objective is its speed
    add_column(table, "candidate")
    for header in ("episodes", "trial\nvalue", *(["objective"] if show_objective else []), "speed (m/s)"):
        add_column(table, header, "right")
    add_column(table, "mean\nratio R", "right")
    add_column(table, "steady R\n(cycle 2 on)", "right")
    add_column(table, "falls", "right")
    # on another engine (sim-to-sim) the best candidate there is not the study's most reliable one
    condition = summary.get("condition", "nominal")
    mark = f"(best on {condition})" if condition in ENGINES else "(most reliable)"
    for candidate in [summary["hand_tuned"], *summary["candidates"]]:
        name = escape(candidate["candidate"])
        if candidate["candidate"] == summary["most_reliable"]:
            name = f"[bold green]{name}\n{mark}[/bold green]"
        cells = [name, str(candidate["objective"]["n"]), fmt(candidate["trial_value"])]
        if show_objective:
            cells.append(_interval(candidate["objective"], stacked=True))
        cells += [_interval(candidate[key], stacked=True) for key in ("speed_mps", "mean_ratio", "steady_mean_ratio")]
        table.add_row(*cells, str(candidate["falls"]))
    return table


def training_table(result: dict[str, Any]) -> Table:
    """How an RL run ended, and its evaluation (``TrainResult.as_dict``)."""
    table = _key_value(f"RL {result['run']} ({result['status']})", show_header=True)
    table.add_row("study", escape(result["study"]))
    table.add_row("steps", f"{result['steps_done']} of {result['steps_target']}")
    table.add_row("wall time (s)", fmt(result["wall_s"]))
    table.add_row("env steps/s (this process)", fmt(result["steps_per_s"]))
    table.add_row("run folder", short_path(result["run_dir"]))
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
        ("steady_mean_ratio", "steady R (after cycle 1)"),
        ("angular_velocity_cost", "angular velocity cost"),
    ):
        if evaluation.get(key, {}).get("n"):
            table.add_row(name, _interval(evaluation[key]))
    table.add_row("falls", str(evaluation["falls"]))


def run_evaluation_table(evaluation: dict[str, Any]) -> Table:
    """The episodes of ``evaluate --run`` (``RunEvaluation.summary``)."""
    table = _key_value(f"Evaluation of {evaluation['run']}", show_header=True)
    _evaluation_rows(table, evaluation)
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
        f"study {result.optimization.study} in {short_path(result.optimization.storage)}; "
        f"report: {short_path(result.report.out / 'report.html')}"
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
        f"optimized CPG ({best['candidate']}): {fmt(mean(best, 'speed_mps'))} m/s, R {fmt(mean(best, 'mean_ratio'))} "
        f"(steady {fmt(mean(best, 'steady_mean_ratio'))}), objective {fmt(mean(best, 'objective'))}  vs  hand-tuned: "
        f"{fmt(mean(hand, 'speed_mps'))} m/s, R {fmt(mean(hand, 'mean_ratio'))} "
        f"(steady {fmt(mean(hand, 'steady_mean_ratio'))}), objective {fmt(mean(hand, 'objective'))}  ->  {fmt(gain)}x"
    )


def replay_lines(replay: TrialReplay, result: dict[str, Any]) -> list[str]:
    """The lines under a replayed trial's table: what was replayed, and whether it measured the
    stored value again."""
    lines = [f"replayed {replay.value_of} of study {replay.study!r} ({replay.gait}) on seed {result['seed']}"]
    if replay.value is None:
        return lines
    if result["objective"] == replay.value:
        lines.append(f"objective {result['objective']!r}: the stored value, exactly")
    else:
        lines.append(
            f"objective {result['objective']!r} differs from the stored {replay.value!r} "
            f"(by {result['objective'] - replay.value:+.3g})"
        )
    return lines
