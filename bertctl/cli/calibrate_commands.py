"""``bertctl calibrate``: fit the simulated robot's model to a target file, as an Optuna study,
and write the best trial's model file."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.markup import escape
from rich.table import Table

from bertctl import defaults
from bertctl.cli.options import EngineOpt, JobsOpt, JsonOpt, StorageOpt, command_line
from bertctl.cli.output import print_json, stderr, stdout
from bertctl.cli.progress import progress_display
from bertctl.cli.render import add_column, fmt, new_table, short_path
from bertctl.errors import InterruptError

if TYPE_CHECKING:
    from bertctl.calibrate import CalibrationProgress

__all__ = ["calibrate", "calibration_tables"]

TargetsArg = Annotated[
    Path,
    typer.Argument(
        metavar="TARGET_FILE", help="Calibration target file (studies/calibration/NAME.toml).", show_default=False
    ),
]
CalibrationTrialsOpt = Annotated[
    int,
    typer.Option(
        help="Finished trials (complete or pruned) the study should hold (with --n-jobs J, up to J-1 more may finish)."
    ),
]
CalibrationSeedOpt = Annotated[
    int | None, typer.Option(help="Seed of the sampler and of the simulated trials (default: the study's, 0 if new).")
]
CalibrationStudyOpt = Annotated[
    str | None, typer.Option(help="Study name (default: calibration-<target file's stem>).")
]
ResumeFlag = Annotated[bool, typer.Option("--resume", help="Continue the study, which must exist.")]
OutOpt = Annotated[Path | None, typer.Option(help="Write the best trial's model here (models/NAME.toml).")]
CalibrationSamplerOpt = Annotated[
    str,
    typer.Option(
        help="Optuna's sampler: tpe (multivariate, to fit) or random (uniform over the ranges: a survey of the family)."
    ),
]
ParamsOutOpt = Annotated[
    Path | None,
    typer.Option(
        help="Write the gait parameters the best trial identified (the target file's \\[nuisance]) into this "
        "folder, one parameter-set file per gait (for simulate --params)."
    ),
]
StartFromOpt = Annotated[
    Path | None,
    typer.Option(
        help="A model file (an earlier fit) whose values of the searched parameters are the first trial this "
        "run queues; each must lie inside its range."
    ),
]
ExportOnlyFlag = Annotated[
    bool, typer.Option("--export-only", help="Run nothing: write --out from the stored study's best trial.")
]


def calibrate(
    targets: TargetsArg,
    trials: CalibrationTrialsOpt = defaults.CALIBRATE_TRIALS,
    n_jobs: JobsOpt = defaults.CALIBRATE_N_JOBS,
    seed: CalibrationSeedOpt = None,
    storage: StorageOpt = None,
    study: CalibrationStudyOpt = None,
    resume: ResumeFlag = False,
    out: OutOpt = None,
    export_only: ExportOnlyFlag = False,
    sampler: CalibrationSamplerOpt = defaults.CALIBRATE_SAMPLER,
    params_out: ParamsOutOpt = None,
    start_from: StartFromOpt = None,
    engine: EngineOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Fit the simulated robot's physical parameters to a target file's features, every trial kept in a study.

    Each trial builds the target file's base model with sampled parameters, runs every target's
    gait on it and scores the weighted squared errors. The study sits beside the optimization
    studies (optuna-dashboard shows it); --resume continues it, --out writes the best trial's
    model, --params-out the gait parameters it identified (a \\[nuisance] table), --export-only
    writes them from a finished study. --engine fits the base model on another physics engine,
    in a study of its own (calibration-<targets>-mujoco).

    Example: bertctl calibrate studies/calibration/paper.toml --trials 200 --n-jobs 2 --out models/paper.toml
    """
    from bertctl.calibrate import CalibrateRequest, export_model
    from bertctl.calibrate import calibrate as run_calibration

    request = CalibrateRequest(
        targets=str(targets),
        trials=trials,
        storage=storage,
        study=study,
        seed=seed,
        n_jobs=n_jobs,
        resume=resume,
        out=str(out) if out is not None else None,
        command_line=command_line(),
        sampler=sampler,
        params_out=str(params_out) if params_out is not None else None,
        start_from=str(start_from) if start_from is not None else None,
        engine=engine,
    )
    if export_only:
        _show(export_model(request).as_dict(), as_json)
        return
    try:
        with progress_display(stderr) as display:
            summary = run_calibration(request, _on_progress(display, f"calibrate {request.study_name}"))
    except InterruptError as exc:  # the summary of what finished, then exit 130
        _show(exc.summary.as_dict(), as_json, to_stderr=not as_json)  # type: ignore[attr-defined]
        raise
    _show(summary.as_dict(), as_json)


