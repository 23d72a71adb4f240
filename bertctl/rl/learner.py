"""A run's environment and its TQC learner: new, or loaded from its last checkpoint.

Only this module (with the tracker's callback and the policy evaluation) imports SB3 and torch,
and only inside the functions that need them.
"""

from __future__ import annotations

from typing import Any

from bertctl.errors import StudyError
from bertctl.rl.env_spec import env_spec_of, make_spec_env
from bertctl.rl.presets import RlPreset
from bertctl.rl.runs import RlRun

__all__ = ["check_checkpoint", "make_env", "make_learner"]


def make_env(run: RlRun, *, push: bool | None = None) -> Any:
    """The run's environment, as it trained, from its env spec (``push`` overrides whether
    episodes are pushed)."""
    return make_spec_env(env_spec_of(run), push=push)


def make_learner(run: RlRun, env: Any, preset: RlPreset, device: str, resume: bool) -> Any:
    """The run's TQC model on ``env``: with ``resume``, its checkpoint and replay buffer
    (checked to belong together), else a new model of the preset, seeded with the run's seed.

    Raises:
        StudyError: a resumed checkpoint whose buffer does not match its model.
    """
    from sb3_contrib import TQC

    tb = run.tensorboard_dir
    if resume:
        model = TQC.load(run.model_path, env=env, device=device, tensorboard_log=tb)
        model.load_replay_buffer(run.replay_buffer_path)
        check_checkpoint(model, run)
        return model
    model = TQC("MlpPolicy", env, seed=run.seed, device=device, tensorboard_log=tb, verbose=0, **preset.tqc_kwargs())
    if preset.zero_init_policy:
        _zero_policy_output(model)
    return model


def _zero_policy_output(model: Any) -> None:
    """Zero the actor's output layer: the first policy adds no residual (the CPG alone)."""
    import torch

    mu = model.actor.mu
    layer = mu[0] if isinstance(mu, torch.nn.Sequential) else mu
    with torch.no_grad():
        layer.weight.zero_()
        layer.bias.zero_()


def check_checkpoint(model: Any, run: RlRun) -> None:
    """A resumed checkpoint must pair its model with its own replay buffer.

    Raises:
        StudyError: the buffer holds another number of transitions than the model's steps.
    """
    buffer = model.replay_buffer
    expected = min(model.num_timesteps, buffer.buffer_size)
    if model.num_timesteps != run.checkpoint_step or buffer.size() != expected:
        raise StudyError(
            f"run {run.id}'s checkpoint is inconsistent (model at step {model.num_timesteps}, row at "
            f"{run.checkpoint_step}, buffer of {buffer.size()} transitions); start a new run"
        )
