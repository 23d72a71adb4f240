"""``bertctl studies`` and ``bertctl trials``: what a storage holds, as plain rows.

A row that cannot be read (``bertctl.study.optuna_study.readable_trials``) is listed as
``unreadable``, with why, never a traceback: a study's row says so in its gait, a trial's in
its state and note; a study's ``unreadable`` count says how many of its trials are.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from bertctl.errors import ConfigError, StorageError
from bertctl.study.metadata import optimized_cpg
from bertctl.study.storage import opened_storage, session_scope
from bertctl.study.trial_rows import UNREADABLE_ERRORS, readable_trials

if TYPE_CHECKING:
    import optuna
    from optuna.storages import RDBStorage

__all__ = ["BEST_VS_RELIABLE", "UNREADABLE", "list_studies", "list_trials"]

UNREADABLE = "unreadable"

# Why the trial Optuna ranks best is not the one bertctl builds on; ``list_trials`` marks both.
BEST_VS_RELIABLE = (
    "best trial: Optuna's best, ranked on its single episode, which is noisy; most reliable: the "
    "candidate bertctl evaluate re-ran over several episodes and found best on average (the optimized "
    "CPG the report and the RL stage use)"
)


def list_studies(storage_url: str | None) -> list[dict[str, Any]]:
    """One row per study: gait, trial counts by state, best value, episodes, optimized candidate.

    Raises:
        StorageError: missing or broken storage.
    """
    import sqlalchemy as sa

    from bertctl.study.schema import Episode

    with opened_storage(storage_url, must_exist=True, heartbeat=False, create=False, check_schema=False) as storage:
        counts: dict[str, int] = {}
        if sa.inspect(storage.engine).has_table(Episode.__tablename__):  # read-only: create nothing
            with session_scope(storage.engine) as session:
                query = sa.select(Episode.study_name, sa.func.count()).group_by(Episode.study_name)
                counts = dict(session.execute(query).all())
        return [_readable_study_row(storage, name, counts) for name in _names(storage)]


def _names(storage: RDBStorage) -> list[str]:
    from bertctl.study.optuna_access import study_names

    return sorted(study_names(storage))


def _minimizes(study: optuna.Study) -> bool:
    """Whether the study's best is its lowest value (a calibration's error), not its highest."""
    return study.direction.name == "MINIMIZE"


def _calibration_label(study: optuna.Study) -> str | None:
    name = study.user_attrs.get("bertctl_calibration")  # calibrate.summary.CALIBRATION_ATTR (a wing above)
    return f"calibration ({name})" if name else None


def _readable_study_row(storage: RDBStorage, name: str, episodes: dict[str, int]) -> dict[str, Any]:
    """The study's row, or one that says it cannot be read."""
    import optuna

    try:
        return _study_row(optuna.load_study(study_name=name, storage=storage), episodes)
    except (*UNREADABLE_ERRORS, StorageError) as exc:
        return {
            "study": name,
            "gait": UNREADABLE,
            "reason": str(exc) if isinstance(exc, StorageError) else f"{type(exc).__name__}: {exc}"[:200],
            **dict.fromkeys(("complete", "failed", "running", "best_value", "optimized")),
            "episodes": episodes.get(name, 0),
            "unreadable": None,
        }


def _study_row(study: optuna.Study, episodes: dict[str, int]) -> dict[str, Any]:
    trials, unreadable = readable_trials(study)
    states = [t.state.name for t in trials]
    values = [t.value for t in trials if t.state.name == "COMPLETE"]
    return {
        "study": study.study_name,
        # a calibration study has no gait: it names its target file (bertctl calibrate)
        "gait": study.user_attrs.get("bertctl_gait") or _calibration_label(study),
        "complete": states.count("COMPLETE"),
        "failed": states.count("FAIL"),
        "running": states.count("RUNNING"),
        "best_value": (min(values) if _minimizes(study) else max(values)) if values else None,
        "episodes": episodes.get(study.study_name, 0),
        "optimized": (optimized_cpg(study) or {}).get("candidate"),
        "unreadable": len(unreadable),
    }


def list_trials(storage_url: str | None, study_name: str | None, top: int | None) -> list[dict[str, Any]]:
    """The study's trials (all, by number; or the ``top`` best finished ones, best first).

    Each row's ``note`` marks Optuna's best trial and the most reliable one (what
    ``BEST_VS_RELIABLE`` explains), None on every other row.

    Raises:
        StorageError, StudyError: missing storage or study.
        ConfigError: ``top`` below 1, an empty study name.
    """
    from optuna.trial import TrialState

    from bertctl.study.optuna_study import check_study_name, load_existing_study, pick_study

    check_study_name(study_name)
    if top is not None and top < 1:
        raise ConfigError(f"--top must be at least 1, got {top}")
    with opened_storage(storage_url, must_exist=True, heartbeat=False, create=False) as storage:
        study = load_existing_study(storage, pick_study(storage, study_name), check_rows=False)
        trials, unreadable = readable_trials(study)
        notes = _notes(study, trials)
        if top is not None:
            finished = (t for t in trials if t.state == TrialState.COMPLETE)
            trials = sorted(finished, key=lambda t: t.value, reverse=not _minimizes(study))[:top]
        rows = [
            {
                "number": t.number,
                "state": t.state.name,
                "value": t.value,
                "params": dict(t.user_attrs.get("all_params", t.params)),
                **{k: v for k, v in t.user_attrs.items() if k != "all_params"},
                "note": notes.get(t.number),
            }
            for t in trials
        ]
        if top is None:  # where they are, by number
            rows += [_unreadable_trial_row(u.number, u.reason) for u in unreadable]
            rows.sort(key=lambda row: row["number"])
        return rows


def _unreadable_trial_row(number: int, reason: str) -> dict[str, Any]:
    return {"number": number, "state": UNREADABLE, "value": None, "params": {}, "note": reason}


def _notes(study: optuna.Study, trials: list[Any]) -> dict[int, str]:
    """``best trial`` on Optuna's best trial, ``most reliable (mean of N episodes)`` on the
    candidate ``evaluate`` chose; by trial number."""
    from optuna.trial import TrialState

    notes: dict[int, list[str]] = {}
    try:
        optimized = optimized_cpg(study) or {}
    except StorageError:  # its row cannot be read: no note rather than no listing
        optimized = {}
    finished = [t for t in trials if t.state == TrialState.COMPLETE]
    if finished:
        best = (min if _minimizes(study) else max)(finished, key=lambda t: t.value)
        notes[best.number] = ["best trial (one episode)" if not _minimizes(study) else "best trial"]
    if optimized.get("trial_number") is not None:
        text = f"most reliable (mean of {optimized.get('episodes', '?')} episodes)"
        notes.setdefault(int(optimized["trial_number"]), []).append(text)
    return {number: ", ".join(texts) for number, texts in notes.items()}
