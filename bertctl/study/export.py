"""``bertctl export``: a stored trial's five parameters as a parameter set, with where they came from."""

from __future__ import annotations

import datetime as dt
from typing import TYPE_CHECKING, Any

from bertctl import __version__
from bertctl.core.cpg import CpgParams
from bertctl.core.param_set import ParamSet
from bertctl.errors import ConfigError, StudyError
from bertctl.study.sessions import session_scope
from bertctl.study.storage import display_url, opened_storage, resolve_storage_url
from bertctl.study.stored_trial import BEST, all_params, bertctl_study, finished_trial, most_reliable_trial

if TYPE_CHECKING:
    import optuna
    from optuna.storages import RDBStorage
    from optuna.trial import FrozenTrial

__all__ = ["BEST", "export_param_set"]


def export_param_set(
    storage_url: str | None, study_name: str | None, trial: int | str, name: str | None = None
) -> ParamSet:
    """The parameter set of trial ``trial`` (or ``best``: evaluate's most reliable candidate, else
    Optuna's best trial), with its provenance: study, storage (no password), trial, value,
    evaluation statistics if evaluated, bertctl version and date. Default name:
    ``<gait>-<study>-trial<N>``.

    Raises:
        ConfigError: a bad name, or ``trial`` neither a number nor ``best``.
        StorageError: missing or broken storage.
        StudyError: no such study, no such trial, a trial that did not finish, no finished trial.
    """
    url = resolve_storage_url(storage_url, must_exist=True)
    with opened_storage(url, must_exist=True, heartbeat=False, create=False) as storage:
        study, gait = bertctl_study(storage, study_name)
        number, chosen_by = _chosen_trial(study, trial)
        finished = finished_trial(study, number)
        provenance = {
            "study": study.study_name,
            "storage": display_url(url),
            "trial": number,
            "value": finished.value,
            "metric": gait.metric_name,
            "sim_seed": finished.user_attrs.get("sim_seed"),
            "chosen_by": chosen_by,
            "evaluation": _evaluation(storage, study, finished),
            "bertctl_version": __version__,
            "created_at": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        }
        params = CpgParams.from_mapping(all_params(gait, finished))
        default = f"{gait.name}-{study.study_name}-trial{number}"
        return ParamSet(gait.name, name or default, params, provenance)


def _chosen_trial(study: optuna.Study, trial: int | str) -> tuple[int, str]:
    """The trial number ``--trial`` names, and how it was chosen."""
    from bertctl.study.metadata import optimized_cpg

    if isinstance(trial, int):
        return trial, "trial number"
    if trial != BEST:
        raise ConfigError(f"--trial takes a trial number or {BEST}, got {trial!r}")
    optimized = optimized_cpg(study) or {}
    if optimized.get("trial_number") is not None:
        episodes = optimized.get("episodes", "?")
        return int(optimized["trial_number"]), f"most reliable (bertctl evaluate, mean of {episodes} episodes)"
    from optuna.trial import TrialState

    finished = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if not finished:
        raise StudyError(f"study {study.study_name!r} has no finished trial")
    best = max(finished, key=lambda t: t.value)
    return best.number, "best trial (one episode; bertctl evaluate finds a more reliable one)"


def _evaluation(storage: RDBStorage, study: optuna.Study, trial: FrozenTrial) -> dict[str, Any] | None:
    """The trial's nominal evaluate episodes, summarized (None if it has none)."""
    import sqlalchemy as sa

    from bertctl.study.episodes import candidate_stats
    from bertctl.study.schema import Episode

    if not sa.inspect(storage.engine).has_table(Episode.__tablename__):
        return None
    name = f"trial-{trial.number}"
    with session_scope(storage.engine) as session:
        stats = candidate_stats(session, study.study_name, name, trial.number, {}, trial.value)
    if stats.objective.n == 0:
        return None
    return {
        "candidate": name,
        "episodes": stats.objective.n,
        "objective_mean": stats.objective.mean,
        "objective_low": stats.objective.low,
        "objective_high": stats.objective.high,
        "speed_mps_mean": stats.speed_mps.mean,
        "falls": stats.falls,
        "most_reliable": most_reliable_trial(study) == trial.number,
    }
