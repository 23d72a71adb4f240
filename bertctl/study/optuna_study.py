"""Studies in Optuna's storage: creation, provenance, and keeping them consistent after crashes.

A bertctl study is an Optuna study whose user attributes say which gait it optimizes and how
it was run (``bertctl_*`` keys). Trials whose process died stay RUNNING in Optuna; TPE's
constant liar steers away from their parameters, so ``reap_dead_trials`` fails them and
enqueues their parameters again, exactly as Optuna's heartbeat callback does for stale ones.
"""

from __future__ import annotations

import datetime as dt
import os
import socket
import warnings
from dataclasses import asdict
from typing import Any

from bertctl import __version__
from bertctl.core.config import GaitConfig
from bertctl.errors import StudyError
from bertctl.study.optuna_access import fail_trial

__all__ = [
    "BASELINE_ATTR",
    "FAULT_ATTR",
    "GAIT_ATTR",
    "WORKER_ATTR",
    "create_or_load_study",
    "load_existing_study",
    "pick_study",
    "provenance",
    "reap_dead_trials",
    "record_invocation",
    "retry_faulted_trials",
    "retry_trial",
    "worker_id",
]

WORKER_ATTR = "worker"
BASELINE_ATTR = "baseline"
GAIT_ATTR = "bertctl_gait"
FAULT_ATTR = "fault"
MAX_RETRIES = 3


def worker_id() -> str:
    """``host:pid`` of this process, stored on each trial it runs."""
    return f"{socket.gethostname()}:{os.getpid()}"


def provenance(gait: GaitConfig, robot: dict[str, Any]) -> dict[str, Any]:
    """What a study records about its configuration: the gait file and the robot model."""
    return {
        "gait": gait.name,
        "pattern": gait.pattern,
        "objective": gait.objective,
        "hand_tuned": gait.hand_tuned.as_dict(),
        "pronk_weights": asdict(gait.pronk_weights),
        "search_space": gait.search_space.as_dict(),
        "study_file": gait.source.read_text(encoding="utf-8"),
        "robot": robot,
    }


def create_or_load_study(storage: Any, name: str, gait: GaitConfig, sampler: Any) -> Any:
    """The study ``name`` for ``gait``, created (maximizing) if new.

    Raises:
        StudyError: the study exists for another gait.
    """
    import optuna

    study = optuna.create_study(
        study_name=name, storage=storage, direction="maximize", sampler=sampler, load_if_exists=True
    )
    existing = study.user_attrs.get(GAIT_ATTR)
    if existing is None:
        study.set_user_attr(GAIT_ATTR, gait.name)
    elif existing != gait.name:
        raise StudyError(f"study {name!r} optimizes {existing!r}, not {gait.name!r}; choose another --study")
    return study


def load_existing_study(storage: Any, name: str, sampler: Any = None) -> Any:
    """Load a study that must exist.

    Raises:
        StudyError: no such study (the message lists those that exist).
    """
    import optuna

    names = optuna.get_all_study_names(storage)
    if name not in names:
        known = ", ".join(sorted(names)) or "none"
        raise StudyError(f"no study {name!r} in this storage; studies: {known}")
    return optuna.load_study(study_name=name, storage=storage, sampler=sampler)


def record_invocation(study: Any, command_line: str, config: dict[str, Any], extra: dict[str, Any]) -> None:
    """Append this command to the study's history, with the configuration and version it ran with."""
    history = list(study.user_attrs.get("bertctl_invocations", []))
    history.append(
        {
            "command_line": command_line,
            "bertctl_version": __version__,
            "started_at": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
            **extra,
        }
    )
    study.set_user_attr("bertctl_invocations", history)
    study.set_user_attr("bertctl_config", config)
    study.set_user_attr("bertctl_version", __version__)


def pid_alive(pid: int) -> bool:
    """Whether a process with this pid exists on this machine."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def reap_dead_trials(study: Any) -> list[int]:
    """Fail the RUNNING trials whose worker process on this host is gone, and retry them.

    Trials of workers on other hosts are left to Optuna's heartbeat (``fail_stale_trials``,
    called here too), which fails them once their grace period has passed.

    Returns:
        The numbers of the trials failed here.
    """
    import optuna
    from optuna.trial import TrialState

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        optuna.storages.fail_stale_trials(study)
    host = socket.gethostname()
    reaped = []
    for trial in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        owner = str(trial.user_attrs.get(WORKER_ATTR, ""))
        owner_host, _, pid = owner.rpartition(":")
        if owner_host != host or not pid.isdigit() or pid_alive(int(pid)):
            continue
        failed = fail_trial(study, trial)
        if failed is not None:  # None: another process got there first
            reaped.append(trial.number)
            retry_trial(study, failed)
    return reaped


def retry_trial(study: Any, trial: Any) -> bool:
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


def retry_faulted_trials(study: Any) -> list[int]:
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


def pick_study(storage: Any, requested: str | None) -> str:
    """The study a command works on: ``requested``, or the storage's only study.

    Raises:
        StudyError: no study, or several and none requested.
    """
    import optuna

    if requested:
        return requested
    names = sorted(optuna.get_all_study_names(storage))
    if len(names) == 1:
        return names[0]
    if not names:
        raise StudyError("the storage holds no study; run bertctl optimize first")
    raise StudyError(f"the storage holds several studies ({', '.join(names)}); choose one with --study")
