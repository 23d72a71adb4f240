"""The ``report`` command: the paper's tables and figures from what the studies hold."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from bertctl import defaults
from bertctl.cli.options import JsonOpt, ReportDirOpt, StorageOpt
from bertctl.cli.output import print_json, stderr
from bertctl.cli.render import fmt, short_path
from bertctl.errors import ConfigError

__all__ = ["report"]

StudiesOpt = Annotated[
    list[str] | None,
    typer.Option("--study", help="Study to report (repeatable; default: every study of bertctl optimize)."),
]
FormatsOpt = Annotated[
    list[str] | None, typer.Option("--format", help="md, csv, latex, html or json (repeatable; default: all).")
]
NoFiguresOpt = Annotated[bool, typer.Option("--no-figures", help="Tables only.")]
NoClipsOpt = Annotated[bool, typer.Option("--no-clips", help="Figures, but no GIF clips of the gaits.")]
SweepOpt = Annotated[
    str | None,
    typer.Option(
        "--sweep",
        help="Studies of one gait optimized with other spring stiffnesses, comma-separated: write only "
        "the stiffness sweep (sweep.png, sweep.svg, sweep.json).",
    ),
]
ResultsJsonOpt = Annotated[
    Path | None,
    typer.Option(
        "--results-json",
        metavar="DIR",
        help="Also write each study's Table I/II arms as DIR/<study>-rl.json: IQM and mean with 95% intervals, "
        "over seeds for an RL arm of several seeds, over episodes for a CPG arm, with per-seed rows.",
    ),
]
SweepPrefixOpt = Annotated[
    str | None, typer.Option("--sweep-prefix", help="As --sweep, with every study whose name starts with this.")
]


def report(
    study: StudiesOpt = None,
    formats: FormatsOpt = None,
    out: ReportDirOpt = defaults.REPORT_DIR,
    storage: StorageOpt = None,
    no_figures: NoFiguresOpt = False,
    no_clips: NoClipsOpt = False,
    sweep: SweepOpt = None,
    sweep_prefix: SweepPrefixOpt = None,
    results_json: ResultsJsonOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Write the paper's tables (Table I for trot, Table II for pronk) and figures for studies.

    Every cell is a mean with its 95% bootstrap interval over stored evaluation episodes (an RL
    arm of several seeds: the IQM over its seeds, with a stratified-bootstrap interval), and
    beside it the paper's value and the ratio simulation / paper.

    Example: bertctl report --study trot --format md --format html --out report

    Example: bertctl report --study trot --study pronk --no-figures --results-json results

    Example: bertctl report --sweep-prefix trot-k --out report
    """
    if sweep is not None or sweep_prefix is not None:
        other = bool(study or formats or no_figures or no_clips or results_json)
        _sweep(sweep, sweep_prefix, storage, out, as_json, other)
        return
    from bertctl.report import FORMATS, ReportRequest, build_report, render_summaries, render_tables

    request = ReportRequest(
        studies=tuple(study or ()),
        storage=storage,
        formats=tuple(formats or FORMATS),
        out=out,
        figures=not no_figures,
        clips=not no_clips,
        results_json=results_json,
    )
    result = build_report(request)
    if as_json:
        print_json(result.as_dict())
        return
    print(render_tables(result.tables, "md"))
    if result.comparisons:
        print(render_summaries(result.comparisons, "md"))
    stderr.print(
        f"report written to {short_path(result.out)}/ ({len(result.files)} files, {fmt(result.wall_s)} s)"
        + (f"; open {short_path(result.out / 'report.html')}" if "html" in request.formats else ""),
        highlight=False,
        soft_wrap=True,
    )


def _sweep(sweep: str | None, prefix: str | None, storage: str | None, out: Path, as_json: bool, other: bool) -> None:
    """``--sweep`` / ``--sweep-prefix``: the stiffness sweep alone."""
    if other:
        raise ConfigError(
            "--sweep writes only the sweep: leave out --study, --format, --no-figures, --no-clips and --results-json"
        )
    from bertctl.report import SweepRequest, build_sweep, render_sweep

    names = tuple(name.strip() for name in sweep.split(",")) if sweep is not None else ()  # "" is refused
    result = build_sweep(SweepRequest(studies=names, prefix=prefix, storage=storage, out=out))
    if as_json:
        print_json(result.as_dict())
        return
    print(render_sweep(result))
    stderr.print(f"sweep written to {short_path(result.out)}/ ({len(result.files)} files)", highlight=False)
