"""RL runs (rows of ``bertctl_rl_runs``, defined in ``bertctl.study.schema``): queries, writes, liveness.

One row per ``train-residual`` / ``train-scratch`` run: what it was asked (configuration, seed,
the CPG it sits on), where it stands (status, steps done, wall time, learning curve) and where
its artefacts are (a run folder beside the database). A row says ``running`` only while its
process lives: ``reap_dead_runs`` turns the rows of dead processes into ``interrupted``, and
every RL command calls it before it looks at the table.

The writes follow a run's life: ``create_run`` inserts it, ``claim_for_resume`` takes over an
interrupted one, ``add_segment`` records each start, ``record_progress`` its progress and
checkpoints (called by ``bertctl.rl.tracker``), ``finish_run`` how it ended.

The runs of one command with several seeds form a seed group (``bertctl.rl.seeds``): each run's
configuration holds the group's record under ``seed_group`` (its name, every seed it was asked
for, the request), stamped by ``create_run`` inside ``with seed_group(record)``.
"""

from __future__ import annotations

import contextlib
import contextvars
import datetime as dt
import json
import os
import socket
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import sqlalchemy as sa
from sqlalchemy.orm import Session

from bertctl import __version__
from bertctl.errors import ConfigError, StudyError
from bertctl.rl.run_folder import write_folder_config
from bertctl.rl.train_request import TrainRequest
from bertctl.study.optuna_study import pid_alive
from bertctl.study.schema import RUN_STATUSES, RlRun, create_tables, utc_now
from bertctl.study.storage import opened_storage, session_scope

__all__ = [
    "RUN_STATUSES",
    "SEED_GROUP_KEY",
    "STALE_HEARTBEAT_S",
    "RlRun",
    "add_segment",
    "claim_for_resume",
    "create_run",
    "fetch_run",
    "find_run",
    "finish_run",
    "get_run",
    "is_dead",
    "list_runs",
    "opened_run_storage",
    "reap_dead_runs",
    "record_progress",
    "run_dict",
    "run_folder",
    "run_group",
    "runs_of",
    "seed_group",
]

# A run's process refreshes its heartbeat at least every 30 s; a row silent for this long
# belongs to a dead process even where its pid cannot be checked (another machine).
STALE_HEARTBEAT_S = 300.0
# The key of a run's configuration that holds its seed group's record.
SEED_GROUP_KEY = "seed_group"
_SEED_GROUP: contextvars.ContextVar[dict[str, Any] | None] = contextvars.ContextVar("seed_group", default=None)


@contextlib.contextmanager
def seed_group(record: dict[str, Any]) -> Iterator[None]:
    """Runs created inside the block (``create_run``) belong to the seed group ``record``
    (``{"name": ..., "seeds": [...], "request": {...}}``, JSON-able), kept in their configuration."""
    token = _SEED_GROUP.set(record)
    try:
        yield
    finally:
        _SEED_GROUP.reset(token)


def run_group(run: RlRun) -> str | None:
    """The name of the seed group the run belongs to (None: a run of one seed, or an older run)."""
    record = run.config.get(SEED_GROUP_KEY)
    return record.get("name") if isinstance(record, dict) else None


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


@contextlib.contextmanager
def opened_run_storage(storage_url: str | None) -> Iterator[Any]:
    """The study storage an RL command works on: it must exist; bertctl's tables are created
    if missing. Closed on every path out of the block.

    Raises:
        StorageError: missing or broken storage.
        StorageFault: the storage failed while the block ran.
    """
    with opened_storage(storage_url, must_exist=True, heartbeat=False, create=False) as storage:
        create_tables(storage.engine)
        yield storage


# -- queries ------------------------------------------------------------------------------


def is_dead(run: RlRun, now: dt.datetime | None = None) -> bool:
    """Whether a ``running`` row's process is gone: on this machine, its pid; on another one,
    a heartbeat silent for ``STALE_HEARTBEAT_S``."""
    if run.host == socket.gethostname():
        return not pid_alive(run.pid) or _is_zombie(run.pid)
    now = now or utc_now()
    beat = run.heartbeat_at if run.heartbeat_at.tzinfo else run.heartbeat_at.replace(tzinfo=dt.UTC)
    return (now - beat).total_seconds() > STALE_HEARTBEAT_S


