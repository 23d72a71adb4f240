"""``bertctl calibrate``: system identification of the simulated robot as an Optuna study.

A calibration searches the robot model's physical parameters (``bertctl.core.model``) so that
simulated trials reproduce a target file's features (``bertctl.core.calibration_targets``):
each trial builds the base model with sampled parameters, runs every target's gait on it and
stores each feature's simulated value on the trial (``bertctl.calibrate.fit_trial``). The study
lives in the same storage as the optimization studies, so ``bertctl studies`` lists it and
optuna-dashboard shows its trials; its provenance holds the target file and the base model.

``--trials N`` counts finished trials (complete or pruned) in the study; a study that exists is
continued only with ``--resume``, against the same target file, base model and seed. The best
trial's model is written with ``out`` (``models/NAME.toml``), and with ``params_out`` the gait
parameters it identified (a target file's ``[nuisance]``) as parameter-set files in that folder;
``export_model`` writes both from a finished study without running anything.
"""

from __future__ import annotations

import logging
import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from bertctl import defaults
from bertctl.calibrate.calibrate_workers import CALIBRATION_SAMPLERS, CalibrationSpec, finished_count, run_trials
from bertctl.calibrate.fit_trial import (
    FAILURE_ATTR,
    FEATURE_PREFIX,
    GAITS_ATTR,
    MODEL_ATTR,
    base_result,
    base_values,
    gait_parameters,
)
from bertctl.calibrate.summary import (
    CALIBRATION_ATTR,
    CalibrationSummary,
    best_trial,
    calibration_config,
    summarize,
    write_calibrated_model,
    write_identified_param_sets,
)
from bertctl.core.calibration_targets import CalibrationTargets, load_targets
from bertctl.core.interrupt import deferred_interrupts
from bertctl.core.model import ENGINES, RobotModel, load_model
from bertctl.errors import ConfigError, InterruptError, StudyError, UnknownNameError
from bertctl.optimize.objective import MAX_SEED, sampler_seed
from bertctl.robot.factory import robot_description
from bertctl.study.metadata import record_invocation, study_config
from bertctl.study.optuna_study import BASELINE_ATTR, check_study_name, reap_dead_trials
from bertctl.study.storage import display_url, opened_storage, resolve_storage_url

if TYPE_CHECKING:
    import optuna
    from optuna.storages import RDBStorage

__all__ = ["METRIC_NAME", "CalibrateRequest", "CalibrationProgress", "calibrate", "export_model"]

log = logging.getLogger(__name__)
METRIC_NAME = "calibration_error"
START_ATTR = "start_from"  # on a trial queued by --start-from: the model file it came from
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}")


