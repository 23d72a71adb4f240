"""The RL stage of ``bertctl reproduce GAIT --seeds N``: every RL arm's seeds as one queue.

Each arm is a seed group (``bertctl.pipeline.arms_plan``); their jobs go to one
``bertctl.rl.seed_runner.run_seed_jobs`` call, seed-major (seed 0 of every arm, then seed 1, ...),
so that ``n_jobs`` seeds train at once until no work remains, whichever arm they belong to, and a
stop leaves every arm about as far along. Seeds that another process is training (the workers of
a command killed with kill -9 train on: each in its own process group) are waited for, not trained
again; one that ended interrupted is then resumed from its checkpoint. Progress goes to
``on_progress`` as one ``ArmProgress`` per arm; nothing is printed.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from bertctl.errors import InterruptError
from bertctl.pipeline.arms_plan import ArmPlan, arm_request, plan_arm
from bertctl.rl.run_table import RlRun, opened_run_storage, reap_dead_runs, runs_of
from bertctl.rl.seed_runner import SeedJob, SeedOutcome, run_seed_jobs
from bertctl.rl.train_request import TrainRequest
from bertctl.study.storage import session_scope

__all__ = ["ArmOutcome", "ArmProgress", "train_arms"]

WAIT_POLL_S = 5.0
"""How often the rows of seeds trained by another process are read while they are waited for."""
_ROUNDS = 3  # queues per call: the first, then what seeds of other processes left interrupted


@dataclass(frozen=True)
class ArmProgress:
    """One RL arm's progress: env steps over all its seeds, and its finished seeds."""

    arm: str
    steps_done: int
    steps_total: int
    seeds_done: int
    seeds_total: int


@dataclass
class ArmOutcome:
    """How one RL arm stands after the stage: its seed group, the seeds it has finished, and this
    call's outcome of each seed it trained."""

    arm: str
    group: str
    seeds: tuple[int, ...]
    finished: list[int] = field(default_factory=list)
    trained: list[SeedOutcome] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    devices: tuple[str, ...] = ()  # where its seeds' gradient steps ran (``learners.device_used``)

    @property
    def complete(self) -> bool:
        return set(self.seeds) <= set(self.finished)

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-able data."""
        return {
            "arm": self.arm,
            "group": self.group,
            "seeds": list(self.seeds),
            "finished_seeds": sorted(self.finished),
            "complete": self.complete,
            "trained": [o.as_dict() for o in self.trained],
            "notes": self.notes,
            "devices": list(self.devices),
        }


class _Tally:
    """Env steps and finished seeds per arm, from the plans and the workers' events."""

    def __init__(self, plans: Sequence[ArmPlan], steps: int, on_progress: Callable[[ArmProgress], None] | None):
        self.steps, self.on_progress = steps, on_progress
        # a resumed seed counts its checkpoint's steps from the start: they are not this call's work
        self.done = {p.arm: {s: steps for s in p.finished} | dict(p.running) | dict(p.resumed) for p in plans}
        self.finished = {p.arm: set(p.finished) for p in plans}
        self.seeds = {p.arm: p.seeds for p in plans}

    def event(self, job: SeedJob, event: dict[str, Any]) -> None:
        arm = str(job.group.get("arm"))
        kind = event.get("event")
        if kind == "progress":
            # a seed at its last step still has its final evaluation to run: its arm ends at its result
            self.done[arm][job.seed] = min(int(event.get("steps") or 0), self.steps - 1)
        elif kind == "result" and (event.get("result") or {}).get("status") == "finished":
            self.done[arm][job.seed] = self.steps
            self.finished[arm].add(job.seed)
        self.show(arm)

    def show(self, arm: str) -> None:
        if self.on_progress is not None:
            total = len(self.seeds[arm])
            done = min(sum(self.done[arm].values()), total * self.steps)
            self.on_progress(ArmProgress(arm, done, total * self.steps, len(self.finished[arm]), total))


