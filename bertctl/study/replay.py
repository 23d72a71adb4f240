"""What replaying or exporting a stored CPG needs: a trial's parameters and seed, evaluate's most
reliable candidate, and the parameter set ``bertctl export`` writes.

A trial keeps all five parameters (``all_params``, the fixed ones included) and the seed of its
noise (``sim_seed``) in its user attributes: with both, ``bertctl simulate --study S --trial N``
runs the trial again and, on the same model, measures the same value. The study's provenance
holds the robot description it was optimized with, its robot model included: a replay runs on
that model unless told otherwise (``TrialReplay.on``), and ``robot_changes`` says what differs.
"""

from __future__ import annotations

import datetime as dt
import json
from dataclasses import dataclass, field, replace
from typing import Any

from bertctl import __version__
from bertctl.core.config import GaitConfig, load_gait
from bertctl.core.cpg import CpgParams
from bertctl.core.model import LEGACY_MODEL, RobotModel, load_model
from bertctl.core.param_set import ParamSet
from bertctl.errors import ConfigError, StudyError
from bertctl.study.sessions import session_scope
from bertctl.study.storage import display_url, opened_storage, resolve_storage_url

__all__ = [
    "BEST",
    "TrialReplay",
    "candidate_replay",
    "description_changes",
    "export_param_set",
    "robot_changes",
    "trial_replay",
]

