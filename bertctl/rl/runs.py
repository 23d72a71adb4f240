"""RL runs (rows of ``bertctl_rl_runs``, defined in ``bertctl.study.tables``): queries and liveness.

One row per ``train-residual`` / ``train-scratch`` run: what it was asked (configuration, seed,
the CPG it sits on), where it stands (status, steps done, wall time, learning curve) and where
its artefacts are (a run folder beside the database). A row says ``running`` only while its
process lives: ``reap_dead_runs`` turns the rows of dead processes into ``interrupted``, and
every RL command calls it before it looks at the table.
"""

from __future__ import annotations

import datetime as dt
import os
import socket
from pathlib import Path

import sqlalchemy as sa
from sqlalchemy.orm import Session

from bertctl.errors import StudyError
from bertctl.study.optuna_study import pid_alive
from bertctl.study.tables import RUN_STATUSES, RlRun, utc_now

__all__ = [
    "RUN_STATUSES",
    "STALE_HEARTBEAT_S",
    "RlRun",
    "get_run",
    "is_dead",
    "reap_dead_runs",
    "run_folder",
    "runs_of",
]

# A run's process refreshes its heartbeat at least every 30 s; a row silent for this long
# belongs to a dead process even where its pid cannot be checked (another machine).
STALE_HEARTBEAT_S = 300.0


def run_folder(storage_url: str, run_id: int) -> Path:
    """The run's artefact folder: ``<db>.runs/run-<id>`` beside an SQLite file; for a server
    database, ``studies/runs/<database>/run-<id>`` of the project (``BERTCTL_RUNS_DIR`` overrides
    the parent folder)."""
    override = os.environ.get("BERTCTL_RUNS_DIR")
    if override:
        return Path(override) / f"run-{run_id}"
    url = sa.engine.make_url(storage_url)
    if url.get_backend_name() == "sqlite" and url.database not in (None, "", ":memory:"):
        db = Path(url.database)
        return db.with_name(db.stem + ".runs") / f"run-{run_id}"
    from bertctl.core.paths import studies_dir

    return studies_dir() / "runs" / (url.database or "default") / f"run-{run_id}"


def is_dead(run: RlRun, now: dt.datetime | None = None) -> bool:
    """Whether a ``running`` row's process is gone: on this machine, its pid; on another one,
    a heartbeat silent for ``STALE_HEARTBEAT_S``."""
    if run.host == socket.gethostname():
        return not pid_alive(run.pid)
    now = now or utc_now()
    beat = run.heartbeat_at if run.heartbeat_at.tzinfo else run.heartbeat_at.replace(tzinfo=dt.UTC)
    return (now - beat).total_seconds() > STALE_HEARTBEAT_S


def reap_dead_runs(session: Session, study_name: str | None = None) -> list[int]:
    """Mark ``running`` rows whose process died as ``interrupted``; returns their ids.

    What they finished stays: the last checkpoint (and its replay buffer) is in the run
    folder, and ``--resume`` continues from it.
    """
    query = sa.select(RlRun).where(RlRun.status == "running")
    if study_name is not None:
        query = query.where(RlRun.study_name == study_name)
    reaped = []
    for run in session.scalars(query):
        if is_dead(run):
            run.status = "interrupted"
            run.error = run.error or "its process died; resume with --resume"
            reaped.append(run.id)
    return reaped


def get_run(session: Session, run_id: int) -> RlRun:
    """The run with this id.

    Raises:
        StudyError: no such run.
    """
    run = session.get(RlRun, run_id)
    if run is None:
        raise StudyError(f"no RL run {run_id} in this storage (bertctl runs lists them)")
    return run


def runs_of(session: Session, study_name: str | None = None) -> list[RlRun]:
    """The RL runs (of one study), oldest first."""
    query = sa.select(RlRun)
    if study_name is not None:
        query = query.where(RlRun.study_name == study_name)
    return list(session.scalars(query.order_by(RlRun.id)))
