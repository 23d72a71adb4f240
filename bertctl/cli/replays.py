"""What ``simulate`` adds to run a stored CPG or policy again: which stored one the options name,
the robot model it runs on, and the lines that say what ran and whether it measured the stored
value again."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from bertctl.core.param_set import ParamSet
from bertctl.errors import ConfigError

if TYPE_CHECKING:
    from bertctl.core.model import RobotModel
    from bertctl.study.replay import TrialReplay

__all__ = [
    "check_run_options",
    "replay_lines",
    "replay_model",
    "replay_seed",
    "replay_warnings",
    "replayed_gait",
    "stored_replay",
]

MISSING_GAIT = (
    "Missing argument 'GAIT': name a gait, or run a stored one with --trial N, --candidate best, "
    "--run RUN or --params FILE.toml"
)


def stored_replay(
    storage: str | None, study: str | None, trial: int | None, candidate: str | None, params: str | ParamSet | None
) -> TrialReplay | None:
    """The stored trial (``--trial``) or candidate (``--candidate``) to replay; None without either.

    Raises:
        ConfigError: ``--study``/``--storage`` without either, both given, or with ``--params``.
        StorageError, StudyError: see ``bertctl.study.replay``.
    """
    from bertctl.study.replay import candidate_replay, trial_replay

    if trial is None and candidate is None:
        if study is not None or storage is not None:
            raise ConfigError("--study and --storage say where --trial N or --candidate best is read: give one")
        return None
    if trial is not None and candidate is not None:
        raise ConfigError("give --trial N or --candidate best, not both")
    if params is not None:
        raise ConfigError("--params and --trial/--candidate both choose the parameters: give one of them")
    if trial is not None:
        return trial_replay(storage, study, trial)
    return candidate_replay(storage, study, candidate or "")


def replayed_gait(gait: str | None, replay: TrialReplay | None, params: str | ParamSet | None) -> str:
    """The gait to simulate: GAIT, else the stored trial's or the parameter file's.

    Raises:
        ConfigError: none of them, or a GAIT other than the stored trial's.
    """
    if replay is not None:
        if gait is not None and gait != replay.gait:
            raise ConfigError(f"study {replay.study!r} optimizes {replay.gait}, not {gait}")
        return replay.gait
    if gait is not None:
        return gait
    if isinstance(params, ParamSet):
        return params.gait  # a file of another gait than GAIT is refused later
    raise ConfigError(MISSING_GAIT)


# What shapes a CPG trial, by ``simulate``'s parameter name: ``--run`` takes none of them.
_NOT_FOR_RUN = {
    "param": "--param",
    "params": "--params",
    "study": "--study",
    "trial": "--trial",
    "candidate": "--candidate",
    "deterministic": "--deterministic",
    "model": "--model",
    "stiffness": "--stiffness",
    "urdf": "--urdf",
    "trajectory_path": "--save-trajectory",
}


def check_run_options(options: dict[str, Any], *, default_seconds: float) -> None:
    """``--run`` replays a policy as it trained: refuse the options (``simulate``'s arguments, by
    name) that shape a CPG trial.

    Raises:
        ConfigError: the first such option given.
    """
    given = [flag for name, flag in _NOT_FOR_RUN.items() if options[name] not in (None, False, [])]
    if options["seconds"] != default_seconds:
        given.append("--seconds")
    if given:
        raise ConfigError(f"{given[0]} does not apply to --run: the policy runs on the CPG and rules it trained with")


def replay_model(
    model: RobotModel | None, stiffness_nm_per_rad: float | None, rigid: bool, replay: TrialReplay | None
) -> tuple[RobotModel, bool]:
    """The robot model ``simulate`` runs on, and whether its joints are rigid: ``--model``'s, else
    the replayed study's, else the default; ``--stiffness`` on top (a replay keeps its study's
    rigid joints unless ``--stiffness`` says otherwise).

    Raises:
        ConfigError: a stiffness out of range.
    """
    from bertctl.core.model import load_model

    stored = replay.model if replay is not None else None
    chosen = model or stored or load_model()
    if stiffness_nm_per_rad is not None:
        chosen = chosen.with_parameters({"stiffness_nm_per_rad": stiffness_nm_per_rad})
    elif replay is not None and not rigid:
        rigid = replay.rigid
    return chosen, rigid


def replay_seed(seed: int | None, replay: TrialReplay | None, default: int) -> int:
    """``--seed``, else the stored trial's seed, else ``default``."""
    if seed is not None:
        return seed
    if replay is not None and replay.seed is not None:
        return replay.seed
    return default


def replay_warnings(replay: TrialReplay) -> list[str]:
    """Why the replay may not measure the stored value: another backend, model, or no seed."""
    warnings = []
    if replay.backend not in (None, "sim"):
        warnings.append(f"{replay.value_of} ran on the {replay.backend} backend; the replay runs on the PyBullet model")
    if replay.robot_changes:
        changed = ", ".join(replay.robot_changes[:4]) + (", ..." if len(replay.robot_changes) > 4 else "")
        warnings.append(f"the robot description differs from study {replay.study!r}'s ({changed})")
    if replay.seed is None:
        warnings.append(f"{replay.value_of} has no stored seed (stored before bertctl kept it)")
    return warnings


def replay_lines(replay: TrialReplay, result: dict[str, Any]) -> list[str]:
    """What was replayed, and whether it measured the stored value again."""
    lines = [f"replayed {replay.value_of} of study {replay.study!r} ({replay.gait}) on seed {result['seed']}"]
    if replay.value is None:
        return lines
    if result["objective"] == replay.value:
        lines.append(f"objective {result['objective']!r}: the stored value, exactly")
    else:
        lines.append(
            f"objective {result['objective']!r} differs from the stored {replay.value!r} "
            f"(by {result['objective'] - replay.value:+.3g})"
        )
    return lines
