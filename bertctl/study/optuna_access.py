"""The few Optuna internals bertctl relies on, in one place.

Optuna's public API has no way to fail a RUNNING trial from outside the process that runs it,
to name a study or trial by its database id, to tell whether a trial ever sent a heartbeat, to
delete a study attribute, nor to read a study's trials one by one when one of them cannot be
decoded; bertctl needs all five (to reap the trials of dead workers, to read
finished trials with one SQL query, and to move its old study attributes into its own tables).
Each function below says why it is needed. What they touch: ``Study._storage``,
``Study._study_id``, ``FrozenTrial._trial_id``, the storage's ``set_trial_state_values``,
``get_trial`` and ``engine``, and the tables ``trial_heartbeats``, ``study_user_attributes``
and ``studies`` (Optuna's RDB schema v12 and later).

Checked against Optuna 5.1.0 (the version installed; ``pyproject.toml`` asks for
``optuna>=4.0``). Optuna's own ``optuna.storages.fail_stale_trials`` reaches for the same
attributes in 4.x and 5.x, and ``tests/test_optimize.py`` (the kill -9 test) breaks if one goes.
If an Optuna upgrade changes them, only this module changes.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

import sqlalchemy as sa

if TYPE_CHECKING:
    import optuna
    from optuna.storages import BaseStorage
    from optuna.trial import FrozenTrial

__all__ = [
    "engine_of",
    "fail_trial",
    "heartbeat_trial_ids",
    "lost_queued_trial_race",
    "storage_of",
    "study_id_of",
    "study_names",
    "take_study_user_attrs",
    "trial_id_of",
    "trials_one_by_one",
]

_HEARTBEATS = sa.table("trial_heartbeats", sa.column("trial_id"))
_STUDY_USER_ATTRS = sa.table("study_user_attributes", sa.column("study_id"), sa.column("key"), sa.column("value_json"))
_STUDIES = sa.table("studies", sa.column("study_id"), sa.column("study_name"))
_TRIALS = sa.table("trials", sa.column("trial_id"), sa.column("number"), sa.column("study_id"))


def storage_of(study: optuna.Study) -> BaseStorage:
    """The storage a study was loaded from (``Study._storage``).

    Needed to change a trial's state from outside its own process: ``Study`` only tells trials
    of its own process (``tell``), and refuses to tell a trial another process created.
    """
    return study._storage


def study_id_of(study: optuna.Study) -> int:
    """The study's row id in Optuna's tables (``Study._study_id``).

    Needed by the report's direct SQL query of finished trials (``bertctl.report.build``),
    50 times faster than loading every attribute of every trial through the API.
    """
    return int(study._study_id)


def trial_id_of(trial: FrozenTrial) -> int:
    """The trial's row id in the storage (``FrozenTrial._trial_id``); its ``number`` counts
    within the study only, and the storage's methods take the id."""
    return int(trial._trial_id)


def fail_trial(study: optuna.Study, trial: FrozenTrial) -> FrozenTrial | None:
    """Mark a RUNNING trial of another process FAIL, as Optuna's heartbeat does for stale trials.

    Returns:
        The failed trial as now stored, or None if it had finished meanwhile (another process,
        or its own worker, got there first).
    """
    import optuna
    from optuna.trial import TrialState

    storage = storage_of(study)
    trial_id = trial_id_of(trial)
    try:
        failed = storage.set_trial_state_values(trial_id, state=TrialState.FAIL)
    except optuna.exceptions.UpdateFinishedTrialError:
        return None
    return storage.get_trial(trial_id) if failed else None


def engine_of(study: optuna.Study) -> sa.Engine:
    """The SQLAlchemy engine of the RDB storage a study was loaded from (``_CachedStorage``
    wraps the ``RDBStorage``, whose ``engine`` is public).

    Needed to write bertctl's own tables through the study a function was handed.
    """
    storage = storage_of(study)
    return getattr(storage, "_backend", storage).engine


