"""bertctl's own tables beside Optuna's: evaluation episodes, RL runs, stored trajectories,
and what bertctl knows about a study (its configuration, its command history).

Optuna keeps the optimization trials; re-evaluations of candidates (and of RL policies) are
episodes that belong to no trial, so they live here. So do a study's study file, robot model
and command history, which would otherwise flood Optuna's study attributes (``optuna studies``
prints them all). The schema is versioned in ``bertctl_meta`` independently of Optuna's own
(``optuna storage upgrade`` leaves it alone).
"""

from __future__ import annotations

import datetime as dt
import json
import math
from typing import Any

import sqlalchemy as sa
from sqlalchemy.orm import DeclarativeBase, Mapped, Session, mapped_column

from bertctl import __version__
from bertctl.errors import DuplicateKeyError
from bertctl.study.optuna_access import take_study_user_attrs
from bertctl.study.sessions import session_scope

__all__ = [
    "CONDITION_NOMINAL",
    "CONDITION_PUSH",
    "CONFIG_KEY",
    "LABEL_CPG_RL_HAND_TUNED",
    "LABEL_CPG_RL_OPTIMIZED",
    "LABEL_HAND_TUNED",
    "LABEL_OPTIMIZED_CANDIDATE",
    "LABEL_RL_SCRATCH",
    "LEGACY_ATTRS",
    "OPTIMIZED_KEY",
    "RUN_STATUSES",
    "SCHEMA_VERSION",
    "Base",
    "Episode",
    "EpisodeClaim",
    "Invocation",
    "Meta",
    "RlRun",
    "StudyMeta",
    "Trajectory",
    "create_tables",
    "episodes_of",
    "next_episode_index",
    "replace_study_fact",
    "utc_now",
]

# 2: episodes gained ``condition`` and ``run_id``; table bertctl_rl_runs. 3: tables
# bertctl_study_meta, bertctl_invocations and bertctl_episode_claims; the study attributes
# bertctl_config, bertctl_invocations, bertctl_version and bertctl_optimized_cpg moved into them.
SCHEMA_VERSION = 3
# What an episode evaluated; the report's columns select episodes by these labels.
LABEL_HAND_TUNED = "cpg-hand-tuned"
LABEL_OPTIMIZED_CANDIDATE = "cpg-optimized-candidate"
LABEL_RL_SCRATCH = "rl-scratch"
LABEL_CPG_RL_HAND_TUNED = "cpg+rl-hand-tuned"
LABEL_CPG_RL_OPTIMIZED = "cpg+rl-optimized"
# The conditions an episode ran under; the report's main table uses nominal episodes only. An
# episode run on another physics engine than its study's (``evaluate --engine``, sim-to-sim) has
# that engine's name as its condition (``bertctl.core.model_fields.ENGINES``: "mujoco", "pybullet").
CONDITION_NOMINAL = "nominal"
CONDITION_PUSH = "push"


class Base(DeclarativeBase):
    """Declarative base of bertctl's tables."""


class Meta(Base):
    """Key-value facts about bertctl's tables (their schema version)."""

    __tablename__ = "bertctl_meta"
    key: Mapped[str] = mapped_column(sa.String(64), primary_key=True)
    value: Mapped[str] = mapped_column(sa.Text)


class Episode(Base):
    """One evaluation episode of one candidate of a study.

    ``candidate`` names what ran: ``hand-tuned``, ``trial-<number>`` or ``run-<id>`` (an RL
    policy), with ``@push`` appended for episodes with a lateral push (``condition`` "push"),
    ``@<engine>`` for episodes on another physics engine than the study's (``condition`` the
    engine's name, e.g. "mujoco");
    ``episode_index`` counts that candidate's episodes, so a candidate never has two rows for
    the same index.
    """

    __tablename__ = "bertctl_episodes"
    __table_args__ = (sa.UniqueConstraint("study_name", "candidate", "episode_index"),)

    id: Mapped[int] = mapped_column(primary_key=True, autoincrement=True)
    study_name: Mapped[str] = mapped_column(sa.String(512), index=True)
    candidate: Mapped[str] = mapped_column(sa.String(64))
    label: Mapped[str] = mapped_column(sa.String(64))
    trial_number: Mapped[int | None]
    episode_index: Mapped[int]
    seed: Mapped[int] = mapped_column(sa.BigInteger)
    params_json: Mapped[str] = mapped_column(sa.Text)
    objective: Mapped[float]
    speed_mps: Mapped[float]
    mean_ratio: Mapped[float | None]
    reward: Mapped[float]
    max_height_gain_m: Mapped[float]
    termination: Mapped[str] = mapped_column(sa.String(32))
    fell: Mapped[bool]
    duration_s: Mapped[float]
    metrics_json: Mapped[str] = mapped_column(sa.Text)
    config_json: Mapped[str] = mapped_column(sa.Text)
    backend: Mapped[str] = mapped_column(sa.String(32))
    bertctl_version: Mapped[str] = mapped_column(sa.String(64))
    created_at: Mapped[dt.datetime] = mapped_column(sa.DateTime(timezone=True))
    condition: Mapped[str] = mapped_column(sa.String(32), default=CONDITION_NOMINAL, server_default=CONDITION_NOMINAL)
    run_id: Mapped[int | None] = mapped_column(default=None)

    @property
    def params(self) -> dict[str, float]:
        """The CPG parameters the episode ran with."""
        return json.loads(self.params_json)

    @property
    def metrics(self) -> dict[str, Any]:
        """Every metric of the episode (``TrialResult.as_dict``)."""
        return json.loads(self.metrics_json)


