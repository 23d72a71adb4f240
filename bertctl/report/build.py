"""``bertctl report``: the paper's tables and figures, regenerated from what a study stores.

Tables come from the evaluation episodes only: first the CPG parameters in human units and the
evaluated candidates (``bertctl.report.candidates``), then the paper's Tables I/II
(``bertctl.report.paper_tables``), then each beside the paper's own numbers (``bertctl.report.paper``).
Figures and clips (``bertctl.report.media``) come from trajectories and clips simulated
once and kept in ``bertctl_trajectories``. Everything lands in ``--out``: the tables in each
format, PNG and SVG figures, and one self-contained HTML file (``bertctl.report.page``) with the
clips embedded. ``bertctl.report.sweep`` draws the stiffness sweep across several studies.
An RL column aggregates its seed group over seeds (``bertctl.report.arms``); with CSV, every RL
arm's per-seed rows go to ``seeds.csv``, and ``results_json`` writes each study's arms as
``<study>-rl.json`` (``bertctl.report.results_json``). The main table holds nominal episodes
only; where episodes ran on another engine (``evaluate --engine``), a sim-to-sim table
(``bertctl.report.engines``) follows the evaluated candidates.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sqlalchemy.exc import SQLAlchemyError

from bertctl import defaults
from bertctl.errors import ConfigError, StorageError, StudyError
from bertctl.report.candidates import SummaryTable, candidate_table, evaluated_names, parameter_table, render_summaries
from bertctl.report.history import Finished, finished_trials, hand_tuned_level, trials_to_match
from bertctl.report.paper import PaperResults, attach_paper, comparison_table, load_paper_results
from bertctl.report.paper_tables import FORMATS, ReportTable, build_table, render_tables
from bertctl.study.storage import (
    database_reason,
    display_url,
    is_fault,
    opened_storage,
    resolve_storage_url,
    session_scope,
    storage_fault,
)

if TYPE_CHECKING:
    import optuna
    from optuna.storages import RDBStorage
    from sqlalchemy.orm import Session

    from bertctl.core.config import GaitConfig
    from bertctl.report.media import Medium
    from bertctl.study.schema import Episode, RlRun

__all__ = ["EXTENSIONS", "ReportRequest", "ReportResult", "build_report", "prepare_out", "read_errors"]

EXTENSIONS = {"md": "md", "csv": "csv", "latex": "tex", "html": "html", "json": "json"}


@dataclass(frozen=True)
class ReportRequest:
    """What ``bertctl report`` was asked for; an empty ``studies`` means every study of ``bertctl optimize``.
    ``figures`` False skips figures and clips; ``clips`` False skips only the clips;
    ``results_json`` names a folder for each study's ``<study>-rl.json``."""

    studies: tuple[str, ...] = ()
    storage: str | None = None
    formats: tuple[str, ...] = FORMATS
    out: Path = defaults.REPORT_DIR
    figures: bool = True
    clips: bool = True
    results_json: Path | None = None

    def __post_init__(self) -> None:
        from bertctl.errors import UnknownNameError
        from bertctl.study.optuna_study import check_study_name

        unknown = [f for f in self.formats if f not in FORMATS]
        if unknown:
            raise UnknownNameError(f"unknown format {unknown[0]!r}; known: {', '.join(FORMATS)}")
        for name in self.studies:
            check_study_name(name)