@dataclass(frozen=True)
class CalibrateRequest:
    """What ``bertctl calibrate`` was asked to do (``seed`` None: the study's, 0 for a new one).

    ``sampler``: ``tpe`` (multivariate TPE, to fit) or ``random`` (uniform over the search ranges:
    a survey of what the model family can do, every model an unbiased draw). It holds for this
    invocation's trials, is recorded with it, and may differ between invocations of one study.
    ``params_out``: a folder for the identified gait parameters' parameter-set files.
    ``start_from``: a model file (an earlier fit, say) whose values of the searched parameters
    are this invocation's first trial, queued before the sampler's (its nuisance parameters: each
    set's own values); every value must lie inside its range. ``engine``: the physics engine the
    base model runs on (None: its own).
    """

    targets: str
    trials: int = defaults.CALIBRATE_TRIALS
    storage: str | None = None
    study: str | None = None
    seed: int | None = None
    n_jobs: int = defaults.CALIBRATE_N_JOBS
    resume: bool = False
    out: str | None = None
    command_line: str = ""
    sampler: str = defaults.CALIBRATE_SAMPLER
    params_out: str | None = None
    start_from: str | None = None
    engine: str | None = None

    def __post_init__(self) -> None:
        if self.engine is not None and self.engine not in ENGINES:
            raise UnknownNameError(f"unknown engine {self.engine!r}; known: {', '.join(ENGINES)}")
        if self.sampler not in CALIBRATION_SAMPLERS:
            raise UnknownNameError(f"unknown sampler {self.sampler!r}; known: {', '.join(CALIBRATION_SAMPLERS)}")
        if self.trials < 1:
            raise ConfigError(f"--trials must be at least 1, got {self.trials}")
        if not 1 <= self.n_jobs <= 64:
            raise ConfigError(f"--n-jobs must be between 1 and 64, got {self.n_jobs}")
        if self.seed is not None and not 0 <= self.seed <= MAX_SEED:
            raise ConfigError(f"--seed must be in 0..{MAX_SEED}, got {self.seed}")
        check_study_name(self.study)
        if not _NAME.fullmatch(self.study_name):
            raise ConfigError(f"--study {self.study_name[:40]!r}: use letters, digits, '.', '_' and '-' (at most 100)")
        if self.out is not None:
            check_model_path(self.out)
        if self.params_out is not None and not Path(self.params_out).is_dir():
            raise ConfigError(f"--params-out {self.params_out}: no such folder")

    @property
    def study_name(self) -> str:
        """``--study``, or ``calibration-<target file's stem>`` (``-<engine>`` after it for an
        engine other than PyBullet, so that each engine's fit is a study of its own)."""
        if self.study is not None:
            return self.study
        suffix = f"-{self.engine}" if self.engine not in (None, ENGINES[0]) else ""
        return f"calibration-{Path(self.targets).stem}{suffix}"


@dataclass(frozen=True)
class CalibrationProgress:
    """The study's state after a trial finished (for progress bars)."""

    finished: int
    target: int
    best_value: float | None
    base_value: float | None


def check_model_path(path: str | Path) -> Path:
    """A model file to write: ``NAME.toml`` in a folder that exists.

    Raises:
        ConfigError: otherwise (before anything runs).
    """
    path = Path(path)
    if path.suffix != ".toml":
        raise ConfigError(f"--out {path}: a model file ends in .toml (models/NAME.toml)")
    if not path.parent.is_dir():
        raise ConfigError(f"--out {path}: folder {path.parent} does not exist")
    return path


def calibrate(
    request: CalibrateRequest, on_progress: Callable[[CalibrationProgress], None] | None = None
) -> CalibrationSummary:
    """Run (or, with ``resume``, continue) the calibration until the study holds
    ``request.trials`` finished trials; write the best trial's model to ``request.out``.

    Raises:
        ConfigError, UnknownNameError, StorageError, StudyError: bad input; nothing is stored.
        StorageFault: the storage failed while running.
        InterruptError: Ctrl-C or SIGTERM; finished trials are stored, ``summary`` is attached.
    """
    targets = load_targets(request.targets, request.engine)
    if request.params_out is not None and not targets.nuisance:
        raise ConfigError(f"--params-out: {targets.source} has no [nuisance] table, so no gait parameters to write")
    base = load_model(targets.model).with_engine(request.engine)
    first = _start_values(targets, request.start_from)  # checked before anything is stored
    url = resolve_storage_url(request.storage, must_exist=request.resume)
    start = time.perf_counter()
    with opened_storage(url, heartbeat=True, create=True) as storage:
        study, seed, reaped = _prepare_study(storage, request, targets, base)
        if first is not None:
            study.enqueue_trial(first, user_attrs={START_ATTR: request.start_from})
        base_error = calibration_config(study).get("base_result", {}).get("error")
        before = finished_count(study)
        spec = CalibrationSpec(
            url,
            request.study_name,
            targets,
            base,
            request.trials,
            sampler_seed(seed, len(study.get_trials(deepcopy=False))),
            seed,
            request.sampler,
        )
        interrupted = False
        try:
            with deferred_interrupts():  # Ctrl-C and SIGTERM stop at a safe point (core.interrupt)
                run_trials(spec, request.n_jobs, _reporter(request.trials, base_error, on_progress))
        except KeyboardInterrupt:
            interrupted = True
        model_path, param_paths = None, []
        if request.out is not None and not interrupted:
            model_path = str(write_calibrated_model(study, Path(request.out)))
        if request.params_out is not None and not interrupted:
            param_paths = [
                str(p) for p in write_identified_param_sets(study, display_url(url), Path(request.params_out))
            ]
        summary = summarize(
            study,
            display_url(url),
            request.trials,
            before,
            reaped_trials=reaped,
            interrupted=interrupted,
            wall_s=time.perf_counter() - start,
            model_path=model_path,
            param_paths=param_paths,
        )
    if interrupted:
        error = InterruptError(f"interrupted; {summary.finished} finished trials are stored in {summary.storage}")
        error.summary = summary  # type: ignore[attr-defined]
        raise error
    return summary


