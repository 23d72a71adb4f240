"""Evaluation episodes: what an episode evaluates (a ``Candidate``), its seed, and its row.

Every command that stores episodes (``evaluate``, the RL stage's final evaluation, ``evaluate
--run``) goes through ``store_episode``; the report and ``evaluate`` read them back with
``candidate_stats``. Seeds of evaluation episodes are ``EVAL_SEED_BASE + index``: far above
every trial seed, and the same for every candidate, so two candidates meet the same noise.

An episode's index, and so its seed, is claimed before the episode runs (``claim_episode``: a
row of ``bertctl_episode_claims``, taken in one statement), so that two processes evaluating
the same candidate at once run different seeds; storing the episode drops its claim in the
same transaction. A process that dies mid-episode leaves only its claim: the index is skipped,
and nothing half-written is ever counted.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING, Any, NamedTuple

import sqlalchemy as sa

from bertctl import __version__
from bertctl.core.cpg import CpgParams
from bertctl.core.stats import Estimate, bootstrap_mean
from bertctl.errors import DuplicateKeyError, StudyError
from bertctl.study.schema import (
    CONDITION_NOMINAL,
    CONDITION_PUSH,
    LABEL_HAND_TUNED,
    LABEL_OPTIMIZED_CANDIDATE,
    Episode,
    EpisodeClaim,
    episodes_of,
    finite_or_none,
)

if TYPE_CHECKING:
    from sqlalchemy.orm import Session

    from bertctl.robot.trial import TrialResult


__all__ = [
    "EVAL_SEED_BASE",
    "HAND_TUNED",
    "LABELS",
    "OPTIMIZED_ATTR",
    "PUSH_SUFFIX",
    "Candidate",
    "CandidateStats",
    "ClaimedEpisode",
    "candidate_stats",
    "claim_episode",
    "engine_suffix",
    "episode_row",
    "on_engine",
    "pushed",
    "release_claim",
    "steady_ratio",
    "store_episode",
    "stored_episodes",
]

EVAL_SEED_BASE = 10**12  # far above every trial seed (study_seed * 1_000_003 + trial number)
HAND_TUNED = "hand-tuned"
OPTIMIZED_ATTR = "bertctl_optimized_cpg"  # the study attribute of schema 2; now bertctl.study.metadata.optimized_cpg
LABELS = {HAND_TUNED: LABEL_HAND_TUNED}
PUSH_SUFFIX = "@push"


@dataclass(frozen=True)
class Candidate:
    """What an episode evaluates; ``label`` None means the label of ``name`` (``LABELS``, else
    an optimized-CPG candidate)."""

    name: str
    trial_number: int | None
    params: CpgParams | None
    trial_value: float | None
    label: str | None = None
    condition: str = CONDITION_NOMINAL
    run_id: int | None = None

    @property
    def resolved_label(self) -> str:
        """The label its episodes are stored under."""
        return self.label or LABELS.get(self.name, LABEL_OPTIMIZED_CANDIDATE)


def pushed(candidate: Candidate) -> Candidate:
    """The same candidate, evaluated with lateral pushes: its episodes are kept apart."""
    return replace(
        candidate, name=f"{candidate.name}{PUSH_SUFFIX}", label=candidate.resolved_label, condition=CONDITION_PUSH
    )


def engine_suffix(engine: str) -> str:
    """What a candidate's name gets for its episodes on another physics engine (``@mujoco``)."""
    return f"@{engine}"


def on_engine(candidate: Candidate, engine: str) -> Candidate:
    """The same candidate, evaluated on another physics engine than its study's (sim-to-sim):
    its episodes are kept apart, named ``<name>@<engine>``, with the engine as their condition.
    Its episode indices, and so its seeds, start at 0 as the nominal episodes' did: episode k
    on either engine meets the same noise."""
    return replace(
        candidate, name=f"{candidate.name}{engine_suffix(engine)}", label=candidate.resolved_label, condition=engine
    )


