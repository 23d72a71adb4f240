"""``bertctl optimize``: black-box optimization of a gait's five CPG parameters with Optuna.

The paper's first stage: each trial is one run of the robot with parameters proposed by the
sampler (TPE by default, multivariate), starting from the hand-tuned gait, which is enqueued as
the first trial. Trials are stored in Optuna's RDB storage as they finish; ``--trials N`` counts
finished trials in the study, so running the command again resumes it.

Several processes share one study: ``n_jobs`` spawns local workers (the parent creates the
schema and the study first; concurrent creation races on SQLite), and several ``bertctl
optimize`` commands on several machines can share a PostgreSQL URL.
"""

from __future__ import annotations

import dataclasses
import logging
import multiprocessing
import os
import re
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

from bertctl.core.config import GaitConfig, load_gait
from bertctl.errors import ConfigError, InterruptError, SimulationError, UnknownNameError
from bertctl.hardware.client import HardwareFault
from bertctl.hardware.protocol import DriverLostError
from bertctl.robot.factory import BACKENDS, check_backend, make_backend, robot_description
from bertctl.study.optuna_study import (
    BASELINE_ATTR,
    FAULT_ATTR,
    WORKER_ATTR,
    create_or_load_study,
    provenance,
    reap_dead_trials,
    record_invocation,
    retry_faulted_trials,
    worker_id,
)
from bertctl.study.storage import close_storage, display_url, open_storage, resolve_storage_url

__all__ = ["BACKENDS", "SAMPLERS", "OptimizeRequest", "OptimizeSummary", "Progress", "optimize", "trial_seed"]

log = logging.getLogger(__name__)
SAMPLERS: tuple[str, ...] = ("tpe", "cmaes", "random")
_POLL_S = 0.5
# Trial seeds are seed * 1_000_003 + trial number: below evaluate's 10**12 for any seed up to this.
MAX_SEED = 100_000
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}")
MAX_CONSECUTIVE_FAULTS = 3


@dataclass(frozen=True)
class OptimizeRequest:
    """What ``bertctl optimize`` was asked to do."""

    gait: str
    trials: int
    storage: str | None = None
    study: str | None = None
    sampler: str = "tpe"
    seed: int = 0
    n_jobs: int = 1
    backend: str = "sim"
    robot: str | None = None
    token: str | None = None
    command_line: str = ""

    def __post_init__(self) -> None:
        if self.trials < 1:
            raise ConfigError(f"--trials must be at least 1, got {self.trials}")
        if self.sampler not in SAMPLERS:
            raise UnknownNameError(f"unknown sampler {self.sampler!r}; known: {', '.join(SAMPLERS)}")
        if not 1 <= self.n_jobs <= 64:
            raise ConfigError(f"--n-jobs must be between 1 and 64, got {self.n_jobs}")
        check_backend(self.backend, self.robot)
        if not 0 <= self.seed <= MAX_SEED:
            raise ConfigError(f"--seed must be in 0..{MAX_SEED}, got {self.seed}")
        if not _NAME.fullmatch(self.study_name):
            raise ConfigError(f"--study {self.study_name!r}: use letters, digits, '.', '_' and '-' (at most 100)")
        if self.backend == "hardware" and self.n_jobs != 1:
            raise ConfigError("--backend hardware runs one trial at a time: there is one robot (--n-jobs 1)")

    @property
    def study_name(self) -> str:
        """The study's name: ``--study`` or the gait's."""
        return self.study or self.gait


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


def trial_seed(study_seed: int, trial_number: int) -> int:
    """The simulation seed of trial ``trial_number``: reproducible, distinct per trial."""
    return study_seed * 1_000_003 + trial_number


def sampler_seed(seed: int, trials_stored: int, worker: int = 0) -> int:
    """The sampler's seed for a run that starts with ``trials_stored`` trials in the study.

    A resumed study must not restart the sampler's random stream, or its random draws (all of
    random search, TPE's first trials) would repeat the earlier ones; the same history still
    gives the same seed, so a resumed run stays reproducible.
    """
    import numpy as np

    return int(np.random.SeedSequence([seed, trials_stored, worker]).generate_state(1)[0])


def make_sampler(name: str, seed: int, gait: GaitConfig) -> Any:
    """The Optuna sampler called ``name``, seeded."""
    import optuna

    if name == "tpe":
        return optuna.samplers.TPESampler(seed=seed, multivariate=True)
    if name == "cmaes":
        x0 = gait.search_space.searched_values(gait.hand_tuned)
        return optuna.samplers.CmaEsSampler(seed=seed, x0=x0, warn_independent_sampling=False)
    return optuna.samplers.RandomSampler(seed=seed)


