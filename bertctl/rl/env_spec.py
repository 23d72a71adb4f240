"""A run's environment as plain data: the Gymnasium id and every constructor argument, as JSON.

A run stores its ``env_spec`` in its configuration (the row's ``config_json`` and the run
folder's ``config.json``), so that the folder alone rebuilds the env it trained on:
``gym.make(spec["id"], **env_kwargs(spec["kwargs"]))``. The CPG parameters are in it, never
left to the env's hand-tuned default, and so is the robot model (its parameters, never its file
name alone: a worker or a later command rebuilds the same robot). Training, the policy
evaluation and ``load_run`` all build the env from the spec, so they cannot drift apart. A spec
stored before bertctl stored models has none: its env runs on the default model (``nominal``).

The spec holds the action's symmetry, the control rate, the action repeat of training
(``action_repeat``) and of evaluation (``eval_action_repeat``: the paper trained at 30 Hz and
evaluated at 60 Hz), the reward kind and whether roll, pitch and yaw are observed. ``env_kwargs``
gives the evaluation env by default (what ``load_run``, replays and ``evaluate --run`` rebuild)
and the training env with ``training=True``. A spec stored before bertctl stored these has none
of them: its env is the one that bertctl built (8 actions, one action per control period, the
optimization's reward, no roll, pitch and yaw: ``LEGACY_SETTINGS``).
"""

from __future__ import annotations

import json
from dataclasses import asdict
from typing import TYPE_CHECKING, Any

from bertctl.core.config import load_gait
from bertctl.core.cpg import CpgParams
from bertctl.core.model import LEGACY_MODEL, RobotModel, load_model, model_from_dict
from bertctl.core.noise import NoiseSettings
from bertctl.core.push import PushSettings
from bertctl.errors import ConfigError
from bertctl.rl.train_request import ACTION_REPEAT, EVAL_ACTION_REPEAT, REWARD, default_symmetry
from bertctl.robot.rollout import TrialSettings
from bertctl.study.schema import RlRun

if TYPE_CHECKING:
    from bertctl.rl.env import ResidualCpgEnv


__all__ = ["ENTRY_POINT", "LEGACY_SETTINGS", "env_id", "env_kwargs", "env_spec", "env_spec_of", "make_spec_env"]

ENTRY_POINT = "bertctl.rl.env:ResidualCpgEnv"
_KWARGS = ("gait", "cpg", "params", "control_hz", "residual_scale_m", "noise", "settings", "push")
# what a spec stored before bertctl stored the authors' setting ran on: today's behaviour then
LEGACY_SETTINGS: dict[str, Any] = {
    "symmetry": "none",
    "action_repeat": 1,
    "reward": "objective",
    "observe_rpy": False,
}
# absent from specs stored before bertctl stored models (model, rigid) or the authors' setting
_OPTIONAL_KWARGS = ("model", "rigid", "eval_action_repeat", *LEGACY_SETTINGS)


def env_id(gait: str, cpg: bool) -> str:
    """The Gymnasium id of a gait's env: ``bertctl/ResidualTrot-v0``, ``bertctl/ScratchPronk-v0``, ..."""
    return f"bertctl/{'Residual' if cpg else 'Scratch'}{gait.capitalize()}-v0"


def env_spec(
    *,
    gait: str,
    cpg: bool,
    params: CpgParams | None,
    control_hz: float,
    residual_scale_m: float,
    pushes: bool,
    model: RobotModel | None = None,
    rigid: bool = False,
    symmetry: str = "auto",
    action_repeat: int = ACTION_REPEAT,
    eval_action_repeat: int = EVAL_ACTION_REPEAT,
    reward: str = REWARD,
    observe_rpy: bool = True,
) -> dict[str, Any]:
    """``{"id": ..., "kwargs": ...}`` of a run's env, the noise, trial rules and robot model
    included (today's defaults, written out so that a later change of a default does not change
    an old run; ``model`` None: the default model; ``symmetry`` ``auto``: the authors' for the
    gait, stored as what it resolves to)."""
    if symmetry == "auto":
        symmetry = default_symmetry(load_gait(gait).pattern, cpg)
    kwargs = {
        "gait": gait,
        "cpg": cpg,
        "params": params.as_dict() if params is not None else None,
        "control_hz": control_hz,
        "residual_scale_m": [residual_scale_m, residual_scale_m],
        "noise": asdict(NoiseSettings()),
        "settings": asdict(TrialSettings()),
        "push": asdict(PushSettings()) if pushes else None,
        "model": (model if model is not None else load_model()).as_dict(),
        "rigid": rigid,
        "symmetry": symmetry,
        "action_repeat": action_repeat,
        "eval_action_repeat": eval_action_repeat,
        "reward": reward,
        "observe_rpy": observe_rpy,
    }
    return {"id": env_id(gait, cpg), "kwargs": json.loads(json.dumps(kwargs))}


