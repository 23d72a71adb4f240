"""The processes of a seed group: one ``bertctl.rl.seed_worker`` per seed, ``n_jobs`` at a time.

Each seed trains in a process of its own, started in its own process group, so that a Ctrl-C at
the terminal reaches this process only; this one forwards it. The first Ctrl-C or SIGTERM sends
each running seed one SIGTERM (it checkpoints at its next environment step and is marked
interrupted, as a single run is) and starts no more seeds; a second one sends another (each
seed then stops at once, still saving what it learned). A seed that fails does not stop the
others. A worker reports on a pipe of its own, one JSON object a line (``progress``,
``episode``, then ``result`` or ``error``); its stdout and stderr go to a log whose last lines
its outcome keeps.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import queue
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

from bertctl.core.model import model_from_dict, resolve_model
from bertctl.errors import ConfigError
from bertctl.rl.train_request import TrainRequest

__all__ = [
    "LOG_TAIL_LINES",
    "WORKER",
    "SeedEvent",
    "SeedGroupResult",
    "SeedJob",
    "SeedOutcome",
    "request_from_record",
    "request_record",
    "run_seed_jobs",
]

WORKER: tuple[str, ...] = (sys.executable, "-m", "bertctl.rl.seed_worker")
LOG_TAIL_LINES = 8
_POLL_S = 0.2
_EXIT_GRACE_S = 2.0  # a worker that exited but whose pipe stays open (an heir holds it)
_STOP_WAIT_S = 120.0  # for a stopped seed to save its checkpoint
SeedEvent = Callable[[int, dict[str, Any]], None]


def request_record(request: TrainRequest) -> dict[str, Any]:
    """The request's fields as JSON-able data (what a worker gets, and a seed group keeps), the
    robot model in its stored form (``RobotModel.as_dict``): a worker never reads its file."""
    fields = dataclasses.asdict(request)
    fields["model"] = request.model.as_dict() if request.model is not None else None
    return fields


def request_from_record(fields: dict[str, Any]) -> TrainRequest:
    """The request ``request_record`` made ``fields`` of. A seed group of an older bertctl kept
    the model's name or file (a string), read as it was then.

    Raises:
        ConfigError, UnknownNameError: a field ``TrainRequest`` refuses, a broken stored model.
    """
    model = fields.get("model")
    if isinstance(model, dict):
        model = model_from_dict(model)
    elif model is not None:
        model = resolve_model(str(model))
    return TrainRequest(**{**fields, "model": model})


@dataclass(frozen=True)
class SeedJob:
    """One seed's run: its request (``resume`` set where it continues a run) and its group's record."""

    seed: int
    request: TrainRequest
    group: dict[str, Any]
    run_id: int | None = None


@dataclass
class SeedOutcome:
    """How one seed ended: ``finished``, ``interrupted``, ``failed`` or ``not started``."""

    seed: int
    status: str
    exit_code: int = 0
    run_id: int | None = None
    error: str | None = None
    result: dict[str, Any] | None = None  # ``TrainResult.as_dict`` of a finished seed
    steps_done: int | None = None
    log_tail: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-able data."""
        return {
            "seed": self.seed,
            "run": f"run-{self.run_id}" if self.run_id is not None else None,
            "run_id": self.run_id,
            "status": self.status,
            "exit_code": self.exit_code,
            "steps_done": self.result["steps_done"] if self.result else self.steps_done,
            "steps_target": self.result["steps_target"] if self.result else None,
            "evaluation": self.result.get("evaluation") if self.result else None,
            "error": self.error,
            "log_tail": self.log_tail,
        }


