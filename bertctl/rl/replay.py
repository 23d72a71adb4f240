"""One episode of a stored RL policy, run again (``bertctl simulate --run RUN``); nothing is stored
(a stored CPG run again is ``bertctl.study.replay``).

The run's env is rebuilt from its stored spec (``bertctl.rl.env_spec``: gait, CPG, control rate,
noise, trial rules and pushes as it trained), its policy loaded from its last checkpoint (with
the learner the run recorded, ``bertctl.rl.learners``), and
one episode of the deterministic policy runs on a seed: by default ``EVAL_SEED_BASE``, the seed
of the first episode ``bertctl evaluate --run`` and the run's final evaluation store, so the
replay shows that episode. It can be filmed (``.mp4``/``.gif``, as ``simulate --video`` films a
trial) or watched in PyBullet's window.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from bertctl.errors import ConfigError, StudyError
from bertctl.rl.checkpoint import load_model
from bertctl.rl.env_spec import env_kwargs, env_spec_of
from bertctl.rl.learners import learner_of_config
from bertctl.rl.policy_eval import PolicyEpisode, run_policy_episode
from bertctl.rl.run_table import get_run, opened_run_storage
from bertctl.study.episodes import EVAL_SEED_BASE
from bertctl.study.schema import RlRun
from bertctl.study.sessions import session_scope

if TYPE_CHECKING:
    import gymnasium as gym

    from bertctl.rl.env import ResidualCpgEnv
    from bertctl.robot.backend import Backend

__all__ = ["PolicyReplay", "PolicyReplayRequest", "replay_policy"]

# what to do about a stored run's broken model file
REPLAY_ADVICE = "restore the run folder's checkpoint, or train a new run"


@dataclass(frozen=True)
class PolicyReplayRequest:
    """Which policy to run again, on which seed, filmed into ``video`` or shown in a window
    (``gui``); ``gait``, where given, must be the run's; ``engine``, where given, the physics
    engine it runs on instead of the one it trained on (a sim-to-sim replay)."""

    run_id: int
    gait: str | None = None
    storage: str | None = None
    seed: int = EVAL_SEED_BASE
    video: Path | None = None
    gui: bool = False
    engine: str | None = None

    def __post_init__(self) -> None:
        if not 0 <= self.seed < 2**63:
            raise ConfigError(f"--seed must be a non-negative integer below 2**63, got {self.seed}")
        if self.video is not None:
            from bertctl.robot.video import video_suffix

            video_suffix(self.video)  # before anything is loaded


@dataclass(frozen=True)
class PolicyReplay:
    """The episode, and what ran it.

    Attributes:
        run: ``run-<id>``.
        status: the run's status (an unfinished run's policy is its last checkpoint's).
        checkpoint_step: the environment steps of the checkpoint that ran.
        pushes: whether the episode was pushed (as the run trained).
        episode: the episode's measures, return and length.
        video_frames: frames written to the video (None without one).
    """

    run: str
    status: str
    checkpoint_step: int
    pushes: bool
    episode: PolicyEpisode
    video_frames: int | None = None


def replay_policy(request: PolicyReplayRequest) -> PolicyReplay:
    """Run one episode of the stored run's deterministic policy.

    Raises:
        StorageError: missing or broken storage.
        StudyError: no such run, one without a saved policy, a model file missing or broken.
        ConfigError: a bad seed or video file, a run of another gait than ``gait``, no display
            for ``gui``.
    """
    with opened_run_storage(request.storage) as storage, session_scope(storage.engine) as session:
        run = get_run(session, request.run_id)
        session.expunge(run)
    if request.gait is not None and request.gait != run.gait:
        raise ConfigError(f"run {run.id} is a {run.gait} policy, not {request.gait}")
    if not run.model_path:
        raise StudyError(f"run {run.id} has no saved policy yet")
    env = _env(run, request)
    try:
        label, learner = f"run {run.id}'s model", learner_of_config(run.config)
        model = load_model(Path(run.model_path), label, REPLAY_ADVICE, learner=learner, fits=env, device="cpu")
        episode, frames = _episode(model, env, request.seed, request.video, f"{run.name} {run.gait}")
    finally:
        env.close()
    return PolicyReplay(run.name, run.status, run.checkpoint_step, env.push is not None, episode, frames)


def _env(run: RlRun, request: PolicyReplayRequest) -> ResidualCpgEnv:
    """The run's env as it trained (its robot model included, on ``request.engine`` where
    given), with a window for ``gui``, rendering for a video."""
    from bertctl.rl.env import ResidualCpgEnv
    from bertctl.robot.factory import sim_backend
    from bertctl.robot.pybullet_sim import SimSettings

    kwargs = env_kwargs(env_spec_of(run)["kwargs"])
    kwargs["model"] = kwargs["model"].with_engine(request.engine)

    def backend() -> Backend:
        return sim_backend(kwargs["model"], rigid=kwargs["rigid"], settings=SimSettings(gui=request.gui))

    render_mode = "rgb_array" if request.video is not None else None
    return ResidualCpgEnv(**kwargs, backend_factory=backend, render_mode=render_mode)


def _episode(model: Any, env: gym.Env, seed: int, video: Path | None, label: str) -> tuple[PolicyEpisode, int | None]:
    """One deterministic episode (as the policy evaluation runs it), filmed into ``video``."""
    from bertctl.robot.simulation import filming

    obs, _ = env.reset(seed=seed)  # the env builds its backend here
    if video is None:
        return run_policy_episode(model, env, obs, seed), None
    with filming(video, env.backend, label, env.settings.duration_s) as film:
        film(env.rollout)
        episode = run_policy_episode(model, env, obs, seed, on_step=film)
    return episode, film.frames
