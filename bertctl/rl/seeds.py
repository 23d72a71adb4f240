"""Seeds as an axis: ``train-residual --seeds 0-4 --n-jobs 2`` trains one run per seed, each in a
process of its own (``bertctl.rl.seed_runner``), the runs forming a seed group.

A seed group is the runs of one command: each run's configuration holds the group's record
(``bertctl.rl.run_table.seed_group``): its name (``seeds-<UTC time>-<hex>``), every seed it was asked
for and the request every seed was built from, so that ``--resume GROUP`` can continue the
group later: each interrupted run from its checkpoint, and each seed that has no run yet (the
command was stopped before its turn) or whose run died before its first checkpoint as a new run
of the group. The report aggregates a group's seeds into one arm (``bertctl.report.arms``).

``parse_seeds`` reads ``--seeds``; ``train_seeds`` and ``resume_group`` run a group and return a
``SeedGroupResult`` with each seed's outcome.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import os
import re
import secrets
from collections.abc import Sequence

from bertctl.errors import ConfigError, StudyError
from bertctl.rl.run_table import SEED_GROUP_KEY, RlRun, opened_run_storage, reap_dead_runs, run_group, runs_of
from bertctl.rl.seed_runner import (
    SeedEvent,
    SeedGroupResult,
    SeedJob,
    SeedOutcome,
    request_from_record,
    request_record,
    run_seed_jobs,
)
from bertctl.rl.train_request import TrainRequest
from bertctl.study.storage import resolve_storage_url, session_scope

__all__ = [
    "MAX_SEEDS",
    "SeedGroupResult",
    "SeedJob",
    "SeedOutcome",
    "group_jobs",
    "is_group_name",
    "new_group_name",
    "parse_seeds",
    "resume_group",
    "resume_jobs",
    "train_seeds",
]

MAX_SEEDS = 1000
_MAX_SEED = 2**31 - 1
_ITEM = re.compile(r"([0-9]+)(?:-([0-9]+))?", re.ASCII)
_GROUP = re.compile(r"seeds-[0-9]{8}-[0-9]{6}-[0-9a-f]{4}", re.ASCII)


def parse_seeds(text: str) -> tuple[int, ...]:
    """The seeds of ``--seeds``: ``0-4`` (a range, both ends in), ``0,2,5``, or both (``0-2,7``).

    Raises:
        ConfigError: anything else: a range that runs backwards (``3-1``), a non-number, an
            empty item, a seed given twice, one past 2^31 - 1, more than ``MAX_SEEDS`` seeds.
    """
    seeds: list[int] = []
    for raw in text.split(","):
        item = raw.strip()
        match = _ITEM.fullmatch(item)
        if match is None:
            raise ConfigError(f"--seeds expects seeds such as 0-4 or 0,2,5, got {text!r}")
        first = int(match.group(1))
        last = int(match.group(2)) if match.group(2) is not None else first
        if last < first:
            raise ConfigError(f"--seeds: the range {item} runs backwards (did you mean {last}-{first}?)")
        if last > _MAX_SEED:
            raise ConfigError(f"--seeds: seeds must be in [0, 2^31 - 1], got {last}")
        if len(seeds) + last - first + 1 > MAX_SEEDS:
            raise ConfigError(f"--seeds: at most {MAX_SEEDS} seeds, got more in {text!r}")
        seeds += range(first, last + 1)
    twice = sorted({s for s in seeds if seeds.count(s) > 1})
    if twice:
        raise ConfigError(f"--seeds: seed {twice[0]} is given twice in {text!r}")
    return tuple(seeds)


def new_group_name(now: dt.datetime | None = None) -> str:
    """A new seed group's name: ``seeds-20250101-120000-1a2b`` (UTC time, 4 random hex digits)."""
    now = now or dt.datetime.now(dt.UTC)
    return f"seeds-{now:%Y%m%d-%H%M%S}-{secrets.token_hex(2)}"


def is_group_name(text: str) -> bool:
    """Whether ``text`` names a seed group (``new_group_name``'s form), not a run id."""
    return _GROUP.fullmatch(text) is not None


