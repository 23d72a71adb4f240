"""Studies in Optuna's storage: creation, choosing one, and keeping them consistent after crashes.

A bertctl study is an Optuna study whose one user attribute, ``bertctl_gait``, says which gait
it optimizes; its metric name is the objective's (``speed_mps``, ``pronk_reward``), which
optuna-dashboard shows. How it was run lives in bertctl's tables (``bertctl.study.metadata``).

Trials whose process died stay RUNNING in Optuna; TPE's constant liar steers away from their
parameters, so ``reap_dead_trials`` fails them and enqueues their parameters again, exactly as
Optuna's heartbeat callback does for stale ones. That includes the orphans of a process killed
between Optuna creating its trial and the trial's first heartbeat: no worker attribute, no
heartbeat row, so Optuna's check never sees them.

``load_existing_study`` and ``create_or_load_study`` refuse a study holding a row that cannot
be read (``bertctl.study.trial_rows``) before anything is written.
"""

from __future__ import annotations

import datetime as dt
import os
import socket
import time
import warnings
from typing import TYPE_CHECKING

from bertctl.core.config import GaitConfig
from bertctl.errors import ConfigError, StudyError
from bertctl.study.optuna_access import engine_of, fail_trial, heartbeat_trial_ids, study_names, trial_id_of
from bertctl.study.trial_rows import UNREADABLE_ERRORS, check_readable, unreadable_row

if TYPE_CHECKING:
    import optuna
    from optuna.samplers import BaseSampler
    from optuna.storages import RDBStorage
    from optuna.trial import FrozenTrial

__all__ = [
    "BASELINE_ATTR",
    "FAULT_ATTR",
    "GAIT_ATTR",
    "GRACE_PERIOD_S",
    "HEARTBEAT_INTERVAL_S",
    "WORKER_ATTR",
    "check_study_name",
    "create_or_load_study",
    "load_existing_study",
    "pick_study",
    "reap_dead_trials",
    "retry_faulted_trials",
    "retry_trial",
    "worker_id",
]

# Every writer sends a heartbeat this often; a RUNNING trial without one for the grace period
# is stale (its process died) and gets failed and retried (``bertctl.study.storage`` sets them).
HEARTBEAT_INTERVAL_S = 2
GRACE_PERIOD_S = 10
WORKER_ATTR = "worker"
BASELINE_ATTR = "baseline"
GAIT_ATTR = "bertctl_gait"
FAULT_ATTR = "fault"
MAX_RETRIES = 3


def worker_id() -> str:
    """``host:pid`` of this process, stored on each trial it runs."""
    return f"{socket.gethostname()}:{os.getpid()}"


def create_or_load_study(storage: RDBStorage, name: str, gait: GaitConfig, sampler: BaseSampler | None) -> optuna.Study:
    """The study ``name`` for ``gait``, created (maximizing) if new.

    Raises:
        StudyError: the study exists for another gait, or was not made by ``bertctl optimize``
            (a calibration study, another tool's): it is left as it was.
    """
    import optuna

    if name in study_names(storage):
        _check_adoptable(load_existing_study(storage, name), name)
    study = optuna.create_study(
        study_name=name, storage=storage, direction="maximize", sampler=sampler, load_if_exists=True
    )
    existing = study.user_attrs.get(GAIT_ATTR)
    if existing is None:
        study.set_user_attr(GAIT_ATTR, gait.name)
    elif existing != gait.name:
        raise StudyError(f"study {name!r} optimizes {existing!r}, not {gait.name!r}; choose another --study")
    if study.metric_names != [gait.metric_name]:
        with warnings.catch_warnings():  # "experimental" since Optuna 3.2
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            study.set_metric_names([gait.metric_name])
    return study


def _check_adoptable(study: optuna.Study, name: str) -> None:
    """An existing study without bertctl's gait tag is adopted only if it is empty: one that
    ``create_or_load_study`` created and did not get to tag (a crash in between)."""
    import optuna

    if GAIT_ATTR in study.user_attrs:
        return
    if study.direction != optuna.study.StudyDirection.MAXIMIZE or study.user_attrs or study.trials:
        raise StudyError(
            f"study {name!r} was not made by bertctl optimize (a calibration study, or another tool's); "
            "choose another --study"
        )


def load_existing_study(
    storage: RDBStorage, name: str, sampler: BaseSampler | None = None, *, check_rows: bool = True
) -> optuna.Study:
    """Load a study that must exist; with ``check_rows``, every row of it must be readable
    (``check_readable``). A listing passes False and shows an unreadable trial as such.

    Raises:
        StudyError: no such study (the message lists those that exist).
        StorageError: a row of the study cannot be read.
    """
    import optuna

    names = study_names(storage)
    if name not in names:
        known = ", ".join(sorted(names)) or "none"
        raise StudyError(f"no study {name!r} in this storage; studies: {known}")
    try:
        study = optuna.load_study(study_name=name, storage=storage, sampler=sampler)
    except UNREADABLE_ERRORS as exc:
        raise unreadable_row(name, "the study", exc) from None
    if check_rows:
        check_readable(study)
    return study


