"""The processes that run a calibration's trials: this one, or ``n_jobs`` spawned workers.

As ``bertctl.optimize.workers`` does for an optimization: each worker loads the study from the
storage and runs trials until the study holds the target number of finished ones (complete or
pruned), so workers and several ``bertctl calibrate --resume`` commands share one study.
Spawned workers start from ``worker_main`` (imported by module path: it must stay a
module-level function) and stop on SIGTERM like on Ctrl-C, at the next safe point. Queued
trials (the base model, retries of dead workers' trials) run in the parent first, never in two
workers at once.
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

from bertctl.calibrate.objective import CalibrationObjective
from bertctl.core.calibration_targets import CalibrationTargets
from bertctl.core.interrupt import deferred_interrupts, raise_if_stop_requested
from bertctl.core.model import RobotModel
from bertctl.errors import SimulationError
from bertctl.optimize.objective import sampler_seed
from bertctl.optimize.workers import POLL_S, state_counts
from bertctl.study.optuna_access import lost_queued_trial_race
from bertctl.study.optuna_study import reap_dead_trials
from bertctl.study.storage import opened_storage

__all__ = ["CalibrationSpec", "finished_count", "run_trials", "run_worker", "worker_main"]


@dataclass(frozen=True)
class CalibrationSpec:
    """What a worker needs to join a calibration study (picklable: spawned workers receive it)."""

    url: str
    study: str
    targets: CalibrationTargets
    base: RobotModel
    target: int
    sampler_seed: int
    study_seed: int


def finished_count(study: Any) -> int:
    """Trials that count towards ``--trials``: complete and pruned (a model the simulation refused)."""
    from optuna.trial import TrialState

    counts = state_counts(study)
    return counts[TrialState.COMPLETE] + counts[TrialState.PRUNED]


def make_sampler(seed: int) -> Any:
    """Multivariate TPE, seeded."""
    import optuna

    return optuna.samplers.TPESampler(seed=seed, multivariate=True)


def run_worker(spec: CalibrationSpec, on_trial: Callable[[Any], None] | None = None) -> int:
    """Run trials until the study holds ``spec.target`` finished ones; returns how many it ran."""
    import optuna
    from optuna.trial import TrialState

    optuna.logging.set_verbosity(optuna.logging.ERROR)  # pruned trials are counted in the summary
    objective = CalibrationObjective(spec.targets, spec.base, spec.study_seed)
    callbacks = [lambda study, trial: on_trial(study)] if on_trial else []
    ran = 0
    with opened_storage(spec.url, heartbeat=True, create=False, check_file=False) as storage:
        study = optuna.load_study(study_name=spec.study, storage=storage, sampler=make_sampler(spec.sampler_seed))
        while True:
            done = finished_count(study)
            if done >= spec.target:
                return ran
            raise_if_stop_requested()  # between trials: a safe point for Ctrl-C (core.interrupt)
            if done + state_counts(study)[TrialState.RUNNING] >= spec.target:
                time.sleep(POLL_S)  # the last trials run elsewhere; one may still fail
                reap_dead_trials(study)  # ... or belong to a process that died
                continue
            try:
                study.optimize(objective, n_trials=1, catch=(SimulationError,), callbacks=callbacks)
            except ValueError as exc:
                if not lost_queued_trial_race(exc):
                    raise
                continue  # another process ran the same queued trial and told it first
            ran += 1


def worker_main(spec: CalibrationSpec) -> None:
    """Entry point of a spawned worker: SIGTERM stops it like Ctrl-C, at the next safe point."""
    try:
        with deferred_interrupts():
            run_worker(spec)
    except KeyboardInterrupt:
        sys.exit(130)


def run_trials(spec: CalibrationSpec, n_jobs: int, report: Callable[[Any], None]) -> None:
    """Run the queued trials here, then the rest here (``n_jobs`` 1) or in ``n_jobs`` workers.

    Raises:
        KeyboardInterrupt: Ctrl-C or SIGTERM (workers are stopped first).
        SimulationError: a worker stopped with an error (its finished trials are stored).
    """
    _drain_waiting(spec, report)
    if n_jobs == 1:
        run_worker(spec, report)
    else:
        _run_parallel(spec, n_jobs, report)


def _drain_waiting(spec: CalibrationSpec, report: Callable[[Any], None]) -> None:
    import optuna
    from optuna.trial import TrialState

    with opened_storage(spec.url, heartbeat=False, create=False, check_file=False) as storage:
        study = optuna.load_study(study_name=spec.study, storage=storage)
        while True:
            done = finished_count(study)
            if state_counts(study)[TrialState.WAITING] == 0 or done >= spec.target:
                return
            run_worker(dataclasses.replace(spec, target=done + 1), report)


def _run_parallel(spec: CalibrationSpec, n_jobs: int, report: Callable[[Any], None]) -> None:
    import optuna

    context = multiprocessing.get_context("spawn")  # each worker builds its own PyBullet clients
    workers = []
    for index in range(n_jobs):
        worker_spec = dataclasses.replace(spec, sampler_seed=sampler_seed(spec.sampler_seed, 0, index + 1))
        process = context.Process(target=worker_main, args=(worker_spec,), name=f"bertctl-calibrate-{index}")
        process.start()
        workers.append(process)
    with opened_storage(spec.url, heartbeat=False, create=False, check_file=False) as storage:
        study = optuna.load_study(study_name=spec.study, storage=storage)
        try:
            while any(p.is_alive() for p in workers):
                raise_if_stop_requested()
                report(study)
                if finished_count(study) >= spec.target:
                    break
                time.sleep(POLL_S)
        except KeyboardInterrupt:
            for process in workers:
                if process.is_alive():
                    os.kill(process.pid, signal.SIGTERM)
            raise
        finally:
            for process in workers:
                process.join()
            report(study)
    crashed = [p.exitcode for p in workers if p.exitcode not in (0, None)]
    if crashed:
        raise SimulationError(
            f"{len(crashed)} of {len(workers)} calibration workers stopped with exit codes {crashed}; "
            "their finished trials are stored"
        )
