"""``bertctl report``: the paper's tables and figures, regenerated from what a study stores.

Tables come from the evaluation episodes only (``bertctl.report.tables``). Figures: the
optimization history, and, from a recorded trajectory of the optimized candidate (or the
hand-tuned gait before any evaluation), the gait pattern, joint against motor velocity of the
front-right leg, and for pronking studies the energy over one cycle. A trajectory that is not
stored yet is simulated once from the candidate's stored parameters and seed, then kept in
``bertctl_trajectories``. Everything lands in ``--out``: the tables in each format, PNG and SVG
figures, and one self-contained HTML file.
"""

from __future__ import annotations

import base64
import datetime as dt
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy.exc import SQLAlchemyError

from bertctl import __version__
from bertctl.errors import ConfigError, StorageError, StudyError
from bertctl.report.tables import FORMATS, ReportTable, build_table, render_tables
from bertctl.study.optuna_access import study_id_of
from bertctl.study.storage import (
    database_reason,
    display_url,
    is_fault,
    opened_storage,
    resolve_storage_url,
    session_scope,
    storage_fault,
)

__all__ = ["EXTENSIONS", "ReportRequest", "ReportResult", "build_report"]

EXTENSIONS = {"md": "md", "csv": "csv", "latex": "tex", "html": "html", "json": "json"}


