"""The whole pipeline on one study: optimize, evaluate, train a residual, report. Every stage resumes.

``bertctl demo`` runs it on a small budget, ``bertctl reproduce GAIT`` with the paper's. Re-running
either picks up where it stopped: optimize tops the study up to its trial budget, evaluate tops
each candidate up to its episode count, the residual RL run is reused when one with the same
settings finished (and resumed when one was interrupted), and the report is redrawn from what
is stored.

The RL stage trains on the authors' setting (``authors`` preset: the policy starts as the CPG
alone and warms up for 1,200 steps with gSDE around it), so that a short stage cannot undo the
CPG it sits on; ``rl_verdict`` is the demo's last line, saying whether CPG+RL ended at or above
that CPG, and why not where it did not.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from bertctl.cli.options import default_of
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
from bertctl.rl.request import DEFAULT_PRESETS
from bertctl.robot.factory import model_of

__all__ = ["DEMO", "PipelineRequest", "PipelineResult", "paper_request", "rl_verdict", "run_pipeline"]

_SPEED_ROW = "Speed (m/s)"
_CPG, _CPG_RL = "CPG optimized", "CPG+RL optimized"


# the demo's RL stage: about 2 minutes of training on 2 cores, past the 1,200-step warm-up
DEMO_RL_STEPS = 4_000


@dataclass(frozen=True)
class PipelineRequest:
    """Budgets and places for one run of the pipeline."""

    gait: str
    trials: int
    top: int
    episodes: int
    study: str | None = None
    storage: str | None = None
    seed: int = 0
    n_jobs: int = 2
    out: Path = Path("report")
    command_line: str = ""
    rl_steps: int = 0  # 0: no RL stage
    rl_preset: str = DEFAULT_PRESETS["residual"]
    # torch's threads in the RL stage: one. Its nets are small, and torch's default (a thread per
    # core) is ruinous on a shared machine: on 2 cores with other work running, `authors` learned
    # at 1.7 env steps/s with 2 threads and at 30 with 1 (docs/rl.md)
    rl_torch_threads: int | None = 1
    model: str | None = None  # the robot model of a new study (None: the study's, else the default)

    def __post_init__(self) -> None:
        if self.rl_steps < 0:
            raise ConfigError(f"--rl-steps must be 0 (no RL stage) or more, got {self.rl_steps}")
        get_preset(self.rl_preset)  # an unknown preset fails before any stage runs
        if self.rl_torch_threads is not None and self.rl_torch_threads < 1:
            raise ConfigError(f"the RL stage's torch threads must be at least 1, got {self.rl_torch_threads}")
        if self.model is not None:
            model_of(self.model)  # so does a bad model


DEMO = PipelineRequest(
    gait="trot", trials=40, top=5, episodes=3, study="demo-trot", rl_steps=DEMO_RL_STEPS, rl_preset="authors"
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
    top, episodes = default_of(EvaluateRequest, "top"), default_of(EvaluateRequest, "episodes")
    return PipelineRequest(gait=gait, trials=trials, top=top, episodes=episodes, study=gait, **options)


@dataclass
class PipelineResult:
    """What each stage left."""

    optimization: OptimizeSummary
    evaluation: EvaluationSummary
    report: ReportResult
    training: TrainResult | None = None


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
        ),
        on_episode,
    )
    training = None
    if request.rl_steps > 0:
        training = _train_residual(request, optimization.study, on_step, on_policy_episode)
    if on_report is not None:
        on_report(request.out)
    report = build_report(ReportRequest(studies=(optimization.study,), storage=request.storage, out=request.out))
    return PipelineResult(optimization, evaluation, report, training)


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
    )
    found = find_run(wanted)
    if found is not None and found["status"] == "finished":
        return None
    if found is not None and found["checkpoint_step"] > 0:
        return train(replace(wanted, resume=found["id"]), on_step, on_episode)
    return train(wanted, on_step, on_episode)


def rl_verdict(result: PipelineResult) -> str | None:
    """One line: whether CPG+RL's mean speed ended at or above the optimized CPG's it trained on
    (the same evaluation seeds), and why not where it did not. None without both cells (no RL
    stage, or a gait whose table has no speed row)."""
    table = next((t for t in result.report.tables if "push" not in t.title), None)
    if table is None or _SPEED_ROW not in table.rows:
        return None
    rl, cpg = table.cells.get((_SPEED_ROW, _CPG_RL)), table.cells.get((_SPEED_ROW, _CPG))
    if rl is None or cpg is None or rl.estimate is None or cpg.estimate is None or not rl.episodes:
        return None
    ours, base = rl.estimate, cpg.estimate
    if ours.mean >= base.mean:
        return f"CPG+RL {ours.mean:.3f} m/s is at or above the CPG it started from ({base.mean:.3f} m/s)."
    steps = result.training.steps_done if result.training is not None else None
    budget = f"{steps} RL steps" if steps is not None else "its RL steps"
    below = f"CPG+RL ended below the CPG it started from: {ours.mean:.3f} vs {base.mean:.3f} m/s"
    paper = (
        "the paper trained about 100k steps (train-residual --steps 100000), but on this model an optimized "
        "CPG's motors sit at their velocity cap most of the time, which leaves a residual little speed to add "
        "(docs/results.md, 'Residual RL on the calibrated model')"
    )
    # the speed ratio's interval (the line above the verdict prints it) where the table has one,
    # else whether the two arms' intervals overlap
    ratio = table.speed_vs_cpg.get(_CPG_RL) or {}
    if ratio.get("ci_high") is not None:
        below += f" ({ratio['ratio']:.3f}x, 95% interval [{ratio['ci_low']:.3f}, {ratio['ci_high']:.3f}])"
        measured = ratio["ci_high"] < 1.0
    else:
        measured = ours.high < base.low
    if not measured:
        return f"{below}, within the 95% intervals of {ours.n} episodes: not a measured loss after {budget}; {paper}."
    return (
        f"{below}: after {budget} the learned residual (it started at zero, the CPG alone) still costs speed; {paper}."
    )
