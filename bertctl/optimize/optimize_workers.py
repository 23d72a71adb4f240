"""The processes that run an optimization's trials: this one, or ``n_jobs`` spawned workers.

Each worker loads the study from the storage and runs trials until the study holds the target
number of finished ones, so several workers (and several ``bertctl optimize`` commands) share
one study without knowing of each other (the bookkeeping is ``bertctl.study.trial_workers``'s,
shared with calibrate). Spawned workers start from ``worker_main`` (imported
by module path, so it must stay a module-level function here) and stop on SIGTERM like on Ctrl-C.
Workers skip the file's integrity check (``check_file``): the command that started them has
just made it.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from bertctl.core.config import load_gait
from bertctl.core.interrupt import deferred_interrupts
from bertctl.core.model import RobotModel
from bertctl.errors import SimulationError
from bertctl.hardware.client import HardwareFault
from bertctl.optimize.objective import Objective, make_sampler, sampler_seed
from bertctl.robot.factory import make_backend
from bertctl.study import trial_workers
from bertctl.study.optuna_study import FAULT_ATTR, retry_faulted_trials
from bertctl.study.storage import opened_storage
from bertctl.study.trial_workers import state_counts

if TYPE_CHECKING:
    import optuna
    from optuna.trial import FrozenTrial, TrialState

__all__ = [
    "MAX_CONSECUTIVE_FAULTS",
    "WorkerSpec",
    "complete_count",
    "drain_waiting",
    "run_parallel",
    "run_worker",
    "state_counts",
    "worker_main",
]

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
    model: RobotModel | None = None  # the resolved robot model (pickled to spawned workers; None: the default)
    rigid: bool = False


def complete_count(counts: dict[TrialState, int]) -> int:
    """Trials that count towards ``--trials``: the complete ones (a failed trial runs again)."""
    from optuna.trial import TrialState

    return counts[TrialState.COMPLETE]


def run_worker(spec: WorkerSpec, on_trial: Callable[[optuna.Study], None] | None = None) -> int:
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


def _run_until(
    study: optuna.Study, objective: Objective, target: int, on_trial: Callable[[optuna.Study], None] | None
) -> int:
    from optuna.trial import TrialState

    # A trial failed by a hardware fault is queued again at once (it runs before any new one);
    # a robot that faults trial after trial stops the run instead of burning the budget.
    faults: list[str] = []

    def after_trial(study: optuna.Study, trial: FrozenTrial) -> None:
        fault = trial.user_attrs.get(FAULT_ATTR) if trial.state == TrialState.FAIL else None
        faults[:] = [*faults, fault] if fault else []
        retry_faulted_trials(study)

    callbacks = [after_trial]
    if on_trial:
        callbacks.append(lambda study, trial: on_trial(study))

    def run_one() -> None:
        study.optimize(objective, n_trials=1, catch=(SimulationError, HardwareFault), callbacks=callbacks)
        if len(faults) >= MAX_CONSECUTIVE_FAULTS:
            raise HardwareFault(
                "repeated",
                f"the robot faulted in {len(faults)} trials in a row ({', '.join(faults)}); "
                "their parameters are queued again: fix the robot and run the command again",
            )

    return trial_workers.run_until(study, run_one, complete_count, target)


def worker_main(spec: WorkerSpec) -> None:
    """Entry point of a spawned worker: SIGTERM stops it like Ctrl-C, at the next safe point
    (Optuna fails the trial it interrupts)."""
    try:
        with deferred_interrupts():
            run_worker(spec)
    except KeyboardInterrupt:
        sys.exit(130)


def drain_waiting(spec: WorkerSpec, report: Callable[[optuna.Study], None]) -> None:
    """Run the queued trials (the baseline, retries of dead workers' trials) in this process."""
    trial_workers.drain_waiting(spec, run_worker, complete_count, report)


def run_parallel(spec: WorkerSpec, n_jobs: int, report: Callable[[optuna.Study], None]) -> None:
    """Spawn ``n_jobs`` workers (each with its own PyBullet client and sampler seed) and poll the study.

    Raises:
        KeyboardInterrupt: Ctrl-C or SIGTERM (the workers are stopped first).
        SimulationError: a worker stopped with an error (its finished trials are stored).
    """
    specs = [
        dataclasses.replace(spec, sampler_seed=sampler_seed(spec.sampler_seed, 0, index + 1)) for index in range(n_jobs)
    ]
    trial_workers.run_parallel(specs, worker_main, complete_count, report, "worker")