@dataclass
class CandidateStats:
    """A candidate's stored episodes, summarized. ``steady_mean_ratio`` is eq. ratio after the
    first gait cycle (``TrialResult.steady_mean_ratio``), over the episodes that measured it
    (none in a study stored before it existed: its estimate then has ``n`` 0)."""

    candidate: str
    trial_number: int | None
    params: dict[str, float]
    trial_value: float | None
    objective: Estimate
    speed_mps: Estimate
    mean_ratio: Estimate
    steady_mean_ratio: Estimate
    falls: int

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-able data."""
        data = asdict(self)
        for key in ("objective", "speed_mps", "mean_ratio", "steady_mean_ratio"):
            data[key] = getattr(self, key).as_dict()
        return data


class ClaimedEpisode(NamedTuple):
    """An episode index this process claimed, and the seed that goes with it."""

    index: int
    seed: int


def claim_episode(engine: sa.Engine, study_name: str, candidate: str) -> ClaimedEpisode:
    """Claim the candidate's next episode index (one past every stored or claimed one) before
    running the episode; its seed is ``EVAL_SEED_BASE + index``.

    Raises:
        StudyError: the index kept being taken (ten times).
        StorageError, StorageFault: the database refused the write.
    """
    from bertctl.study.optuna_study import worker_id
    from bertctl.study.sessions import session_scope

    taken = sa.union_all(
        sa.select(Episode.episode_index).where(Episode.study_name == study_name, Episode.candidate == candidate),
        sa.select(EpisodeClaim.episode_index).where(
            EpisodeClaim.study_name == study_name, EpisodeClaim.candidate == candidate
        ),
    ).subquery()
    following = sa.select(
        sa.literal(study_name),
        sa.literal(candidate),
        sa.func.coalesce(sa.func.max(taken.c.episode_index), -1) + 1,
        sa.literal(worker_id()),
        sa.literal(dt.datetime.now(dt.UTC), sa.DateTime(timezone=True)),
    )
    columns = ["study_name", "candidate", "episode_index", "worker", "claimed_at"]
    claim = sa.insert(EpisodeClaim).from_select(columns, following).returning(EpisodeClaim.episode_index)
    for _ in range(10):
        try:
            with session_scope(engine) as session:  # one statement: reads and writes under one lock
                index = int(session.execute(claim).scalar_one())
            return ClaimedEpisode(index, EVAL_SEED_BASE + index)
        except DuplicateKeyError:  # PostgreSQL: another process claimed the same index at once
            continue
    raise StudyError(f"could not claim an episode of {candidate}: its index kept being taken")


def release_claim(engine: sa.Engine, study_name: str, candidate: str, index: int) -> None:
    """Give back a claimed index whose episode did not run (interrupted, failed); best effort."""
    from bertctl.errors import BertctlError
    from bertctl.study.sessions import session_scope

    with contextlib.suppress(BertctlError), session_scope(engine) as session:
        session.execute(_unclaim(study_name, candidate, index))


def _unclaim(study_name: str, candidate: str, index: int) -> sa.Delete:
    return sa.delete(EpisodeClaim).where(
        EpisodeClaim.study_name == study_name,
        EpisodeClaim.candidate == candidate,
        EpisodeClaim.episode_index == index,
    )


def store_episode(
    engine: sa.Engine, study_name: str, candidate: Candidate, index: int, seed: int, result: TrialResult, config: str
) -> None:
    """Insert one episode's row, and drop the claim on its index, committed at once.

    ``index`` is the one claimed for the episode (``claim_episode``). A writer that did not
    claim it may find the index taken meanwhile: the next free index is then what this
    episode becomes known as (with the seed it ran with): an episode is never lost.

    Raises:
        StudyError: the index kept being taken (ten times).
        StorageError, StorageFault: the database refused the write.
    """
    from bertctl.study.schema import next_episode_index
    from bertctl.study.sessions import session_scope

    claimed = index
    for _ in range(10):
        try:
            with session_scope(engine) as session:
                session.add(episode_row(study_name, candidate, index, seed, result, config))
                session.execute(_unclaim(study_name, candidate.name, claimed))
            return
        except DuplicateKeyError:
            with session_scope(engine) as session:
                index = next_episode_index(session, study_name, candidate.name)
    raise StudyError(f"could not store an episode of {candidate.name}: its index kept being taken")


def stored_episodes(session: Session, study_name: str, candidate: str) -> int:
    """How many episodes of the candidate are stored (claims of running ones not counted)."""
    query = sa.select(sa.func.count()).where(Episode.study_name == study_name, Episode.candidate == candidate)
    return int(session.scalar(query))


def episode_row(
    study_name: str, candidate: Candidate, index: int, seed: int, result: TrialResult, config: str
) -> Episode:
    """The ``bertctl_episodes`` row of one measured episode (a ``TrialResult``)."""
    return Episode(
        study_name=study_name,
        candidate=candidate.name,
        label=candidate.resolved_label,
        condition=candidate.condition,
        run_id=candidate.run_id,
        trial_number=candidate.trial_number,
        episode_index=index,
        seed=seed,
        params_json=json.dumps(result.params),
        objective=result.objective,
        speed_mps=result.speed_mps,
        mean_ratio=finite_or_none(result.mean_ratio),
        reward=result.reward,
        max_height_gain_m=result.max_height_gain_m,
        termination=result.termination,
        fell=result.fell,
        duration_s=result.duration_s,
        metrics_json=json.dumps(result.as_dict(), allow_nan=True),
        config_json=config,
        backend=result.backend,
        bertctl_version=__version__,
        created_at=dt.datetime.now(dt.UTC),
    )


def candidate_stats(
    session: Session,
    study_name: str,
    candidate: str,
    trial_number: int | None,
    params: dict[str, float],
    trial_value: float | None,
    condition: str = CONDITION_NOMINAL,
) -> CandidateStats:
    """Statistics over every stored episode of one candidate (under one condition)."""
    rows = episodes_of(session, study_name, candidate, condition)
    return CandidateStats(
        candidate=candidate,
        trial_number=trial_number,
        params=params,
        trial_value=trial_value,
        objective=bootstrap_mean([r.objective for r in rows]),
        speed_mps=bootstrap_mean([r.speed_mps for r in rows]),
        mean_ratio=bootstrap_mean([r.mean_ratio for r in rows if r.mean_ratio is not None]),
        steady_mean_ratio=bootstrap_mean([steady_ratio(r) for r in rows]),
        falls=sum(r.fell for r in rows),
    )


def steady_ratio(episode: Episode) -> float:
    """An episode's steady-state R, from its stored metrics (its own column would need a schema
    version; the metrics' JSON holds every ``TrialResult`` field); NaN where it was not measured
    or the episode was stored before it existed."""
    value = episode.metrics.get("steady_mean_ratio")
    return float(value) if isinstance(value, int | float) else float("nan")
