"""Evaluating a run's policy: episodes of its deterministic policy, stored beside the CPG's.

Each episode becomes a row of ``bertctl_episodes`` (``bertctl.study.episodes.store_episode``):
candidate ``run-<id>`` (``run-<id>@push`` with pushes), on the evaluation seeds of
``bertctl evaluate``, so that the report compares a policy with the CPG it sits on. The policy
acts at the run's evaluation rate (its env spec's ``eval_action_repeat``: 60 Hz for a run of the
authors' setting, trained at 30 Hz, as the paper evaluated; an older run at the rate it trained
at). A finished
run is evaluated at its end (``top_up_evaluation``); ``evaluate_stored_run`` adds episodes
later, and evaluates an unfinished run's checkpoint apart from any final evaluation. Besides the
trial's measures, an episode's ``metrics_json`` holds its return (``episode_return``: the sum of
the env's step rewards, what SB3 calls the return; the row's ``reward`` is the trial's reward,
summed over the tracking samples) and its length in policy steps (``episode_steps``).

On another physics engine than the one the run trained on (``evaluate --run RUN --engine
mujoco``: sim-to-sim), the run's env is rebuilt with only its model's engine changed, and its
episodes are candidate ``run-<id>@<engine>`` (condition: the engine's name), unpushed, on the
seeds of the run's nominal episodes.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import sqlalchemy as sa

from bertctl.core.cpg import CpgParams
from bertctl.errors import ConfigError, StudyError
from bertctl.rl.checkpoint import load_model
from bertctl.rl.env_spec import env_kwargs, env_spec_of
from bertctl.rl.run_setup import make_env
from bertctl.rl.run_table import RlRun, get_run, opened_run_storage, reap_dead_runs
from bertctl.robot.rollout import Rollout
from bertctl.robot.trial import TrialResult
from bertctl.study.episodes import (
    PUSH_SUFFIX,
    Candidate,
    claim_episode,
    on_engine,
    release_claim,
    steady_ratio,
    store_episode,
    stored_episodes,
)
from bertctl.study.schema import CONDITION_NOMINAL, CONDITION_PUSH, Episode
from bertctl.study.storage import session_scope

if TYPE_CHECKING:
    import gymnasium as gym

    from bertctl.rl.env import ResidualCpgEnv

__all__ = [
    "PolicyEpisode",
    "RunEvaluation",
    "episode_candidate",
    "evaluate_run",
    "evaluate_stored_run",
    "run_policy_episode",
    "top_up_evaluation",
]

EpisodeCallback = Callable[[int, int], None]
# what to do about a stored run's broken model file
EVALUATE_ADVICE = "restore the run folder's checkpoint, or train a new run"


@dataclass
class PolicyEpisode(TrialResult):
    """A policy's episode: the trial's measures, plus its return (the sum of the env's step
    rewards) and its length in policy steps; both land in the episode row's ``metrics_json``."""

    episode_return: float = 0.0
    episode_steps: int = 0


@dataclass
class RunEvaluation:
    """The deterministic policy's episodes of one evaluation."""

    run: str
    condition: str
    episodes: list[dict[str, Any]]

    def summary(self) -> dict[str, Any]:
        """Means over the episodes (speed, reward, R) and the falls."""
        from bertctl.core.stats import bootstrap_mean

        def estimate(key: str) -> dict[str, Any]:
            values = [e[key] for e in self.episodes if e.get(key) is not None and e[key] == e[key]]
            return bootstrap_mean(values).as_dict()

        return {
            "run": self.run,
            "condition": self.condition,
            "episodes": len(self.episodes),
            "speed_mps": estimate("speed_mps"),
            "reward": estimate("reward"),
            "mean_ratio": estimate("mean_ratio"),
            "steady_mean_ratio": estimate("steady_mean_ratio"),
            "angular_velocity_cost": estimate("angular_velocity_cost"),
            "falls": sum(e["fell"] for e in self.episodes),
        }


def episode_candidate(run: RlRun, pushes: bool) -> str:
    """The candidate name of the run's final-evaluation episodes (``run-<id>``, ``...@push``)."""
    return run.name + (PUSH_SUFFIX if pushes else "")


