"""A new RL run's configuration: the study it trains in, the CPG it sits on, what it stores.

``new_run`` makes the row (``bertctl.rl.run_table.create_run``) from them: the CPG chosen by ``--cpg``
(``cpg_choice``), and the full configuration kept in ``config_json`` and the run folder's
``config.json`` (``run_config``: the request, the preset, the CPG's parameters, the env's id and
constructor arguments, the robot, the package versions): enough to rebuild the run's env from
the folder alone (``bertctl.rl.load_run``). A run trains on the robot model its study was
optimized on (``run_model``), which ``--model`` must name if given.
"""

from __future__ import annotations

import json
import platform
from dataclasses import asdict
from typing import TYPE_CHECKING, Any

import sqlalchemy as sa

from bertctl import __version__
from bertctl.core.config import GaitConfig, load_gait
from bertctl.core.cpg import CpgParams
from bertctl.core.model import LEGACY_MODEL, RobotModel, load_model
from bertctl.core.param_set import is_param_file, load_param_set
from bertctl.core.push import PushSettings
from bertctl.errors import ConfigError, StudyError
from bertctl.rl.env_spec import env_kwargs, env_spec, env_spec_of
from bertctl.rl.presets import RlPreset, get_preset
from bertctl.rl.run_table import RlRun, create_run
from bertctl.rl.train_request import TrainRequest
from bertctl.study.schema import LABEL_CPG_RL_HAND_TUNED, LABEL_CPG_RL_OPTIMIZED, LABEL_RL_SCRATCH

if TYPE_CHECKING:
    import optuna
    from optuna.storages import RDBStorage

__all__ = ["check_run_model", "cpg_choice", "new_run", "run_config", "run_model", "study_for", "versions"]

# A label is "cpg+rl-<candidate>" in a 64-character column.
_CANDIDATE_MAX = 64 - len("cpg+rl-")


def study_for(storage: RDBStorage, request: TrainRequest) -> optuna.Study:
    """The Optuna study a new run trains in: a scratch run's gait study, else the study of
    ``bertctl optimize`` that ``request.study`` names (or the storage's only one).

    Raises:
        StudyError: no such study, or one of another gait or not made by bertctl optimize.
    """
    from bertctl.study.optuna_study import GAIT_ATTR, load_existing_study, pick_study

    if request.kind == "scratch":
        gait = load_gait(request.gait or "")
        name = request.study or gait.name
        study = load_existing_study(storage, name)
        if study.user_attrs.get(GAIT_ATTR) != gait.name:
            raise StudyError(f"study {name!r} is not a {gait.name} study")
        return study
    study = load_existing_study(storage, pick_study(storage, request.study))
    if study.user_attrs.get(GAIT_ATTR) is None:
        raise StudyError(f"study {study.study_name!r} was not made by bertctl optimize")
    return study


def cpg_choice(study: optuna.Study, gait: GaitConfig, choice: str) -> tuple[str, CpgParams, int | None, str]:
    """(candidate, params, trial number, episode label) of the CPG named by ``--cpg``.

    Raises:
        StudyError: no evaluated candidate (``best``), no finished trial of that number.
        ConfigError: a parameter set file that is missing, broken or another gait's.
    """
    from optuna.trial import TrialState

    from bertctl.study.episodes import HAND_TUNED
    from bertctl.study.metadata import optimized_cpg

    optimized = optimized_cpg(study)
    if is_param_file(choice):
        return _file_choice(study, gait, choice)
    if choice == "hand-tuned":
        return HAND_TUNED, gait.hand_tuned, None, LABEL_CPG_RL_HAND_TUNED
    if choice == "best":
        if not optimized:
            raise StudyError(
                f"study {study.study_name!r} has no evaluated candidates; run bertctl evaluate first "
                "(or choose --cpg hand-tuned or --cpg TRIAL)"
            )
        params = CpgParams.from_mapping({**gait.hand_tuned.as_dict(), **optimized["params"]})
        return optimized["candidate"], params, optimized.get("trial_number"), LABEL_CPG_RL_OPTIMIZED
    number = int(choice)
    trials = {t.number: t for t in study.get_trials(deepcopy=False)}
    trial = trials.get(number)
    if trial is None or trial.state != TrialState.COMPLETE:
        raise StudyError(f"study {study.study_name!r} has no finished trial {number}")
    params = CpgParams.from_mapping({**gait.hand_tuned.as_dict(), **trial.user_attrs.get("all_params", trial.params)})
    name = f"trial-{number}"
    is_optimized = optimized is not None and optimized.get("candidate") == name
    return name, params, number, LABEL_CPG_RL_OPTIMIZED if is_optimized else f"cpg+rl-{name}"


def _file_choice(study: optuna.Study, gait: GaitConfig, path: str) -> tuple[str, CpgParams, int | None, str]:
    """``--cpg FILE.toml``: candidate ``params-<name>`` (cut to fit the label's 64 characters),
    and the trial it was exported from where that is a trial of this study."""
    param_set = load_param_set(path)
    if param_set.gait != gait.name:
        raise ConfigError(f"{path} holds parameters of the {param_set.gait} gait, not of {gait.name}")
    provenance = param_set.provenance
    trial = provenance.get("trial") if provenance.get("study") == study.study_name else None
    candidate = f"params-{param_set.name}"[:_CANDIDATE_MAX]
    return candidate, param_set.params, trial if isinstance(trial, int) else None, f"cpg+rl-{candidate}"


