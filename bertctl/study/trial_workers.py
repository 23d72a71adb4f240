"""Processes that share one Optuna study's trials: the loop each runs, and the parent's pool.

Every worker (this process or a spawned one) loads the study from the storage and runs trials
until the study holds the target number of finished ones, so workers and several commands on
the same study share it without knowing of each other. What "finished" means is the caller's
(optimize counts complete trials; calibrate also counts pruned ones, models the simulation
refused). Queued trials (a baseline, retries of dead workers' trials) run in the parent first,
never in two workers at once. ``bertctl.optimize.optimize_workers`` and ``bertctl.calibrate.calibrate_workers``
supply the objective and the worker entry point; this module is the bookkeeping they share.
"""

from __future__ import annotations

import contextlib
import dataclasses
import multiprocessing
import os
import signal
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from typing import TYPE_CHECKING, Any, Protocol, TypeVar

from bertctl.core.interrupt import raise_if_stop_requested
from bertctl.errors import BertctlError, SimulationError, StorageFault
from bertctl.study.optuna_access import fail_trial, lost_queued_trial_race
from bertctl.study.optuna_study import WORKER_ATTR, reap_dead_trials, worker_id
from bertctl.study.sessions import fault_reason
from bertctl.study.storage import opened_storage

if TYPE_CHECKING:
    import optuna


__all__ = ["POLL_S", "PoolSpec", "drain_waiting", "run_parallel", "run_until", "state_counts", "worker_entry"]

POLL_S = 0.5

Counts = dict[Any, int]  # TrialState -> how many


class PoolSpec(Protocol):
    """What every worker spec carries (a frozen dataclass, picklable for spawned workers)."""

    url: str
    study: str
    target: int


Spec = TypeVar("Spec", bound=PoolSpec)


def state_counts(study: optuna.Study) -> Counts:
    """How many of the study's trials are in each ``TrialState``."""
    from optuna.trial import TrialState

    counts = dict.fromkeys(TrialState, 0)
    for trial in study.get_trials(deepcopy=False):
        counts[trial.state] += 1
    return counts


def run_until(study: optuna.Study, run_one: Callable[[], None], finished: Callable[[Counts], int], target: int) -> int:
    """Run trials here (``run_one``: one ``study.optimize(..., n_trials=1)``) until ``finished``
    counts ``target``; returns how many this process ran.

    Between trials is a safe point for Ctrl-C (``core.interrupt``). While the last trials run
    elsewhere it waits, reaping trials of processes that died, rather than overshooting.
    """
    from optuna.trial import TrialState

    ran = 0
    while True:
        counts = state_counts(study)
        done = finished(counts)
        if done >= target:
            return ran
        raise_if_stop_requested()
        if done + counts[TrialState.RUNNING] >= target:
            time.sleep(POLL_S)  # the last trials are running elsewhere; one may still fail
            reap_dead_trials(study)  # ... or belong to a process that died
            continue
        try:
            with _storage_faults(study):
                run_one()
        except ValueError as exc:
            if not lost_queued_trial_race(exc):
                raise
            continue  # another process ran the same queued trial and told it first: its result stands
        ran += 1


def _fault_behind(exc: BaseException) -> BaseException | None:
    """The storage's error behind ``exc`` (itself, or one it was raised from or while handling),
    or None: Optuna turns a failed ``tell`` into ``AssertionError("Should not reach.")``."""
    import sqlite3

    import optuna
    from sqlalchemy.exc import SQLAlchemyError

    seen: BaseException | None = exc
    while seen is not None:
        if isinstance(seen, (StorageFault, SQLAlchemyError, sqlite3.Error, optuna.exceptions.StorageInternalError)):
            return seen
        seen = seen.__cause__ or seen.__context__
    return None


