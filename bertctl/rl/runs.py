"""bertctl's table of RL runs (``bertctl_rl_runs``), beside Optuna's trials and the episodes.

One row per ``train-residual`` / ``train-scratch`` run: what it was asked (configuration, seed,
the CPG it sits on), where it stands (status, steps done, wall time, learning curve) and where
its artefacts are (a run folder beside the database). A row says ``running`` only while its
process lives: ``reap_dead_runs`` turns the rows of dead processes into ``interrupted``, and
every RL command calls it before it looks at the table.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import socket
from pathlib import Path
from typing import Any

import sqlalchemy as sa
from sqlalchemy.orm import Mapped, Session, mapped_column

from bertctl.errors import StudyError
from bertctl.study.optuna_study import pid_alive
from bertctl.study.tables import Base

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

RUN_STATUSES = ("running", "finished", "interrupted", "failed")
# A run's process refreshes its heartbeat at least every 30 s; a row silent for this long
# belongs to a dead process even where its pid cannot be checked (another machine).
STALE_HEARTBEAT_S = 300.0


def _now() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


class RlRun(Base):
    """One RL run. ``curve_json`` is a list of ``[step, mean_return, mean_length, wall_s]``
    points (means over the last 10 training episodes); ``segments_json`` lists each start or
    resume as ``{"start_step", "buffer_size", "pid", "started_at"}``."""

    __tablename__ = "bertctl_rl_runs"

    id: Mapped[int] = mapped_column(primary_key=True, autoincrement=True)
    study_name: Mapped[str] = mapped_column(sa.String(512), index=True)
    kind: Mapped[str] = mapped_column(sa.String(16))  # residual | scratch
    gait: Mapped[str] = mapped_column(sa.String(64))
    label: Mapped[str] = mapped_column(sa.String(64))
    cpg_candidate: Mapped[str | None] = mapped_column(sa.String(64))
    cpg_params_json: Mapped[str | None] = mapped_column(sa.Text)
    preset: Mapped[str] = mapped_column(sa.String(64))
    config_json: Mapped[str] = mapped_column(sa.Text)
    seed: Mapped[int] = mapped_column(sa.BigInteger)
    status: Mapped[str] = mapped_column(sa.String(16))
    steps_target: Mapped[int]
    steps_done: Mapped[int] = mapped_column(default=0)
    checkpoint_step: Mapped[int] = mapped_column(default=0)
    wall_s: Mapped[float] = mapped_column(default=0.0)
    curve_json: Mapped[str] = mapped_column(sa.Text, default="[]")
    segments_json: Mapped[str] = mapped_column(sa.Text, default="[]")
    run_dir: Mapped[str] = mapped_column(sa.Text)
    model_path: Mapped[str | None] = mapped_column(sa.Text)
    replay_buffer_path: Mapped[str | None] = mapped_column(sa.Text)
    tensorboard_dir: Mapped[str | None] = mapped_column(sa.Text)
    evaluated: Mapped[bool] = mapped_column(default=False)
    host: Mapped[str] = mapped_column(sa.String(255))
    pid: Mapped[int]
    heartbeat_at: Mapped[dt.datetime] = mapped_column(sa.DateTime(timezone=True))
    error: Mapped[str | None] = mapped_column(sa.Text)
    bertctl_version: Mapped[str] = mapped_column(sa.String(64))
    created_at: Mapped[dt.datetime] = mapped_column(sa.DateTime(timezone=True))
    finished_at: Mapped[dt.datetime | None] = mapped_column(sa.DateTime(timezone=True))

    @property
    def name(self) -> str:
        """How commands and the report call the run: ``run-<id>``."""
        return f"run-{self.id}"

    @property
    def config(self) -> dict[str, Any]:
        """The run's full configuration."""
        return json.loads(self.config_json)

    @property
    def curve(self) -> list[list[float]]:
        """The learning curve, ``[step, mean_return, mean_length, wall_s]`` per point."""
        return json.loads(self.curve_json)

    @property
    def segments(self) -> list[dict[str, Any]]:
        """Each start and resume of the run."""
        return json.loads(self.segments_json)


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
    now = now or _now()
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
