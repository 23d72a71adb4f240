"""The whole pipeline on one study: optimize, evaluate, train a residual, report. Every stage resumes.

``bertctl demo`` runs it on a small budget, ``bertctl reproduce GAIT`` with the paper's. Re-running
either picks up where it stopped: optimize tops the study up to its trial budget, evaluate tops
each candidate up to its episode count, the residual RL run is reused when one with the same
settings finished (and resumed when one was interrupted), and the report is redrawn from what
is stored.

The RL stage trains on the authors' setting (``authors`` preset: the policy starts as the CPG
alone and warms up for 1,200 steps with gSDE around it), so that a short stage cannot undo the
CPG it sits on; ``bertctl.pipeline.verdict`` says whether CPG+RL ended at or above that CPG.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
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
from bertctl.report import ReportRequest, ReportResult, build_report
from bertctl.rl import TrainRequest, TrainResult, find_run, get_preset, train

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
    model: RobotModel | None = None  # the robot model of a new study (None: the study's, else the default)
    engine: str | None = None  # its physics engine (None: the model's)

    def __post_init__(self) -> None:
        if self.rl_steps < 0:
            raise ConfigError(f"--rl-steps must be 0 (no RL stage) or more, got {self.rl_steps}")
        get_preset(self.rl_preset)  # an unknown preset fails before any stage runs
        if self.rl_torch_threads is not None and self.rl_torch_threads < 1:
            raise ConfigError(f"the RL stage's torch threads must be at least 1, got {self.rl_torch_threads}")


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
    other fields (``rl_steps``, ``rl_preset``, ``n_jobs``, ``seed``, ...).

    Raises:
        ConfigError: unknown gait, or a bad option (see ``PipelineRequest``).
    """
    trials = load_gait(gait).paper_trials
    top, episodes = defaults.EVALUATE_TOP, defaults.EVALUATE_EPISODES
    return PipelineRequest(gait=gait, trials=trials, top=top, episodes=episodes, study=gait, **options)


@dataclass
class PipelineResult:
    """What each stage left. ``training`` is None where this run trained nothing (no RL stage, or
    a finished run with the same settings reused); ``rl_steps`` is the RL stage's budget either way."""

    optimization: OptimizeSummary
    evaluation: EvaluationSummary
    report: ReportResult
    training: TrainResult | None = None
    rl_steps: int = 0


def run_pipeline(
    request: PipelineRequest,
    on_trial: Callable[[Progress], None] | None = None,
    on_episode: Callable[[int, int], None] | None = None,
    on_step: Callable[[int, int, float | None], None] | None = None,
    on_policy_episode: Callable[[int, int], None] | None = None,
    on_report: Callable[[Path], None] | None = None,
) -> PipelineResult:
    """Optimize, evaluate (top-up), train a residual on the optimized CPG (if ``rl_steps``), report.

    ``on_trial``, ``on_episode``, ``on_step`` and ``on_policy_episode`` report the progress of
    the optimization, the evaluation, the training and the policy's evaluation; ``on_report(out)``
    is called as the report starts.

    Raises:
        BertctlError: whatever a stage raises; stages already done stay stored.
    """
    optimization = optimize(
        OptimizeRequest(
            gait=request.gait,
            trials=request.trials,
            storage=request.storage,
            study=request.study,
            seed=request.seed,
            n_jobs=request.n_jobs,
            command_line=request.command_line,
            model=request.model,
            engine=request.engine,
        ),
        on_trial,
    )
    top = min(request.top, max(1, optimization.complete - 1))
    evaluation = evaluate(
        EvaluateRequest(
            study=optimization.study,
            storage=request.storage,
            top=top,
            episodes=request.episodes,
            top_up=True,
            command_line=request.command_line,
            model=request.model,
            engine=request.engine,
        ),
        on_episode,
    )
    training = None
    if request.rl_steps > 0:
        training = _train_residual(request, optimization.study, on_step, on_policy_episode)
    if on_report is not None:
        on_report(request.out)
    report = build_report(ReportRequest(studies=(optimization.study,), storage=request.storage, out=request.out))
    return PipelineResult(optimization, evaluation, report, training, request.rl_steps)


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
    )
    found = find_run(wanted)
    if found is not None and found["status"] == "finished":
        return None
    if found is not None and found["checkpoint_step"] > 0:
        return train(replace(wanted, resume=found["id"]), on_step, on_episode)
    return train(wanted, on_step, on_episode)
