"""The arms of a gait's table as training work: ``bertctl reproduce GAIT --seeds N``'s plan.

An arm is one column of the paper's table (``bertctl.report.arms``), named by its report label:
``rl-scratch``, ``cpg-hand-tuned``, ``cpg-optimized``, ``cpg+rl-hand-tuned``,
``cpg+rl-optimized``, and for the pronk ``cpg+rl-optimized-push``: the residual on the optimized
CPG trained and evaluated with one lateral push per episode (``train-residual --pushes``), which
the report shows in its table "with one lateral push per episode" (``push`` in the results JSON).
The CPG arms come from the evaluate stage; each RL arm is one seed group whose record names its
arm (``ARM_KEY``), so that the same command again finds it by its arm, its study and its settings,
resumes its interrupted seeds, starts the seeds it lacks and trains no seed twice.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from bertctl import defaults
from bertctl.errors import ConfigError
from bertctl.rl.run_table import SEED_GROUP_KEY, RlRun
from bertctl.rl.seed_runner import SeedJob, request_record
from bertctl.rl.seeds import MAX_SEEDS, group_jobs, resume_jobs
from bertctl.rl.train_request import TrainRequest

__all__ = [
    "ARM_KEY",
    "CPG_ARMS",
    "PUSH_ARM",
    "RL_ARMS",
    "ArmPlan",
    "arm_request",
    "check_arms",
    "check_seed_options",
    "default_arms",
    "gait_arms",
    "parse_arms",
    "plan_arm",
]

ARM_KEY = "arm"
"""The key of a seed group's record that names the arm it trains."""

PUSH_ARM = "cpg+rl-optimized-push"
CPG_ARMS = ("cpg-hand-tuned", "cpg-optimized")
# each RL arm's run: (kind, --cpg, --pushes)
RL_ARMS: dict[str, tuple[str, str, bool]] = {
    "rl-scratch": ("scratch", "best", False),
    "cpg+rl-hand-tuned": ("residual", "hand-tuned", False),
    "cpg+rl-optimized": ("residual", "best", False),
    PUSH_ARM: ("residual", "best", True),
}
_TABLE_ORDER = ("rl-scratch", *CPG_ARMS, "cpg+rl-hand-tuned", "cpg+rl-optimized", PUSH_ARM)
# the settings that make two seed groups the same arm (besides the arm and the study)
_SAME_ARM = ("kind", "cpg", "pushes", "steps", "preset", "learner", "eval_episodes", "residual_scale_m", "control_hz")


def gait_arms(gait: str) -> tuple[str, ...]:
    """The arms ``gait``'s table has a column for: Table I's five for the trot; Table II's four
    and the pushed residual for every other gait (no RL-from-scratch column)."""
    if gait == "trot":
        return tuple(a for a in _TABLE_ORDER if a != PUSH_ARM)
    return tuple(a for a in _TABLE_ORDER if a != "rl-scratch")


def default_arms(gait: str) -> tuple[str, ...]:
    """What ``--seeds`` trains without ``--arms``: the issue's RL arms of the gait's table (trot:
    scratch, CPG+RL hand-tuned and optimized; pronk: CPG+RL optimized with and without pushes),
    beside the CPG arms that the evaluate stage fills."""
    if gait == "trot":
        return gait_arms(gait)
    return (*CPG_ARMS, "cpg+rl-optimized", PUSH_ARM)


def check_arms(gait: str, arms: Sequence[str]) -> tuple[str, ...]:
    """``arms`` in table order, each known and with a column in ``gait``'s table.

    Raises:
        ConfigError: no arm, an unknown arm, one named twice, or one the gait's table lacks.
    """
    if not arms:
        raise ConfigError("--arms names no arm")
    for arm in arms:
        if arm not in _TABLE_ORDER:
            raise ConfigError(f"unknown arm {arm!r}; known: {', '.join(_TABLE_ORDER)}")
        if arm not in gait_arms(gait):
            raise ConfigError(f"the {gait} table has no {arm} arm; its arms: {', '.join(gait_arms(gait))}")
    twice = sorted({a for a in arms if list(arms).count(a) > 1})
    if twice:
        raise ConfigError(f"--arms names {twice[0]} twice")
    return tuple(a for a in _TABLE_ORDER if a in arms)


def check_seed_options(gait: str, seeds: int, arms: Sequence[str], rl_steps: int) -> None:
    """``reproduce --seeds N [--arms ...] [--steps K]``, checked before any stage stores anything.

    Raises:
        ConfigError: fewer than one seed or more than ``MAX_SEEDS``, no RL steps, or a bad
            arm (``check_arms``).
    """
    if not 1 <= seeds <= MAX_SEEDS:
        raise ConfigError(f"--seeds must be in [1, {MAX_SEEDS}], got {seeds}")
    if rl_steps < 1:
        raise ConfigError(f"--steps must be at least 1 with --seeds (the paper's: 100000), got {rl_steps}")
    if arms:
        check_arms(gait, arms)