@dataclass
class ReportResult:
    """Where the report went and what it holds."""

    out: Path
    files: list[Path]
    tables: list[ReportTable]
    wall_s: float = 0.0
    recorded_trajectories: list[str] = field(default_factory=list)
    comparisons: list[SummaryTable] = field(default_factory=list)  # Tables I/II beside the paper's
    rendered_clips: list[str] = field(default_factory=list)
    sim_to_sim: list[SummaryTable] = field(default_factory=list)  # other-engine episodes beside their own

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-able data."""
        return {
            "out": str(self.out),
            "files": [str(f) for f in self.files],
            "tables": [t.as_dict() for t in self.tables],
            "wall_s": self.wall_s,
            "recorded_trajectories": self.recorded_trajectories,
            "rendered_clips": self.rendered_clips,
            "comparisons": [c.as_dict() for c in self.comparisons],
            "sim_to_sim": [t.as_dict() for t in self.sim_to_sim],
        }


def prepare_out(out: Path) -> Path:
    """``out``, created, once it is known to be writable.

    Raises:
        ConfigError: it cannot be written.
    """
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".bertctl-write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise ConfigError(f"cannot write the report to {out}: {exc.strerror or exc}") from None
    return out


def _study_names(storage: RDBStorage, requested: tuple[str, ...]) -> list[str]:
    from bertctl.study.optuna_access import study_names

    names = sorted(study_names(storage))  # the studies table alone: a bad attribute hides no study
    if not names:
        raise StudyError("the storage holds no study; run bertctl optimize first")
    for name in requested:
        if name not in names:
            raise StudyError(f"no study {name!r} in this storage; studies: {', '.join(names)}")
    if requested:
        return list(requested)
    # by default every optimization study: a calibration study beside them is not reported
    optimizations = [name for name in names if _is_optimization(storage, name)]
    if not optimizations:
        raise StudyError(f"the storage holds no study of bertctl optimize; studies: {', '.join(names)}")
    return optimizations


def _is_optimization(storage: RDBStorage, name: str) -> bool:
    """Whether ``bertctl optimize`` made the study (its attributes only, not its trials).

    Raises:
        StorageError: its attributes cannot be decoded (one line, exit 2).
    """
    from bertctl.study.optuna_study import GAIT_ATTR
    from bertctl.study.trial_rows import UNREADABLE_ERRORS, unreadable_row

    try:
        return GAIT_ATTR in storage.get_study_user_attrs(storage.get_study_id_from_name(name))
    except UNREADABLE_ERRORS as exc:
        raise unreadable_row(name, "the study's attributes", exc) from None


@dataclass
class _StudyData:
    name: str
    gait: GaitConfig
    study: optuna.Study
    trials: list[Finished]
    episodes: list[Episode]
    optimized: str | None
    table: ReportTable
    runs: list[RlRun] = field(default_factory=list)
    push_table: ReportTable | None = None
    chosen: dict[str, Any] = field(default_factory=dict)  # the optimized CPG (``optimized_cpg``)
    summaries: list[SummaryTable] = field(default_factory=list)  # parameters, evaluated candidates
    comparison: SummaryTable | None = None  # the main table beside the paper's (``bertctl.report.paper``)
    sim_to_sim: SummaryTable | None = None  # episodes on another engine (``bertctl.report.engines``)

    @property
    def tables(self) -> list[ReportTable]:
        """The main table, and the pushed one where episodes with pushes exist."""
        return [self.table] if self.push_table is None else [self.table, self.push_table]


def _load(storage: RDBStorage, name: str, paper: PaperResults) -> _StudyData:
    from bertctl.core.config import load_gait
    from bertctl.report.engines import engine_table
    from bertctl.rl.run_table import run_group, runs_of
    from bertctl.study.metadata import optimized_cpg, study_model
    from bertctl.study.optuna_study import GAIT_ATTR, load_existing_study
    from bertctl.study.schema import CONDITION_NOMINAL, CONDITION_PUSH, episodes_of

    # a row Optuna cannot decode is refused in one line: a report that skipped it would misstate the study
    study = load_existing_study(storage, name)
    trials = finished_trials(storage, study)
    if not trials:
        raise StudyError(f"study {name!r} has no finished trial yet; nothing to report")
    gait_name = study.user_attrs.get(GAIT_ATTR)
    if gait_name is None:
        raise StudyError(f"study {name!r} was not made by bertctl optimize")
    chosen = optimized_cpg(study) or {}
    optimized = chosen.get("candidate")
    gait = load_gait(gait_name)
    with session_scope(storage.engine) as session:
        episodes = episodes_of(session, name, condition=None)
        runs = runs_of(session, name)
        summaries = _summaries(session, name, gait, episodes, trials, chosen)
        session.expunge_all()
    # an RL column shows the newest seed group with a finished seed; an unfinished run's evaluated
    # checkpoint only where no run of that column finished, and its source says so
    best = max(trials, key=lambda t: t.value).number
    table = build_table(name, gait.name, episodes, optimized, runs=runs, best_trial=best)
    push_table = None
    if any(e.condition == CONDITION_PUSH for e in episodes):
        push_table = build_table(name, gait.name, episodes, optimized, CONDITION_PUSH, runs, best)
    nominal = [e for e in episodes if e.condition == CONDITION_NOMINAL]  # not pushed, not on another engine
    attach_paper(table, paper)  # the paper ran no pushes: the pushed table has no counterpart
    match = trials_to_match(trials, *hand_tuned_level(nominal, trials))
    comparison = comparison_table(table, paper, match)
    stored = study_model(study)
    groups = {run.name: group for run in runs if (group := run_group(run)) is not None}
    sim_to_sim = engine_table(name, stored[0].engine if stored else "pybullet", episodes, groups)
    summaries += [sim_to_sim] if sim_to_sim is not None else []
    return _StudyData(
        name, gait, study, trials, nominal, optimized, table, runs, push_table, chosen, summaries, comparison,
        sim_to_sim,
    )  # fmt: skip


def _summaries(
    session: Session,
    name: str,
    gait: GaitConfig,
    episodes: list[Episode],
    trials: list[Finished],
    chosen: dict[str, Any],
) -> list[SummaryTable]:
    """The parameter table and ``evaluate``'s candidate table, from the nominal episodes."""
    from bertctl.study.episodes import HAND_TUNED, candidate_stats
    from bertctl.study.schema import CONDITION_NOMINAL

    nominal = [e for e in episodes if e.condition == CONDITION_NOMINAL]
    values = {f"trial-{t.number}": t.value for t in trials}
    stats = [
        candidate_stats(session, name, c, int(c.split("-")[1]) if c in values else None, {}, values.get(c))
        for c in evaluated_names(nominal)
    ]
    hand = (
        candidate_stats(session, name, HAND_TUNED, None, {}, None)
        if any(e.candidate == HAND_TUNED for e in nominal)
        else None
    )
    return [
        parameter_table(name, gait, chosen or None, nominal),
        candidate_table(name, gait, stats, hand, chosen.get("candidate")),
    ]


