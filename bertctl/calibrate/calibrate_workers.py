"""The processes that run a calibration's trials: this one, or ``n_jobs`` spawned workers.

As ``bertctl.optimize.optimize_workers`` does for an optimization, on the same bookkeeping
(``bertctl.study.trial_workers``): each worker loads the study from the storage and runs trials
until the study holds the target number of finished ones (complete or pruned), so workers and
several ``bertctl calibrate --resume`` commands share one study.
Spawned workers start from ``worker_main`` (imported by module path: it must stay a
module-level function) and stop on SIGTERM like on Ctrl-C, at the next safe point. Queued
trials (the base model, retries of dead workers' trials) run in the parent first, never in two
workers at once.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from bertctl.calibrate.fit_trial import CalibrationObjective
from bertctl.core.calibration_targets import CalibrationTargets
from bertctl.core.interrupt import deferred_interrupts
from bertctl.core.model import RobotModel
from bertctl.errors import SimulationError
from bertctl.optimize.objective import make_sampler, sampler_seed
from bertctl.study import trial_workers
from bertctl.study.storage import opened_storage
from bertctl.study.trial_workers import state_counts

if TYPE_CHECKING:
    import optuna


__all__ = ["CALIBRATION_SAMPLERS", "CalibrationSpec", "finished_count", "run_trials", "run_worker", "worker_main"]

# ``bertctl calibrate --sampler``: TPE fits; random surveys the model family without bias.
CALIBRATION_SAMPLERS: tuple[str, ...] = ("tpe", "random")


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
    sampler: str = "tpe"


def _finished(counts: dict[Any, int]) -> int:
    from optuna.trial import TrialState

    return counts[TrialState.COMPLETE] + counts[TrialState.PRUNED]


def finished_count(study: optuna.Study) -> int:
    """Trials that count towards ``--trials``: complete and pruned (a model the simulation refused)."""
    return _finished(state_counts(study))


def run_worker(spec: CalibrationSpec, on_trial: Callable[[Any], None] | None = None) -> int:
    """Run trials until the study holds ``spec.target`` finished ones; returns how many it ran."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.ERROR)  # pruned trials are counted in the summary
    objective = CalibrationObjective(spec.targets, spec.base, spec.study_seed)
    callbacks = [lambda study, trial: on_trial(study)] if on_trial else []
    with opened_storage(spec.url, heartbeat=True, create=False, check_file=False) as storage:
        sampler = make_sampler(spec.sampler, spec.sampler_seed)  # optimize's: multivariate TPE or random
        study = optuna.load_study(study_name=spec.study, storage=storage, sampler=sampler)

        def run_one() -> None:
            study.optimize(objective, n_trials=1, catch=(SimulationError,), callbacks=callbacks)

        return trial_workers.run_until(study, run_one, _finished, spec.target)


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
    trial_workers.drain_waiting(spec, run_worker, _finished, report)
    if n_jobs == 1:
        run_worker(spec, report)
    else:
        specs = [
            dataclasses.replace(spec, sampler_seed=sampler_seed(spec.sampler_seed, 0, index + 1))
            for index in range(n_jobs)
        ]
        trial_workers.run_parallel(specs, worker_main, _finished, report, "calibration")