def env_spec_of(run: RlRun) -> dict[str, Any]:
    """The run's env spec: stored in its configuration, or (a run made before bertctl stored
    it) rebuilt from the row as that bertctl built the env."""
    config = run.config
    if "env" in config:
        return config["env"]
    params = CpgParams.from_mapping(json.loads(run.cpg_params_json)) if run.cpg_params_json else None
    return env_spec(
        gait=run.gait,
        cpg=run.kind == "residual",
        params=params,
        control_hz=config["control_hz"],
        residual_scale_m=config["residual_scale_m"],
        pushes=config["pushes"],
        eval_action_repeat=LEGACY_SETTINGS["action_repeat"],
        **LEGACY_SETTINGS,
    )


def env_kwargs(data: dict[str, Any], *, push: bool | None = None, training: bool = False) -> dict[str, Any]:
    """The env's constructor arguments from a spec's JSON ``kwargs``: the evaluation env (its
    ``eval_action_repeat``), or with ``training`` the env as it trained (its ``action_repeat``);
    ``push`` overrides whether episodes are pushed (with the stored push settings, else the
    default ones). A setting the spec lacks is ``LEGACY_SETTINGS``'s (an older run's).

    Raises:
        ConfigError: an unknown or missing argument, or a value out of range (the robot
            model's included).
        UnknownNameError: an unknown model parameter.
    """
    unknown = sorted(set(data) - set(_KWARGS) - set(_OPTIONAL_KWARGS))
    missing = [k for k in _KWARGS if k not in data]
    if unknown or missing:
        raise ConfigError(f"env kwargs: unknown {unknown}, missing {missing}")
    pushed = data["push"]
    if push is not None:
        pushed = (pushed or asdict(PushSettings())) if push else None
    settings = {name: data.get(name, legacy) for name, legacy in LEGACY_SETTINGS.items()}
    if not training:
        settings["action_repeat"] = data.get("eval_action_repeat", settings["action_repeat"])
    return {
        "gait": data["gait"],
        "cpg": bool(data["cpg"]),
        "params": CpgParams.from_mapping(data["params"]) if data["params"] is not None else None,
        "control_hz": float(data["control_hz"]),
        "residual_scale_m": tuple(float(v) for v in data["residual_scale_m"]),
        "noise": _settings(NoiseSettings, data["noise"]),
        "settings": _settings(TrialSettings, data["settings"]),
        "push": _settings(PushSettings, pushed) if pushed is not None else None,
        # a spec stored before bertctl stored models ran on the nominal model
        "model": model_from_dict(data["model"]) if data.get("model") is not None else load_model(LEGACY_MODEL),
        "rigid": bool(data.get("rigid", False)),
        "symmetry": str(settings["symmetry"]),
        "action_repeat": _repeat(settings["action_repeat"]),
        "reward": str(settings["reward"]),
        "observe_rpy": bool(settings["observe_rpy"]),
    }


def make_spec_env(spec: dict[str, Any], *, push: bool | None = None, training: bool = False) -> ResidualCpgEnv:
    """The env of ``spec`` itself (``ResidualCpgEnv``, no Gymnasium wrappers), as the policy
    evaluation steps it, or with ``training`` as training steps it."""
    from bertctl.rl.env import ResidualCpgEnv

    return ResidualCpgEnv(**env_kwargs(spec["kwargs"], push=push, training=training))


def _repeat(value: Any) -> int:
    """A stored action repeat: a whole number (the env checks its range)."""
    if isinstance(value, bool) or not isinstance(value, int | float) or value != int(value):
        raise ConfigError(f"env kwargs: action repeat must be a whole number, got {value!r}")
    return int(value)


def _settings(cls: type, data: dict[str, Any]) -> Any:
    """A settings dataclass from its JSON form (lists back to tuples)."""
    try:
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})
    except TypeError as exc:
        raise ConfigError(f"env kwargs: bad {cls.__name__}: {exc}") from None