@dataclass
class SeedGroupResult:
    """A seed group's outcome, one per seed in the order asked."""

    group: str
    outcomes: list[SeedOutcome]
    stopped: bool = False  # a Ctrl-C or SIGTERM stopped the group
    notes: list[str] = field(default_factory=list)

    def seeds_with(self, status: str) -> list[int]:
        """The seeds that ended so."""
        return [o.seed for o in self.outcomes if o.status == status]

    @property
    def exit_code(self) -> int:
        """0 when every seed finished; 130 when stopped (or a seed was interrupted); else 1."""
        if self.stopped or self.seeds_with("interrupted"):
            return 130
        return 1 if any(o.status != "finished" for o in self.outcomes) else 0

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-able data."""
        return {
            "group": self.group,
            "exit_code": self.exit_code,
            "stopped": self.stopped,
            "failed_seeds": self.seeds_with("failed"),
            "interrupted_seeds": self.seeds_with("interrupted"),
            "notes": self.notes,
            "seeds": [o.as_dict() for o in self.outcomes],
        }


class _Stops:
    """Ctrl-C and SIGTERM counted (main thread only), the previous handlers back on exit."""

    def __init__(self) -> None:
        self.count = 0

    @contextlib.contextmanager
    def installed(self) -> Iterator[_Stops]:
        if threading.current_thread() is not threading.main_thread():
            yield self
            return

        def count(signum: int, frame: object) -> None:
            self.count += 1

        previous = {s: signal.signal(s, count) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield self
        finally:
            for s, handler in previous.items():
                signal.signal(s, handler)


class _Worker:
    """One seed's process, the thread that reads its events, and what it said so far."""

    def __init__(self, job: SeedJob, command: Sequence[str], events: queue.Queue[Any], key: int) -> None:
        self.job = job
        self.outcome = SeedOutcome(job.seed, "running", run_id=job.run_id)
        self.log = tempfile.TemporaryFile()  # noqa: SIM115 - closed in finish(), when the seed ends
        self.eof, self.signalled, self.exited_at = False, 0, None
        read_fd, write_fd = os.pipe()
        try:
            self.proc = subprocess.Popen(
                [*command, str(write_fd)],
                stdin=subprocess.PIPE,
                stdout=self.log,
                stderr=subprocess.STDOUT,
                pass_fds=(write_fd,),
                process_group=0,  # a terminal's Ctrl-C reaches the parent only, which forwards it
            )
        except BaseException:
            os.close(read_fd)
            self.log.close()
            raise
        finally:
            os.close(write_fd)
        threading.Thread(target=_read_events, args=(key, read_fd, events), daemon=True).start()
        payload = json.dumps({"request": request_record(job.request), "group": job.group}).encode()
        with contextlib.suppress(BrokenPipeError):
            self.proc.stdin.write(payload)  # type: ignore[union-attr]
        with contextlib.suppress(BrokenPipeError):
            self.proc.stdin.close()  # type: ignore[union-attr]

    def handle(self, event: dict[str, Any]) -> None:
        kind = event.get("event")
        if kind == "progress":
            self.outcome.steps_done = event.get("steps")
        elif kind == "result":
            result = event.get("result") or {}
            self.outcome.result, self.outcome.run_id = result, result.get("run_id", self.outcome.run_id)
        elif kind == "error":
            self.outcome.error, self.outcome.exit_code = str(event.get("error")), int(event.get("exit_code", 1))

    def stop(self) -> None:
        """Forward one stop (SIGTERM) to the seed."""
        self.signalled += 1
        with contextlib.suppress(ProcessLookupError):
            self.proc.send_signal(signal.SIGTERM)

    def ended(self, now: float) -> bool:
        """Whether the process exited and its events are read (or it exited a while ago)."""
        if self.proc.poll() is None:
            return False
        self.exited_at = self.exited_at or now
        return self.eof or now - self.exited_at > _EXIT_GRACE_S

    def finish(self) -> SeedOutcome:
        """The seed's outcome, from its events, its exit status and its log."""
        outcome, code = self.outcome, self.proc.returncode
        self.log.seek(0)
        outcome.log_tail = self.log.read().decode(errors="replace").splitlines()[-LOG_TAIL_LINES:]
        self.log.close()
        if code == 0 and outcome.result is not None:
            outcome.status, outcome.exit_code = outcome.result.get("status", "finished"), 0
            return outcome
        outcome.exit_code = outcome.exit_code or (128 - code if code < 0 else code) or 1
        if outcome.error is None:
            outcome.error = f"its process ended with exit status {code} and no word on why"
        outcome.status = "interrupted" if outcome.exit_code == 130 else "failed"
        return outcome


