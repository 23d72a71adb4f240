"""The few Optuna internals bertctl relies on, in one place.

Optuna's public API has no way to fail a RUNNING trial from outside the process that runs it,
nor to name a study or trial by its database id; bertctl needs both (to reap the trials of dead
workers, and to read finished trials with one SQL query). Each function below says why it is
needed. What they touch: ``Study._storage``, ``Study._study_id``, ``FrozenTrial._trial_id``,
and the storage's ``set_trial_state_values`` and ``get_trial``.

Checked against Optuna 5.1.0 (the version installed; ``pyproject.toml`` asks for
``optuna>=4.0``). Optuna's own ``optuna.storages.fail_stale_trials`` reaches for the same
attributes in 4.x and 5.x, and ``tests/test_optimize.py`` (the kill -9 test) breaks if one goes.
If an Optuna upgrade changes them, only this module changes.
"""

from __future__ import annotations

from typing import Any

__all__ = ["fail_trial", "storage_of", "study_id_of", "trial_id_of"]


def storage_of(study: Any) -> Any:
    """The storage a study was loaded from (``Study._storage``).

    Needed to change a trial's state from outside its own process: ``Study`` only tells trials
    of its own process (``tell``), and refuses to tell a trial another process created.
    """
    return study._storage


def study_id_of(study: Any) -> int:
    """The study's row id in Optuna's tables (``Study._study_id``).

    Needed by the report's direct SQL query of finished trials (``bertctl.report.build``),
    50 times faster than loading every attribute of every trial through the API.
    """
    return int(study._study_id)


def trial_id_of(trial: Any) -> int:
    """The trial's row id in the storage (``FrozenTrial._trial_id``); its ``number`` counts
    within the study only, and the storage's methods take the id."""
    return int(trial._trial_id)


def fail_trial(study: Any, trial: Any) -> Any | None:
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
