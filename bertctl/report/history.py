"""A study's optimization history as the report reads it: its finished trials, the hand-tuned
level the history figure draws, and how many trials the optimizer needed to reach that level
(the paper: "parameters that match the hand-tuned performance [...] (30 trials)").
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from sqlalchemy.exc import SQLAlchemyError

from bertctl.study.episodes import HAND_TUNED
from bertctl.study.optuna_access import study_id_of

if TYPE_CHECKING:
    import optuna
    from optuna.storages import RDBStorage

__all__ = ["Finished", "Match", "finished_trials", "hand_tuned_level", "trials_to_match"]


@dataclass(frozen=True)
class Finished:
    """One finished trial: its number, value, and whether it is the hand-tuned baseline."""

    number: int
    value: float
    baseline: bool


@dataclass(frozen=True)
class Match:
    """When the optimization first reached the hand-tuned level.

    Attributes:
        level: the hand-tuned level (None: the study has neither hand-tuned episodes nor a
            baseline trial, so nothing can be matched).
        level_source: ``evaluated`` (the mean objective of its evaluation episodes) or
            ``baseline`` (its one baseline trial).
        trials: how many finished trials, the baseline left out, it took (1-based, counting the
            one that reached it); None if none did.
        trial_number: the Optuna number of the trial that reached it.
        finished: the finished trials, the baseline left out.
    """

    level: float | None
    level_source: str
    trials: int | None
    trial_number: int | None
    finished: int

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-able data."""
        return {
            "level": self.level,
            "level_source": self.level_source,
            "trials": self.trials,
            "trial_number": self.trial_number,
            "finished": self.finished,
        }


_FINISHED_SQL = """
SELECT t.number, v.value, a.value_json FROM trials t
JOIN trial_values v ON v.trial_id = t.trial_id AND v.objective = 0
LEFT JOIN trial_user_attributes a ON a.trial_id = t.trial_id AND a.key = 'baseline'
WHERE t.study_id = :study_id AND t.state = 'COMPLETE' AND v.value_type = 'FINITE'
ORDER BY t.number
"""


def finished_trials(storage: RDBStorage, study: optuna.Study) -> list[Finished]:
    """Number, value and baseline flag of every finished trial, in number order.

    Read straight from Optuna's tables (schema v12 and later): Optuna's API loads every
    attribute of every trial, 1 s for 1,000 trials here against 20 ms for this query. Any
    other schema falls back to the API.
    """
    import sqlalchemy as sa

    try:
        with storage.engine.connect() as connection:
            rows = connection.execute(sa.text(_FINISHED_SQL), {"study_id": study_id_of(study)}).all()
        return [Finished(int(n), float(v), baseline == "true") for n, v, baseline in rows]
    except SQLAlchemyError:
        from optuna.trial import TrialState

        trials = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
        return [Finished(t.number, t.value, bool(t.user_attrs.get("baseline"))) for t in trials]


def hand_tuned_level(episodes: Sequence[Any], trials: Sequence[Finished]) -> tuple[float | None, str]:
    """The hand-tuned gait's level: the mean objective of its evaluation episodes, else its
    baseline trial's value; and which of the two (``evaluated``, ``baseline``, ``none``)."""
    hand = [e.objective for e in episodes if e.candidate == HAND_TUNED]
    if hand:
        return float(np.mean(hand)), "evaluated"
    baseline = [t.value for t in trials if t.baseline]
    return (baseline[0], "baseline") if baseline else (None, "none")


def trials_to_match(trials: Sequence[Finished], level: float | None, level_source: str = "evaluated") -> Match:
    """How many finished trials (the baseline left out, in number order) it took until one
    reached ``level``. One trial is one noisy episode, so a lucky trial counts as a match: as
    in the paper's history figure, where a dot first crosses the hand-tuned line."""
    searched = sorted((t for t in trials if not t.baseline), key=lambda t: t.number)
    if level is None:
        return Match(None, "none", None, None, len(searched))
    for count, trial in enumerate(searched, start=1):
        if trial.value >= level:
            return Match(level, level_source, count, trial.number, len(searched))
    return Match(level, level_source, None, None, len(searched))