class EpisodeClaim(Base):
    """An episode index a process took before running the episode (``claim_episode``), so that
    two processes evaluating one candidate never run the same index, and so the same seed.

    The claim is deleted when its episode's row is stored; one left behind marks an episode
    whose process died while running it (its index is skipped; no report counts it).
    """

    __tablename__ = "bertctl_episode_claims"
    __table_args__ = (sa.UniqueConstraint("study_name", "candidate", "episode_index"),)

    id: Mapped[int] = mapped_column(primary_key=True, autoincrement=True)
    study_name: Mapped[str] = mapped_column(sa.String(512), index=True)
    candidate: Mapped[str] = mapped_column(sa.String(64))
    episode_index: Mapped[int]
    worker: Mapped[str] = mapped_column(sa.String(300))  # host:pid
    claimed_at: Mapped[dt.datetime] = mapped_column(sa.DateTime(timezone=True))


class StudyMeta(Base):
    """One fact bertctl keeps about a study, as JSON: ``config`` (the study file, the robot
    model), ``optimized_cpg`` (the candidate ``evaluate`` found most reliable)."""

    __tablename__ = "bertctl_study_meta"

    study_name: Mapped[str] = mapped_column(sa.String(512), primary_key=True)
    key: Mapped[str] = mapped_column(sa.String(64), primary_key=True)
    value_json: Mapped[str] = mapped_column(sa.Text)
    bertctl_version: Mapped[str] = mapped_column(sa.String(64))
    updated_at: Mapped[dt.datetime] = mapped_column(sa.DateTime(timezone=True))


class Invocation(Base):
    """One command that wrote to a study (``optimize``, ``evaluate``): a row each, so that
    commands running at once never overwrite each other's entry."""

    __tablename__ = "bertctl_invocations"

    id: Mapped[int] = mapped_column(primary_key=True, autoincrement=True)
    study_name: Mapped[str] = mapped_column(sa.String(512), index=True)
    command_line: Mapped[str] = mapped_column(sa.Text)
    bertctl_version: Mapped[str] = mapped_column(sa.String(64))
    started_at: Mapped[str] = mapped_column(sa.String(40))  # ISO 8601, UTC, as the history always had it
    details_json: Mapped[str] = mapped_column(sa.Text, default="{}")

    def as_dict(self) -> dict[str, Any]:
        """The entry as the study attribute ``bertctl_invocations`` held it."""
        return {
            "command_line": self.command_line,
            "bertctl_version": self.bertctl_version,
            "started_at": self.started_at,
            **json.loads(self.details_json),
        }

    @classmethod
    def from_entry(cls, study_name: str, entry: dict[str, Any]) -> Invocation:
        """The row of one entry of that attribute (``as_dict``'s inverse)."""
        details = {k: v for k, v in entry.items() if k not in ("command_line", "bertctl_version", "started_at")}
        return cls(
            study_name=study_name,
            command_line=str(entry.get("command_line", "")),
            bertctl_version=str(entry.get("bertctl_version", "")),
            started_at=str(entry.get("started_at", "")),
            details_json=json.dumps(details),
        )


class Trajectory(Base):
    """A recorded time series of one candidate's episode (``trial.save_trajectory``'s .npz bytes),
    kept so that figures can be redrawn without simulating again."""

    __tablename__ = "bertctl_trajectories"
    __table_args__ = (sa.UniqueConstraint("study_name", "candidate", "seed"),)

    id: Mapped[int] = mapped_column(primary_key=True, autoincrement=True)
    study_name: Mapped[str] = mapped_column(sa.String(512), index=True)
    candidate: Mapped[str] = mapped_column(sa.String(64))
    seed: Mapped[int] = mapped_column(sa.BigInteger)
    npz: Mapped[bytes] = mapped_column(sa.LargeBinary)
    bertctl_version: Mapped[str] = mapped_column(sa.String(64))
    created_at: Mapped[dt.datetime] = mapped_column(sa.DateTime(timezone=True))


RUN_STATUSES = ("running", "finished", "interrupted", "failed")


def utc_now() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