def new_run(engine: sa.Engine, url: str, request: TrainRequest, study: optuna.Study) -> int:
    """Start a new run of ``request`` in ``study``, on the study's robot model; returns its id.

    Raises:
        ConfigError: ``request.model`` is not the study's model (nothing is written).
        StudyError: see ``cpg_choice``.
    """
    from bertctl.study.metadata import model_for_study
    from bertctl.study.optuna_study import GAIT_ATTR

    gait = load_gait(study.user_attrs[GAIT_ATTR])
    robot = model_for_study(study, request.model, engine=request.engine)
    cpg: CpgParams | None = None
    candidate, trial_number, label = None, None, LABEL_RL_SCRATCH
    if request.kind == "residual":
        candidate, cpg, trial_number, label = cpg_choice(study, gait, request.cpg)
    preset = get_preset(request.preset_name)
    row = RlRun(
        study_name=study.study_name,
        kind=request.kind,
        gait=gait.name,
        label=label,
        cpg_candidate=candidate,
        cpg_params_json=json.dumps(cpg.as_dict()) if cpg is not None else None,
        preset=preset.name,
        seed=request.seed,
        steps_target=request.steps,
    )
    config = run_config(request, preset, study.study_name, gait.name, (candidate, cpg, trial_number), robot)
    return create_run(engine, url, row, config)


def run_model(run: RlRun) -> tuple[RobotModel, bool]:
    """The robot model a run trains on, from its env spec (a run stored before bertctl stored
    models: ``nominal``), and whether its joints are rigid."""
    kwargs = env_kwargs(env_spec_of(run)["kwargs"])
    return kwargs["model"] or load_model(LEGACY_MODEL), kwargs["rigid"]


def check_run_model(run: RlRun, requested: RobotModel | None, engine: str | None = None) -> None:
    """Refuse a ``--model`` or ``--engine`` other than the one ``run`` trains on (resuming it).

    Raises:
        ConfigError: ``run N trained on model A, not B``.
    """
    from bertctl.study.metadata import check_model

    stored = run_model(run)
    if engine is not None:
        requested = (requested or stored[0]).with_engine(engine)
    check_model(f"run {run.id} trained", stored, requested, None)


def run_config(
    request: TrainRequest,
    preset: RlPreset,
    study: str,
    gait: str,
    cpg_chosen: tuple[str | None, CpgParams | None, int | None],
    robot: tuple[RobotModel, bool] | None = None,
) -> dict[str, Any]:
    """The run's full configuration, stored with it (``config_json`` and ``config.json``).

    Args:
        request: what was asked.
        preset: its TQC preset.
        study: the study it trains in.
        gait: the gait's name.
        cpg_chosen: the CPG it sits on: candidate (``trial-N``, ``hand-tuned``), parameters and
            trial number; all None for a scratch run (no CPG).
        robot: the robot model it trains on and whether its joints are rigid (default: the
            default model, with springs).
    """
    from bertctl.robot.factory import robot_description

    candidate, cpg, trial_number = cpg_chosen
    model, rigid = robot or (load_model(), False)

    env = env_spec(
        gait=gait,
        cpg=request.kind == "residual",
        params=cpg,
        control_hz=request.control_hz,
        residual_scale_m=request.residual_scale_m,
        pushes=request.pushes,
        model=model,
        rigid=rigid,
    )
    return {
        "kind": request.kind,
        "study": study,
        "gait": gait,
        "preset": preset.as_dict(),
        "learner": request.learner,
        "steps": request.steps,
        "seed": request.seed,
        "control_hz": request.control_hz,
        "residual_scale_m": request.residual_scale_m,
        "pushes": request.pushes,
        "push": asdict(PushSettings()) if request.pushes else None,
        "eval_episodes": request.eval_episodes,
        "checkpoint_every": request.checkpoint_every,
        "cpg_trial_number": trial_number,
        "cpg_choice": request.cpg,
        "cpg_candidate": candidate,
        "cpg_params": cpg.as_dict() if cpg is not None else None,
        "env": env,
        "keep_replay_buffer": request.keep_replay_buffer,
        "robot": robot_description(model, rigid=rigid),
        "command_line": request.command_line,
        "device": request.device,
        "versions": versions(),
    }


def versions() -> dict[str, str]:
    """The versions of bertctl and of the packages that shape a run (``missing`` if absent)."""
    from importlib.metadata import PackageNotFoundError, version

    found = {"bertctl": __version__, "python": platform.python_version()}
    for package in ("torch", "stable-baselines3", "sb3-contrib", "gymnasium", "pybullet", "optuna", "numpy"):
        try:
            found[package] = version(package)
        except PackageNotFoundError:
            found[package] = "missing"
    return found