def export_model(request: CalibrateRequest) -> CalibrationSummary:
    """Write the best trial's model of a stored calibration study to ``request.out`` and its
    identified gait parameters into ``request.params_out``; runs nothing.

    Raises:
        ConfigError: neither ``out`` nor ``params_out``; ``params_out`` for a study without
            nuisance parameters.
        StorageError, StudyError: no such storage or study, not a calibration study, no finished trial.
    """
    if request.out is None and request.params_out is None:
        raise ConfigError(
            "--export-only writes a model or gait parameters: give --out models/NAME.toml or --params-out"
        )
    from bertctl.study.optuna_study import load_existing_study

    url = resolve_storage_url(request.storage, must_exist=True)
    with opened_storage(url, heartbeat=False, create=False) as storage:
        study = load_existing_study(storage, request.study_name)
        calibration_config(study)
        shown = display_url(url)
        param_paths = []
        if request.params_out is not None:  # first: it refuses a study without nuisance parameters
            param_paths = [str(p) for p in write_identified_param_sets(study, shown, Path(request.params_out))]
        path = write_calibrated_model(study, Path(request.out)) if request.out is not None else None
        done = finished_count(study)
        model_path = str(path) if path is not None else None
        return summarize(study, shown, done, done, model_path=model_path, param_paths=param_paths)


def _prepare_study(
    storage: RDBStorage, request: CalibrateRequest, targets: CalibrationTargets, base: RobotModel
) -> tuple[Any, int, list[int]]:
    """The study, created (minimising) or, with ``resume``, loaded and checked; returns it, the
    trials' seed and the trials of dead workers reaped.

    Raises:
        StudyError: a new study's name is taken, or a resumed one is missing or was started
            against another target file, base model or seed.
    """
    import optuna

    from bertctl.study.optuna_access import study_names
    from bertctl.study.optuna_study import load_existing_study

    name = request.study_name
    # names from the studies table alone, and a study with a row Optuna cannot decode refused in one line
    study = load_existing_study(storage, name) if name in study_names(storage) else None
    # a study a crash left between creating it and storing its configuration is made anew
    exists = study is not None and not _half_made(study)
    if exists and not request.resume:
        raise StudyError(f"study {name!r} exists: continue it with --resume, or name another with --study")
    if request.resume and not exists:
        raise StudyError(f"no calibration study {name!r} to resume in this storage")
    if exists:
        seed = _check_resumable(study, request, targets, base)
        record_invocation(study, request.command_line, None, _details(request, seed))
        return study, seed, reap_dead_trials(study)
    seed = request.seed if request.seed is not None else 0
    base_score = base_result(targets, base, seed)  # before anything is stored
    study = optuna.create_study(study_name=name, storage=storage, direction="minimize", load_if_exists=True)
    study.set_user_attr(CALIBRATION_ATTR, targets.name)
    _set_metric_name(study)
    config = {
        "kind": "calibration",
        "targets": targets.as_dict(),
        "targets_file": targets.text,
        "base_model": base.as_dict(),
        "base_result": base_score,
        "study_seed": seed,
        "robot": robot_description(base),
    }
    record_invocation(study, request.command_line, config, _details(request, seed))
    _add_base_trial(study, targets, base, base_score)
    return study, seed, []


