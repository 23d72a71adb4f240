"""The whole pipeline on one study: optimize, evaluate, train a residual, report. Every stage resumes.

``bertctl demo`` runs it on a small budget, ``bertctl reproduce GAIT`` with the paper's;
``reproduce GAIT --seeds N`` trains every RL arm of the gait's table over N seeds as one queue
(``bertctl.pipeline.arm_training``), each arm a seed group found again by its arm. Re-running
either picks up where it stopped: optimize tops the study up to its trial budget, evaluate tops
each candidate up to its episode count, the residual RL run is reused when one with the same
settings finished (and resumed when one was interrupted), and the report is redrawn from what
is stored.

The RL stage trains on the authors' setting (``authors`` preset: the policy starts as the CPG
alone and warms up for 1,200 steps with gSDE around it), so that a short stage cannot undo the
CPG it sits on; ``bertctl.pipeline.verdict`` says whether CPG+RL ended at or above that CPG.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from bertctl import defaults
from bertctl.core import load_gait
from bertctl.errors import ConfigError
from bertctl.optimize import (
    EvaluateRequest,
    EvaluationSummary,
    OptimizeRequest,
    OptimizeSummary,
    Progress,
    evaluate,
    optimize,
)
from bertctl.pipeline.arm_training import ArmOutcome, ArmProgress, train_arms
from bertctl.pipeline.arms_plan import PUSH_ARM, RL_ARMS, check_seed_options, default_arms
from bertctl.pipeline.timeline import CALL_KEY, Timeline, calls_of, deviations, write_manifest
from bertctl.report import ReportRequest, ReportResult, build_report
from bertctl.rl import TrainRequest, TrainResult, find_run, get_preset, train
from bertctl.rl.learners import get_learner
from bertctl.rl.run_table import opened_run_storage
from bertctl.rl.training import check_device
from bertctl.study.metadata import invocations_of, start_invocation, update_invocation
from bertctl.study.storage import resolve_storage_url

if TYPE_CHECKING:
    from bertctl.core.model import RobotModel

__all__ = ["DEMO", "PipelineRequest", "PipelineResult", "paper_request", "run_pipeline"]


@dataclass(frozen=True)
class PipelineRequest:
    """Budgets and places for one run of the pipeline."""

    gait: str
    trials: int
    top: int
    episodes: int
    study: str | None = None
    storage: str | None = None
    seed: int = defaults.PIPELINE_SEED
    n_jobs: int = defaults.PIPELINE_N_JOBS
    out: Path = defaults.REPORT_DIR
    command_line: str = ""
    rl_steps: int = 0  # 0: no RL stage
    rl_preset: str = defaults.RESIDUAL_PRESET
    # torch's threads in the RL stage: one. Its nets are small, and torch's default (a thread per
    # core) is ruinous on a shared machine: on 2 cores with other work running, `authors` learned
    # at 1.7 env steps/s with 2 threads and at 30 with 1 (docs/rl.md)
    rl_torch_threads: int | None = 1
    rl_learner: str = defaults.LEARNER  # the RL library (bertctl.rl.learners): the authors' sb3-contrib TQC
    rl_device: str = defaults.TRAIN_DEVICE  # where the learners' gradient steps run (auto: a GPU if one is seen)
    model: RobotModel | None = None  # the robot model of a new study (None: the study's, else the default)
    engine: str | None = None  # its physics engine (None: the model's)
    # --seeds N: every RL arm of the gait's table over seeds 0..N-1 (bertctl.pipeline.arm_training);
    # None: one residual run on the optimized CPG, as before seeds were an axis
    seeds: int | None = None
    arms: tuple[str, ...] = ()  # with seeds: the arms (arms_plan.check_arms); () the gait's default
    backend: str = defaults.OPTIMIZE_BACKEND  # of optimize and evaluate (tests: fake)
    results_json: Path | None = None  # the report's <study>-rl.json goes here
    report_figures: bool = True  # False: the report's tables only (tests)

    def __post_init__(self) -> None:
        if self.rl_steps < 0:
            raise ConfigError(f"--rl-steps must be 0 (no RL stage) or more, got {self.rl_steps}")
        get_preset(self.rl_preset)  # an unknown preset, learner or device fails before any stage runs
        get_learner(self.rl_learner)
        check_device(self.rl_device)
        if self.rl_torch_threads is not None and self.rl_torch_threads < 1:
            raise ConfigError(f"the RL stage's torch threads must be at least 1, got {self.rl_torch_threads}")
        if self.seeds is not None:
            check_seed_options(self.gait, self.seeds, self.arms, self.rl_steps)
        elif self.arms:
            raise ConfigError("--arms chooses among the arms --seeds trains: give --seeds N too")


DEMO = PipelineRequest(
    gait=defaults.DEMO_GAIT,
    trials=defaults.DEMO_TRIALS,
    top=defaults.DEMO_TOP,
    episodes=defaults.DEMO_EPISODES,
    study=defaults.DEMO_STUDY,
    rl_steps=defaults.DEMO_RL_STEPS,
    rl_preset=defaults.RESIDUAL_PRESET,
)
"""``bertctl demo``: the trot on a small budget, in study demo-trot, with a short residual run on the
authors' preset (a demonstration of the pipeline; the paper's RL budget is 100k steps)."""


def paper_request(gait: str, **options: Any) -> PipelineRequest:
    """``bertctl reproduce GAIT``: the paper's budgets, in the study named after the gait.

    The study file's trial budget (250 for trot, 160 for pronk); the top candidates re-evaluated
    as ``evaluate`` does by default (the paper's 5 for 5 episodes each); ``options`` set the
    other fields (``rl_steps``, ``rl_preset``, ``n_jobs``, ``seed``, ``seeds``, ``arms``, ...);
    ``trials`` None is the paper's budget.

    Raises:
        ConfigError: unknown gait, or a bad option (see ``PipelineRequest``).
    """
    trials = options.pop("trials", None)
    trials = load_gait(gait).paper_trials if trials is None else trials
    top, episodes = defaults.EVALUATE_TOP, defaults.EVALUATE_EPISODES
    return PipelineRequest(gait=gait, trials=trials, top=top, episodes=episodes, study=gait, **options)


@dataclass
class PipelineResult:
    """What each stage left. ``training`` is None where this run trained nothing (no RL stage, or
    a finished run with the same settings reused); ``rl_steps`` is the RL stage's budget either way.
    With ``--seeds``: ``arms`` holds each RL arm's outcome, ``timeline`` each stage's span and
    ``deviations`` where the budgets depart from the paper's."""

    optimization: OptimizeSummary
    evaluation: EvaluationSummary
    report: ReportResult
    training: TrainResult | None = None
    rl_steps: int = 0
    arms: list[ArmOutcome] = field(default_factory=list)
    timeline: Timeline = field(default_factory=Timeline)
    deviations: list[str] = field(default_factory=list)


def run_pipeline(
    request: PipelineRequest,
    on_trial: Callable[[Progress], None] | None = None,
    on_episode: Callable[[int, int], None] | None = None,
    on_step: Callable[[int, int, float | None], None] | None = None,
    on_policy_episode: Callable[[int, int], None] | None = None,
    on_report: Callable[[Path], None] | None = None,
    on_arm: Callable[[ArmProgress], None] | None = None,
) -> PipelineResult:
    """Optimize, evaluate (top-up), train, report. The RL stage: with ``request.seeds``, every RL
    arm of ``request.arms`` (else the gait's default arms) over that many seeds, as one queue
    (``bertctl.pipeline.arm_training``); without, one residual run on the optimized CPG (if
    ``rl_steps``). ``on_trial``, ``on_episode``, ``on_step`` and ``on_policy_episode`` report the
    progress of the optimization, the evaluation, the one residual run and its evaluation;
    ``on_arm`` each RL arm's ``ArmProgress`` (``--seeds``); ``on_report(out)`` is called as the
    report starts.

    Raises:
        BertctlError: whatever a stage raises; stages already done stay stored.
    """
    timeline = Timeline()
    with timeline.stage("optimize"):
        optimization = optimize(_optimize_request(request), on_trial)
    timeline.set_sink(_history_row(request, optimization.study))  # the study exists now
    top = min(request.top, max(1, optimization.complete - 1))
    arms = (request.arms or default_arms(request.gait)) if request.seeds is not None else ()
    with timeline.stage("evaluate"):
        evaluation = _evaluate(request, optimization.study, top, on_episode, PUSH_ARM in arms)
    training, outcomes = None, []
    with timeline.stage("rl"):
        if request.seeds is not None:
            outcomes = _train_arms(request, optimization.study, [a for a in arms if a in RL_ARMS], on_arm)
        elif request.rl_steps > 0:
            training = _train_residual(request, optimization.study, on_step, on_policy_episode)
    if on_report is not None:
        on_report(request.out)
    with timeline.stage("report"):
        report = build_report(
            ReportRequest(
                studies=(optimization.study,), storage=request.storage, out=request.out,
                results_json=request.results_json, figures=request.report_figures,
            )
        )  # fmt: skip
    result = PipelineResult(optimization, evaluation, report, training, request.rl_steps, outcomes, timeline)
    if request.seeds is not None:
        result.deviations = deviations(
            request.gait, request.trials, top, request.episodes, request.rl_steps, request.rl_learner
        )
        _write_manifests(request, result, arms)
    return result


def _optimize_request(request: PipelineRequest) -> OptimizeRequest:
    return OptimizeRequest(
        gait=request.gait, trials=request.trials, storage=request.storage, study=request.study, seed=request.seed,
        n_jobs=request.n_jobs, command_line=request.command_line, model=request.model, engine=request.engine,
        backend=request.backend,
    )  # fmt: skip


def _evaluate(
    request: PipelineRequest, study: str, top: int, on_episode: Callable[[int, int], None] | None, pushes: bool
) -> EvaluationSummary:
    """Top up the top candidates' episodes; with the pushed arm, their pushed episodes too (the
    CPG columns of the report's table with pushes)."""
    wanted = EvaluateRequest(
        study=study, storage=request.storage, top=top, episodes=request.episodes, top_up=True,
        command_line=request.command_line, model=request.model, engine=request.engine, backend=request.backend,
    )  # fmt: skip
    summary = evaluate(wanted, on_episode)
    if pushes and request.backend == "sim":
        evaluate(replace(wanted, pushes=True), on_episode)
    return summary


def _train_arms(
    request: PipelineRequest, study: str, arms: list[str], on_arm: Callable[[ArmProgress], None] | None
) -> list[ArmOutcome]:
    """``--seeds``: every RL arm's seeds over ``request.n_jobs`` processes."""
    base = TrainRequest(
        kind="residual", study=study, gait=request.gait, storage=resolve_storage_url(request.storage, must_exist=True),
        steps=request.rl_steps, preset=request.rl_preset, eval_episodes=request.episodes,
        torch_threads=request.rl_torch_threads, command_line=request.command_line, model=request.model,
        engine=request.engine, learner=request.rl_learner, device=request.rl_device,
    )  # fmt: skip
    seeds = list(range(request.seeds or 0))
    return train_arms(base, arms, seeds, request.n_jobs, on_arm) if arms else []


def _history_row(request: PipelineRequest, study: str) -> Callable[[dict[str, Any]], None]:
    """Where this call keeps its timeline: a row of its own in the study's history, written
    at once (dated when the call's first stage began) and rewritten as each stage starts and
    ends (``Timeline.set_sink``)."""
    url = resolve_storage_url(request.storage, must_exist=True)
    row: list[int] = []

    def sink(record: dict[str, Any]) -> None:
        details = {CALL_KEY: record, "gait": request.gait, "seeds": request.seeds, "rl_learner": request.rl_learner}
        with opened_run_storage(url) as storage:
            if row:
                update_invocation(storage.engine, row[0], details)
            else:
                started = dt.datetime.fromisoformat(record["stages"][0]["started_utc"]) if record["stages"] else None
                row.append(start_invocation(storage.engine, study, request.command_line, details, started))

    return sink


def _write_manifests(request: PipelineRequest, result: PipelineResult, arms: tuple[str, ...]) -> None:
    """``reproduce.json`` in the report folder (and the results-JSON folder)."""
    with opened_run_storage(resolve_storage_url(request.storage, must_exist=True)) as storage:
        calls = calls_of(invocations_of(storage.engine, result.optimization.study))
    manifest = {
        "gait": request.gait, "study": result.optimization.study, "arms": list(arms), "seeds": request.seeds,
        "rl_steps": request.rl_steps, "trials": request.trials, "deviations": result.deviations,
        "learner": request.rl_learner, "device": request.rl_device,
        "stages": [s.as_dict() for s in result.timeline.stages], "arm_outcomes": [a.as_dict() for a in result.arms],
        "calls": calls,
    }  # fmt: skip
    for folder in {request.out, *([request.results_json] if request.results_json else [])}:
        result.report.files.append(write_manifest(folder, manifest))


def _train_residual(
    request: PipelineRequest,
    study: str,
    on_step: Callable[[int, int, float | None], None] | None,
    on_episode: Callable[[int, int], None] | None,
) -> TrainResult | None:
    """The RL stage: reuse a finished run with these settings, resume an interrupted one, or
    start one."""
    wanted = TrainRequest(
        kind="residual",
        study=study,
        storage=request.storage,
        cpg="best",
        steps=request.rl_steps,
        seed=request.seed,
        preset=request.rl_preset,
        eval_episodes=request.episodes,  # as many as each CPG candidate gets
        torch_threads=request.rl_torch_threads,
        command_line=request.command_line,
        model=request.model,
        engine=request.engine,
        learner=request.rl_learner,
        device=request.rl_device,
    )
    found = find_run(wanted)
    if found is not None and found["status"] == "finished":
        return None
    if found is not None and found["checkpoint_step"] > 0:
        return train(replace(wanted, resume=found["id"]), on_step, on_episode)
    return train(wanted, on_step, on_episode)