@contextlib.contextmanager
def _storage_faults(study: optuna.Study) -> Iterator[None]:
    """A storage that fails while a trial runs (a full disk, ``ulimit -f``, failing I/O, a replaced
    file) becomes one ``StorageFault``; the trial this process was running is failed if the
    storage still takes the write, else the next run reaps it (its process is gone by then).

    Raises:
        StorageFault: the storage failed; the trial in flight was not stored.
    """
    try:
        yield
    except Exception as exc:  # Optuna raises AssertionError or UnboundLocalError when its tell failed
        fault = _fault_behind(exc)
        if fault is None:
            raise
        _fail_own_trials(study)
        if isinstance(fault, StorageFault):
            raise fault from None
        raise StorageFault(
            f"the storage failed while a trial ran: {fault_reason(fault)} (a full disk, or a file size limit such "
            "as ulimit -f?); that trial was not stored and runs again next time"
        ) from None


def _fail_own_trials(study: optuna.Study) -> None:
    """Fail this process's RUNNING trials, if the storage still takes a write (best effort)."""
    from optuna.trial import TrialState

    with contextlib.suppress(Exception):  # the storage is failing: the next run reaps them instead
        for trial in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
            if trial.user_attrs.get(WORKER_ATTR) == worker_id():
                fail_trial(study, trial)


def drain_waiting(
    spec: Spec,
    run_worker: Callable[[Spec, Callable[[Any], None]], int],
    finished: Callable[[Counts], int],
    report: Callable[[Any], None],
) -> None:
    """Run the study's queued trials in this process, one worker target at a time."""
    import optuna
    from optuna.trial import TrialState

    with opened_storage(spec.url, heartbeat=False, create=False, check_file=False) as storage:
        study = optuna.load_study(study_name=spec.study, storage=storage)
        while True:
            counts = state_counts(study)
            done = finished(counts)
            if counts[TrialState.WAITING] == 0 or done >= spec.target:
                return
            run_worker(dataclasses.replace(spec, target=done + 1), report)


def worker_entry(entry: Callable[[Spec], None], spec: Spec, errors: Any) -> None:
    """A spawned worker: ``entry(spec)``, and a ``BertctlError`` sent to the parent (``errors``)
    and exited with instead of a traceback on the terminal (multiprocessing printed one per worker)."""
    try:
        entry(spec)
    except BertctlError as exc:
        errors.put((type(exc).__name__, str(exc)))
        sys.exit(exc.exit_code)


def _drained(errors: Any) -> list[tuple[str, str]]:
    drained = []
    while not errors.empty():
        drained.append(errors.get())
    return drained


def run_parallel(
    specs: Sequence[Spec],
    entry: Callable[[Spec], None],
    finished: Callable[[Counts], int],
    report: Callable[[Any], None],
    what: str,
) -> None:
    """Spawn one worker per spec (each builds its own PyBullet clients) and poll the study.

    ``entry`` must be a module-level function (spawned workers import it by module path) that
    stops on SIGTERM like on Ctrl-C. ``what`` names the workers in process names and errors.

    Raises:
        KeyboardInterrupt: Ctrl-C or SIGTERM here (the workers are stopped and joined first).
        SimulationError: a worker stopped with an error (its finished trials are stored).
    """
    import optuna

    context = multiprocessing.get_context("spawn")
    errors = context.SimpleQueue()  # each worker's BertctlError, as one line for the parent to raise
    workers = []
    for index, spec in enumerate(specs):
        process = context.Process(target=worker_entry, args=(entry, spec, errors), name=f"bertctl-{what}-{index}")
        process.start()
        workers.append(process)
    first = specs[0]
    with opened_storage(first.url, heartbeat=False, create=False, check_file=False) as storage:
        study = optuna.load_study(study_name=first.study, storage=storage)
        try:
            while any(p.is_alive() for p in workers):
                raise_if_stop_requested()
                report(study)
                if finished(state_counts(study)) >= first.target:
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
    faults = [message for kind, message in _drained(errors) if kind == "StorageFault"]
    if faults:  # the storage failed under them: the same one line as a single process gives
        raise StorageFault(faults[0])
    if crashed:
        raise SimulationError(
            f"{len(crashed)} of {len(workers)} {what} workers stopped with exit codes {crashed}; "
            "their finished trials are stored"
        )