class Objective:
    """One trial: sample parameters, run them on the backend, store every metric on the trial."""

    def __init__(self, gait: GaitConfig, backend: Any, study_seed: int) -> None:
        self.gait, self.backend, self.study_seed = gait, backend, study_seed

    def __call__(self, trial: Any) -> float:
        from bertctl.robot.trial import run_trial

        trial.set_user_attr(WORKER_ATTR, worker_id())
        trial.set_user_attr("backend", self.backend.name)
        params = self.gait.search_space.sample(trial)
        seed = trial_seed(self.study_seed, trial.number)
        try:
            result = run_trial(self.gait, params, self.backend, seed=seed)
        except (HardwareFault, DriverLostError) as fault:
            # not the gait's doing: the trial fails and its parameters are tried again
            trial.set_user_attr(FAULT_ATTR, getattr(fault, "kind", "driver_lost"))
            raise
        metrics = result.as_dict()
        for key in ("gait", "params", "seed", "deterministic"):
            metrics.pop(key)
        metrics["sim_seed"] = seed
        metrics["all_params"] = params.as_dict()  # fixed parameters included
        for key, value in metrics.items():
            trial.set_user_attr(key, value)
        return result.objective


@dataclass(frozen=True)
class _WorkerSpec:
    url: str
    study: str
    gait: str
    target: int
    sampler: str
    sampler_seed: int
    study_seed: int
    backend: str = "sim"
    robot: str | None = None
    token: str | None = None


def _counts(study: Any) -> dict[Any, int]:
    from optuna.trial import TrialState

    counts = dict.fromkeys(TrialState, 0)
    for trial in study.get_trials(deepcopy=False):
        counts[trial.state] += 1
    return counts


def _run_worker(spec: _WorkerSpec, on_trial: Callable[[Any], None] | None = None) -> int:
    """Run trials until the study holds ``spec.target`` finished ones; returns how many it ran."""
    import optuna
    from optuna.trial import TrialState

    from bertctl.study.optuna_study import retry_faulted_trials

    optuna.logging.set_verbosity(optuna.logging.ERROR)  # failed trials are counted in the summary
    gait = load_gait(spec.gait)
    storage = open_storage(spec.url, heartbeat=True, create=False)
    study = optuna.load_study(
        study_name=spec.study, storage=storage, sampler=make_sampler(spec.sampler, spec.sampler_seed, gait)
    )
    backend = make_backend(spec.backend, spec.robot, spec.token)
    objective = Objective(gait, backend, spec.study_seed)
    ran = 0
    # A trial failed by a hardware fault is queued again at once (it runs before any new one);
    # a robot that faults trial after trial stops the run instead of burning the budget.
    faults: list[str] = []

    def after_trial(study: Any, trial: Any) -> None:
        fault = trial.user_attrs.get(FAULT_ATTR) if trial.state == TrialState.FAIL else None
        faults[:] = [*faults, fault] if fault else []
        retry_faulted_trials(study)

    callbacks = [after_trial]
    if on_trial:
        callbacks.append(lambda study, trial: on_trial(study))
    try:
        while True:
            counts = _counts(study)
            complete = counts[TrialState.COMPLETE]
            if complete >= spec.target:
                return ran
            if complete + counts[TrialState.RUNNING] >= spec.target:
                time.sleep(_POLL_S)  # the last trials are running elsewhere; one may still fail
                reap_dead_trials(study)  # ... or belong to a process that died
                continue
            study.optimize(objective, n_trials=1, catch=(SimulationError, HardwareFault), callbacks=callbacks)
            ran += 1
            if len(faults) >= MAX_CONSECUTIVE_FAULTS:
                raise HardwareFault(
                    "repeated",
                    f"the robot faulted in {len(faults)} trials in a row ({', '.join(faults)}); "
                    "their parameters are queued again: fix the robot and run the command again",
                )
    finally:
        backend.close()
        close_storage(storage)


def _worker_main(spec: _WorkerSpec) -> None:
    """Entry point of a spawned worker: SIGTERM stops it like Ctrl-C (Optuna fails its trial)."""
    signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        _run_worker(spec)
    except KeyboardInterrupt:
        sys.exit(130)