def parse_arms(gait: str, text: str | None) -> tuple[str, ...]:
    """``--arms a,b`` (None: ``default_arms``).

    Raises:
        ConfigError: see ``check_arms``.
    """
    if text is None:
        return default_arms(gait)
    return check_arms(gait, [item.strip() for item in text.split(",") if item.strip()])


def arm_request(arm: str, base: TrainRequest) -> TrainRequest:
    """The run an RL arm's seeds train: ``base`` (study, storage, steps, preset, ...) with the
    arm's kind, CPG and pushes. A scratch arm keeps ``base.preset`` only where it is not the
    residual default (``authors``): otherwise it gets the scratch runs' own preset."""
    kind, cpg, pushes = RL_ARMS[arm]
    preset = base.preset
    if kind == "scratch" and preset == defaults.RESIDUAL_PRESET:
        preset = None
    return dataclasses.replace(base, kind=kind, cpg=cpg, pushes=pushes, preset=preset)


@dataclass
class ArmPlan:
    """What one RL arm still needs: its seed group's jobs (none where every seed is done), the
    group's name, the seeds it has (finished or running elsewhere) and notes on the seeds left alone."""

    arm: str
    group: str
    seeds: tuple[int, ...]
    jobs: list[SeedJob]
    finished: tuple[int, ...] = ()
    running: dict[int, int] = dataclasses.field(default_factory=dict)  # seed -> steps done, in another process
    resumed: dict[int, int] = dataclasses.field(default_factory=dict)  # seed -> the checkpoint step its job resumes
    notes: list[str] = dataclasses.field(default_factory=list)
    devices: tuple[str, ...] = ()  # where its runs' gradient steps ran so far (each segment's device)


def _record(run: RlRun) -> dict[str, Any] | None:
    record = run.config.get(SEED_GROUP_KEY)
    return record if isinstance(record, dict) else None


def _same_arm(record: dict[str, Any], arm: str, wanted: dict[str, Any]) -> bool:
    stored = record.get("request")
    if record.get(ARM_KEY) != arm or not isinstance(stored, dict):
        return False
    return all(stored.get(key) == wanted.get(key) for key in _SAME_ARM)


def arm_group(arm: str, request: TrainRequest, runs: Sequence[RlRun]) -> tuple[str, list[RlRun]] | None:
    """The newest seed group of ``runs`` (one study's) that trains ``arm`` with ``request``'s
    settings, and its runs; None where there is none."""
    wanted = request_record(request)
    groups: dict[str, list[RlRun]] = {}
    for run in runs:
        record = _record(run)
        if record is not None and _same_arm(record, arm, wanted):
            groups.setdefault(str(record.get("name")), []).append(run)
    if not groups:
        return None
    name = max(groups, key=lambda n: max(r.id for r in groups[n]))
    return name, groups[name]


def plan_arm(arm: str, request: TrainRequest, seeds: Sequence[int], runs: Sequence[RlRun]) -> ArmPlan:
    """The jobs that bring ``arm`` to ``seeds`` finished seeds: a new seed group, or the arm's
    group resumed (its interrupted seeds from their checkpoints, the seeds it lacks as new runs
    of it). A seed finished, failed or running in another process is not trained again.

    Args:
        arm: an RL arm (``RL_ARMS``).
        request: ``arm_request``'s run (its storage resolved).
        seeds: the seeds the arm should have.
        runs: the study's RL runs, dead ones already marked interrupted.
    """
    found = arm_group(arm, request, runs)
    if found is None:
        jobs = group_jobs(request, seeds)
        record = {**jobs[0].group, ARM_KEY: arm}
        jobs = [dataclasses.replace(j, group=record) for j in jobs]
        return ArmPlan(arm, str(record["name"]), tuple(seeds), jobs)
    name, group = found
    newest = {r.seed: r for r in sorted(group, key=lambda r: r.id)}
    record = _record(max(group, key=lambda r: r.id)) or {}
    asked = [*record.get("seeds", []), *(s for s in seeds if s not in record.get("seeds", []))]
    finished = tuple(s for s in asked if s in newest and newest[s].status == "finished")
    running = {s: newest[s].steps_done for s in asked if s in newest and newest[s].status == "running"}
    todo = [s for s in asked if s not in newest or newest[s].status == "interrupted"]
    devices = tuple(sorted({str(seg["device"]) for r in group for seg in r.segments if seg.get("device")}))
    plan = ArmPlan(arm, name, tuple(asked), [], finished, running, devices=devices)
    if todo:
        added = [s for s in seeds if s not in record.get("seeds", [])]
        plan.jobs, plan.notes = resume_jobs(request, name, group, added)
        plan.resumed = {j.seed: newest[j.seed].checkpoint_step for j in plan.jobs if j.request.resume is not None}
    else:
        plan.notes = [f"seed {s}: {newest[s].name} {newest[s].status}" for s in asked if s not in finished]
    return plan
