"""The processes that run an optimization's trials: this one, or ``n_jobs`` spawned workers.

Each worker loads the study from the storage and runs trials until the study holds the target
number of finished ones, so several workers (and several ``bertctl optimize`` commands) share
one study without knowing of each other. Spawned workers start from ``worker_main`` (imported
by module path, so it must stay a module-level function here) and stop on SIGTERM like on Ctrl-C.
Workers skip the file's integrity check (``check_file``): the command that started them has
just made it.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from bertctl.core.config import load_gait
from bertctl.core.interrupt import deferred_interrupts, raise_if_stop_requested
from bertctl.errors import SimulationError
from bertctl.hardware.client import HardwareFault
from bertctl.optimize.objective import Objective, make_sampler, sampler_seed
from bertctl.robot.factory import make_backend
from bertctl.study.optuna_access import lost_queued_trial_race
from bertctl.study.optuna_study import FAULT_ATTR, reap_dead_trials, retry_faulted_trials
from bertctl.study.storage import opened_storage

__all__ = [
    "MAX_CONSECUTIVE_FAULTS",
    "WorkerSpec",
    "drain_waiting",
    "run_parallel",
    "run_worker",
    "state_counts",
    "worker_main",
]

POLL_S = 0.5
MAX_CONSECUTIVE_FAULTS = 3


@dataclass(frozen=True)
class WorkerSpec:
    """What a worker needs to join a study (picklable: spawned workers receive it)."""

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
    model: dict[str, Any] | None = None  # the robot model as the study stores it (None: the default)
    rigid: bool = False


def state_counts(study: Any) -> dict[Any, int]:
    """How many of the study's trials are in each ``TrialState``."""
    from optuna.trial import TrialState

    counts = dict.fromkeys(TrialState, 0)
    for trial in study.get_trials(deepcopy=False):
        counts[trial.state] += 1
    return counts


def run_worker(spec: WorkerSpec, on_trial: Callable[[Any], None] | None = None) -> int:
    """Run trials until the study holds ``spec.target`` finished ones; returns how many it ran."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.ERROR)  # failed trials are counted in the summary
    gait = load_gait(spec.gait)
    with opened_storage(spec.url, heartbeat=True, create=False, check_file=False) as storage:
        sampler = make_sampler(spec.sampler, spec.sampler_seed, gait)
        study = optuna.load_study(study_name=spec.study, storage=storage, sampler=sampler)
        backend = make_backend(spec.backend, spec.robot, spec.token, spec.model, rigid=spec.rigid)
        try:
            return _run_until(study, Objective(gait, backend, spec.study_seed), spec.target, on_trial)
        finally:
            backend.close()


def _run_until(study: Any, objective: Objective, target: int, on_trial: Callable[[Any], None] | None) -> int:
    from optuna.trial import TrialState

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
    while True:
        counts = state_counts(study)
        complete = counts[TrialState.COMPLETE]
        if complete >= target:
            return ran
        raise_if_stop_requested()  # between trials: a safe point for Ctrl-C (core.interrupt)
        if complete + counts[TrialState.RUNNING] >= target:
            time.sleep(POLL_S)  # the last trials are running elsewhere; one may still fail
            reap_dead_trials(study)  # ... or belong to a process that died
            continue
        try:
            study.optimize(objective, n_trials=1, catch=(SimulationError, HardwareFault), callbacks=callbacks)
        except ValueError as exc:
            if not lost_queued_trial_race(exc):
                raise
            continue  # another process ran the same queued trial and told it first: its result stands
        ran += 1
        if len(faults) >= MAX_CONSECUTIVE_FAULTS:
            raise HardwareFault(
                "repeated",
                f"the robot faulted in {len(faults)} trials in a row ({', '.join(faults)}); "
                "their parameters are queued again: fix the robot and run the command again",
            )


def worker_main(spec: WorkerSpec) -> None:
    """Entry point of a spawned worker: SIGTERM stops it like Ctrl-C, at the next safe point
    (Optuna fails the trial it interrupts)."""
    try:
        with deferred_interrupts():
            run_worker(spec)
    except KeyboardInterrupt:
        sys.exit(130)


def drain_waiting(spec: WorkerSpec, report: Callable[[Any], None]) -> None:
    """Run the queued trials (the baseline, retries of dead workers' trials) in this process."""
    import optuna
    from optuna.trial import TrialState

    with opened_storage(spec.url, heartbeat=True, create=False, check_file=False) as storage:
        study = optuna.load_study(study_name=spec.study, storage=storage)
        while True:
            counts = state_counts(study)
            if counts[TrialState.WAITING] == 0 or counts[TrialState.COMPLETE] >= spec.target:
                return
            run_worker(dataclasses.replace(spec, target=counts[TrialState.COMPLETE] + 1), report)


def run_parallel(spec: WorkerSpec, n_jobs: int, report: Callable[[Any], None]) -> None:
    """Spawn ``n_jobs`` workers (each with its own PyBullet client) and poll the study.

    Raises:
        SimulationError: a worker stopped with an error (its finished trials are stored).
    """
    import optuna

    context = multiprocessing.get_context("spawn")
    workers = []
    for index in range(n_jobs):
        worker_spec = dataclasses.replace(spec, sampler_seed=sampler_seed(spec.sampler_seed, 0, index + 1))
        process = context.Process(target=worker_main, args=(worker_spec,), name=f"bertctl-worker-{index}")
        process.start()
        workers.append(process)
    with opened_storage(spec.url, heartbeat=False, create=False, check_file=False) as storage:
        study = optuna.load_study(study_name=spec.study, storage=storage)
        try:
            _await_workers(study, workers, spec.target, report)
        except KeyboardInterrupt:
            for process in workers:
                if process.is_alive():
                    os.kill(process.pid, signal.SIGTERM)
            for process in workers:
                process.join()
            raise
        finally:
            report(study)


def _await_workers(study: Any, workers: list[Any], target: int, report: Callable[[Any], None]) -> None:
    from optuna.trial import TrialState

    while any(p.is_alive() for p in workers):
        raise_if_stop_requested()
        report(study)
        if state_counts(study)[TrialState.COMPLETE] >= target:
            break
        time.sleep(POLL_S)
    for process in workers:
        process.join()
    crashed = [p.exitcode for p in workers if p.exitcode not in (0, None)]
    if crashed:
        raise SimulationError(
            f"{len(crashed)} of {len(workers)} workers stopped with exit codes {crashed}; "
            "their finished trials are stored"
        )