def _on_progress(display: Any, description: str) -> Any:
    update = display.counter(description, "trials")

    def on_progress(p: CalibrationProgress) -> None:
        note = ""
        if p.best_value is not None:
            base = f" (base model {fmt(p.base_value)})" if p.base_value is not None else ""
            note = f"best error {fmt(p.best_value)}{base}"
        update(p.finished, p.target, note)

    return on_progress


def _show(summary: dict[str, Any], as_json: bool, to_stderr: bool = False) -> None:
    if as_json:
        print_json(summary)
        return
    console = stderr if to_stderr else stdout
    for table in calibration_tables(summary):
        console.print(table)


def calibration_tables(summary: dict[str, Any]) -> list[Table]:
    """The study's state, each target against the best trial, and each parameter's fit."""
    facts = new_table(f"Calibration study {escape(summary['study'])}", show_header=False)
    add_column(facts, "")
    add_column(facts, "value", "right")
    best = summary["best_trial"]
    rows = [
        ("targets", short_path(summary["targets_file"])),
        ("base model", summary["base_model"]),
        ("storage", short_path(summary["storage"])),
        ("finished trials", f"{summary['finished']} of {summary['target']} ({summary['run_now']} run now)"),
        ("complete / pruned / failed", f"{summary['complete']} / {summary['pruned']} / {summary['failed']}"),
        ("base model's error", fmt(summary["base_value"])),
        ("best trial", f"#{best}: error {fmt(summary['best_value'])}" if best is not None else "—"),
        ("model written", short_path(summary["model_path"])),
        *(("gait parameters written", short_path(path)) for path in summary.get("param_paths", [])),
        ("wall time (s)", fmt(summary["wall_s"])),
    ]
    if summary["failures"]:
        last = summary["failures"][-1]
        rows.append((f"pruned, e.g. trial {last['trial']}", last["reason"]))
    for key, value in rows:
        facts.add_row(escape(key), escape(value))
    targets = new_table("Targets: the best trial's simulated values")
    add_column(targets, "target")
    for header in ("value ± scale", "base\nmodel", "best\ntrial", "error\n(scales)"):
        add_column(targets, header, "right")
    for row in summary["targets"]:
        name = row["label"] + (f" (weight {fmt(row['weight'])})" if row["weight"] != 1 else "")
        cells = [f"{fmt(row['value'])} ± {fmt(row['scale'])}", *(fmt(row[k]) for k in ("base", "best", "error"))]
        targets.add_row(escape(name), *cells)
    parameters = new_table("Parameters")
    add_column(parameters, "parameter")
    for header in ("range", "base model", "best trial"):
        add_column(parameters, header, "right")
    for row in summary["parameters"]:
        span = f"fixed {fmt(row['fixed'])}" if row["fixed"] is not None else f"[{fmt(row['low'])}, {fmt(row['high'])}]"
        parameters.add_row(row["name"], span + (" log" if row["log"] else ""), fmt(row["base"]), fmt(row["best"]))
    tables = [facts, targets, parameters]
    if summary.get("nuisance"):
        tables.append(_nuisance_table(summary["nuisance"]))
    return tables


def _nuisance_table(rows: list[dict[str, Any]]) -> Table:
    """The gait parameters searched with the model: each range, its source and the fit."""
    table = new_table("Gait parameters searched with the model (nuisance)")
    add_column(table, "gait / set")
    add_column(table, "parameter")
    for header in ("range", "set's own", "best trial"):
        add_column(table, header, "right")
    add_column(table, "range's source")
    for row in rows:
        span = f"[{fmt(row['low'])}, {fmt(row['high'])}]"
        where = escape(f"{row['gait']}/{row['params']}")
        cells = (span, fmt(row["base"]), fmt(row["best"]), escape(row["source"]))
        table.add_row(where, escape(row["parameter"]), *cells)
    return table
