"""A run's environment and its TQC learner: new, or loaded from its last checkpoint.

Only this module (with the tracker's callback and the policy evaluation) imports SB3 and torch,
and only inside the functions that need them.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from bertctl.errors import StudyError
from bertctl.rl.checkpoint import load_model, load_replay_buffer
from bertctl.rl.env_spec import env_spec_of, make_spec_env
from bertctl.rl.presets import RlPreset
from bertctl.rl.run_table import RlRun

if TYPE_CHECKING:
    import gymnasium as gym

    from bertctl.rl.env import ResidualCpgEnv

__all__ = ["RESUME_ADVICE", "check_checkpoint", "make_env", "make_learner"]

# what to do about a resumed run's broken checkpoint file (the run stays interrupted)
RESUME_ADVICE = "restore the run folder's checkpoint, or start a new run (this one stays interrupted)"


def make_env(run: RlRun, *, push: bool | None = None, training: bool = False) -> ResidualCpgEnv:
    """The run's environment from its env spec: as its policy is evaluated, or with
    ``training`` as it trains (the action repeat differs: ``bertctl.rl.env_spec``); ``push``
    overrides whether episodes are pushed."""
    return make_spec_env(env_spec_of(run), push=push, training=training)


def make_learner(run: RlRun, env: gym.Env, preset: RlPreset, device: str, resume: bool) -> Any:
    """The run's TQC model on ``env``: with ``resume``, its checkpoint and replay buffer
    (checked to belong together), else a new model of the preset, seeded with the run's seed.

    Raises:
        StudyError: a resumed checkpoint's file is missing or broken, or its buffer does not
            match its model (the message names the file).
    """
    from bertctl.rl.learners import LEGACY_LEARNER, build_model, learner_of_config

    tb = run.tensorboard_dir
    learner = learner_of_config(run.config) if run.config_json else LEGACY_LEARNER
    if resume:
        model = load_model(
            Path(run.model_path),
            f"run {run.id}'s model",
            RESUME_ADVICE,
            learner=learner,
            env=env,
            device=device,
            tensorboard_log=tb,
        )
        buffer_path = Path(run.replay_buffer_path)
        load_replay_buffer(model, buffer_path, f"run {run.id}'s replay buffer", RESUME_ADVICE)
        check_checkpoint(model, run)
        return model
    # a new model of the run's learner (bertctl.rl.learners; zero-initialised where the preset says)
    return build_model(learner, env, preset, seed=run.seed, device=device, tensorboard_log=tb)


def check_checkpoint(model: Any, run: RlRun) -> None:
    """A resumed checkpoint must pair its model with its own replay buffer: the row's step, as
    many transitions as the model's steps (up to the buffer's size), the env's spaces.

    Raises:
        StudyError: the model or the buffer is another checkpoint's (the message names both files).
    """
    buffer = model.replay_buffer
    expected = min(model.num_timesteps, buffer.buffer_size)
    spaces = (buffer.obs_shape, buffer.action_dim) == (model.observation_space.shape, model.action_space.shape[0])
    if model.num_timesteps != run.checkpoint_step or buffer.size() != expected or not spaces:
        raise StudyError(
            f"run {run.id}'s checkpoint is inconsistent: its model {run.model_path} is at step "
            f"{model.num_timesteps} (the row at {run.checkpoint_step}), its replay buffer "
            f"{run.replay_buffer_path} holds {buffer.size()} transitions of observations {buffer.obs_shape}; "
            f"{RESUME_ADVICE}"
        )