@dataclass(frozen=True)
class ReportRequest:
    """What ``bertctl report`` was asked for; an empty ``studies`` means every study."""

    studies: tuple[str, ...] = ()
    storage: str | None = None
    formats: tuple[str, ...] = FORMATS
    out: Path = Path("report")
    figures: bool = True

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

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-able data."""
        return {
            "out": str(self.out),
            "files": [str(f) for f in self.files],
            "tables": [t.as_dict() for t in self.tables],
            "wall_s": self.wall_s,
            "recorded_trajectories": self.recorded_trajectories,
        }


def _prepare_out(out: Path) -> Path:
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".bertctl-write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise ConfigError(f"cannot write the report to {out}: {exc.strerror or exc}") from None
    return out


def _study_names(storage: Any, requested: tuple[str, ...]) -> list[str]:
    import optuna

    names = sorted(optuna.get_all_study_names(storage))  # summaries would load every trial
    if not names:
        raise StudyError("the storage holds no study; run bertctl optimize first")
    for name in requested:
        if name not in names:
            raise StudyError(f"no study {name!r} in this storage; studies: {', '.join(names)}")
    return list(requested) or names


@dataclass
class _StudyData:
    name: str
    gait: Any
    study: Any
    trials: list[Any]
    episodes: list[Any]
    optimized: str | None
    table: ReportTable
    runs: list[Any] = field(default_factory=list)
    push_table: ReportTable | None = None
    chosen: dict[str, Any] = field(default_factory=dict)  # the optimized CPG (``optimized_cpg``)

    @property
    def tables(self) -> list[ReportTable]:
        """The main table, and the pushed one where episodes with pushes exist."""
        return [self.table] if self.push_table is None else [self.table, self.push_table]


@dataclass(frozen=True)
class _Finished:
    number: int
    value: float
    baseline: bool


_FINISHED_SQL = """
SELECT t.number, v.value, a.value_json FROM trials t
JOIN trial_values v ON v.trial_id = t.trial_id AND v.objective = 0
LEFT JOIN trial_user_attributes a ON a.trial_id = t.trial_id AND a.key = 'baseline'
WHERE t.study_id = :study_id AND t.state = 'COMPLETE' AND v.value_type = 'FINITE'
ORDER BY t.number
"""


def _finished_trials(storage: Any, study: Any) -> list[_Finished]:
    """Number, value and baseline flag of every finished trial.

    Read straight from Optuna's tables (schema v12 and later): Optuna's API loads every
    attribute of every trial, 1 s for 1,000 trials here against 20 ms for this query. Any
    other schema falls back to the API.
    """
    import sqlalchemy as sa

    try:
        with storage.engine.connect() as connection:
            rows = connection.execute(sa.text(_FINISHED_SQL), {"study_id": study_id_of(study)}).all()
        return [_Finished(int(n), float(v), baseline == "true") for n, v, baseline in rows]
    except SQLAlchemyError:
        from optuna.trial import TrialState

        trials = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
        return [_Finished(t.number, t.value, bool(t.user_attrs.get("baseline"))) for t in trials]


def _load(storage: Any, name: str) -> _StudyData:
    import optuna

    from bertctl.core.config import load_gait
    from bertctl.rl.runs import runs_of
    from bertctl.study.metadata import optimized_cpg
    from bertctl.study.optuna_study import GAIT_ATTR
    from bertctl.study.tables import CONDITION_PUSH, episodes_of

    study = optuna.load_study(study_name=name, storage=storage)
    trials = _finished_trials(storage, study)
    if not trials:
        raise StudyError(f"study {name!r} has no finished trial yet; nothing to report")
    gait_name = study.user_attrs.get(GAIT_ATTR)
    if gait_name is None:
        raise StudyError(f"study {name!r} was not made by bertctl optimize")
    with session_scope(storage.engine) as session:
        episodes = episodes_of(session, name, condition=None)
        runs = runs_of(session, name)
        session.expunge_all()
    chosen = optimized_cpg(study) or {}
    optimized = chosen.get("candidate")
    gait = load_gait(gait_name)
    # a finished run's final evaluation fills an RL column; an unfinished run's evaluated
    # checkpoint only where no run of that column finished, and its source says so
    notes = {r.id: f"preset {r.preset}, {r.steps_done} of {r.steps_target} env steps, seed {r.seed}" for r in runs}
    finished = {r.id for r in runs if r.status == "finished"}
    best = max(trials, key=lambda t: t.value).number
    table = build_table(name, gait.name, episodes, optimized, run_notes=notes, finished_runs=finished, best_trial=best)
    push_table = None
    if any(e.condition == CONDITION_PUSH for e in episodes):
        push_table = build_table(name, gait.name, episodes, optimized, CONDITION_PUSH, notes, finished, best)
    nominal = [e for e in episodes if e.condition != CONDITION_PUSH]
    return _StudyData(name, gait, study, trials, nominal, optimized, table, runs, push_table, chosen)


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
        out = _prepare_out(Path(request.out))
        result = ReportResult(out=out, files=[], tables=[t for s in studies for t in s.tables])
        figures: dict[str, list[tuple[str, Path]]] = {}
        if request.figures:
            for data in studies:
                figures[data.name] = _figures(storage, data, out, result)
        for fmt in request.formats:
            path = out / f"tables.{EXTENSIONS[fmt]}"
            if fmt == "html":
                path = out / "report.html"
                text = _html(studies, figures, url)
            else:
                text = render_tables(result.tables, fmt)
            path.write_text(text, encoding="utf-8")
            result.files.append(path)
    result.wall_s = time.perf_counter() - start
    return result


def _load_studies(storage: Any, url: str, requested: tuple[str, ...]) -> list[_StudyData]:
    """Every requested study's data; a schema this Optuna cannot read is bad input, a lock or
    a full disk a fault."""
    import optuna

    from bertctl.study.tables import create_tables

    try:
        names = _study_names(storage, requested)
        create_tables(storage.engine)  # older files may lack bertctl_trajectories or newer columns
        return [_load(storage, name) for name in names]
    except (SQLAlchemyError, optuna.exceptions.StorageInternalError) as exc:
        if is_fault(exc):
            raise storage_fault(exc) from None
        reason = database_reason(exc)
        raise StorageError(f"cannot read {display_url(url)} (try `optuna storage upgrade`): {reason}") from None


def _hand_tuned_level(data: _StudyData) -> float | None:
    hand = [e.objective for e in data.episodes if e.candidate == "hand-tuned"]
    if hand:
        return float(np.mean(hand))
    baseline = [t.value for t in data.trials if t.baseline]
    return baseline[0] if baseline else None


def _figures(storage: Any, data: _StudyData, out: Path, result: ReportResult) -> list[tuple[str, Path]]:
    from bertctl.report import figures

    made: list[tuple[str, Path]] = []
    ylabel = "mean forward speed (m/s)" if data.gait.objective == "forward_speed" else "episode reward"
    fig = figures.optimization_history(
        [t.number for t in data.trials],
        [t.value for t in data.trials],
        _hand_tuned_level(data),
        f"Optimization history: study {data.name}",
        ylabel,
    )
    made.append(("Optimization history", figures.save(fig, out, f"{data.name}-optimization-history")[0]))
    candidate = data.optimized or "hand-tuned"
    traj = _trajectory(storage, data, candidate, result)
    label = f"{data.name}, {candidate}"
    t, contacts = traj["time_s"], traj["foot_contacts"]
    fig = figures.gait_pattern(t, contacts, f"Gait pattern ({label}): stance dark, swing light")
    made.append(("Gait pattern", figures.save(fig, out, f"{data.name}-gait-pattern")[0]))
    window = (t >= t[-1] - 2.0) if t[-1] > 2.5 else np.ones_like(t, dtype=bool)
    fig = figures.joint_vs_motor_velocity(
        t[window],
        traj["joint_velocity_radps"][window][:, :2],
        traj["motor_velocity_radps"][window][:, :2],
        contacts[window][:, 0],
        f"Front-right leg, joint vs motor velocity ({label})",
    )
    made.append(("Joint vs motor velocity", figures.save(fig, out, f"{data.name}-joint-vs-motor-velocity")[0]))
    if data.gait.pattern == "pronk":
        params = data.gait.hand_tuned.as_dict()
        if candidate != "hand-tuned":
            params = data.chosen.get("params", params)
        cycle_s = np.pi / params["omega_swing_radps"] + np.pi / params["omega_stance_radps"]
        keep = (t >= t[-1] - cycle_s) if t[-1] > cycle_s else np.ones_like(t, dtype=bool)
        energies = {k: traj[k][keep] for k in ("spring_potential_j", "gravitational_j", "kinetic_j")}
        fig = figures.pronk_energy(t[keep], energies, f"Energy over one pronking cycle ({label})")
        made.append(("Energy over a pronking cycle", figures.save(fig, out, f"{data.name}-pronk-energy")[0]))
    curves = [(f"{r.name} {r.label} ({r.preset})", r.curve) for r in data.runs if r.curve]
    if curves:
        fig = figures.learning_curves(curves, f"RL learning curves: study {data.name}", "training episode return")
        made.append(("RL learning curves", figures.save(fig, out, f"{data.name}-learning-curves")[0]))
    result.files += [p for _, p in made] + [p.with_suffix(".svg") for _, p in made]
    return made


def _trajectory(storage: Any, data: _StudyData, candidate: str, result: ReportResult) -> dict[str, np.ndarray]:
    """The stored trajectory of ``candidate``, recorded (and stored) first if there is none."""
    from bertctl.core.cpg import CpgParams
    from bertctl.report.trajectories import record_trajectory, trajectory_of
    from bertctl.study.episodes import EVAL_SEED_BASE

    def record() -> bytes:
        params = data.gait.hand_tuned
        if candidate != "hand-tuned":
            params = CpgParams.from_mapping(data.chosen["params"])
        return record_trajectory(data.gait, params, EVAL_SEED_BASE)

    arrays, recorded = trajectory_of(storage.engine, data.name, candidate, EVAL_SEED_BASE, record)
    if recorded:
        result.recorded_trajectories.append(f"{data.name}/{candidate}")
    return arrays


_HTML = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>bertctl report</title>
<style>
body { font-family: sans-serif; margin: 2em auto; max-width: 1100px; color: #222; }
table.results { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }
table.results th, table.results td { border: 1px solid #bbb; padding: 0.3em 0.6em; text-align: right; }
.note { color: #666; font-size: 0.9em; margin: 0.2em 0; }
img { max-width: 100%; border: 1px solid #ddd; margin: 0.5em 0; }
pre { background: #f6f6f6; padding: 0.8em; overflow-x: auto; font-size: 0.8em; }
</style></head><body>
<h1>bertctl report</h1>
<p>Generated {{ generated }} by bertctl {{ version }} from <code>{{ storage }}</code>.
Each cell: mean [95% bootstrap interval] (number of evaluation episodes), from stored episodes only.</p>
{% for study in studies %}
<h2>Study {{ study.name }} ({{ study.gait }})</h2>
{{ study.table_html | safe }}
{% for caption, image in study.figures %}
<figure><img alt="{{ caption }}" src="data:image/png;base64,{{ image }}"><figcaption>{{ caption }}</figcaption></figure>
{% endfor %}
<h3>Provenance</h3>
<ul>{% for run in study.invocations %}<li><code>{{ run.command_line }}</code> (bertctl {{ run.bertctl_version }},
{{ run.started_at }})</li>{% endfor %}</ul>
<details><summary>Configuration</summary><pre>{{ study.config }}</pre></details>
{% endfor %}
</body></html>
"""


def _html(studies: list[_StudyData], figures: dict[str, list[tuple[str, Path]]], url: str) -> str:
    import jinja2

    from bertctl.study.metadata import study_config, study_invocations

    template = jinja2.Environment(autoescape=True).from_string(_HTML)
    return template.render(
        generated=dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        version=__version__,
        storage=display_url(url),
        studies=[
            {
                "name": s.name,
                "gait": s.gait.name,
                "table_html": render_tables(s.tables, "html"),
                "figures": [(c, base64.b64encode(p.read_bytes()).decode()) for c, p in figures.get(s.name, [])],
                "invocations": study_invocations(s.study),
                "config": json.dumps(study_config(s.study), indent=1),
            }
            for s in studies
        ],
    )