def _raise_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def _catch_sigterm() -> Any:
    """Make SIGTERM stop the run like Ctrl-C (only the main thread may set handlers)."""
    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGTERM, _raise_interrupt)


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
        InterruptError: Ctrl-C or SIGTERM; finished trials are stored, ``summary`` is attached.
    """
    from optuna.trial import TrialState

    gait = load_gait(request.gait)
    url = resolve_storage_url(request.storage)
    start = time.perf_counter()
    storage = open_storage(url, heartbeat=True, create=True)
    study = create_or_load_study(storage, request.study_name, gait, None)
    record_invocation(
        study,
        request.command_line,
        provenance(gait, robot_description()),
        {
            "sampler": request.sampler,
            "seed": request.seed,
            "n_jobs": request.n_jobs,
            "backend": request.backend,
            "trials": request.trials,
        },
    )
    reaped = reap_dead_trials(study)
    retry_faulted_trials(study)
    _enqueue_baseline(study, gait)
    before = _counts(study)
    spec = _WorkerSpec(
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
    )
    report = _reporter(study, request.trials, on_progress)
    previous_term = _catch_sigterm()
    interrupted = False
    try:
        _drain_waiting(spec, report)  # enqueued trials run here, never in two workers at once
        if request.n_jobs == 1:
            _run_worker(spec, report)
        else:
            _run_parallel(spec, request.n_jobs, report)
    except KeyboardInterrupt:
        interrupted = True
    except DriverLostError as exc:
        retry_faulted_trials(study)  # the lost trial runs again when the driver is back
        complete = _counts(study)[TrialState.COMPLETE]
        close_storage(storage)
        raise DriverLostError(
            f"lost the robot driver ({exc}); {complete} finished trials are stored and the interrupted trial "
            "runs again next time"
        ) from None
    finally:
        if previous_term is not None:
            signal.signal(signal.SIGTERM, previous_term)
    summary = _summary(study, request, url, gait, before, reaped, interrupted, time.perf_counter() - start)
    close_storage(storage)
    if interrupted:
        error = InterruptError(f"interrupted; {summary.complete} finished trials are stored in {summary.storage}")
        error.summary = summary  # type: ignore[attr-defined]
        raise error
    return summary


def _enqueue_baseline(study: Any, gait: GaitConfig) -> None:
    """Enqueue the hand-tuned parameters unless a baseline trial is finished, running or queued."""
    from optuna.trial import TrialState

    for trial in study.get_trials(deepcopy=False):
        if trial.user_attrs.get(BASELINE_ATTR) and trial.state != TrialState.FAIL:
            return
    study.enqueue_trial(gait.search_space.searched_values(gait.hand_tuned), user_attrs={BASELINE_ATTR: True})


def _drain_waiting(spec: _WorkerSpec, report: Callable[[Any], None]) -> None:
    """Run the queued trials (the baseline, retries of dead workers' trials) in this process."""
    import optuna
    from optuna.trial import TrialState

    storage = open_storage(spec.url, heartbeat=True, create=False)
    study = optuna.load_study(study_name=spec.study, storage=storage)
    while True:
        counts = _counts(study)
        if counts[TrialState.WAITING] == 0 or counts[TrialState.COMPLETE] >= spec.target:
            break
        _run_worker(_limited(spec, counts[TrialState.COMPLETE] + 1), report)
    close_storage(storage)


def _limited(spec: _WorkerSpec, target: int) -> _WorkerSpec:
    return dataclasses.replace(spec, target=target)


def _run_parallel(spec: _WorkerSpec, n_jobs: int, report: Callable[[Any], None]) -> None:
    """Spawn ``n_jobs`` workers (each with its own PyBullet client) and poll the study."""
    import optuna
    from optuna.trial import TrialState

    context = multiprocessing.get_context("spawn")
    workers = []
    for index in range(n_jobs):
        worker_spec = dataclasses.replace(spec, sampler_seed=sampler_seed(spec.sampler_seed, 0, index + 1))
        process = context.Process(target=_worker_main, args=(worker_spec,), name=f"bertctl-worker-{index}")
        process.start()
        workers.append(process)
    storage = open_storage(spec.url, heartbeat=False, create=False)
    study = optuna.load_study(study_name=spec.study, storage=storage)
    try:
        while any(p.is_alive() for p in workers):
            report(study)
            if _counts(study)[TrialState.COMPLETE] >= spec.target:
                break
            time.sleep(_POLL_S)
        for process in workers:
            process.join()
        crashed = [p.exitcode for p in workers if p.exitcode not in (0, None)]
        if crashed:
            raise SimulationError(
                f"{len(crashed)} of {n_jobs} workers stopped with exit codes {crashed}; "
                "their finished trials are stored"
            )
    except KeyboardInterrupt:
        for process in workers:
            if process.is_alive():
                os.kill(process.pid, signal.SIGTERM)
        for process in workers:
            process.join()
        raise
    finally:
        report(study)
        close_storage(storage)


def _reporter(study: Any, target: int, on_progress: Callable[[Progress], None] | None) -> Callable[[Any], None]:
    def report(current: Any) -> None:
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
    study: Any,
    request: OptimizeRequest,
    url: str,
    gait: GaitConfig,
    before: dict[Any, int],
    reaped: list[int],
    interrupted: bool,
    wall_s: float,
) -> OptimizeSummary:
    from optuna.trial import TrialState

    counts = _counts(study)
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