def _is_zombie(pid: int) -> bool:
    """Whether ``pid`` is a process that has exited but was never waited for: the seed worker of
    a command killed with kill -9 is an orphan, and where no init reaps orphans (a container's
    first process often does not) it stays a zombie that ``os.kill(pid, 0)`` still finds."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False  # gone, or no /proc (not Linux): pid_alive has said
    return stat.rsplit(")", 1)[-1].split()[:1] == ["Z"]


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
    # an id past SQL's 64-bit integers names no run (the database would refuse to look it up)
    run = session.get(RlRun, run_id) if -(2**63) <= run_id < 2**63 else None
    if run is None:
        raise StudyError(f"no RL run {run_id} in this storage (bertctl runs lists them)")
    return run


def fetch_run(engine: sa.Engine, run_id: int) -> RlRun:
    """The run's row as it stands now, detached from any session (its id must exist)."""
    with session_scope(engine) as session:
        run = session.get(RlRun, run_id)
        session.expunge(run)
        return run


def runs_of(session: Session, study_name: str | None = None) -> list[RlRun]:
    """The RL runs (of one study), oldest first."""
    query = sa.select(RlRun)
    if study_name is not None:
        query = query.where(RlRun.study_name == study_name)
    return list(session.scalars(query.order_by(RlRun.id)))


def list_runs(storage_url: str | None, study: str | None = None) -> list[dict[str, Any]]:
    """Every RL run (of one study) as plain data (``run_dict``), after marking dead runs interrupted.

    Raises:
        StorageError: missing or broken storage.
    """
    with opened_run_storage(storage_url) as storage:
        with session_scope(storage.engine) as session:
            reap_dead_runs(session)
        with session_scope(storage.engine) as session:
            return [run_dict(run) for run in runs_of(session, study)]


def find_run(request: TrainRequest) -> dict[str, Any] | None:
    """The newest run of the request's study that was started with the same kind, CPG choice,
    preset, steps and seed (and did not fail), or None."""
    for run in reversed(list_runs(request.storage, request.study)):
        if (
            run["kind"] == request.kind
            and run["preset"] == request.preset_name
            and run["steps_target"] == request.steps
            and run["seed"] == request.seed
            and run["config"].get("cpg_choice") == request.cpg
            and run["status"] != "failed"
        ):
            return run
    return None


def run_dict(run: RlRun) -> dict[str, Any]:
    """The run as plain JSON-able data (``bertctl runs --json``)."""
    curve = run.curve
    return {
        "run": run.name,
        "id": run.id,
        "study": run.study_name,
        "kind": run.kind,
        "gait": run.gait,
        "label": run.label,
        "cpg": run.cpg_candidate,
        "preset": run.preset,
        "seed": run.seed,
        "group": run_group(run),
        "status": run.status,
        "steps_done": run.steps_done,
        "steps_target": run.steps_target,
        "checkpoint_step": run.checkpoint_step,
        "wall_s": run.wall_s,
        "last_return": curve[-1][1] if curve else None,
        "curve": curve,
        "config": run.config,
        "segments": run.segments,
        "run_dir": run.run_dir,
        "model_path": run.model_path,
        "replay_buffer_path": run.replay_buffer_path,
        "tensorboard_dir": run.tensorboard_dir,
        "error": run.error,
        "bertctl_version": run.bertctl_version,
    }


# -- writes, in the order of a run's life -------------------------------------------------


def create_run(engine: sa.Engine, storage_url: str, run: RlRun, config: dict[str, Any]) -> int:
    """Insert a new run, ``running`` in this process, give it its run folder and write the
    folder's ``config.json`` (``bertctl.rl.run_folder.folder_config``); returns its id.

    Args:
        run: a new row with what the run was asked (study, kind, gait, label, CPG, preset,
            seed, steps_target); the rest is filled in here.
        config: the run's full configuration (``config_json`` and ``config.json``), with the
            seed group's record added inside ``with seed_group(...)``.

    Raises:
        ConfigError: the run folder cannot be created (the row is then ``failed``).
    """
    now = utc_now()
    group = _SEED_GROUP.get()
    run.config_json = json.dumps(config if group is None else {**config, SEED_GROUP_KEY: group})
    run.status, run.run_dir = "running", ""
    run.host, run.pid, run.heartbeat_at = socket.gethostname(), os.getpid(), now
    run.bertctl_version, run.created_at = __version__, now
    with session_scope(engine) as session:
        session.add(run)
        session.flush()
        folder = run_folder(storage_url, run.id)
        run.run_dir = str(folder)
        run.tensorboard_dir = str(folder / "tb")
        run_id = run.id
        session.flush()
        session.expunge(run)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        write_folder_config(run)
    except OSError as exc:
        with session_scope(engine) as session:
            row = session.get(RlRun, run_id)
            row.status, row.error = "failed", f"cannot create the run folder: {exc}"
        raise ConfigError(f"cannot create the run folder {folder}: {exc.strerror or exc}") from None
    return run_id


