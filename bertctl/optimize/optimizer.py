"""``bertctl optimize``: black-box optimization of a gait's five CPG parameters with Optuna.

The paper's first stage: each trial is one run of the robot with parameters proposed by the
sampler (TPE by default, multivariate), starting from the hand-tuned gait, which is enqueued as
the first trial. Trials are stored in Optuna's RDB storage as they finish; ``--trials N`` counts
finished trials in the study, so running the command again resumes it.

Several processes share one study: ``n_jobs`` spawns local workers (the parent creates the
schema and the study first; concurrent creation races on SQLite), and several ``bertctl
optimize`` commands on several machines can share a PostgreSQL URL. One trial (seeds, sampler,
objective) is ``bertctl.optimize.objective``; the processes that run trials are
``bertctl.optimize.optimize_workers``.
"""

from __future__ import annotations

import logging
import re
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

from bertctl import defaults
from bertctl.core.config import GaitConfig, load_gait
from bertctl.core.interrupt import deferred_interrupts
from bertctl.core.model import RobotModel, load_model
from bertctl.errors import ConfigError, InterruptError, UnknownNameError
from bertctl.hardware.protocol import DriverLostError, parse_address
from bertctl.optimize.objective import MAX_SEED, SAMPLERS, sampler_seed, trial_seed
from bertctl.optimize.optimize_workers import (
    WorkerSpec,
    drain_waiting,
    run_parallel,
    run_worker,
    state_counts,
)
from bertctl.robot.factory import BACKENDS, check_backend, robot_description
from bertctl.study.metadata import check_model, provenance, record_invocation, study_model
from bertctl.study.optuna_study import (
    BASELINE_ATTR,
    check_study_name,
    create_or_load_study,
    reap_dead_trials,
    retry_faulted_trials,
)
from bertctl.study.storage import display_url, opened_storage, resolve_storage_url

if TYPE_CHECKING:
    import optuna
    from optuna.storages import RDBStorage
    from optuna.trial import TrialState

__all__ = ["BACKENDS", "SAMPLERS", "OptimizeRequest", "OptimizeSummary", "Progress", "optimize", "trial_seed"]

log = logging.getLogger(__name__)
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}")


@dataclass(frozen=True)
class OptimizeRequest:
    """What ``bertctl optimize`` was asked to do."""

    gait: str
    trials: int
    storage: str | None = None
    study: str | None = None
    sampler: str = defaults.OPTIMIZE_SAMPLER
    seed: int = defaults.OPTIMIZE_SEED
    n_jobs: int = defaults.OPTIMIZE_N_JOBS
    backend: str = defaults.OPTIMIZE_BACKEND
    robot: str | None = None
    token: str | None = None
    command_line: str = ""
    model: RobotModel | None = None  # --model, resolved by the caller (None: the study's, else the default)
    stiffness_nm_per_rad: float | None = None  # --stiffness K: the model's spring stiffness
    rigid: bool = False  # --stiffness rigid: the no-spring ablation
    engine: str | None = None  # --engine: the model's physics engine (None: the model's own)

    def __post_init__(self) -> None:
        if self.stiffness_nm_per_rad is not None and self.rigid:
            raise ConfigError("--stiffness takes a stiffness or rigid, not both")
        self.requested_model()  # a stiffness out of range fails before anything is written
        if self.trials < 1:
            raise ConfigError(f"--trials must be at least 1, got {self.trials}")
        if self.sampler not in SAMPLERS:
            raise UnknownNameError(f"unknown sampler {self.sampler!r}; known: {', '.join(SAMPLERS)}")
        if not 1 <= self.n_jobs <= 64:
            raise ConfigError(f"--n-jobs must be between 1 and 64, got {self.n_jobs}")
        check_backend(self.backend, self.robot)
        if self.robot is not None:
            parse_address(self.robot)  # before anything is written
        if not 0 <= self.seed <= MAX_SEED:
            raise ConfigError(f"--seed must be in 0..{MAX_SEED}, got {self.seed}")
        check_study_name(self.study)
        if not _NAME.fullmatch(self.study_name):
            shown = repr(self.study_name) if len(self.study_name) <= 40 else f"{self.study_name[:40]!r}..."
            raise ConfigError(f"--study {shown}: use letters, digits, '.', '_' and '-' (at most 100)")
        if self.backend == "hardware" and self.n_jobs != 1:
            raise ConfigError("--backend hardware runs one trial at a time: there is one robot (--n-jobs 1)")

    @property
    def study_name(self) -> str:
        """The study's name: ``--study`` or, without one, the gait's (an empty one is refused)."""
        return self.gait if self.study is None else self.study

    def requested_model(self, base: RobotModel | None = None) -> RobotModel | None:
        """The robot model ``--model``, ``--stiffness K`` and ``--engine`` ask for, K and the
        engine set on ``--model``'s model or, without one, on ``base`` (the study's, else the
        default); None if none is given.

        Raises:
            ConfigError: K out of range.
            UnknownNameError: an unknown engine.
        """
        if self.model is None and self.stiffness_nm_per_rad is None and self.engine is None:
            return None
        model = (self.model if self.model is not None else (base or load_model())).with_engine(self.engine)
        if self.stiffness_nm_per_rad is None:
            return model
        return model.with_parameters({"stiffness_nm_per_rad": self.stiffness_nm_per_rad})

    @property
    def requested_rigid(self) -> bool | None:
        """Whether ``--stiffness`` asks for rigid joints (True) or springs (False); None if not given."""
        if self.rigid:
            return True
        return False if self.stiffness_nm_per_rad is not None else None