def _read_events(key: int, fd: int, events: queue.Queue[Any]) -> None:
    """Put each JSON line a worker writes on ``events`` as ``(key, event)``; ``(key, None)`` at its end."""
    try:
        with os.fdopen(fd, "r", encoding="utf-8", errors="replace") as pipe:
            for line in pipe:
                with contextlib.suppress(ValueError):
                    event = json.loads(line)
                    if isinstance(event, dict):
                        events.put((key, event))
    finally:
        events.put((key, None))


def run_seed_jobs(
    jobs: Sequence[SeedJob],
    n_jobs: int,
    on_event: SeedEvent | None = None,
    worker: Sequence[str] = WORKER,
    on_job_event: Callable[[SeedJob, dict[str, Any]], None] | None = None,
) -> SeedGroupResult:
    """Run each job in a worker process, ``n_jobs`` at a time, until all have ended.

    Args:
        jobs: one per seed, of one group; or of several groups (``bertctl reproduce --seeds``
            queues every arm's seeds at once: a seed number may then come once per group).
        n_jobs: processes at once.
        on_event: called in this thread as ``on_event(seed, event)`` for each worker event.
        on_job_event: called as ``on_job_event(job, event)`` beside it (the job tells groups apart).
        worker: the worker's command; the number of its event pipe's descriptor is appended.

    Raises:
        ConfigError: ``n_jobs`` < 1, no jobs; or every seed that ran failed with the same bad
            input (exit status 2) before any trained, e.g. an unknown trial for ``--cpg``: its
            message (the seeds not yet started are then never started).
    """
    if n_jobs < 1:
        raise ConfigError(f"--n-jobs must be at least 1, got {n_jobs}")
    if not jobs:
        raise ConfigError("no seed to run")
    events: queue.Queue[Any] = queue.Queue()
    pending: deque[tuple[int, SeedJob]] = deque(enumerate(jobs))
    running: dict[int, _Worker] = {}  # by the job's place in ``jobs``
    ended: dict[int, SeedOutcome] = {}
    trained, halted = False, False
    with _Stops().installed() as stops, _stopped_on_error(running):
        while running or (pending and not stops.count and not halted):
            while pending and len(running) < n_jobs and not stops.count and not halted:
                key, job = pending.popleft()
                running[key] = _Worker(job, worker, events, key)
            for child in running.values():
                while child.signalled < min(stops.count, 2):
                    child.stop()
            with contextlib.suppress(queue.Empty):
                key, event = events.get(timeout=_POLL_S)
                if key in running and event is None:
                    running[key].eof = True
                elif key in running:
                    running[key].handle(event)
                    trained = trained or event.get("event") == "progress"
                    if on_event is not None:
                        on_event(running[key].job.seed, event)
                    if on_job_event is not None:
                        on_job_event(running[key].job, event)
            now = time.monotonic()
            for key in [k for k, child in running.items() if child.ended(now)]:
                ended[key] = running.pop(key).finish()
                halted = halted or (ended[key].exit_code == 2 and not trained)
    outcomes = [ended.get(k) or SeedOutcome(j.seed, "not started", run_id=j.run_id) for k, j in enumerate(jobs)]
    _raise_shared_bad_input(outcomes)
    return SeedGroupResult(group=str(jobs[0].group.get("name")), outcomes=outcomes, stopped=stops.count > 0)


@contextlib.contextmanager
def _stopped_on_error(running: dict[int, _Worker]) -> Iterator[None]:
    """Should anything escape the loop (a process that cannot be started), the seeds still
    running are stopped as by a Ctrl-C and waited for, never left behind."""
    try:
        yield
    except BaseException:
        for child in running.values():
            child.stop()
        for child in running.values():
            with contextlib.suppress(subprocess.TimeoutExpired):
                child.proc.wait(timeout=_STOP_WAIT_S)
        raise


def _raise_shared_bad_input(outcomes: Sequence[SeedOutcome]) -> None:
    """Every seed that ran refused with one bad input and nothing trained: that is the error."""
    ran = [o for o in outcomes if o.status != "not started"]
    errors = {o.error for o in ran}
    if ran and all(o.exit_code == 2 and o.steps_done is None for o in ran) and len(errors) == 1:
        raise ConfigError(errors.pop() or "every seed refused its request")