def claim_for_resume(engine: sa.Engine, run_id: int) -> RlRun:
    """Take over an interrupted run: it must exist and be interrupted; one stopped before its
    first checkpoint (step 0) starts again from step 0. The claim is one conditional UPDATE, so
    two resumes of one run cannot both win.

    Returns:
        The claimed row, detached, ``running`` in this process at its checkpoint's step.

    Raises:
        StudyError: no such run, one running or finished, one past step 0 without its
            checkpoint's files, or one that another process claimed meanwhile.
    """
    status, curve = _resumable(engine, run_id)
    with session_scope(engine) as session:
        claimed = session.execute(
            sa.update(RlRun)
            .where(RlRun.id == run_id, RlRun.status == status)
            .values(
                status="running",
                error=None,
                host=socket.gethostname(),
                pid=os.getpid(),
                heartbeat_at=dt.datetime.now(dt.UTC),
                steps_done=RlRun.checkpoint_step,
                curve_json=json.dumps(curve),
            )
        ).rowcount
    if claimed != 1:
        raise StudyError(f"run {run_id} was just taken over by another process")
    with session_scope(engine) as session:
        run = get_run(session, run_id)
        session.expunge(run)
        return run


def _resumable(engine: sa.Engine, run_id: int) -> tuple[str, list[list[float]]]:
    """The status and the learning curve up to its checkpoint of a run that can be resumed."""
    with session_scope(engine) as session:
        run = get_run(session, run_id)
        if run.status == "running":
            raise StudyError(f"run {run_id} is running (pid {run.pid} on {run.host}); it cannot be resumed twice")
        if run.status == "finished":
            raise StudyError(f"run {run_id} has finished; nothing to resume (bertctl evaluate --run {run_id})")
        if run.checkpoint_step == 0:  # stopped before its first checkpoint: it starts again
            return run.status, []
        if not run.model_path:
            raise StudyError(f"run {run_id} has no checkpoint to resume from; start a new run")
        if not run.replay_buffer_path:
            raise StudyError(f"run {run_id} has no replay buffer to resume with; start a new run")
        # what the dead process logged after its last checkpoint is replayed by the resume
        return run.status, [p for p in run.curve if p[0] <= run.checkpoint_step]


def add_segment(
    engine: sa.Engine, run_id: int, start_step: int, buffer_size: int, resume: bool, device: str | None = None
) -> None:
    """Record one start (or resume) of the run in ``segments_json``, with the device its gradient
    steps ran on (``bertctl.rl.learners.device_used``)."""
    with session_scope(engine) as session:
        run = session.get(RlRun, run_id)
        segments = json.loads(run.segments_json)
        segments.append(
            {
                "start_step": start_step,
                "buffer_size": buffer_size,
                "resumed": resume,
                "device": device,
                "pid": os.getpid(),
                "started_at": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
            }
        )
        run.segments_json = json.dumps(segments)


def record_progress(engine: sa.Engine, run_id: int, curve: list[list[float]], wall_s: float, **values: Any) -> None:
    """Append ``curve`` points to the run's learning curve, set its wall time and the columns
    in ``values`` (``steps`` sets ``steps_done``), and refresh its heartbeat."""
    with session_scope(engine) as session:
        run = session.get(RlRun, run_id)
        if "steps" in values:
            run.steps_done = values.pop("steps")
        for key, value in values.items():
            setattr(run, key, value)
        run.curve_json = json.dumps([*json.loads(run.curve_json), *curve])
        run.wall_s = wall_s
        run.heartbeat_at = dt.datetime.now(dt.UTC)


def finish_run(engine: sa.Engine, run_id: int, status: str, error: str | None) -> None:
    """Set how the run ended (``finished``, ``interrupted`` or ``failed``, with its error)."""
    with session_scope(engine) as session:
        run = session.get(RlRun, run_id)
        run.status, run.error = status, error
        run.heartbeat_at = dt.datetime.now(dt.UTC)
        if status == "finished":
            run.finished_at = dt.datetime.now(dt.UTC)
            run.evaluated = True
