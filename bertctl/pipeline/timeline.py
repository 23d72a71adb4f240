"""What one ``bertctl reproduce GAIT --seeds N`` call did: each stage's start and end, where the
run departs from the paper's budgets, and the manifest that says both beside the report.

``reproduce.json`` (in the report folder, and in the ``--results-json`` folder where one is
given)::

    {"gait", "study", "arms", "seeds", "rl_steps", "trials", "deviations": ["..."],
     "stages": [{"stage", "started_utc", "ended_utc", "wall_s"}], "arm_outcomes": [...]}

Each call rewrites it: its ``stages`` are that call's (a resumed call's are short).
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as dt
import json
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bertctl import defaults
from bertctl.core import load_gait
from bertctl.core.atomic_file import atomic_write

__all__ = ["MANIFEST_NAME", "StageTime", "Timeline", "deviations", "write_manifest"]

MANIFEST_NAME = "reproduce.json"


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
    """The stages of one call, in the order they ran."""

    stages: list[StageTime] = field(default_factory=list)

    @contextlib.contextmanager
    def stage(self, name: str) -> Iterator[None]:
        """Time the block as stage ``name`` (kept only when the block ends without an error)."""
        started, start_s = dt.datetime.now(dt.UTC), time.perf_counter()
        yield
        ended = dt.datetime.now(dt.UTC)
        self.stages.append(StageTime(name, started.isoformat(), ended.isoformat(), time.perf_counter() - start_s))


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