def _half_made(study: optuna.Study) -> bool:
    """A minimising study without trials or a configuration: what a crash right after
    ``create_study`` leaves (it could be neither resumed nor made again)."""
    import optuna

    return study.direction == optuna.study.StudyDirection.MINIMIZE and not study.trials and not study_config(study)


def _check_resumable(
    study: optuna.Study, request: CalibrateRequest, targets: CalibrationTargets, base: RobotModel
) -> int:
    config = calibration_config(study)
    name = study.study_name
    if not targets.reads_as(config.get("targets_file")):
        raise StudyError(
            f"{targets.source} is not the target file study {name!r} was started with; "
            "start a new study (--study) for new targets"
        )
    if config.get("base_model") != base.as_dict():
        raise StudyError(f"model {base.name} changed since study {name!r} was started; start a new study (--study)")
    seed = int(config["study_seed"])
    if request.seed is not None and request.seed != seed:
        raise StudyError(f"study {name!r} runs with --seed {seed}, not {request.seed}")
    return seed


def _details(request: CalibrateRequest, seed: int) -> dict[str, Any]:
    return {
        "trials": request.trials,
        "n_jobs": request.n_jobs,
        "seed": seed,
        "resume": request.resume,
        "sampler": request.sampler,
    }


def _set_metric_name(study: optuna.Study) -> None:
    import warnings

    import optuna

    with warnings.catch_warnings():  # "experimental" since Optuna 3.2
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        study.set_metric_names([METRIC_NAME])


def _start_values(targets: CalibrationTargets, start_from: str | None) -> dict[str, float] | None:
    """The searched (and nuisance) values ``--start-from``'s model gives, or None without it.

    Raises:
        ConfigError, UnknownNameError: no such model, or one of its values outside its range.
    """
    if start_from is None:
        return None
    model = load_model(start_from)
    values = base_values(targets, model)
    if values is None:
        outside = [
            f"{p.name} {getattr(model, p.model_names[0]):.6g} (range {p.low:g}-{p.high:g})"
            for p in targets.searched
            if not p.low <= getattr(model, p.model_names[0]) <= p.high
        ]
        detail = f": {outside[0]}" if outside else ": its shared parameters differ"
        raise ConfigError(f"--start-from {start_from}: the model lies outside the search ranges{detail}")
    return values


def _add_base_trial(study: optuna.Study, targets: CalibrationTargets, base: RobotModel, result: dict[str, Any]) -> None:
    """The base model as the study's first trial, already scored (``result``): TPE starts from
    it and every later trial is compared with it. Left out where the base model lies outside
    the search ranges."""
    import optuna
    from optuna.trial import TrialState

    values = base_values(targets, base)
    if values is None:
        log.info("the base model lies outside the search ranges: it is not a trial")
        return
    distributions = {p.name: optuna.distributions.FloatDistribution(p.low, p.high, log=p.log) for p in targets.searched}
    distributions.update(
        {p.search_name: optuna.distributions.FloatDistribution(p.low, p.high) for p in targets.nuisance}
    )
    attrs: dict[str, Any] = {BASELINE_ATTR: True, MODEL_ATTR: targets.model_values(values)}
    if targets.nuisance:
        attrs[GAITS_ATTR] = gait_parameters(targets, {})
    if "failure" in result:
        state, value, attrs[FAILURE_ATTR] = TrialState.PRUNED, None, result["failure"]
    else:
        state, value = TrialState.COMPLETE, result["error"]
        attrs.update({f"{FEATURE_PREFIX}{label}": v for label, v in result["values"].items()})
        attrs.update(sim_s=result["sim_s"], sim_wall_s=result["wall_s"])
    trial = optuna.trial.create_trial(
        state=state, value=value, params=values, distributions=distributions, user_attrs=attrs
    )
    study.add_trial(trial)


def _reporter(
    target: int, base_error: float | None, on_progress: Callable[[CalibrationProgress], None] | None
) -> Callable[[Any], None]:
    def report(study: optuna.Study) -> None:
        if on_progress is None:
            return
        best = best_trial(study)
        value = best.value if best else None
        on_progress(CalibrationProgress(finished_count(study), target, value, base_error))

    return report