def evaluate_run(
    engine: sa.Engine,
    run: RlRun,
    episodes: int,
    pushes: bool,
    on_episode: EpisodeCallback | None = None,
    checkpoint: bool = False,
    on: str | None = None,
) -> RunEvaluation:
    """Run ``episodes`` episodes of the run's deterministic policy and store each one in
    ``bertctl_episodes`` (candidate ``run-<id>``, ``@push`` with pushes) as soon as it ends;
    ``on``, where given, another physics engine than the run trained on (``@<engine>``).

    Seeds are the evaluation seeds of ``bertctl evaluate`` (EVAL_SEED_BASE + index), so a
    policy and the CPG it sits on meet the same noise and the same pushes. Each index is
    claimed before its episode runs (``claim_episode``), as ``evaluate`` does: two evaluations
    of one run at once never run the same seed.

    Raises:
        StudyError: the run has no model file, or it is missing or broken, or its spaces are not
            its env's (on ``on`` too: nothing is stored; the message names the file).
    """
    if not run.model_path:
        raise StudyError(f"run {run.id} has no saved policy yet")
    env, trained_on = _env(run, pushes, on)
    candidate = _candidate(run, pushes, checkpoint)
    facts: dict[str, Any] = {"gait": run.gait, "run": run.id, "run_config": run.config}
    label = f"run {run.id}'s model"
    if on is not None:
        candidate = on_engine(candidate, on)
        facts.update(engine=on, own_engine=trained_on)
        label = f"run {run.id}'s model (trained on {trained_on}, evaluated on {on})"
    config = json.dumps(facts)
    rows = []
    try:
        model = load_model(Path(run.model_path), label, EVALUATE_ADVICE, fits=env, device="cpu")
        for done in range(1, episodes + 1):
            index, seed = claim_episode(engine, run.study_name, candidate.name)
            try:
                obs, _ = env.reset(seed=seed)
                result = run_policy_episode(model, env, obs, seed)
            except BaseException:  # Ctrl-C, a diverged simulation: the index is free again
                release_claim(engine, run.study_name, candidate.name, index)
                raise
            store_episode(engine, run.study_name, candidate, index, seed, result, config)
            rows.append(_episode_summary(result))
            if on_episode is not None:
                on_episode(done, episodes)
    finally:
        env.close()
    return RunEvaluation(run=run.name, condition=candidate.condition, episodes=rows)


def _env(run: RlRun, pushes: bool, on: str | None) -> tuple[ResidualCpgEnv, str]:
    """The run's evaluation env (on engine ``on`` where given, all else as it trained), and the
    engine the run trained on."""
    if on is None:
        env = make_env(run, push=pushes)
        return env, env.model.engine
    from bertctl.rl.env import ResidualCpgEnv

    kwargs = env_kwargs(env_spec_of(run)["kwargs"], push=pushes)
    return ResidualCpgEnv(**kwargs, engine=on), kwargs["model"].engine


def _candidate(run: RlRun, pushes: bool, checkpoint: bool) -> Candidate:
    """What the run's episodes evaluate; an unfinished run's ``checkpoint`` is kept apart from
    the run's final evaluation (``run-<id>@step<k>``, label ``...@checkpoint``)."""
    name = episode_candidate(run, pushes)
    label = run.label
    if checkpoint:
        name = f"{run.name}@step{run.checkpoint_step}" + name[len(run.name) :]
        label = f"{run.label}@checkpoint"
    params = CpgParams.from_mapping(json.loads(run.cpg_params_json)) if run.cpg_params_json else None
    trial_number = run.config.get("cpg_trial_number")
    condition = CONDITION_PUSH if pushes else CONDITION_NOMINAL
    return Candidate(name, trial_number, params, None, label=label, condition=condition, run_id=run.id)


def run_policy_episode(
    model: Any, env: gym.Env, obs: np.ndarray, seed: int, on_step: Callable[[Rollout], Any] | None = None
) -> PolicyEpisode:
    """Run the model's deterministic policy in ``env`` (a ``ResidualCpgEnv`` just reset on
    ``seed``, whose first observation is ``obs``) to the episode's end, measured as a trial;
    ``on_step`` (a video's hook) sees the env's rollout after every step."""
    episode_return, steps, done = 0.0, 0, False
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, _ = env.step(action)
        episode_return, steps, done = episode_return + float(reward), steps + 1, terminated or truncated
        if on_step is not None:
            on_step(env.rollout)
    result = env.episode_result(seed)
    measures = {f.name: getattr(result, f.name) for f in fields(result)}
    return PolicyEpisode(**measures, episode_return=episode_return, episode_steps=steps)


def _episode_summary(result: PolicyEpisode) -> dict[str, Any]:
    return {
        "seed": result.seed,
        "speed_mps": result.speed_mps,
        "reward": result.reward,
        "episode_return": result.episode_return,
        "mean_ratio": result.mean_ratio,
        "steady_mean_ratio": result.steady_mean_ratio,
        "fell": result.fell,
        "termination": result.termination,
        "angular_velocity_cost": result.reward_terms.get("angular_velocity_cost"),
    }


