"""A stored CPG run again (``bertctl simulate --trial N`` / ``--candidate best``): which trial, its
parameters and seed, the robot model it runs on, and whether it measured the stored value again.

A trial keeps all five parameters (``all_params``, the fixed ones included) and the seed of its
noise (``sim_seed``) in its user attributes: with both, ``bertctl simulate --study S --trial N``
runs the trial again and, on the same model, measures the same value. The study's provenance
holds the robot description it was optimized with, its robot model included: a replay runs on
that model unless told otherwise (``TrialReplay.on``), and ``robot_changes`` says what differs.
A stored RL policy run again is ``bertctl.rl.replay``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from bertctl import defaults
from bertctl.core.model import LEGACY_MODEL, RobotModel, load_model
from bertctl.errors import ConfigError, StudyError
from bertctl.robot.simulation import SimulationRequest, simulate_trial
from bertctl.robot.trial import TrialResult
from bertctl.study.sessions import session_scope
from bertctl.study.storage import opened_storage
from bertctl.study.stored_trial import BEST, all_params, bertctl_study, finished_trial, most_reliable_trial

if TYPE_CHECKING:
    import optuna
    from optuna.storages import RDBStorage

__all__ = [
    "ReplayRequest",
    "ReplayedTrial",
    "TrialReplay",
    "candidate_replay",
    "description_changes",
    "replay_trial",
    "trial_replay",
]


@dataclass(frozen=True)
class TrialReplay:
    """A stored CPG to run again, and what its run measured.

    Attributes:
        study: the study's name.
        gait: the study's gait.
        trial_number: the trial the parameters are from.
        params: all five parameters.
        seed: the seed that reproduces ``value`` (None: a trial stored before bertctl kept it).
        value: the stored objective value to compare the replay with (None if none stored).
        value_of: what ``value`` is (``trial 12``, ``episode 0 of trial-12's evaluation``).
        backend: where the trial ran (``sim``, ``hardware``, ``fake``; None if not stored).
        robot_changes: the parts of the robot description that differ from the study's
            (``actuator.stiffness_nm_per_rad``, ``model.friction_fr``, ...) on the model the
            replay runs on; empty if none, or if the study stored none.
        model: the robot model the study was optimized on (``nominal`` for a study optimized
            before bertctl stored models), which the replay runs on unless told otherwise.
        rigid: whether the study's joints were rigid (the no-spring ablation).
        stored_robot: the robot description the study stored (None if none).
    """

    study: str
    gait: str
    trial_number: int
    params: dict[str, float]
    seed: int | None
    value: float | None
    value_of: str
    backend: str | None
    robot_changes: list[str] = field(default_factory=list)
    model: RobotModel = field(default_factory=RobotModel)
    rigid: bool = False
    stored_robot: dict[str, Any] | None = None

    def on(self, model: RobotModel, rigid: bool) -> TrialReplay:
        """This replay run on ``model`` (rigid joints with ``rigid``): its ``robot_changes`` say
        what differs from the study's description there."""
        return replace(self, robot_changes=description_changes(self.stored_robot, model, rigid))

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-able data."""
        return {
            "study": self.study,
            "trial": self.trial_number,
            "seed": self.seed,
            "stored_value": self.value,
            "value_of": self.value_of,
            "backend": self.backend,
            "study_model": self.model.name,
            "robot_changes": self.robot_changes,
        }


def trial_replay(storage_url: str | None, study_name: str | None, trial_number: int) -> TrialReplay:
    """Trial ``trial_number``'s parameters (all five), its seed and its value.

    Raises:
        StorageError: missing or broken storage.
        StudyError: no such study (or several and none named), one not made by bertctl
            optimize, no such trial, or a trial that did not finish.
    """
    with opened_storage(storage_url, must_exist=True, heartbeat=False, create=False) as storage:
        study, gait = bertctl_study(storage, study_name)
        trial = finished_trial(study, trial_number)
        return TrialReplay(
            study=study.study_name,
            gait=gait.name,
            trial_number=trial.number,
            params=all_params(gait, trial),
            seed=trial.user_attrs.get("sim_seed"),
            value=trial.value,
            value_of=f"trial {trial.number}",
            backend=trial.user_attrs.get("backend"),
            **_study_robot(study),
        )


def candidate_replay(storage_url: str | None, study_name: str | None, candidate: str) -> TrialReplay:
    """Evaluate's most reliable candidate (``candidate`` ``best``), with the seed and value of its
    first stored evaluation episode.

    Raises:
        ConfigError: a candidate other than ``best``.
        StorageError: missing or broken storage.
        StudyError: no such study, or one not evaluated yet.
    """
    if candidate != BEST:
        raise ConfigError(f"--candidate takes {BEST} (evaluate's most reliable candidate), got {candidate!r}")
    with opened_storage(storage_url, must_exist=True, heartbeat=False, create=False) as storage:
        study, gait = bertctl_study(storage, study_name)
        number = most_reliable_trial(study)
        if number is None:
            raise StudyError(f"study {study.study_name!r} has no evaluated candidates; run bertctl evaluate first")
        trial = finished_trial(study, number)
        name = f"trial-{number}"
        index, seed, value, backend = _first_episode(storage, study.study_name, name)
        return TrialReplay(
            study=study.study_name,
            gait=gait.name,
            trial_number=number,
            params=all_params(gait, trial),
            seed=seed,
            value=value,
            value_of=f"episode {index} of {name}'s evaluation",
            backend=backend,
            **_study_robot(study),
        )


def _first_episode(
    storage: RDBStorage, study_name: str, candidate: str
) -> tuple[int, int | None, float | None, str | None]:
    """(index, seed, objective, backend) of the candidate's first nominal evaluation episode;
    (0, None, None, None) if it has none."""
    import sqlalchemy as sa

    from bertctl.study.schema import Episode, episodes_of

    if not sa.inspect(storage.engine).has_table(Episode.__tablename__):
        return 0, None, None, None
    with session_scope(storage.engine) as session:
        rows = episodes_of(session, study_name, candidate)
        if not rows:
            return 0, None, None, None
        first = min(rows, key=lambda e: e.episode_index)
        return first.episode_index, first.seed, first.objective, first.backend


def description_changes(stored: Any, model: RobotModel, rigid: bool) -> list[str]:
    """The dotted names of ``stored`` (a stored robot description) that differ from the
    description of ``model`` now; empty if ``stored`` is None. A description stored before
    bertctl stored models is compared as if it named ``nominal``."""
    from bertctl.robot.factory import robot_description

    if not isinstance(stored, dict):
        return []
    if "model" not in stored:
        stored = {**stored, "model": load_model(LEGACY_MODEL).as_dict()}
    now = json.loads(json.dumps(robot_description(model, rigid=rigid)))  # tuples as lists, as stored
    return [name for name in _differences(stored, now) if name != "model.description"]  # words, not physics


def _study_robot(study: optuna.Study) -> dict[str, Any]:
    """The ``TrialReplay`` fields of the study's robot: its model, joints, stored description,
    and what differs from that description on the study's own model now."""
    from bertctl.study.metadata import study_config, study_model

    model, rigid = study_model(study) or (load_model(LEGACY_MODEL), False)
    stored = study_config(study).get("robot")
    stored = stored if isinstance(stored, dict) else None
    return {
        "model": model,
        "rigid": rigid,
        "stored_robot": stored,
        "robot_changes": description_changes(stored, model, rigid),
    }


def _differences(stored: Any, now: Any, prefix: str = "") -> list[str]:
    if not (isinstance(stored, dict) and isinstance(now, dict)):
        return [] if stored == now else [prefix or "robot"]
    found = []
    for key in sorted(set(stored) | set(now)):
        found += _differences(stored.get(key), now.get(key), f"{prefix}{key}" if not prefix else f"{prefix}.{key}")
    return found


@dataclass(frozen=True)
class ReplayRequest:
    """What ``simulate --trial N`` or ``--candidate best`` asks: a stored CPG of ``study`` in
    ``storage``, run again.

    ``gait``, where given, must be the study's; ``overrides`` replace some of the stored
    parameters; ``seed`` None: the stored trial's seed; ``model`` None: the study's model, with
    ``stiffness_nm_per_rad`` on top (the study's rigid joints are kept unless a stiffness or
    ``rigid`` is given); ``engine`` None: the model's. The rest is ``SimulationRequest``'s.
    """

    trial: int | None = None
    candidate: str | None = None
    study: str | None = None
    storage: str | None = None
    gait: str | None = None
    overrides: dict[str, float] = field(default_factory=dict)
    seed: int | None = None
    model: RobotModel | None = None
    engine: str | None = None
    stiffness_nm_per_rad: float | None = None
    rigid: bool = False
    seconds: float = defaults.SIMULATE_SECONDS
    deterministic: bool = False
    urdf_path: Path | None = None
    record: bool = False
    video: Path | None = None
    gui: bool = False

    def __post_init__(self) -> None:
        if self.trial is not None and self.candidate is not None:
            raise ConfigError("give --trial N or --candidate best, not both")
        if self.trial is None and self.candidate is None:
            raise ConfigError("name the stored CPG to replay: --trial N or --candidate best")


@dataclass(frozen=True)
class ReplayedTrial:
    """The trial run again, what it replayed, and the robot model it ran on.

    Attributes:
        trial: the trial's result.
        replay: the stored CPG, its ``robot_changes`` those on ``model``.
        model: the robot model the trial ran on.
        warnings: why the replay may not measure the stored value (another backend, another
            robot description, no stored seed); empty if none.
    """

    trial: TrialResult
    replay: TrialReplay
    model: RobotModel
    warnings: list[str]

    @property
    def same_value(self) -> bool:
        """Whether the trial measured the stored value, exactly."""
        return self.trial.objective == self.replay.value


def replay_trial(request: ReplayRequest) -> ReplayedTrial:
    """Read the stored CPG ``request`` names and run its trial again.

    Raises:
        ConfigError: a GAIT other than the study's, a candidate other than ``best``, or what
            ``simulate_trial`` refuses.
        StorageError: missing or broken storage.
        StudyError: no such study, trial or evaluated candidate, or a trial that did not finish.
        UnknownNameError: no such model.
    """
    if request.trial is not None:
        replay = trial_replay(request.storage, request.study, request.trial)
    else:
        replay = candidate_replay(request.storage, request.study, request.candidate or "")
    if request.gait is not None and request.gait != replay.gait:
        raise ConfigError(f"study {replay.study!r} optimizes {replay.gait}, not {request.gait}")
    model, rigid = _replay_model(request, replay)
    replay = replay.on(model, rigid)
    simulation = SimulationRequest(
        gait=replay.gait,
        overrides={**replay.params, **request.overrides},
        seconds=request.seconds,
        seed=_replay_seed(request.seed, replay),
        deterministic=request.deterministic,
        rigid=rigid,
        model=model,
        urdf_path=request.urdf_path,
        record=request.record,
        video=request.video,
        gui=request.gui,
    )
    return ReplayedTrial(simulate_trial(simulation), replay, model, _warnings(replay))


def _replay_model(request: ReplayRequest, replay: TrialReplay) -> tuple[RobotModel, bool]:
    """The robot model the replay runs on, and whether its joints are rigid: ``--model``'s, else
    the study's; ``--engine`` and ``--stiffness`` on top (the study's rigid joints kept unless it
    says otherwise). Another engine is a sim-to-sim replay: the warnings name ``model.engine``."""
    chosen = (request.model or replay.model).with_engine(request.engine)
    rigid = request.rigid
    if request.stiffness_nm_per_rad is not None:
        chosen = chosen.with_parameters({"stiffness_nm_per_rad": request.stiffness_nm_per_rad})
    elif not rigid:
        rigid = replay.rigid
    return chosen, rigid


def _replay_seed(seed: int | None, replay: TrialReplay) -> int:
    """``--seed``, else the stored trial's seed, else simulate's default."""
    if seed is not None:
        return seed
    return replay.seed if replay.seed is not None else defaults.SIMULATE_SEED


def _warnings(replay: TrialReplay) -> list[str]:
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