def _runs(url: str, study: str) -> list[RlRun]:
    """The study's runs, dead ones first marked interrupted."""
    with opened_run_storage(url) as storage:
        with session_scope(storage.engine) as session:
            reap_dead_runs(session, study)
        with session_scope(storage.engine) as session:
            runs = runs_of(session, study)
            session.expunge_all()
    return runs


def train_arms(
    base: TrainRequest,
    arms: Sequence[str],
    seeds: Sequence[int],
    n_jobs: int,
    on_progress: Callable[[ArmProgress], None] | None = None,
    sleep: Callable[[float], None] = time.sleep,
) -> list[ArmOutcome]:
    """Bring each RL arm of ``arms`` to ``seeds`` finished seeds, ``n_jobs`` processes at a time.

    Args:
        base: what every arm's runs share (``base.storage`` a resolved URL, ``base.study`` set);
            ``arm_request`` gives each arm's kind, CPG and pushes.
        arms: the RL arms (``arms_plan.RL_ARMS``), in table order.
        seeds: the seeds each arm trains.
        n_jobs: worker processes at once.
        on_progress: each arm's progress, in this thread.
        sleep: how to wait for seeds another process trains (tests pass a fake).

    Returns:
        One outcome per arm.

    Raises:
        InterruptError: a Ctrl-C or SIGTERM stopped the queue, once its running seeds had
            checkpointed (the same call again resumes them).
        ConfigError: every seed refused the same bad input before any trained.
        StorageError: the storage cannot be read.
    """
    requests = {arm: arm_request(arm, base) for arm in arms}
    outcomes = {arm: ArmOutcome(arm, "", tuple(seeds)) for arm in arms}
    rounds = 0
    while True:
        runs = _runs(str(base.storage), str(base.study))
        plans = [plan_arm(arm, requests[arm], seeds, runs) for arm in arms]
        tally = _Tally(plans, base.steps, on_progress)
        for plan in plans:
            outcome = outcomes[plan.arm]
            outcome.group, outcome.seeds, outcome.finished, outcome.notes, outcome.devices = (
                plan.group,
                plan.seeds,
                sorted(plan.finished),
                plan.notes,
                plan.devices,
            )
            tally.show(plan.arm)
        jobs = _seed_major([j for p in plans for j in p.jobs])
        if jobs and rounds < _ROUNDS:
            rounds += 1
            if _run_round(jobs, n_jobs, tally, outcomes):
                raise InterruptError(_stopped_message(outcomes.values()))
        elif any(p.running for p in plans):
            sleep(WAIT_POLL_S)
        else:
            break
    return [outcomes[arm] for arm in arms]


def _run_round(jobs: list[SeedJob], n_jobs: int, tally: _Tally, outcomes: dict[str, ArmOutcome]) -> bool:
    """Run one queue of jobs; whether a Ctrl-C or SIGTERM stopped it."""
    result = run_seed_jobs(jobs, n_jobs, on_job_event=tally.event)
    for job, outcome in zip(jobs, result.outcomes, strict=True):
        outcomes[str(job.group.get("arm"))].trained.append(outcome)
    for arm, done in tally.finished.items():
        outcomes[arm].finished = sorted(done)
    return result.stopped


def _stopped_message(outcomes: Iterable[ArmOutcome]) -> str:
    """``interrupted; finished seeds: rl-scratch 1 of 2, ...; the same command resumes the rest``."""
    done = ", ".join(f"{o.arm} {len(o.finished)} of {len(o.seeds)}" for o in outcomes)
    return f"interrupted; finished seeds: {done}; the same command resumes the rest from their checkpoints"


def _seed_major(jobs: Sequence[SeedJob]) -> list[SeedJob]:
    """Seed 0 of every arm first, then seed 1, ...: a stopped stage leaves the arms even."""
    return sorted(jobs, key=lambda j: j.seed)