def _threads_each(request: TrainRequest, n_jobs: int) -> TrainRequest:
    """With several processes at once and no --torch-threads, the cores shared out among them."""
    if request.torch_threads is not None or n_jobs <= 1:
        return request
    return dataclasses.replace(request, torch_threads=max(1, (os.cpu_count() or 1) // n_jobs))


def group_jobs(request: TrainRequest, seeds: Sequence[int], name: str | None = None) -> list[SeedJob]:
    """One job per seed of a new seed group: ``request`` with that seed.

    Raises:
        ConfigError: no seeds, or a seed ``TrainRequest`` refuses.
    """
    if not seeds:
        raise ConfigError("--seeds names no seed")
    fields = {**request_record(request), "storage": None}  # a server URL may hold a password; resume names it
    record = {"name": name or new_group_name(), "seeds": list(seeds), "request": fields}
    return [SeedJob(seed, dataclasses.replace(request, seed=seed), record) for seed in seeds]


def train_seeds(
    request: TrainRequest, seeds: Sequence[int], n_jobs: int = 1, on_event: SeedEvent | None = None
) -> SeedGroupResult:
    """Train one run per seed, ``n_jobs`` processes at a time, as one seed group.

    Args:
        request: what every seed runs (its ``seed`` is replaced; ``resume`` must be None).
        seeds: the seeds (``parse_seeds``).
        n_jobs: processes at once (each with cpu_count / n_jobs torch threads unless
            ``request.torch_threads`` says otherwise).
        on_event: called in this thread as ``on_event(seed, event)`` with each seed's progress
            (``{"event": "progress", "steps", "target", "recent_return"}``, ``{"event":
            "episode", "done", "total"}``) and its end (``result`` or ``error``).

    Raises:
        ConfigError, StorageError: bad input (nothing is stored); also when every seed failed
            with the same bad input (its message).
    """
    _check_jobs(n_jobs)
    if request.resume is not None:
        raise ConfigError("a seed group resumes with --resume GROUP; leave out --seeds")
    url = resolve_storage_url(request.storage, must_exist=True)
    request = _threads_each(dataclasses.replace(request, storage=url), n_jobs)
    jobs = group_jobs(request, seeds)
    return _with_run_ids(url, run_seed_jobs(jobs, n_jobs, on_event))


def resume_group(
    request: TrainRequest,
    name: str,
    n_jobs: int = 1,
    on_event: SeedEvent | None = None,
    add_seeds: Sequence[int] = (),
) -> SeedGroupResult:
    """Continue a seed group: resume its interrupted runs and start the seeds it lacks.

    ``request`` gives the storage and how to run (torch threads, device, keeping the replay
    buffer); what each seed trains is the group's own. ``add_seeds`` widens the group: those
    seeds train what the group's others trained, and the report counts them as its seeds.

    Raises:
        ConfigError: an added seed the group already has.
        StudyError: no such group, or nothing in it to resume (every seed finished, running or
            failed, and none added).
    """
    _check_jobs(n_jobs)
    url = resolve_storage_url(request.storage, must_exist=True)
    with opened_run_storage(url) as storage:
        with session_scope(storage.engine) as session:
            reap_dead_runs(session)
        with session_scope(storage.engine) as session:
            runs = [r for r in runs_of(session) if run_group(r) == name]
            session.expunge_all()
    request = _threads_each(dataclasses.replace(request, storage=url), n_jobs)
    jobs, notes = resume_jobs(request, name, runs, add_seeds)
    result = _with_run_ids(url, run_seed_jobs(jobs, n_jobs, on_event))
    result.notes = notes + result.notes
    return result


def resume_jobs(
    request: TrainRequest, name: str, runs: Sequence[RlRun], add_seeds: Sequence[int] = ()
) -> tuple[list[SeedJob], list[str]]:
    """The jobs that continue seed group ``name`` from its ``runs`` (and train ``add_seeds``, which
    join the group), and notes on the seeds left alone.

    Raises:
        ConfigError: an added seed the group already has.
        StudyError: no run of that group, or nothing to resume.
    """
    if not runs:
        raise StudyError(f"no seed group {name!r} in this storage (bertctl runs --json shows each run's group)")
    record = max(runs, key=lambda r: r.id).config[SEED_GROUP_KEY]
    taken = sorted(set(add_seeds) & set(record["seeds"]))
    if taken:
        raise ConfigError(f"seed {taken[0]} is already in seed group {name}; --seeds with --resume adds new seeds")
    if add_seeds:
        record = {**record, "seeds": [*record["seeds"], *add_seeds]}
    known = {f.name for f in dataclasses.fields(TrainRequest)}  # a field of an older bertctl is left out
    stored = {k: v for k, v in record["request"].items() if k in known}
    stored.update(storage=request.storage, resume=None, command_line=request.command_line)
    for key in ("torch_threads", "device", "keep_replay_buffer"):
        stored[key] = getattr(request, key)
    newest = {r.seed: r for r in sorted(runs, key=lambda r: r.id)}
    jobs, notes = [], []
    for seed in record["seeds"]:
        run = newest.get(seed)
        if run is None or (run.status == "interrupted" and not _has_checkpoint(run)):
            if run is not None:
                notes.append(f"seed {seed}: {run.name} stopped before its first checkpoint; it starts again")
            jobs.append(SeedJob(seed, request_from_record({**stored, "seed": seed}), record))
        elif run.status == "interrupted":
            jobs.append(SeedJob(seed, dataclasses.replace(request, resume=run.id, seed=seed), record, run.id))
        elif run.status == "running":
            notes.append(f"seed {seed}: {run.name} is running (pid {run.pid} on {run.host}); left alone")
        elif run.status == "failed":
            notes.append(f"seed {seed}: {run.name} failed ({run.error}); not resumed")
    if not jobs:
        states = ", ".join(f"seed {s}: {newest[s].status}" for s in record["seeds"] if s in newest)
        raise StudyError(f"seed group {name}: nothing to resume ({states})")
    return jobs, notes


def _has_checkpoint(run: RlRun) -> bool:
    return bool(run.model_path and run.checkpoint_step > 0 and run.replay_buffer_path)


def _check_jobs(n_jobs: int) -> None:
    if n_jobs < 1:
        raise ConfigError(f"--n-jobs must be at least 1, got {n_jobs}")


def _with_run_ids(url: str, result: SeedGroupResult) -> SeedGroupResult:
    """Each unfinished outcome's run (the group's newest run of its seed) and the steps it stands
    at, from the rows: a stopped seed's checkpoint is newer than its last progress event."""
    if all(o.status == "finished" for o in result.outcomes):
        return result
    with opened_run_storage(url) as storage, session_scope(storage.engine) as session:
        newest = {r.seed: (r.id, r.steps_done) for r in runs_of(session) if run_group(r) == result.group}
    for outcome in result.outcomes:
        if outcome.status not in ("finished", "not started") and outcome.seed in newest:
            outcome.run_id, outcome.steps_done = newest[outcome.seed]
    return result
