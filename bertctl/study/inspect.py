"""``bertctl studies`` and ``bertctl trials``: what a storage holds, as plain rows."""

from __future__ import annotations

from typing import Any

from bertctl.errors import ConfigError
from bertctl.study.storage import opened_storage, session_scope

__all__ = ["list_studies", "list_trials"]


def list_studies(storage_url: str | None) -> list[dict[str, Any]]:
    """One row per study: gait, trial counts by state, best value, episodes, optimized candidate.

    Raises:
        StorageError: missing or broken storage.
    """
    import optuna
    import sqlalchemy as sa

    from bertctl.study.tables import Episode

    with opened_storage(storage_url, must_exist=True, heartbeat=False, create=False, check_schema=False) as storage:
        counts: dict[str, int] = {}
        if sa.inspect(storage.engine).has_table(Episode.__tablename__):  # read-only: create nothing
            with session_scope(storage.engine) as session:
                query = sa.select(Episode.study_name, sa.func.count()).group_by(Episode.study_name)
                counts = dict(session.execute(query).all())
        return [_study_row(optuna.load_study(study_name=name, storage=storage), counts) for name in _names(storage)]


def _names(storage: Any) -> list[str]:
    import optuna

    return sorted(optuna.get_all_study_names(storage))


def _study_row(study: Any, episodes: dict[str, int]) -> dict[str, Any]:
    trials = study.get_trials(deepcopy=False)
    states = [t.state.name for t in trials]
    values = [t.value for t in trials if t.state.name == "COMPLETE"]
    return {
        "study": study.study_name,
        "gait": study.user_attrs.get("bertctl_gait"),
        "complete": states.count("COMPLETE"),
        "failed": states.count("FAIL"),
        "running": states.count("RUNNING"),
        "best_value": max(values) if values else None,
        "episodes": episodes.get(study.study_name, 0),
        "optimized": study.user_attrs.get("bertctl_optimized_cpg", {}).get("candidate"),
    }


def list_trials(storage_url: str | None, study_name: str | None, top: int | None) -> list[dict[str, Any]]:
    """The study's trials (all, by number; or the ``top`` best finished ones, best first).

    Raises:
        StorageError, StudyError: missing storage or study.
        ConfigError: ``top`` below 1.
    """
    from optuna.trial import TrialState

    from bertctl.study.optuna_study import load_existing_study, pick_study

    if top is not None and top < 1:
        raise ConfigError(f"--top must be at least 1, got {top}")
    with opened_storage(storage_url, must_exist=True, heartbeat=False, create=False) as storage:
        study = load_existing_study(storage, pick_study(storage, study_name))
        trials = study.get_trials(deepcopy=False)
        if top is not None:
            finished = (t for t in trials if t.state == TrialState.COMPLETE)
            trials = sorted(finished, key=lambda t: t.value, reverse=True)[:top]
        return [
            {
                "number": t.number,
                "state": t.state.name,
                "value": t.value,
                "params": dict(t.user_attrs.get("all_params", t.params)),
                **{k: v for k, v in t.user_attrs.items() if k != "all_params"},
            }
            for t in trials
        ]
