"""The whole pipeline on one study: optimize, evaluate, train a residual, report. Every stage resumes.

``bertctl demo`` runs it on a small budget, ``bertctl reproduce GAIT`` with the paper's. Re-running
either picks up where it stopped: optimize tops the study up to its trial budget, evaluate tops
each candidate up to its episode count, the residual RL run is reused when one with the same
settings finished (and resumed when one was interrupted), and the report is redrawn from what
is stored.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from bertctl.optimize.evaluation import EvaluateRequest, EvaluationSummary, evaluate
from bertctl.optimize.optimizer import OptimizeRequest, OptimizeSummary, Progress, optimize
from bertctl.report.build import ReportRequest, ReportResult, build_report
from bertctl.rl.training import TrainResult

__all__ = ["PipelineRequest", "PipelineResult", "run_pipeline"]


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
    rl_preset: str = "zoo"

    def __post_init__(self) -> None:
        from bertctl.errors import ConfigError
        from bertctl.rl.presets import get_preset

        if self.rl_steps < 0:
            raise ConfigError(f"--rl-steps must be 0 (no RL stage) or more, got {self.rl_steps}")
        get_preset(self.rl_preset)  # an unknown preset fails before any stage runs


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
) -> PipelineResult:
    """Optimize, evaluate (top-up), train a residual on the optimized CPG (if ``rl_steps``), report.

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
        ),
        on_episode,
    )
    training = None
    if request.rl_steps > 0:
        training = _train_residual(request, optimization.study, on_step)
    report = build_report(ReportRequest(studies=(optimization.study,), storage=request.storage, out=request.out))
    return PipelineResult(optimization, evaluation, report, training)


def _train_residual(
    request: PipelineRequest, study: str, on_step: Callable[[int, int, float | None], None] | None
) -> TrainResult | None:
    """The RL stage: reuse a finished run with these settings, resume an interrupted one, or
    start one."""
    from bertctl.rl.training import TrainRequest, find_run, train

    wanted = TrainRequest(
        kind="residual",
        study=study,
        storage=request.storage,
        cpg="best",
        steps=request.rl_steps,
        seed=request.seed,
        preset=request.rl_preset,
        eval_episodes=request.episodes,  # as many as each CPG candidate gets
        command_line=request.command_line,
    )
    found = find_run(wanted)
    if found is not None and found["status"] == "finished":
        return None
    if found is not None and found["checkpoint_step"] > 0:
        return train(replace(wanted, resume=found["id"]), on_step)
    return train(wanted, on_step)


def _distinct_candidates(storage: str | None, study_name: str) -> int:
    """How many distinct parameter sets besides the hand-tuned one the study's finished trials hold."""
    import optuna
    from optuna.trial import TrialState

    from bertctl.study.storage import close_storage, open_storage, resolve_storage_url

    opened = open_storage(resolve_storage_url(storage), heartbeat=False, create=False, check_schema=False)
    study = optuna.load_study(study_name=study_name, storage=opened)
    seen = {
        tuple(sorted(t.params.items()))
        for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
        if not t.user_attrs.get("baseline")
    }
    close_storage(opened)
    return max(1, len(seen))


def comparison(evaluation: dict[str, Any]) -> str:
    """One line: the optimized CPG against the hand-tuned gait (speed, ratio R, objective)."""
    best = next(c for c in evaluation["candidates"] if c["candidate"] == evaluation["most_reliable"])
    hand = evaluation["hand_tuned"]

    def mean(c: dict[str, Any], key: str) -> float:
        return c[key]["mean"]

    gain = mean(best, "objective") / mean(hand, "objective") if mean(hand, "objective") else float("nan")
    return (
        f"optimized CPG ({best['candidate']}): {mean(best, 'speed_mps'):.3f} m/s, R {mean(best, 'mean_ratio'):.2f}, "
        f"objective {mean(best, 'objective'):.4g}  vs  hand-tuned: {mean(hand, 'speed_mps'):.3f} m/s, "
        f"R {mean(hand, 'mean_ratio'):.2f}, objective {mean(hand, 'objective'):.4g}  ->  {gain:.2f}x"
    )
