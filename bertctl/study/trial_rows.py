"""A study's rows as bertctl reads them: those Optuna can decode, and those it cannot.

A study file may hold rows Optuna cannot decode: bad JSON in an attribute, an unknown state, a
date that is none, an unknown distribution, a value or a parameter that is no number, JSON
nested past Python's recursion limit. Each made every command that read the study fail with a
traceback. ``readable_trials`` sorts them out for the listings, which show such a trial as
``unreadable``; ``check_readable`` refuses a study holding one (``StorageError``, exit 2), which
``load_existing_study`` and ``create_or_load_study`` call before anything is written.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from bertctl.errors import StorageError
from bertctl.study.optuna_access import trials_one_by_one

if TYPE_CHECKING:
    import optuna
    from optuna.trial import FrozenTrial

__all__ = ["UNREADABLE_ERRORS", "UnreadableTrial", "check_readable", "readable_trials", "unreadable_row"]

# What decoding a hostile row raises in Optuna (json: ValueError, RecursionError; SQLAlchemy's
# enum: LookupError; datetime: ValueError; a NULL value of a finished trial: AssertionError).
UNREADABLE_ERRORS: tuple[type[BaseException], ...] = (
    ValueError,
    TypeError,
    LookupError,
    AssertionError,
    RecursionError,
)


@dataclass(frozen=True)
class UnreadableTrial:
    """A trial whose row cannot be decoded, and why."""

    number: int
    reason: str


def _reason(exc: BaseException) -> str:
    """One short line: the error's kind and the first 120 characters of its message."""
    text = " ".join(str(exc).split()) or "Optuna's check of the row failed"
    return f"{type(exc).__name__}: {text[:120]}{'...' if len(text) > 120 else ''}"


def unreadable_row(study_name: str, where: str, exc: BaseException | str) -> StorageError:
    """The error of a study holding a row bertctl cannot read: nothing was written."""
    reason = exc if isinstance(exc, str) else _reason(exc)
    return StorageError(f"the study {study_name!r} holds an unreadable row: {where}: {reason}; nothing was written")


def _not_a_number(value: object) -> bool:
    return isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value)


def _value_problem(trial: FrozenTrial) -> str | None:
    """Why a decoded trial cannot be used: a value or a numeric parameter that is no number."""
    from optuna.distributions import CategoricalDistribution

    for value in trial.values or ():
        if _not_a_number(value):
            return f"its value {str(value)[:40]!r} is not a number"
    for name, distribution in trial.distributions.items():
        if not isinstance(distribution, CategoricalDistribution) and _not_a_number(trial.params.get(name)):
            return f"its parameter {name[:40]!r} is {str(trial.params.get(name))[:40]!r}, not a number"
    return None


def readable_trials(study: optuna.Study) -> tuple[list[FrozenTrial], list[UnreadableTrial]]:
    """The study's trials that can be read, by number, and those that cannot (with why)."""
    try:
        read = [(t.number, t) for t in study.get_trials(deepcopy=False)]
    except UNREADABLE_ERRORS:
        read = trials_one_by_one(study, UNREADABLE_ERRORS)
    trials, unreadable = [], []
    for number, trial in read:
        problem = _reason(trial) if isinstance(trial, BaseException) else _value_problem(trial)
        if problem is None:
            trials.append(trial)
        else:
            unreadable.append(UnreadableTrial(number, problem))
    return trials, unreadable  # type: ignore[return-value]


def check_readable(study: optuna.Study) -> None:
    """Refuse a study with a row that cannot be read, before anything is written to it.

    Raises:
        StorageError: a study attribute or a trial that cannot be decoded.
    """
    try:
        study.user_attrs, study.direction  # noqa: B018 - decoded on access
    except UNREADABLE_ERRORS as exc:
        raise unreadable_row(study.study_name, "a study attribute", exc) from None
    _, unreadable = readable_trials(study)
    if unreadable:
        first = unreadable[0]
        raise unreadable_row(study.study_name, f"trial {first.number}", first.reason)
