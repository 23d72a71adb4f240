"""``load_run``: a run's policy and the env it trained on, rebuilt from its run folder alone.

The run folder's ``config.json`` (``bertctl.rl.run_folder``) names the model file of the run's last
checkpoint and holds the env's Gymnasium id and every constructor argument
(``bertctl.rl.env_spec``: gait, CPG parameters, control rate, residual scale, noise, trial
rules, pushes). ``load_run`` needs nothing else: no database, no study, so a folder copied to
another machine still gives the policy and its env (the gait's study file, ``studies/<gait>.toml``,
is read by name as the env always reads it).

The model is loaded with the learner ``config.json`` names (``learner``: ``sb3-tqc``,
``sbx-tqc``, ...; a folder written before bertctl stored it was trained with ``sb3-tqc``).

A folder written before bertctl stored these fields is refused with a ``ConfigError`` that
names what is missing: its run can still be evaluated from its database
(``bertctl evaluate --run RUN``), whose row has them.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from bertctl.errors import ConfigError
from bertctl.rl.checkpoint import load_model
from bertctl.rl.env_spec import ENTRY_POINT, env_kwargs
from bertctl.rl.learners import learner_of_config
from bertctl.rl.run_config import versions
from bertctl.rl.run_folder import CONFIG_FILE

if TYPE_CHECKING:
    import gymnasium as gym


__all__ = ["REQUIRED_FIELDS", "LoadedRun", "load_run"]

logger = logging.getLogger(__name__)

# what config.json must hold to stand alone (written by every run since bertctl stored the env)
REQUIRED_FIELDS = ("env", "model", "cpg_params", "preset", "seed", "versions")
# what to do about a broken model file in a run folder
LOAD_ADVICE = "copy the run folder again from where it trained (its config.json names the file)"


@dataclass
class LoadedRun:
    """A run rebuilt from its folder. Use it in ``with`` (or call ``close()``) to close the env.

    Attributes:
        model: the model of the run's last checkpoint, of the run's learner (``learner``):
            ``model.predict(obs, deterministic=True)`` is the policy the final evaluation ran.
        env: the env it trained on: ``gym.make(config["env"]["id"], **kwargs)`` (Gymnasium's
            wrappers around ``ResidualCpgEnv``; ``env.unwrapped.episode_result(seed)`` measures
            an episode as a trial).
        config: the folder's ``config.json``.
        folder: the run folder.
        version_changes: packages whose version differs from the run's, ``{name: (run's, now)}``.
    """

    model: Any
    env: gym.Env
    config: dict[str, Any]
    folder: Path
    version_changes: dict[str, tuple[str, str]] = field(default_factory=dict)

    @property
    def policy(self) -> Any:
        """The policy network (``model.policy``)."""
        return self.model.policy

    @property
    def learner(self) -> str:
        """The learner that trained the run (``bertctl.rl.learners``: ``sb3-tqc``, ``sbx-tqc``, ...)."""
        return learner_of_config(self.config)

    def close(self) -> None:
        """Close the env (and its simulator)."""
        self.env.close()

    def __enter__(self) -> LoadedRun:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def load_run(path: str | Path, *, push: bool | None = None, device: str = "cpu") -> LoadedRun:
    """The policy of a run's last checkpoint and the env it trained on, from its run folder.

    Args:
        path: the run folder (``studies/bertctl.runs/run-1``) or a file in it (its ``config.json``).
        push: whether the env's episodes are pushed (default: as the run trained).
        device: where torch puts the policy (``cpu`` as ``bertctl evaluate --run``).

    Raises:
        ConfigError: not a run folder, a folder written before run folders stood alone (the
            message names the missing fields), a run without a checkpoint yet, or a model file
            that is missing or broken (the message names it).
    """
    folder = Path(path)
    folder = folder.parent if folder.is_file() else folder
    config = _folder_config(folder)
    env = _make_env(config["env"], push)
    try:
        model = _load_model(folder, config, env, device)
    except BaseException:
        env.close()
        raise
    changes = _version_changes(config["versions"])
    if changes:
        logger.warning("run trained with other package versions (run's, now): %s", changes)
    return LoadedRun(model=model, env=env, config=config, folder=folder, version_changes=changes)


def _folder_config(folder: Path) -> dict[str, Any]:
    """The folder's ``config.json``, checked to hold every field ``load_run`` needs."""
    path = folder / CONFIG_FILE
    if not path.is_file():
        raise ConfigError(f"{folder} is not a run folder (it has no {CONFIG_FILE})")
    try:
        config = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"cannot read {path}: {exc}") from None
    if not isinstance(config, dict):
        raise ConfigError(f"{path} is not a run folder's configuration (not a JSON object)")
    missing = [name for name in REQUIRED_FIELDS if name not in config]
    if missing:
        run = config.get("run_id") or folder.name.removeprefix("run-")
        raise ConfigError(
            f"{path} lacks {', '.join(missing)}: it was written before run folders stood alone "
            f"(bertctl {config.get('versions', {}).get('bertctl', '?')}); evaluate the run from its "
            f"database instead: bertctl evaluate --storage DB --run {run}"
        )
    return config


def _load_model(folder: Path, config: dict[str, Any], env: gym.Env, device: str) -> Any:
    """The model of the file ``config.json`` names, loaded with the run's learner and checked
    to fit ``env``.

    Raises:
        ConfigError: no checkpoint yet, or a model file that is missing, broken, another
            learner's or another env's.
        UnknownNameError: a learner this bertctl does not know.
    """
    name = config["model"]
    if name is None:
        raise ConfigError(f"run folder {folder} has no checkpoint yet (no model file)")
    if not isinstance(name, str) or not name or Path(name).name != name:
        raise ConfigError(f'{folder / CONFIG_FILE}: "model" must name a file in the run folder, got {name!r}')
    learner = learner_of_config(config)
    return load_model(
        folder / name, "the run's model", LOAD_ADVICE, learner=learner, error=ConfigError, fits=env, device=device
    )


def _make_env(spec: dict[str, Any], push: bool | None) -> Any:
    """``gym.make`` of the spec's id with its constructor arguments (all of them explicit, so an
    id this bertctl does not register is registered with the env's entry point)."""
    import gymnasium as gym

    from bertctl.rl.env import register_envs

    register_envs()
    if spec["id"] not in gym.registry:
        gym.register(id=spec["id"], entry_point=ENTRY_POINT)
    return gym.make(spec["id"], **env_kwargs(spec["kwargs"], push=push))


def _version_changes(stored: dict[str, str]) -> dict[str, tuple[str, str]]:
    now = versions()
    return {name: (old, now[name]) for name, old in stored.items() if name in now and now[name] != old}