def top_up_evaluation(
    engine: sa.Engine, run: RlRun, episodes: int, pushes: bool, on_episode: EpisodeCallback | None
) -> RunEvaluation | None:
    """A run's final evaluation: ``episodes`` in all, minus those a resumed run already stored;
    returns the whole evaluation as stored (None with ``episodes`` 0)."""
    candidate = episode_candidate(run, pushes)
    with session_scope(engine) as session:
        have = stored_episodes(session, run.study_name, candidate)  # a killed episode's index is skipped
    if episodes <= 0:
        return None
    evaluate_run(engine, run, max(0, episodes - have), pushes, on_episode)
    return _stored_evaluation(engine, run, candidate, pushes)


def _stored_evaluation(engine: sa.Engine, run: RlRun, candidate: str, pushes: bool) -> RunEvaluation:
    """The run's whole final evaluation as stored (a resumed run's episodes included)."""
    with session_scope(engine) as session:
        rows = session.scalars(
            sa.select(Episode)
            .where(Episode.study_name == run.study_name, Episode.candidate == candidate)
            .order_by(Episode.episode_index)
        )
        episodes = [_episode_summary_row(e) for e in rows]
    return RunEvaluation(run=run.name, condition=CONDITION_PUSH if pushes else CONDITION_NOMINAL, episodes=episodes)


def _episode_summary_row(episode: Episode) -> dict[str, Any]:
    metrics = episode.metrics
    terms = metrics.get("reward_terms", {})
    return {
        "seed": episode.seed,
        "speed_mps": episode.speed_mps,
        "reward": episode.reward,
        "episode_return": metrics.get("episode_return"),  # None: stored before bertctl kept it
        "mean_ratio": episode.mean_ratio,
        "steady_mean_ratio": steady_ratio(episode),  # NaN: stored before bertctl measured it
        "fell": episode.fell,
        "termination": episode.termination,
        "angular_velocity_cost": terms.get("angular_velocity_cost"),
    }


def evaluate_stored_run(
    storage_url: str | None,
    run_id: int,
    episodes: int,
    pushes: bool | None = None,
    on_episode: EpisodeCallback | None = None,
    engine: str | None = None,
) -> RunEvaluation:
    """``bertctl evaluate --run RUN``: more episodes of a stored policy (with or without pushes;
    default: as it trained). An unfinished run's last checkpoint is evaluated as candidate
    ``run-<id>@step<k>`` (label ``...@checkpoint``): never mixed with a final evaluation, and
    not in the report's columns. ``engine`` (``--engine``) another physics engine than the run
    trained on: sim-to-sim episodes (``run-<id>@<engine>``), always unpushed; None or the run's
    own engine: as without it.

    Raises:
        StorageError, StudyError: unknown run, one without a saved policy, or one whose model
            file is missing or broken, or whose spaces differ from its env's on ``engine``.
        ConfigError: another engine with ``pushes`` True.
        UnknownNameError: an unknown engine.
    """
    if episodes < 1:
        raise ConfigError(f"--episodes must be at least 1, got {episodes}")
    with opened_run_storage(storage_url) as storage:
        with session_scope(storage.engine) as session:
            reap_dead_runs(session)
        with session_scope(storage.engine) as session:
            run = get_run(session, run_id)
            if run.status == "running":
                raise StudyError(f"run {run_id} is still training (pid {run.pid} on {run.host})")
            session.expunge(run)
        if not run.model_path:
            raise StudyError(f"run {run_id} has no saved policy yet")
        other = _other_engine(run, engine, pushes)
        use_pushes = (run.config["pushes"] if pushes is None else pushes) and other is None
        unfinished = run.status != "finished"
        return evaluate_run(storage.engine, run, episodes, use_pushes, on_episode, checkpoint=unfinished, on=other)


def _other_engine(run: RlRun, engine: str | None, pushes: bool | None) -> str | None:
    """``engine`` where it is another engine than the run trained on, else None.

    Raises:
        UnknownNameError: an unknown engine.
        ConfigError: another engine with ``pushes`` True (sim-to-sim episodes are unpushed).
    """
    own = env_kwargs(env_spec_of(run)["kwargs"])["model"]
    other = own.with_engine(engine).engine
    if other == own.engine:
        return None
    if pushes:
        raise ConfigError(
            f"--engine {other} does not take --pushes: episodes on another engine are nominal ones, "
            f"compared with run {run.id}'s nominal episodes on {own.engine}"
        )
    return other