def build_report(request: ReportRequest) -> ReportResult:
    """Write the report of the requested studies into ``request.out``.

    Raises:
        StorageError, StudyError: unknown or empty study, missing or broken storage.
        ConfigError: ``out`` cannot be written, unknown format.
    """
    start = time.perf_counter()
    url = resolve_storage_url(request.storage, must_exist=True)
    with opened_storage(url, heartbeat=False, create=False, check_schema=False) as storage:
        studies = _load_studies(storage, url, request.studies)
        out = prepare_out(Path(request.out))
        if request.results_json is not None:
            prepare_out(Path(request.results_json))
        result = ReportResult(out=out, files=[], tables=[t for s in studies for t in s.tables])
        result.comparisons = [s.comparison for s in studies if s.comparison is not None]
        result.sim_to_sim = [s.sim_to_sim for s in studies if s.sim_to_sim is not None]
        media = _media(storage, url, studies, request, result)
        for fmt in request.formats:
            _write(out, fmt, studies, media, url, result)
        if request.results_json is not None:
            from bertctl.report.results_json import write_results_json

            result.files += write_results_json(result.tables, Path(request.results_json), result.sim_to_sim)
    result.wall_s = time.perf_counter() - start
    return result


def _media(
    storage: RDBStorage, url: str, studies: list[_StudyData], request: ReportRequest, result: ReportResult
) -> dict[str, list[Medium]]:
    """Each study's figures (written into ``out``) and clips."""
    from bertctl.report.media import Media, study_clips, study_figures

    made, media = Media(), {}
    if request.figures:
        for data in studies:
            media[data.name] = study_figures(storage, data, result.out, made)
            result.files += [m.path for m in media[data.name]] + [m.path.with_suffix(".svg") for m in media[data.name]]
            if request.clips:
                media[data.name] += study_clips(storage, url, data, made)
    result.recorded_trajectories, result.rendered_clips = made.recorded_trajectories, made.rendered_clips
    return media


def _write(
    out: Path, fmt: str, studies: list[_StudyData], media: dict[str, list[Medium]], url: str, result: ReportResult
) -> None:
    """One format's file(s): ``tables.<ext>`` (and ``summary.json``), or ``report.html``."""
    from bertctl.report.page import html_page

    summaries, comparisons = [t for s in studies for t in s.summaries], result.comparisons
    path = out / f"tables.{EXTENSIONS[fmt]}"
    if fmt == "html":
        path = out / "report.html"
        text = html_page(studies, media, display_url(url))
    elif fmt in ("md", "latex"):
        text = render_summaries(summaries, fmt) + "\n" + render_tables(result.tables, fmt)
        text += "\n" + render_summaries(comparisons, fmt) if comparisons else ""
    else:
        text = render_tables(result.tables, fmt)
    if fmt == "csv":
        from bertctl.report.results_json import render_seed_rows

        seeds = out / "seeds.csv"
        seeds.write_text(render_seed_rows(result.tables), encoding="utf-8")
        result.files.append(seeds)
    if fmt == "json":
        extra = out / "summary.json"
        data = [t.as_dict() for t in [*summaries, *comparisons]]
        extra.write_text(json.dumps(data, indent=1, allow_nan=False), encoding="utf-8")
        result.files.append(extra)
    path.write_text(text, encoding="utf-8")
    result.files.append(path)


def _load_studies(storage: RDBStorage, url: str, requested: tuple[str, ...]) -> list[_StudyData]:
    """Every requested study's data."""
    from bertctl.study.schema import create_tables

    with read_errors(url):
        names = _study_names(storage, requested)
        create_tables(storage.engine)  # older files may lack bertctl_trajectories or newer columns
        paper = load_paper_results()
        return [_load(storage, name, paper) for name in names]


@contextmanager
def read_errors(url: str) -> Iterator[None]:
    """Database errors while reading studies, translated: a schema this Optuna cannot read is
    bad input (``StorageError``), a lock or a full disk a fault (``StorageFault``)."""
    import optuna

    try:
        yield
    except (SQLAlchemyError, optuna.exceptions.StorageInternalError) as exc:
        if is_fault(exc):
            raise storage_fault(exc) from None
        reason = database_reason(exc)
        raise StorageError(f"cannot read {display_url(url)} (try `optuna storage upgrade`): {reason}") from None