@dataclass(frozen=True)
class Progress:
    """The study's state after a trial finished (for progress bars)."""

    complete: int
    target: int
    best_value: float | None
    baseline_value: float | None


@dataclass
class OptimizeSummary:
    """Where a study stands at the end of ``optimize`` (also when interrupted)."""

    study: str
    storage: str
    gait: str
    objective: str
    target: int
    complete: int
    failed: int
    running: int
    waiting: int
    run_now: int
    best_trial: int | None
    best_value: float | None
    best_params: dict[str, float] = field(default_factory=dict)
    baseline_value: float | None = None
    reaped_trials: list[int] = field(default_factory=list)
    interrupted: bool = False
    wall_s: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-able data."""
        return asdict(self)


def optimize(request: OptimizeRequest, on_progress: Callable[[Progress], None] | None = None) -> OptimizeSummary:
    """Run (or resume) the optimization of ``request.gait`` until the study holds
    ``request.trials`` finished trials.

    Args:
        request: the validated request.
        on_progress: called after every finished trial (and while polling parallel workers).

    Returns:
        The study's summary.

    Raises:
        ConfigError, StorageError, StudyError: bad input; nothing is written.
        StorageFault: the storage failed while running (locked past the timeout, disk full).
        InterruptError: Ctrl-C or SIGTERM; finished trials are stored, ``summary`` is attached.
    """
    gait = load_gait(request.gait)
    url = resolve_storage_url(request.storage)
    start = time.perf_counter()
    with opened_storage(url, heartbeat=True, create=True) as storage:
        study, before, reaped, (model, rigid) = _prepare_study(storage, request, gait)
        spec = WorkerSpec(
            url,
            request.study_name,
            gait.name,
            request.trials,
            request.sampler,
            sampler_seed(request.seed, sum(before.values())),
            request.seed,
            request.backend,
            request.robot,
            request.token,
            model,  # the resolved model: workers never read its file again
            rigid,
        )
        interrupted = _run_trials(study, spec, request.n_jobs, _reporter(study, request.trials, on_progress))
        summary = _summary(study, request, url, gait, before, reaped, interrupted, time.perf_counter() - start)
    if interrupted:
        error = InterruptError(f"interrupted; {summary.complete} finished trials are stored in {summary.storage}")
        error.summary = summary  # type: ignore[attr-defined]
        raise error
    return summary


def _prepare_study(
    storage: RDBStorage, request: OptimizeRequest, gait: GaitConfig
) -> tuple[optuna.Study, dict[TrialState, int], list[int], tuple[RobotModel, bool]]:
    """The study, created or loaded, with this command recorded, dead workers' trials reaped
    and the baseline queued; returns it, its trial counts by state, the reaped trials, and
    the robot model (with its rigid flag) its trials run on.

    Raises:
        ConfigError: a resumed study was optimized on another model; nothing is written.
    """
    study = create_or_load_study(storage, request.study_name, gait, None)
    model, rigid = _study_robot(study, request)
    record_invocation(
        study,
        request.command_line,
        provenance(gait, robot_description(model, rigid=rigid)),
        {
            "sampler": request.sampler,
            "seed": request.seed,
            "n_jobs": request.n_jobs,
            "backend": request.backend,
            "trials": request.trials,
            "model": model.name,
            "rigid": rigid,
        },
    )
    reaped = reap_dead_trials(study)
    retry_faulted_trials(study)
    _enqueue_baseline(study, gait)
    return study, state_counts(study), reaped, (model, rigid)


def _study_robot(study: optuna.Study, request: OptimizeRequest) -> tuple[RobotModel, bool]:
    """The model a new study is optimized on (``--model``, ``--stiffness``; the default), or the
    one a resumed study was, which ``--model`` and ``--stiffness`` must then name again.

    Raises:
        ConfigError: they name another one.
    """
    stored = study_model(study)
    if stored is None:
        return request.requested_model() or load_model(), request.rigid
    where = f"study {study.study_name} was optimized"
    check_model(where, stored, request.requested_model(stored[0]), request.requested_rigid)
    return stored


def _run_trials(study: optuna.Study, spec: WorkerSpec, n_jobs: int, report: Callable[[optuna.Study], None]) -> bool:
    """Run the study's trials here or in ``n_jobs`` workers; returns whether Ctrl-C or SIGTERM
    stopped them.

    Raises:
        DriverLostError: the robot driver went away; the interrupted trial is queued again.
    """
    from optuna.trial import TrialState

    try:
        with deferred_interrupts():  # Ctrl-C and SIGTERM stop at a safe point (core.interrupt)
            drain_waiting(spec, report)  # enqueued trials run here, never in two workers at once
            if n_jobs == 1:
                run_worker(spec, report)
            else:
                run_parallel(spec, n_jobs, report)
    except KeyboardInterrupt:
        return True
    except DriverLostError as exc:
        retry_faulted_trials(study)  # the lost trial runs again when the driver is back
        complete = state_counts(study)[TrialState.COMPLETE]
        raise DriverLostError(
            f"lost the robot driver ({exc}); {complete} finished trials are stored and the interrupted trial "
            "runs again next time"
        ) from None
    return False


def _enqueue_baseline(study: optuna.Study, gait: GaitConfig) -> None:
    """Enqueue the hand-tuned parameters unless a baseline trial is finished, running or queued."""
    from optuna.trial import TrialState

    for trial in study.get_trials(deepcopy=False):
        if trial.user_attrs.get(BASELINE_ATTR) and trial.state != TrialState.FAIL:
            return
    study.enqueue_trial(gait.search_space.searched_values(gait.hand_tuned), user_attrs={BASELINE_ATTR: True})


def _reporter(
    study: optuna.Study, target: int, on_progress: Callable[[Progress], None] | None
) -> Callable[[optuna.Study], None]:
    def report(current: optuna.Study) -> None:
        if on_progress is None:
            return
        from optuna.trial import TrialState

        trials = current.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
        baseline = [t.value for t in trials if t.user_attrs.get(BASELINE_ATTR)]
        on_progress(
            Progress(
                complete=len(trials),
                target=target,
                best_value=max((t.value for t in trials), default=None),
                baseline_value=baseline[0] if baseline else None,
            )
        )

    return report


def _summary(
    study: optuna.Study,
    request: OptimizeRequest,
    url: str,
    gait: GaitConfig,
    before: dict[TrialState, int],
    reaped: list[int],
    interrupted: bool,
    wall_s: float,
) -> OptimizeSummary:
    from optuna.trial import TrialState

    counts = state_counts(study)
    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    best = max(complete, key=lambda t: t.value, default=None)
    baseline = [t.value for t in complete if t.user_attrs.get(BASELINE_ATTR)]
    return OptimizeSummary(
        study=request.study_name,
        storage=display_url(url),
        gait=gait.name,
        objective=gait.objective,
        target=request.trials,
        complete=counts[TrialState.COMPLETE],
        failed=counts[TrialState.FAIL],
        running=counts[TrialState.RUNNING],
        waiting=counts[TrialState.WAITING],
        run_now=counts[TrialState.COMPLETE] - before[TrialState.COMPLETE],
        best_trial=best.number if best else None,
        best_value=best.value if best else None,
        best_params=dict(best.user_attrs.get("all_params", best.params)) if best else {},
        baseline_value=baseline[0] if baseline else None,
        reaped_trials=reaped,
        interrupted=interrupted,
        wall_s=wall_s,
    )