BEST = "best"  # evaluate's most reliable candidate (export: else Optuna's best trial)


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
        study, gait = _bertctl_study(storage, study_name)
        trial = _finished_trial(study, trial_number)
        return TrialReplay(
            study=study.study_name,
            gait=gait.name,
            trial_number=trial.number,
            params=_all_params(gait, trial),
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
        study, gait = _bertctl_study(storage, study_name)
        number = _most_reliable_trial(study)
        if number is None:
            raise StudyError(f"study {study.study_name!r} has no evaluated candidates; run bertctl evaluate first")
        trial = _finished_trial(study, number)
        name = f"trial-{number}"
        index, seed, value, backend = _first_episode(storage, study.study_name, name)
        return TrialReplay(
            study=study.study_name,
            gait=gait.name,
            trial_number=number,
            params=_all_params(gait, trial),
            seed=seed,
            value=value,
            value_of=f"episode {index} of {name}'s evaluation",
            backend=backend,
            **_study_robot(study),
        )


def _first_episode(storage: Any, study_name: str, candidate: str) -> tuple[int, int | None, float | None, str | None]:
    """(index, seed, objective, backend) of the candidate's first nominal evaluation episode;
    (0, None, None, None) if it has none."""
    import sqlalchemy as sa

    from bertctl.study.tables import Episode, episodes_of

    if not sa.inspect(storage.engine).has_table(Episode.__tablename__):
        return 0, None, None, None
    with session_scope(storage.engine) as session:
        rows = episodes_of(session, study_name, candidate)
        if not rows:
            return 0, None, None, None
        first = min(rows, key=lambda e: e.episode_index)
        return first.episode_index, first.seed, first.objective, first.backend


def export_param_set(
    storage_url: str | None, study_name: str | None, trial: int | str, name: str | None = None
) -> ParamSet:
    """The parameter set of trial ``trial`` (or ``best``: evaluate's most reliable candidate, else
    Optuna's best trial), with its provenance: study, storage (no password), trial, value,
    evaluation statistics if evaluated, bertctl version and date. Default name:
    ``<gait>-<study>-trial<N>``.

    Raises:
        ConfigError: a bad name, or ``trial`` neither a number nor ``best``.
        StorageError: missing or broken storage.
        StudyError: no such study, no such trial, a trial that did not finish, no finished trial.
    """
    url = resolve_storage_url(storage_url, must_exist=True)
    with opened_storage(url, must_exist=True, heartbeat=False, create=False) as storage:
        study, gait = _bertctl_study(storage, study_name)
        number, chosen_by = _chosen_trial(study, trial)
        finished = _finished_trial(study, number)
        provenance = {
            "study": study.study_name,
            "storage": display_url(url),
            "trial": number,
            "value": finished.value,
            "metric": gait.metric_name,
            "sim_seed": finished.user_attrs.get("sim_seed"),
            "chosen_by": chosen_by,
            "evaluation": _evaluation(storage, study, finished),
            "bertctl_version": __version__,
            "created_at": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        }
        params = CpgParams.from_mapping(_all_params(gait, finished))
        default = f"{gait.name}-{study.study_name}-trial{number}"
        return ParamSet(gait.name, name or default, params, provenance)


def robot_changes(study: Any, model: RobotModel | None = None, rigid: bool | None = None) -> list[str]:
    """The parts of the robot description (``robot_description``) of ``model`` (default: the
    study's own, ``study_model``) that differ from the one the study was last optimized with, as
    dotted names; empty if none or if the study stored none."""
    from bertctl.study.metadata import study_config, study_model

    own, own_rigid = study_model(study) or (load_model(LEGACY_MODEL), False)
    stored = study_config(study).get("robot")
    return description_changes(stored, model or own, own_rigid if rigid is None else rigid)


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


def _study_robot(study: Any) -> dict[str, Any]:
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


def _bertctl_study(storage: Any, study_name: str | None) -> tuple[Any, GaitConfig]:
    from bertctl.study.optuna_study import GAIT_ATTR, load_existing_study, pick_study

    study = load_existing_study(storage, pick_study(storage, study_name))
    gait = study.user_attrs.get(GAIT_ATTR)
    if gait is None:
        raise StudyError(f"study {study.study_name!r} was not made by bertctl optimize")
    return study, load_gait(gait)


def _finished_trial(study: Any, number: int) -> Any:
    from optuna.trial import TrialState

    trials = study.get_trials(deepcopy=False)
    trial = next((t for t in trials if t.number == number), None)
    if trial is None:
        span = f"its trials are 0-{len(trials) - 1}" if trials else "it has no trials"
        raise StudyError(f"study {study.study_name!r} has no trial {number}; {span}")
    if trial.state != TrialState.COMPLETE:
        raise StudyError(
            f"trial {number} of study {study.study_name!r} did not finish ({trial.state.name.lower()}): "
            "it has no value to replay"
        )
    return trial


def _all_params(gait: GaitConfig, trial: Any) -> dict[str, float]:
    """All five parameters: ``all_params`` (older trials: the searched ones over the hand-tuned)."""
    return {**gait.hand_tuned.as_dict(), **trial.user_attrs.get("all_params", trial.params)}


def _most_reliable_trial(study: Any) -> int | None:
    from bertctl.study.metadata import optimized_cpg

    number = (optimized_cpg(study) or {}).get("trial_number")
    return int(number) if number is not None else None


def _chosen_trial(study: Any, trial: int | str) -> tuple[int, str]:
    """The trial number ``--trial`` names, and how it was chosen."""
    from bertctl.study.metadata import optimized_cpg

    if isinstance(trial, int):
        return trial, "trial number"
    if trial != BEST:
        raise ConfigError(f"--trial takes a trial number or {BEST}, got {trial!r}")
    optimized = optimized_cpg(study) or {}
    if optimized.get("trial_number") is not None:
        episodes = optimized.get("episodes", "?")
        return int(optimized["trial_number"]), f"most reliable (bertctl evaluate, mean of {episodes} episodes)"
    from optuna.trial import TrialState

    finished = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if not finished:
        raise StudyError(f"study {study.study_name!r} has no finished trial")
    best = max(finished, key=lambda t: t.value)
    return best.number, "best trial (one episode; bertctl evaluate finds a more reliable one)"


def _evaluation(storage: Any, study: Any, trial: Any) -> dict[str, Any] | None:
    """The trial's nominal evaluate episodes, summarized (None if it has none)."""
    import sqlalchemy as sa

    from bertctl.study.episodes import candidate_stats
    from bertctl.study.tables import Episode

    if not sa.inspect(storage.engine).has_table(Episode.__tablename__):
        return None
    name = f"trial-{trial.number}"
    with session_scope(storage.engine) as session:
        stats = candidate_stats(session, study.study_name, name, trial.number, {}, trial.value)
    if stats.objective.n == 0:
        return None
    return {
        "candidate": name,
        "episodes": stats.objective.n,
        "objective_mean": stats.objective.mean,
        "objective_low": stats.objective.low,
        "objective_high": stats.objective.high,
        "speed_mps_mean": stats.speed_mps.mean,
        "falls": stats.falls,
        "most_reliable": _most_reliable_trial(study) == trial.number,
    }
