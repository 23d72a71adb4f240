"""``bertctl evaluate``: re-run the best candidates of a study, because one trial is noisy.

The K best finished trials and the hand-tuned baseline run E more episodes each, with seeds no
trial used. Every episode becomes a row of ``bertctl_episodes`` as soon as it ends; statistics
use all of a candidate's stored episodes, so running evaluate again adds episodes and never
duplicates or drops one. The candidate with the best mean objective is recorded on the study
as "the optimized CPG" (``bertctl.study.metadata.optimized_cpg``), which later commands build on.

With ``engine`` another physics engine than the study's (``evaluate --engine mujoco`` on a
PyBullet study: sim-to-sim), the same candidates run on the study's robot model with only the
engine changed, stored apart as ``<candidate>@<engine>`` (condition: the engine's name), on the
seeds of the nominal episodes; the optimized CPG is not chosen from them.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from bertctl import defaults
from bertctl.core.config import GaitConfig, load_gait
from bertctl.core.cpg import CpgParams
from bertctl.core.interrupt import deferred_interrupts
from bertctl.core.model import RobotModel, load_model
from bertctl.core.push import PushSettings
from bertctl.errors import ConfigError, StudyError
from bertctl.hardware.protocol import parse_address
from bertctl.robot.factory import check_backend, make_backend, robot_description
from bertctl.study.episodes import (
    HAND_TUNED,
    Candidate,
    CandidateStats,
    candidate_stats,
    claim_episode,
    on_engine,
    pushed,
    release_claim,
    store_episode,
    stored_episodes,
)
from bertctl.study.metadata import model_for_study, record_invocation, set_optimized_cpg
from bertctl.study.optuna_study import (
    BASELINE_ATTR,
    GAIT_ATTR,
    check_study_name,
    load_existing_study,
    pick_study,
    reap_dead_trials,
)
from bertctl.study.schema import CONDITION_NOMINAL, create_tables
from bertctl.study.storage import display_url, opened_storage, resolve_storage_url, session_scope

if TYPE_CHECKING:
    import optuna
    import sqlalchemy as sa
    from optuna.storages import RDBStorage

    from bertctl.robot.backend import Backend
    from bertctl.robot.trial import TrialResult


__all__ = [
    "EvaluateRequest",
    "EvaluationSummary",
    "evaluate",
]

MAX_FAULT_RETRIES = 3
log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EvaluateRequest:
    """What ``bertctl evaluate`` was asked to do."""

    study: str | None = None
    storage: str | None = None
    top: int = defaults.EVALUATE_TOP
    episodes: int = defaults.EVALUATE_EPISODES
    top_up: bool = False  # run only what each candidate lacks to reach ``episodes`` stored episodes
    backend: str = defaults.EVALUATE_BACKEND
    robot: str | None = None
    token: str | None = None
    command_line: str = ""
    pushes: bool = False  # one lateral push per episode (bertctl.core.push); stored apart, as "<candidate>@push"
    model: RobotModel | None = None  # --model, resolved by the caller: must be the study's (None: the study's)
    engine: str | None = None  # --engine: None or the study's as today; another one: sim-to-sim episodes

    def __post_init__(self) -> None:
        if self.top < 1:
            raise ConfigError(f"--top must be at least 1, got {self.top}")
        if self.episodes < 1:
            raise ConfigError(f"--episodes must be at least 1, got {self.episodes}")
        check_backend(self.backend, self.robot)
        if self.robot is not None:
            parse_address(self.robot)  # before anything is written
        check_study_name(self.study)
        if self.pushes and self.backend != "sim":
            raise ConfigError("--pushes needs the sim backend (nobody pushes the real robot from here)")


@dataclass
class EvaluationSummary:
    """The result of ``evaluate``: every candidate's statistics and the most reliable one."""

    study: str
    storage: str
    gait: str
    objective: str
    episodes_added: int
    candidates: list[CandidateStats]
    most_reliable: str
    hand_tuned: CandidateStats
    wall_s: float = 0.0
    reaped_trials: list[int] = field(default_factory=list)
    condition: str = CONDITION_NOMINAL  # "push" with pushes, the engine's name on another engine

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-able data."""
        return {
            "study": self.study,
            "storage": self.storage,
            "gait": self.gait,
            "objective": self.objective,
            "episodes_added": self.episodes_added,
            "most_reliable": self.most_reliable,
            "candidates": [c.as_dict() for c in self.candidates],
            "hand_tuned": self.hand_tuned.as_dict(),
            "wall_s": self.wall_s,
            "reaped_trials": self.reaped_trials,
            "condition": self.condition,
        }


def _candidates(study: optuna.Study, gait: GaitConfig, top: int) -> list[Candidate]:
    from optuna.trial import TrialState

    finished = [
        t
        for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
        if not t.user_attrs.get(BASELINE_ATTR)
    ]
    finished.sort(key=lambda t: t.value, reverse=True)
    chosen: list[Candidate] = []
    seen: set[tuple[float, ...]] = set()
    for trial in finished:
        params = CpgParams.from_mapping(
            {**gait.hand_tuned.as_dict(), **trial.user_attrs.get("all_params", trial.params)}
        )
        key = tuple(params.as_dict().values())
        if key in seen:  # a retried trial runs the same parameters again
            continue
        seen.add(key)
        chosen.append(Candidate(f"trial-{trial.number}", trial.number, params, trial.value))
        if len(chosen) == top:
            return chosen
    raise StudyError(
        f"--top {top} asks for more candidates than the study's {len(chosen)} finished trials "
        "(besides the hand-tuned baseline)"
    )


def evaluate(request: EvaluateRequest, on_episode: Callable[[int, int], None] | None = None) -> EvaluationSummary:
    """Re-evaluate the study's top candidates and its hand-tuned baseline.

    Args:
        request: the validated request.
        on_episode: called as ``on_episode(done, total)`` after each stored episode.

    Raises:
        StorageError, StudyError, ConfigError: bad input (a ``model`` other than the study's
            included, another ``engine`` with pushes or on the real robot); nothing is written.
    """
    start = time.perf_counter()
    url = resolve_storage_url(request.storage, must_exist=True)
    with opened_storage(url, heartbeat=True, create=False) as storage:
        return _evaluate(request, storage, url, on_episode, start)


def _evaluate(
    request: EvaluateRequest,
    storage: RDBStorage,
    url: str,
    on_episode: Callable[[int, int], None] | None,
    start: float,
) -> EvaluationSummary:
    study = load_existing_study(storage, pick_study(storage, request.study))
    gait_name = study.user_attrs.get(GAIT_ATTR)
    if gait_name is None:
        raise StudyError(f"study {study.study_name!r} was not made by bertctl optimize")
    gait = load_gait(gait_name)
    candidates = _candidates(study, gait, request.top)
    # the study's model: the episodes must measure what its trials measured (on another engine
    # only where asked: sim-to-sim, everything else of the model kept)
    own, rigid = model_for_study(study, request.model)
    other = _other_engine(request, own)
    model = own.with_engine(other)
    create_tables(storage.engine)
    reaped = reap_dead_trials(study)
    options = {"command": "evaluate", "top": request.top, "episodes": request.episodes, "model": model.name}
    record_invocation(study, request.command_line, None, {**options, **({"engine": other} if other else {})})
    everyone = [Candidate(HAND_TUNED, None, gait.hand_tuned, None), *candidates]
    if request.pushes:
        everyone = [pushed(c) for c in everyone]
    if other is not None:
        everyone = [on_engine(c, other) for c in everyone]
    push = PushSettings() if request.pushes else None
    # an episode on another engine says so in its config: where it ran, and where its study ran
    config = {"engine": other, "own_engine": own.engine} if other else {}
    backend = make_backend(request.backend, request.robot, request.token, model, rigid=rigid)
    try:
        added = _run_episodes(
            storage.engine,
            study.study_name,
            gait,
            everyone,
            request.episodes,
            request.top_up,
            backend,
            on_episode,
            push,
            robot_description(model, rigid=rigid),
            config,
        )
    finally:
        backend.close()
    with session_scope(storage.engine) as session:
        stats = [
            candidate_stats(
                session, study.study_name, c.name, c.trial_number, c.params.as_dict(), c.trial_value, c.condition
            )
            for c in everyone
        ]
    best = max(stats[1:], key=lambda s: s.objective.mean)
    if not request.pushes and other is None:  # the optimized CPG is chosen on nominal episodes only
        set_optimized_cpg(
            study,
            {
                "candidate": best.candidate,
                "trial_number": best.trial_number,
                "params": best.params,
                "mean_objective": best.objective.mean,
                "episodes": best.objective.n,
            },
        )
    return EvaluationSummary(
        study=study.study_name,
        storage=display_url(url),
        gait=gait.name,
        objective=gait.objective,
        episodes_added=added,
        candidates=stats[1:],
        most_reliable=best.candidate,
        hand_tuned=stats[0],
        wall_s=time.perf_counter() - start,
        reaped_trials=reaped,
        condition=everyone[0].condition,
    )


def _other_engine(request: EvaluateRequest, own: RobotModel) -> str | None:
    """``--engine`` where it names another engine than the study's (sim-to-sim), else None.

    Raises:
        UnknownNameError: an unknown engine.
        ConfigError: another engine with ``--pushes`` (sim-to-sim episodes are nominal ones, paired
            with the study's nominal episodes) or on the real robot (the engine is the simulator's).
    """
    engine = own.with_engine(request.engine).engine
    if engine == own.engine:
        return None
    if request.pushes:
        raise ConfigError(
            f"--engine {engine} does not take --pushes: episodes on another engine are nominal ones, "
            f"compared with the study's nominal episodes on {own.engine}"
        )
    if request.backend == "hardware":
        raise ConfigError(f"--engine {engine} needs the sim backend: the real robot runs on no engine")
    return engine


def _run_episodes(
    engine: sa.Engine,
    study_name: str,
    gait: GaitConfig,
    candidates: list[Candidate],
    episodes: int,
    top_up: bool,
    backend: Backend,
    on_episode: Callable[[int, int], None] | None,
    push: PushSettings | None = None,
    robot: dict[str, Any] | None = None,
    extra: dict[str, Any] | None = None,
) -> int:
    """Run and store ``episodes`` new episodes per candidate (with ``top_up``, only as many as
    it lacks to have ``episodes``); each row is committed as soon as its episode ends, with the
    gait's name, ``robot`` (the robot description, default: the default model's) and ``extra``
    in its config."""
    if robot is None:
        robot = robot_description(load_model())
    config = json.dumps({"gait": gait.name, "robot": robot, **(extra or {})})
    todo = {}
    for candidate in candidates:
        with session_scope(engine) as session:
            have = stored_episodes(session, study_name, candidate.name)
        todo[candidate.name] = max(0, episodes - have) if top_up else episodes
    total, done = sum(todo.values()), 0
    for candidate in candidates:
        for _ in range(todo[candidate.name]):
            # the index (and so the seed) is claimed first: another evaluate of the same
            # study running at once takes the next one, never the same seed. A Ctrl-C waits for
            # the episode's next control step, or, once it has ended, until it is stored.
            with deferred_interrupts():
                index, seed = claim_episode(engine, study_name, candidate.name)
                try:
                    result = _run_episode(gait, candidate.params, backend, seed, push)
                except BaseException:
                    release_claim(engine, study_name, candidate.name, index)
                    raise
                store_episode(engine, study_name, candidate, index, seed, result, config)
            done += 1
            if on_episode is not None:
                on_episode(done, total)
    return done


def _run_episode(
    gait: GaitConfig, params: CpgParams, backend: Backend, seed: int, push: PushSettings | None
) -> TrialResult:
    """One episode; a hardware fault is no result: the episode runs again (the operator re-arms)."""
    from bertctl.hardware.client import HardwareFault
    from bertctl.robot.trial import run_trial

    for _ in range(MAX_FAULT_RETRIES):
        try:
            return run_trial(gait, params, backend, seed=seed, push=push)
        except HardwareFault as fault:
            log.warning("episode with seed %d hit a %s fault; running it again", seed, fault.kind)
    raise StudyError(f"the episode with seed {seed} hit {MAX_FAULT_RETRIES} hardware faults in a row; stopping")