def pid_alive(pid: int) -> bool:
    """Whether a process with this pid exists on this machine."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def reap_dead_trials(study: optuna.Study) -> list[int]:
    """Fail the RUNNING trials nobody runs any more, and retry them: those whose worker process
    on this host is gone, and orphans (``orphaned_trials``).

    Trials of workers on other hosts are left to Optuna's heartbeat (``fail_stale_trials``,
    called here too), which fails them once their grace period has passed.

    Returns:
        The numbers of the trials failed here, by either rule: a worker killed more than the
        grace period before this call has a stale heartbeat too, and is reported all the same.
    """
    from optuna.trial import TrialState

    stale = _fail_stale_trials(study)
    host = socket.gethostname()
    running = study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))
    dead = []
    for trial in running:
        owner = str(trial.user_attrs.get(WORKER_ATTR, ""))
        owner_host, _, pid = owner.rpartition(":")
        if owner_host == host and pid.isdigit() and not pid_alive(int(pid)):
            dead.append(trial)
    reaped = []
    for trial in [*dead, *orphaned_trials(study, running)]:
        failed = fail_trial(study, trial)
        if failed is not None:  # None: another process got there first
            reaped.append(trial.number)
            if failed.params or "fixed_params" in failed.system_attrs:  # else nothing was chosen yet
                retry_trial(study, failed)
    return sorted([*stale, *reaped])


def _fail_stale_trials(study: optuna.Study) -> list[int]:
    """Optuna's ``fail_stale_trials`` (which retries through ``retry_trial``, the storage's
    callback); the numbers of the RUNNING trials it failed and queued again."""
    import optuna
    from optuna.trial import TrialState

    running = {t.number for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        optuna.storages.fail_stale_trials(study)
    trials = study.get_trials(deepcopy=False)
    retried = {t.system_attrs.get("failed_trial") for t in trials}
    return [t.number for t in trials if t.number in running and t.state == TrialState.FAIL and t.number in retried]


# When this process first saw each orphan candidate: (storage URL, trial id) -> time.monotonic().
_orphans_seen: dict[tuple[str, int], float] = {}


def orphaned_trials(study: optuna.Study, running: list[FrozenTrial]) -> list[FrozenTrial]:
    """The RUNNING trials no process owns: no ``worker`` attribute and no heartbeat row, for
    longer than the grace period.

    A live trial cannot look like that: Optuna starts its heartbeat as soon as it has created
    the trial, and bertctl's objective sets ``worker`` first thing. Its age is measured on a
    clock its creator shares: by its start time for an SQLite storage (one host), and for
    other storages by how long this process has seen it so (hosts' clocks may differ).
    """
    engine = engine_of(study)
    url = str(engine.url)
    candidates = {trial_id_of(t): t for t in running if WORKER_ATTR not in t.user_attrs}
    beating = heartbeat_trial_ids(study, candidates)
    for key in [k for k in _orphans_seen if k[0] == url and (k[1] not in candidates or k[1] in beating)]:
        del _orphans_seen[key]
    one_host = engine.dialect.name == "sqlite"
    now, wall = time.monotonic(), dt.datetime.now()  # naive local time, as Optuna's datetime_start
    orphans = []
    for trial_id, trial in candidates.items():
        if trial_id in beating:
            continue
        seen_s = now - _orphans_seen.setdefault((url, trial_id), now)
        age_s = (wall - trial.datetime_start).total_seconds() if one_host and trial.datetime_start else 0.0
        if max(seen_s, age_s) > GRACE_PERIOD_S:
            orphans.append(trial)
    return orphans


def retry_trial(study: optuna.Study, trial: FrozenTrial) -> bool:
    """Enqueue the parameters of a trial that failed for a reason not its own (its process died).

    Like Optuna's ``RetryFailedTrialCallback`` (same ``failed_trial`` and ``retry_history``
    system attributes, at most ``MAX_RETRIES`` retries), but without the dead worker's
    ``worker`` attribute, which would make the retry look dead too.
    """
    import optuna

    history = [*trial.system_attrs.get("retry_history", []), trial.number]
    if len(history) > MAX_RETRIES:
        return False
    user_attrs = {k: v for k, v in trial.user_attrs.items() if k in (BASELINE_ATTR,)}
    study.add_trial(
        optuna.create_trial(
            state=optuna.trial.TrialState.WAITING,
            params=trial.params,
            distributions=trial.distributions,
            user_attrs=user_attrs,
            system_attrs={**trial.system_attrs, "failed_trial": trial.number, "retry_history": history},
        )
    )
    return True


def retry_faulted_trials(study: optuna.Study) -> list[int]:
    """Queue again the trials that failed by a hardware fault (``fault`` attribute) and have no
    retry yet; returns their numbers."""
    from optuna.trial import TrialState

    trials = study.get_trials(deepcopy=False)
    retried = {t.system_attrs.get("failed_trial") for t in trials}
    queued = []
    for trial in trials:
        faulted = trial.state == TrialState.FAIL and trial.user_attrs.get(FAULT_ATTR)
        if faulted and trial.number not in retried and retry_trial(study, trial):
            queued.append(trial.number)
    return queued


def check_study_name(name: str | None) -> None:
    """A study a command was asked for by name (None: not asked) must have one.

    Raises:
        ConfigError: an empty name (``--study ''``), which would otherwise mean "the default".
    """
    if name is not None and not name.strip():
        raise ConfigError("--study is empty: give a study's name, or leave it out for the default")


def pick_study(storage: RDBStorage, requested: str | None) -> str:
    """The study a command works on: ``requested``, or the storage's only study.

    Raises:
        ConfigError: an empty name.
        StudyError: no study, or several and none requested.
    """
    check_study_name(requested)
    if requested is not None:
        return requested
    names = sorted(study_names(storage))
    if len(names) == 1:
        return names[0]
    if not names:
        raise StudyError("the storage holds no study; run bertctl optimize first")
    raise StudyError(f"the storage holds several studies ({', '.join(names)}); choose one with --study")
