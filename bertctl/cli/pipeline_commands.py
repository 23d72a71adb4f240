"""The pipeline commands: ``demo`` (a small budget) and ``reproduce`` (the paper's), each
optimize, evaluate, train a residual and report in one go (``bertctl.pipeline``)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated

import typer

from bertctl import defaults
from bertctl.cli.options import EngineOpt, JobsOpt, JsonOpt, ModelOpt, ReportDirOpt, StorageOpt, command_line
from bertctl.cli.output import print_json, stderr, stdout
from bertctl.cli.progress import progress_display
from bertctl.cli.render import short_path
from bertctl.cli.summaries import evaluation_table, pipeline_lines

if TYPE_CHECKING:
    from bertctl.pipeline import PipelineRequest, PipelineResult

__all__ = ["demo", "reproduce"]

TrialsOpt = Annotated[int, typer.Option(help="Optimization budget (the paper's: 250).")]
EpisodesOpt = Annotated[int, typer.Option(help="Evaluation episodes per candidate.")]
RlStepsOpt = Annotated[int, typer.Option(help="Residual RL steps on the optimized CPG (0: no RL stage).")]
RlPresetOpt = Annotated[str, typer.Option(help="TQC preset of the RL stage.")]
PaperGaitArg = Annotated[str, typer.Argument(help="trot or pronk (any gait with a study file).")]
PipelineSeedOpt = Annotated[int, typer.Option(help="Seed of the sampler, of the trial noise and of the RL learner.")]


def demo(
    trials: TrialsOpt = defaults.DEMO_TRIALS,
    episodes: EpisodesOpt = defaults.DEMO_EPISODES,
    rl_steps: RlStepsOpt = defaults.DEMO_RL_STEPS,
    rl_preset: RlPresetOpt = defaults.RESIDUAL_PRESET,
    seed: PipelineSeedOpt = defaults.PIPELINE_SEED,
    storage: StorageOpt = None,
    out: ReportDirOpt = defaults.REPORT_DIR,
    model: ModelOpt = None,
    engine: EngineOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """The main job: the whole pipeline on the trot, on a small budget.

    It optimizes the trot (study demo-trot, 2 processes), re-evaluates the 5 best trials and the
    hand-tuned gait, trains a short residual policy on the optimized CPG (the authors' setting:
    it starts as the CPG alone), compares them and writes the report. The RL stage demonstrates
    the pipeline at 4000 steps; the paper's budget is train-residual --steps 100000. The last
    two lines say whether CPG+RL ended at or above the CPG (the report says why not).

    Example: bertctl demo --trials 40
    """
    from dataclasses import replace

    from bertctl.pipeline import DEMO

    request = replace(
        DEMO, trials=trials, episodes=episodes, rl_steps=rl_steps, rl_preset=rl_preset, seed=seed, storage=storage,
        out=out, command_line=command_line(), model=model, engine=engine,
    )  # fmt: skip
    _show(_run(request), as_json)


def reproduce(
    gait: PaperGaitArg,
    storage: StorageOpt = None,
    n_jobs: JobsOpt = defaults.PIPELINE_N_JOBS,
    seed: PipelineSeedOpt = defaults.PIPELINE_SEED,
    rl_steps: RlStepsOpt = defaults.TRAIN_STEPS,  # the paper's residual budget
    rl_preset: RlPresetOpt = defaults.RESIDUAL_PRESET,
    out: ReportDirOpt = defaults.REPORT_DIR,
    model: ModelOpt = None,
    engine: EngineOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """The paper's experiment for GAIT, with the paper's budgets.

    It optimizes (250 trials for trot, 160 for pronk), evaluates the top 5 for 5 episodes each,
    trains a residual policy on the optimized CPG (TQC + gSDE, 100k steps: about an hour on a
    laptop CPU) and writes the report. Re-running it resumes every stage.

    Example: bertctl reproduce trot
    """
    from bertctl.pipeline import paper_request

    request = paper_request(
        gait, n_jobs=n_jobs, rl_steps=rl_steps, rl_preset=rl_preset, seed=seed, storage=storage, out=out,
        command_line=command_line(), model=model, engine=engine,
    )  # fmt: skip
    _show(_run(request), as_json)


def _run(request: PipelineRequest) -> PipelineResult:
    """``run_pipeline`` with each stage's progress on stderr."""
    from bertctl.pipeline import run_pipeline

    with progress_display(stderr) as display:
        return run_pipeline(
            request,
            on_trial=display.trials(f"optimize {request.study or request.gait}"),
            on_episode=display.episodes("evaluate"),
            on_step=display.steps("train residual"),
            on_policy_episode=display.episodes("evaluate policy"),
            on_report=lambda out: display.note(f"report: writing the tables and figures to {short_path(out)}/"),
        )


def _show(result: PipelineResult, as_json: bool) -> None:
    """Every stage's result as one JSON object, or the evaluation table, the summary lines and,
    last, the verdict's two lines."""
    from bertctl.pipeline import rl_verdict

    verdict = rl_verdict(result)
    if as_json:
        print_json(
            {
                "optimization": result.optimization.as_dict(),
                "evaluation": result.evaluation.as_dict(),
                "report": result.report.as_dict(),
                "training": result.training.as_dict() if result.training else None,
                "rl_verdict": verdict.as_dict() if verdict else None,
            }
        )
        return
    stdout.print(evaluation_table(result.evaluation.as_dict()))
    for line in [*pipeline_lines(result), *(verdict.lines() if verdict else [])]:
        stdout.print(line, highlight=False, soft_wrap=True)
