"""The ``report`` command: the paper's tables and figures from what the studies hold."""

from __future__ import annotations

from typing import Annotated

import typer

from bertctl.cli.options import JsonOpt, ReportDirOpt, StorageOpt, default_of
from bertctl.cli.output import print_json, stderr
from bertctl.cli.render import fmt, short_path
from bertctl.report import FORMATS, ReportRequest, build_report, render_tables

__all__ = ["report"]

StudiesOpt = Annotated[list[str] | None, typer.Option("--study", help="Study to report (repeatable; default: all).")]
FormatsOpt = Annotated[
    list[str] | None, typer.Option("--format", help="md, csv, latex, html or json (repeatable; default: all).")
]
NoFiguresOpt = Annotated[bool, typer.Option("--no-figures", help="Tables only.")]
NoClipsOpt = Annotated[bool, typer.Option("--no-clips", help="Figures, but no GIF clips of the gaits.")]


def report(
    study: StudiesOpt = None,
    formats: FormatsOpt = None,
    out: ReportDirOpt = default_of(ReportRequest, "out"),
    storage: StorageOpt = None,
    no_figures: NoFiguresOpt = False,
    no_clips: NoClipsOpt = False,
    as_json: JsonOpt = False,
) -> None:
    """Write the paper's tables (Table I for trot, Table II for pronk) and figures for studies.

    Every cell is a mean with its 95% bootstrap interval over stored evaluation episodes.

    Example: bertctl report --study trot --format md --format html --out report
    """
    request = ReportRequest(
        studies=tuple(study or ()),
        storage=storage,
        formats=tuple(formats or FORMATS),
        out=out,
        figures=not no_figures,
        clips=not no_clips,
    )
    result = build_report(request)
    if as_json:
        print_json(result.as_dict())
        return
    print(render_tables(result.tables, "md"))
    stderr.print(
        f"report written to {short_path(result.out)}/ ({len(result.files)} files, {fmt(result.wall_s)} s)"
        + (f"; open {short_path(result.out / 'report.html')}" if "html" in request.formats else ""),
        highlight=False,
        soft_wrap=True,
    )
