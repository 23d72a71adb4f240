"""The arms of the paper's tables: what fills each column, and an RL arm's seeds.

A CPG column (hand-tuned, optimized) is one arm over its evaluation episodes. An RL column
(RL, CPG+RL hand-tuned, CPG+RL optimized) shows one seed group (``bertctl.rl.seeds``): the
newest group of its label with a finished seed; a run trained alone is a group of one. A group
of several seeds is aggregated over its seeds, as Agarwal et al. 2021 do: each seed's score is
the mean over its final-evaluation episodes, the arm's the IQM (and the mean) of those scores
with stratified-bootstrap 95% intervals (``bertctl.core.stats.stratified_bootstrap``). Only
finished seeds count; an arm with fewer finished seeds than started is partial and says so. A
group of one seed is shown over its episodes, as before seeds were an axis. Where no run of a
column finished, the newest evaluated checkpoint of an unfinished run fills it, marked so.
Runs of different groups (presets, budgets) are never pooled.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from bertctl.core.stats import Estimate, stratified_bootstrap, stratified_bootstrap_ratio
from bertctl.study.episodes import steady_ratio
from bertctl.study.schema import (
    LABEL_CPG_RL_HAND_TUNED,
    LABEL_CPG_RL_OPTIMIZED,
    LABEL_HAND_TUNED,
    LABEL_RL_SCRATCH,
    Episode,
    RlRun,
)

__all__ = [
    "ARM_LABELS",
    "CPG_OF_COLUMN",
    "RL_COLUMNS",
    "Arm",
    "SeedRun",
    "arm_metrics",
    "reward_term",
    "rl_arm",
    "speed_over_cpg",
]

Metric = Callable[[Episode], float | None]
# The report's label of each column's arm (trot-rl.json's keys).
ARM_LABELS = {
    "RL": LABEL_RL_SCRATCH,
    "CPG hand-tuned": LABEL_HAND_TUNED,
    "CPG optimized": "cpg-optimized",
    "CPG+RL hand-tuned": LABEL_CPG_RL_HAND_TUNED,
    "CPG+RL optimized": LABEL_CPG_RL_OPTIMIZED,
}
RL_COLUMNS = ("RL", "CPG+RL hand-tuned", "CPG+RL optimized")
# The CPG each CPG+RL column starts from: the paper's "1.3x" compares these two columns.
CPG_OF_COLUMN = {"CPG+RL hand-tuned": "CPG hand-tuned", "CPG+RL optimized": "CPG optimized"}


def reward_term(episode: Episode, name: str) -> float | None:
    """One named reward term of the episode (``metrics_json``'s ``reward_terms``), None if absent."""
    return json.loads(episode.metrics_json).get("reward_terms", {}).get(name)


def arm_metrics(gait: str) -> dict[str, Metric]:
    """What an arm reports per episode, by its key in the results JSON: speed, R over the whole
    trial and in steady state (``steady_mean_ratio``, None in a study stored before it), and for
    gaits scored by the pronk reward the angular-velocity cost, the drift cost and the reward."""
    metrics: dict[str, Metric] = {
        "speed_mps": lambda e: e.speed_mps,
        "mean_ratio": lambda e: e.mean_ratio,
        "steady_mean_ratio": steady_ratio,
    }
    if gait != "trot":
        metrics["angular_cost"] = lambda e: reward_term(e, "angular_velocity_cost")
        metrics["drift_cost"] = lambda e: reward_term(e, "drift_cost")
        metrics["reward"] = lambda e: e.reward
    return metrics


def _finite(values: Sequence[float | None]) -> list[float]:
    return [float(v) for v in values if v is not None and math.isfinite(v)]


@dataclass(frozen=True)
class SeedRun:
    """One seed of an RL arm: its run (the group's newest of that seed) and its final-evaluation
    episodes under the table's condition."""

    run_id: int
    seed: int
    status: str
    steps_done: int
    steps_target: int
    wall_s: float
    episodes: tuple[Episode, ...] = ()

    @property
    def finished(self) -> bool:
        """Finished, with an evaluation to score it by."""
        return self.status == "finished" and bool(self.episodes)

    def score(self, metric: Metric) -> float | None:
        """The seed's score: the mean of ``metric`` over its episodes (None without finite values)."""
        values = _finite([metric(e) for e in self.episodes])
        return sum(values) / len(values) if values else None

    def as_dict(self, metrics: dict[str, Metric]) -> dict[str, Any]:
        """The per-seed row: the run, how far it got, and each metric's mean over its episodes."""
        return {
            "run": f"run-{self.run_id}",
            "run_id": self.run_id,
            "seed": self.seed,
            "status": self.status,
            "steps_done": self.steps_done,
            "steps_target": self.steps_target,
            "wall_s": self.wall_s,
            "episodes": len(self.episodes),
            "falls": sum(e.fell for e in self.episodes),
            **{key: self.score(metric) for key, metric in metrics.items()},
        }


@dataclass
class Arm:
    """What one column shows: its episodes, and for an RL column its seed group.

    Attributes:
        column, label: the table's column and the arm's label (``ARM_LABELS``).
        episodes: every episode the column aggregates (a seed arm's: its finished seeds').
        over: ``seeds`` (a group of several seeds) or ``episodes``.
        seeds: an RL arm's seeds, one per seed the group was asked for that has a run.
        group: the seed group's name (``run-<id>`` for a run trained alone).
        preset: the runs' preset.
        learner: the runs' learner (``sb3-tqc``, ``sbx-tqc``, ...; ``bertctl.rl.learners``).
        checkpoint_step: the step of the unfinished run's checkpoint that fills the column.
        seeds_asked: how many seeds the group was asked for (``--seeds``), begun or not.
    """

    column: str
    label: str
    episodes: list[Episode]
    over: str = "episodes"
    seeds: list[SeedRun] = field(default_factory=list)
    group: str | None = None
    preset: str | None = None
    checkpoint_step: int | None = None
    seeds_asked: int = 0
    learner: str | None = None

    @property
    def finished_seeds(self) -> list[SeedRun]:
        return [s for s in self.seeds if s.finished]

    @property
    def seeds_total(self) -> int:
        """The group's seeds: those asked for, or those with a run where more have one."""
        return max(len(self.seeds), self.seeds_asked)

    @property
    def partial(self) -> bool:
        """An RL arm with fewer finished seeds than its group has (or shown from a checkpoint)."""
        return bool(self.seeds) and (self.checkpoint_step is not None or len(self.finished_seeds) < self.seeds_total)

    @property
    def env_steps(self) -> int | None:
        """Environment steps per seed (the group's target; None for a CPG arm)."""
        return min(s.steps_target for s in self.seeds) if self.seeds else None

    def values(self, metric: Metric) -> list[float]:
        """What the arm aggregates: each finished seed's score (``over`` seeds), else each episode's value."""
        if self.over == "seeds":
            return _finite([s.score(metric) for s in self.finished_seeds])
        return _finite([metric(e) for e in self.episodes])

    def estimates(self, metric: Metric) -> tuple[Estimate, Estimate]:
        """(IQM, mean) of ``values`` with their stratified-bootstrap 95% intervals."""
        values = self.values(metric)
        return stratified_bootstrap(values, "iqm"), stratified_bootstrap(values, "mean")

    def source(self) -> str:
        """Which runs fill the column, for the note under the table ("" for a CPG arm)."""
        if not self.seeds:
            return ""
        done = self.finished_seeds
        if self.over == "episodes":
            shown = self.episodes[0].run_id if self.episodes else None
            seed = next((s for s in self.seeds if s.run_id == shown), (done or self.seeds)[0])
            text = (
                f"run-{seed.run_id} ({self._settings()}, {seed.steps_done} of {seed.steps_target} env steps, "
                f"seed {seed.seed})"
            )
            if self.checkpoint_step is not None:
                text += f"; the checkpoint at step {self.checkpoint_step} of an unfinished run"
            return text
        runs = ", ".join(f"run-{s.run_id}" for s in done) or "none"
        state = "partial: " if self.partial else ""
        return (
            f"seed group {self.group} ({state}{len(done)} of {self.seeds_total} seeds finished: {runs}; "
            f"{self._settings()}, {self.env_steps} env steps each): "
            "IQM over seeds of each seed's mean over its episodes"
        )

    def _settings(self) -> str:
        """``preset authors, learner sbx-tqc`` (the learner left out where unknown)."""
        return f"preset {self.preset}" + (f", learner {self.learner}" if self.learner else "")

    def as_dict(self, metrics: dict[str, Metric]) -> dict[str, Any]:
        """The arm's facts and its per-seed rows (``tables.json``)."""
        return {
            "label": self.label,
            "over": self.over,
            "group": self.group,
            "preset": self.preset,
            "learner": self.learner,
            "n_seeds": len(self.finished_seeds) if self.seeds else None,
            "n_seeds_started": len(self.seeds) if self.seeds else None,
            "n_seeds_asked": self.seeds_total if self.seeds else None,
            "partial": self.partial,
            "checkpoint_step": self.checkpoint_step,
            "env_steps": self.env_steps,
            "episodes": len(self.episodes),
            "seeds": [s.as_dict(metrics) for s in self.seeds],
        }


def _seed_run(run: RlRun, episodes: Sequence[Episode]) -> SeedRun:
    return SeedRun(
        run.id, run.seed, run.status, run.steps_done, run.steps_target, run.wall_s,
        tuple(e for e in episodes if e.run_id == run.id),
    )  # fmt: skip


def _seeds_asked(runs: Sequence[RlRun], seeds: Sequence[SeedRun]) -> int:
    """How many seeds the group of ``seeds`` was asked for (its newest run's record's ``seeds``,
    which counts the seeds added by a later ``--resume GROUP --seeds``; 0 if none)."""
    from bertctl.rl.run_table import SEED_GROUP_KEY

    ids = {s.run_id for s in seeds}
    mine = max((r for r in runs if r.id in ids), key=lambda r: r.id, default=None)
    record = mine.config.get(SEED_GROUP_KEY) if mine is not None else None
    asked = record.get("seeds") if isinstance(record, dict) else None
    return len(asked) if isinstance(asked, list) else 0


def _learner(run: RlRun) -> str:
    """The learner the run trained with (``bertctl.rl.learners.learner_of_config``); a name
    this bertctl does not know is shown as stored rather than failing the report."""
    from bertctl.errors import UnknownNameError
    from bertctl.rl.learners import learner_of_config

    try:
        return learner_of_config(run.config)
    except UnknownNameError:
        return str(run.config.get("learner"))


def _groups(runs: Sequence[RlRun], label: str) -> dict[str, list[RlRun]]:
    """The label's runs by seed group (a run trained alone: its own), each the newest run per seed."""
    from bertctl.rl.run_table import run_group

    groups: dict[str, dict[int, RlRun]] = {}
    for run in sorted(runs, key=lambda r: r.id):
        if run.label == label:
            groups.setdefault(run_group(run) or run.name, {})[run.seed] = run
    return {name: list(by_seed.values()) for name, by_seed in groups.items()}


def rl_arm(column: str, episodes: Sequence[Episode], runs: Sequence[RlRun] | None) -> Arm | None:
    """The arm an RL column shows, from the table's episodes (one condition) and the study's runs.

    Args:
        column: ``RL``, ``CPG+RL hand-tuned`` or ``CPG+RL optimized``.
        episodes: the study's episodes under the table's condition.
        runs: the study's RL runs; None: only the episodes are known, and the newest run among
            them fills the column, as it is.

    Returns:
        The newest seed group with a finished, evaluated seed; else the newest evaluated
        checkpoint of an unfinished run; None when neither exists.
    """
    label = ARM_LABELS[column]
    final = [e for e in episodes if e.label == label]
    if runs is None:
        ids = [e.run_id for e in final if e.run_id is not None]
        chosen = [e for e in final if e.run_id == max(ids)] if ids else final
        return Arm(column, label, chosen) if chosen else None
    groups = {name: [_seed_run(r, final) for r in group] for name, group in _groups(runs, label).items()}
    done = {name: seeds for name, seeds in groups.items() if any(s.finished for s in seeds)}
    if done:
        name = max(done, key=lambda n: max(s.run_id for s in done[n]))
        seeds = sorted(done[name], key=lambda s: s.seed)
        shown = [e for s in seeds if s.finished for e in s.episodes]
        over = "seeds" if len(seeds) > 1 else "episodes"
        first = next(r for r in runs if r.id == seeds[0].run_id)
        return Arm(
            column, label, shown, over, seeds, name, first.preset,
            seeds_asked=_seeds_asked(runs, seeds), learner=_learner(first),
        )  # fmt: skip
    return _checkpoint_arm(column, label, episodes, runs, groups)


def _checkpoint_arm(
    column: str, label: str, episodes: Sequence[Episode], runs: Sequence[RlRun], groups: dict[str, list[SeedRun]]
) -> Arm | None:
    """The newest evaluated checkpoint of an unfinished run (``run-<id>@step<k>`` episodes)."""
    checkpoints = [e for e in episodes if e.label == f"{label}@checkpoint" and e.run_id is not None]
    if not checkpoints:
        return None
    newest = max(e.run_id for e in checkpoints)  # type: ignore[type-var]
    mine = [e for e in checkpoints if e.run_id == newest]
    steps = [int(e.candidate.split("@step")[1].split("@")[0]) for e in mine]
    step = max(steps)
    shown = [e for e, k in zip(mine, steps, strict=True) if k == step]
    run = next((r for r in runs if r.id == newest), None)
    if run is None:
        return Arm(column, label, shown, checkpoint_step=step)
    from bertctl.rl.run_table import run_group

    group = run_group(run) or run.name
    seeds = groups.get(group) or [_seed_run(run, [])]
    return Arm(
        column, label, shown, "episodes", seeds, group, run.preset, step, _seeds_asked(runs, seeds), _learner(run)
    )  # fmt: skip


def speed_over_cpg(arm: Arm | None, cpg: Arm | None) -> dict[str, Any] | None:
    """A CPG+RL arm's speed over its CPG's: the IQM over seeds (the mean over episodes for a run
    trained alone) over the mean of the CPG's episodes, with a bootstrap 95% interval that
    resamples both (``stratified_bootstrap_ratio``); None where either arm is missing."""
    if arm is None or cpg is None or not arm.episodes or not cpg.episodes:
        return None

    def speed(e: Episode) -> float | None:
        return e.speed_mps

    ratio = stratified_bootstrap_ratio(arm.values(speed), cpg.values(speed), "iqm" if arm.over == "seeds" else "mean")
    facts = ratio.as_dict()
    return {"ratio": facts["mean"], "ci_low": facts["low"], "ci_high": facts["high"], "n": facts["n"],
            "of": ARM_LABELS[cpg.column]}  # fmt: skip
