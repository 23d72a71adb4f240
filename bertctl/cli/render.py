"""Rich rendering for the CLI: tables and progress bars. The library returns data; this shows it."""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

__all__ = ["evaluation_table", "fmt", "metrics_table", "optimize_table", "progress_bar"]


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


@contextlib.contextmanager
def progress_bars(console: Console, tasks: list[tuple[str, int]]) -> Iterator[list[Callable[..., None]]]:
    """Progress bars with ETAs, one per ``(description, total)``, in one live display; yields
    one ``update(completed, best=None, baseline=None)`` per bar.

    The display appears with the first update, so that input errors found before any work
    starts stay the only line on stderr.
    """
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[status]}"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    )
    progress = Progress(*columns, console=console, transient=False)
    started = False

    def updater(description: str, total: int) -> Callable[..., None]:
        task = None

        def update(completed: int, best: float | None = None, baseline: float | None = None) -> None:
            nonlocal started, task
            if not started:
                progress.start()
                started = True
            if task is None:
                task = progress.add_task(description, total=total, status="")
            status = ""
            if best is not None:
                status = f"best {fmt(best)}" + (f" (hand-tuned {fmt(baseline)})" if baseline is not None else "")
            progress.update(task, completed=min(completed, total), status=status)

        return update

    try:
        yield [updater(description, total) for description, total in tasks]
    finally:
        if started:
            progress.stop()


@contextlib.contextmanager
def progress_bar(console: Console, description: str, total: int) -> Iterator[Callable[..., None]]:
    """One bar of ``progress_bars``."""
    with progress_bars(console, [(description, total)]) as (update,):
        yield update


@contextlib.contextmanager
def training_progress(console: Console, description: str) -> Iterator[Callable[[int, int, float | None], None]]:
    """A bar for RL training: steps done of the target, steps/s, the recent episode return and
    the ETA; yields ``update(steps_done, steps_target, recent_return)``. Appears with the first
    update, like ``progress_bars``."""
    from rich.progress import TaskProgressColumn

    progress = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TaskProgressColumn(),
        TextColumn("{task.fields[rate]} steps/s"),
        TextColumn("return {task.fields[ret]}"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=console,
    )
    state: dict[str, Any] = {"task": None, "first": None}

    def update(steps: int, total: int, recent_return: float | None) -> None:
        import time

        now = time.perf_counter()
        if state["task"] == "stopped":
            return
        if state["task"] is None:
            progress.start()
            state["task"] = progress.add_task(description, total=total, completed=steps, rate="—", ret="—")
            state["first"] = (now, steps)
        t0, s0 = state["first"]
        rate = (steps - s0) / (now - t0) if now > t0 and steps > s0 else None
        progress.update(state["task"], completed=steps, rate=fmt(rate, 3), ret=fmt(recent_return, 3))

    def stop() -> None:
        if state["task"] is not None:
            progress.stop()
            state["task"] = "stopped"

    update.stop = stop  # type: ignore[attr-defined]
    try:
        yield update
    finally:
        stop()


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
