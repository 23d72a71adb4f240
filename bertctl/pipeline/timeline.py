"""What one ``bertctl reproduce GAIT --seeds N`` call did: each stage's start and end, where the
run departs from the paper's budgets, and the manifest that says both beside the report.

``reproduce.json`` (in the report folder, and in the ``--results-json`` folder where one is
given)::

    {"gait", "study", "arms", "seeds", "rl_steps", "trials", "deviations": ["..."],
     "stages": [{"stage", "started_utc", "ended_utc", "wall_s"}], "arm_outcomes": [...]}

Each call rewrites it: its ``stages`` are that call's (a resumed call's are short). Its
``calls`` are every ``reproduce`` call on the study, oldest first, as the study's history keeps
them (``bertctl_invocations``, a row per call, updated as each stage starts and ends)::

    {"command_line", "bertctl_version", "started_at", "stages": [...],
     "open_stage": {"stage", "started_utc"} | null, "stopped": {"stage", "at_utc", "why"} | null}

A call stopped by Ctrl-C or an error ends with ``stopped``; one killed outright (kill -9, a power
loss) with its ``open_stage`` and no ``stopped``: when it died is not known. A call's row is
written once its study exists, after the optimize stage: a first call killed before that has
none, its trials are in Optuna's tables with their times.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as dt
import json
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bertctl import defaults
from bertctl.core import load_gait
from bertctl.core.atomic_file import atomic_write

__all__ = ["CALL_KEY", "MANIFEST_NAME", "StageTime", "Timeline", "calls_of", "deviations", "write_manifest"]

MANIFEST_NAME = "reproduce.json"
CALL_KEY = "reproduce"
"""The key of a ``reproduce`` call's ``Timeline.record`` in its history row's details."""


@dataclass(frozen=True)
class StageTime:
    """One stage's wall-clock span (UTC, ISO 8601) and its length."""

    stage: str
    started_utc: str
    ended_utc: str
    wall_s: float

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-able data."""
        return dataclasses.asdict(self)


@dataclass
class Timeline:
    """The stages of one call, in the order they ran. ``sink``, once set, is given the call's
    ``record`` as each stage starts and ends, and when one stops (``set_sink`` writes it first)."""

    stages: list[StageTime] = field(default_factory=list)
    open_stage: dict[str, str] | None = None
    stopped: dict[str, str] | None = None
    sink: Callable[[dict[str, Any]], None] | None = None

    def record(self) -> dict[str, Any]:
        """The call so far: its finished stages, the one running, and where it stopped."""
        return {
            "stages": [s.as_dict() for s in self.stages],
            "open_stage": self.open_stage,
            "stopped": self.stopped,
        }

    def set_sink(self, sink: Callable[[dict[str, Any]], None]) -> None:
        """Keep the record in ``sink`` from now on, starting with what it holds now."""
        self.sink = sink
        sink(self.record())

    def _changed(self) -> None:
        if self.sink is not None:
            self.sink(self.record())

    @contextlib.contextmanager
    def stage(self, name: str) -> Iterator[None]:
        """Time the block as stage ``name`` (kept in ``stages`` only when the block ends without
        an error; one that raises is the call's ``stopped``)."""
        started, start_s = dt.datetime.now(dt.UTC), time.perf_counter()
        self.open_stage = {"stage": name, "started_utc": started.isoformat()}
        self._changed()
        try:
            yield
        except BaseException as exc:
            why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            self.stopped = {"stage": name, "at_utc": dt.datetime.now(dt.UTC).isoformat(), "why": why}
            with contextlib.suppress(Exception):  # the stage's own error is the one to raise
                self._changed()
            raise
        ended = dt.datetime.now(dt.UTC)
        self.stages.append(StageTime(name, started.isoformat(), ended.isoformat(), time.perf_counter() - start_s))
        self.open_stage = None
        self._changed()


def calls_of(history: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The ``reproduce`` calls of a study's history (``bertctl.study.metadata.invocations_of``),
    oldest first: each one's command line, version, start and ``Timeline.record``."""
    calls = []
    for entry in history:
        record = entry.get(CALL_KEY)
        if isinstance(record, dict):
            keep = ("command_line", "bertctl_version", "started_at")
            calls.append({**{k: entry.get(k) for k in keep}, **record})
    return calls


def deviations(
    gait: str, trials: int, top: int, episodes: int, rl_steps: int, learner: str = defaults.LEARNER
) -> list[str]:
    """Where a run's budgets and learner depart from the paper's: the optimization's trials (the
    gait file's ``paper_trials``), the evaluation (top 5, 5 episodes each), the RL steps per seed
    (100k) and the RL library (the authors': sb3-contrib's TQC with gSDE)."""
    paper_trials = load_gait(gait).paper_trials
    found = []
    if trials != paper_trials:
        found.append(f"optimize: {trials} trials (the paper's: {paper_trials})")
    if (top, episodes) != (defaults.EVALUATE_TOP, defaults.EVALUATE_EPISODES):
        found.append(
            f"evaluate: top {top}, {episodes} episodes each "
            f"(the paper's: top {defaults.EVALUATE_TOP}, {defaults.EVALUATE_EPISODES} each)"
        )
    if rl_steps != defaults.TRAIN_STEPS:
        found.append(f"RL: {rl_steps} env steps per seed (the paper's: {defaults.TRAIN_STEPS})")
    if learner != defaults.LEARNER:
        found.append(f"RL: learner {learner} (the authors': {defaults.LEARNER}, sb3-contrib's TQC with gSDE)")
    return found


def write_manifest(folder: Path, manifest: dict[str, Any]) -> Path:
    """``folder/reproduce.json``, written atomically."""
    text = json.dumps(manifest, indent=2, sort_keys=True).encode()
    return atomic_write(Path(folder) / MANIFEST_NAME, lambda handle: handle.write(text))