def heartbeat_trial_ids(study: optuna.Study, trial_ids: Iterable[int]) -> set[int]:
    """Which of these trials have a heartbeat row (``trial_heartbeats``).

    Needed to tell a trial whose process died between Optuna creating it and its first
    heartbeat (no row, ever) from one that is running: Optuna's stale-trial check skips
    trials without a row.
    """
    ids = list(trial_ids)
    if not ids:
        return set()
    with engine_of(study).connect() as connection:
        rows = connection.execute(sa.select(_HEARTBEATS.c.trial_id).where(_HEARTBEATS.c.trial_id.in_(ids)))
        return {int(r[0]) for r in rows}


def take_study_user_attrs(connection: sa.Connection, keys: Iterable[str]) -> list[tuple[str, str, Any]]:
    """Delete the study attributes called ``keys`` from every study and return them as
    ``(study name, key, value)``; inside the caller's transaction, so that of two processes
    doing this at once, one gets each attribute.

    Needed to move the attributes older bertctl versions kept on studies into bertctl's own
    tables: Optuna can set a study attribute but never delete one.
    """
    keys = list(keys)
    if not sa.inspect(connection).has_table("study_user_attributes"):
        return []
    present = connection.execute(
        sa.select(sa.func.count()).select_from(_STUDY_USER_ATTRS).where(_STUDY_USER_ATTRS.c.key.in_(keys))
    ).scalar_one()
    if not present:  # a read: no write lock taken when there is nothing to move
        return []
    taken = connection.execute(
        sa.delete(_STUDY_USER_ATTRS)
        .where(_STUDY_USER_ATTRS.c.key.in_(keys))
        .returning(_STUDY_USER_ATTRS.c.study_id, _STUDY_USER_ATTRS.c.key, _STUDY_USER_ATTRS.c.value_json)
    ).all()
    names = dict(connection.execute(sa.select(_STUDIES.c.study_id, _STUDIES.c.study_name)).all())
    return [(names[study_id], key, json.loads(value)) for study_id, key, value in taken]


def lost_queued_trial_race(exc: BaseException) -> bool:
    """Whether ``study.optimize`` failed because another process ran the same queued (WAITING)
    trial and told its result first: Optuna pops queued trials without a lock on SQLite, so two
    workers can take one (its FAQ's known issue), and the second ``tell`` raises
    ``ValueError("Cannot tell a COMPLETE trial.")``. Checked against Optuna 5.1.0's message."""
    return isinstance(exc, ValueError) and str(exc).startswith("Cannot tell a ") and str(exc).endswith(" trial.")


def study_names(storage: BaseStorage) -> list[str]:
    """The names of the storage's studies, read from the ``studies`` table alone.

    Needed because ``optuna.get_all_study_names`` decodes every study's attributes too, so one
    attribute that is not JSON made every study of the file unreachable.
    """
    backend = getattr(storage, "_backend", storage)
    with backend.engine.connect() as connection:
        return [str(name) for (name,) in connection.execute(sa.select(_STUDIES.c.study_name))]


def trials_one_by_one(
    study: optuna.Study, unreadable: tuple[type[BaseException], ...]
) -> list[tuple[int, FrozenTrial | BaseException]]:
    """Each of the study's trials by number, read alone from the RDB storage (not Optuna's cache):
    the trial, or the error (one of ``unreadable``) that reading it raised.

    Needed to list a study one of whose rows Optuna cannot decode (bad JSON, an unknown state,
    a date that is none): ``get_trials`` raises for the whole study.
    """
    storage = storage_of(study)
    backend = getattr(storage, "_backend", storage)
    with engine_of(study).connect() as connection:
        query = sa.select(_TRIALS.c.trial_id, _TRIALS.c.number).where(_TRIALS.c.study_id == study_id_of(study))
        rows = connection.execute(query.order_by(_TRIALS.c.number)).all()
    read: list[tuple[int, FrozenTrial | BaseException]] = []
    for trial_id, number in rows:
        try:
            read.append((int(number), backend.get_trial(int(trial_id))))
        except unreadable as exc:
            read.append((int(number), exc))
    return read