class RlRun(Base):
    """One RL run. ``curve_json`` is a list of ``[step, mean_return, mean_length, wall_s]``
    points (means over the last 10 training episodes); ``segments_json`` lists each start or
    resume as ``{"start_step", "buffer_size", "pid", "started_at"}``."""

    __tablename__ = "bertctl_rl_runs"
    # On SQLite a plain integer key reuses the largest id once its row is gone; a run's episodes
    # (candidate ``run-<id>``) and its folder are named by the id, so a row deleted by hand would
    # pass both to the next run. AUTOINCREMENT never reuses an id (tables created since; an
    # older file keeps its table). PostgreSQL's sequences never reuse one.
    __table_args__ = ({"sqlite_autoincrement": True},)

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
        """Each start and resume of the run (none for a row not yet stored, whose column default
        is not applied yet)."""
        return json.loads(self.segments_json or "[]")


# The keys of ``bertctl_study_meta``, and the study attributes of schema 2 and earlier they
# replace; ``bertctl_invocations`` became a table, ``bertctl_version`` a column of every row.
CONFIG_KEY = "config"
OPTIMIZED_KEY = "optimized_cpg"
LEGACY_ATTRS = {"bertctl_config": CONFIG_KEY, "bertctl_optimized_cpg": OPTIMIZED_KEY}
_HISTORY_ATTR = "bertctl_invocations"
_MOVED_ATTRS = (*LEGACY_ATTRS, _HISTORY_ATTR, "bertctl_version")


def replace_study_fact(session: Session, study_name: str, key: str, value: Any) -> None:
    """Replace one row of ``bertctl_study_meta`` inside the caller's transaction."""
    session.execute(sa.delete(StudyMeta).where(StudyMeta.study_name == study_name, StudyMeta.key == key))
    session.execute(
        sa.insert(StudyMeta).values(
            study_name=study_name,
            key=key,
            value_json=json.dumps(value),
            bertctl_version=__version__,
            updated_at=utc_now(),
        )
    )


def _migrate_study_attrs(engine: sa.Engine) -> None:
    """Move the study attributes of schema 2 and earlier into these tables, in one transaction
    (of two processes migrating at once, one moves each attribute)."""
    with session_scope(engine) as session:
        for study_name, attr, value in take_study_user_attrs(session.connection(), _MOVED_ATTRS):
            if attr in LEGACY_ATTRS:
                replace_study_fact(session, study_name, LEGACY_ATTRS[attr], value)
            elif attr == _HISTORY_ATTR:
                session.add_all(Invocation.from_entry(study_name, entry) for entry in value)


# Columns added after schema version 1, with their DDL (SQLite and PostgreSQL alike).
_ADDED_COLUMNS = {
    "condition": f"VARCHAR(32) NOT NULL DEFAULT '{CONDITION_NOMINAL}'",
    "run_id": "INTEGER",
}


def create_tables(engine: sa.Engine) -> None:
    """Create bertctl's tables if missing, bring older ones up to ``SCHEMA_VERSION`` (adding
    columns, moving the study attributes of older versions into them, never dropping data)
    and record the version."""
    Base.metadata.create_all(engine, checkfirst=True)
    present = {c["name"] for c in sa.inspect(engine).get_columns(Episode.__tablename__)}
    with engine.begin() as connection:
        for name, ddl in _ADDED_COLUMNS.items():
            if name not in present:
                connection.execute(sa.text(f"ALTER TABLE {Episode.__tablename__} ADD COLUMN {name} {ddl}"))
    _migrate_study_attrs(engine)
    try:
        with session_scope(engine) as session:
            meta = session.get(Meta, "schema_version")
            if meta is None:
                session.add(Meta(key="schema_version", value=str(SCHEMA_VERSION)))
            elif int(meta.value) < SCHEMA_VERSION:
                meta.value = str(SCHEMA_VERSION)
    except DuplicateKeyError:
        pass  # another process, creating the same tables, recorded the version first


def finite_or_none(value: float) -> float | None:
    """NaN (a ratio with a motor that never moved) is stored as NULL."""
    return value if math.isfinite(value) else None


def episodes_of(
    session: Session, study_name: str, candidate: str | None = None, condition: str | None = CONDITION_NOMINAL
) -> list[Episode]:
    """The study's episodes (of one candidate; under one condition, None for all), oldest first."""
    query = sa.select(Episode).where(Episode.study_name == study_name)
    if candidate is not None:
        query = query.where(Episode.candidate == candidate)
    if condition is not None:
        query = query.where(Episode.condition == condition)
    return list(session.scalars(query.order_by(Episode.id)))


def next_episode_index(session: Session, study_name: str, candidate: str) -> int:
    """The index the candidate's next episode gets."""
    current = session.scalar(
        sa.select(sa.func.max(Episode.episode_index)).where(
            Episode.study_name == study_name, Episode.candidate == candidate
        )
    )
    return 0 if current is None else current + 1
