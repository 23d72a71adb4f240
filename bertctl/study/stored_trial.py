"""A trial bertctl optimize stored, read back: its study and gait, the trial if it finished, all
five of its parameters, and evaluate's most reliable trial. What ``replay`` and ``export`` read."""

from __future__ import annotations

from typing import TYPE_CHECKING

from bertctl.core.config import GaitConfig, load_gait
from bertctl.errors import StudyError

if TYPE_CHECKING:
    import optuna
    from optuna.storages import RDBStorage
    from optuna.trial import FrozenTrial

__all__ = ["BEST", "all_params", "bertctl_study", "finished_trial", "most_reliable_trial"]

BEST = "best"  # evaluate's most reliable candidate (export: else Optuna's best trial)


def bertctl_study(storage: RDBStorage, study_name: str | None) -> tuple[optuna.Study, GaitConfig]:
    """The study ``study_name`` names (None: the storage's only one) and its gait.

    Raises:
        StudyError: no such study (or several and none named), or one not made by bertctl optimize.
    """
    from bertctl.study.optuna_study import GAIT_ATTR, load_existing_study, pick_study

    study = load_existing_study(storage, pick_study(storage, study_name))
    gait = study.user_attrs.get(GAIT_ATTR)
    if gait is None:
        raise StudyError(f"study {study.study_name!r} was not made by bertctl optimize")
    return study, load_gait(gait)


def finished_trial(study: optuna.Study, number: int) -> FrozenTrial:
    """Trial ``number`` of ``study``.

    Raises:
        StudyError: no such trial, or one that did not finish.
    """
    from optuna.trial import TrialState

    trials = study.get_trials(deepcopy=False)
    trial = next((t for t in trials if t.number == number), None)
    if trial is None:
        span = f"its trials are 0-{len(trials) - 1}" if trials else "it has no trials"
        raise StudyError(f"study {study.study_name!r} has no trial {number}; {span}")
    if trial.state != TrialState.COMPLETE:
        raise StudyError(
            f"trial {number} of study {study.study_name!r} did not finish ({trial.state.name.lower()}): "
            "it has no value to replay"
        )
    return trial


def all_params(gait: GaitConfig, trial: FrozenTrial) -> dict[str, float]:
    """All five parameters: ``all_params`` (older trials: the searched ones over the hand-tuned)."""
    return {**gait.hand_tuned.as_dict(), **trial.user_attrs.get("all_params", trial.params)}


def most_reliable_trial(study: optuna.Study) -> int | None:
    """Evaluate's most reliable trial's number; None before any evaluation."""
    from bertctl.study.metadata import optimized_cpg

    number = (optimized_cpg(study) or {}).get("trial_number")
    return int(number) if number is not None else None
