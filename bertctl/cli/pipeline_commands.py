"""The pipeline commands: ``demo`` (a small budget) and ``reproduce`` (the paper's), each
optimize, evaluate, train a residual and report in one go (``bertctl.pipeline``)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from bertctl import defaults
from bertctl.cli.options import (
    DeviceOpt,
    EngineOpt,
    JobsOpt,
    JsonOpt,
    LearnerOpt,
    ModelOpt,
    ReportDirOpt,
    StorageOpt,
    command_line,
)
from bertctl.cli.output import print_json, stderr, stdout
from bertctl.cli.progress import ProgressDisplay, Update, progress_display
from bertctl.cli.render import short_path
from bertctl.cli.summaries import evaluation_table, pipeline_lines

if TYPE_CHECKING:
    from collections.abc import Callable

    from bertctl.pipeline import ArmProgress, PipelineRequest, PipelineResult

__all__ = ["demo", "reproduce"]

TrialsOpt = Annotated[int, typer.Option(help="Optimization budget (the paper's: 250).")]
EpisodesOpt = Annotated[int, typer.Option(help="Evaluation episodes per candidate.")]
RlStepsOpt = Annotated[int, typer.Option(help="Residual RL steps on the optimized CPG (0: no RL stage).")]
ReproduceStepsOpt = Annotated[
    int,
    typer.Option(
        "--rl-steps",
        "--steps",
        help="RL env steps per run (per seed with --seeds; the paper's: 100000; 0 without --seeds: no RL stage).",
    ),
]
SeedsOpt = Annotated[
    int | None,
    typer.Option(
        "--seeds",
        help="Train every RL arm of the gait's table over seeds 0..N-1 (trot: rl-scratch, cpg+rl-hand-tuned, "
        "cpg+rl-optimized; pronk: cpg+rl-optimized and cpg+rl-optimized-push), IQM over seeds in the report. "
        "Without it: one residual seed.",
    ),
]
ArmsOpt = Annotated[
    str | None,
    typer.Option(
        "--arms",
        help="With --seeds: the arms, comma-separated (rl-scratch, cpg-hand-tuned, cpg-optimized, "
        "cpg+rl-hand-tuned, cpg+rl-optimized, cpg+rl-optimized-push), among those of the gait's table.",
    ),
]
ResultsJsonOpt = Annotated[
    Path | None,
    typer.Option(
        "--results-json",
        metavar="DIR",
        help="Also write the report's DIR/<study>-rl.json (each arm's IQM and mean with 95% intervals) "
        "and reproduce.json (stages, deviations).",
    ),
]
ReproduceTrialsOpt = Annotated[
    int | None, typer.Option("--trials", help="Optimization budget (default: the paper's, 250 trot / 160 pronk).")
]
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
    seeds: SeedsOpt = None,
    arms: ArmsOpt = None,
    storage: StorageOpt = None,
    n_jobs: JobsOpt = defaults.PIPELINE_N_JOBS,
    seed: PipelineSeedOpt = defaults.PIPELINE_SEED,
    rl_steps: ReproduceStepsOpt = defaults.TRAIN_STEPS,  # the paper's residual budget
    rl_preset: RlPresetOpt = defaults.RESIDUAL_PRESET,
    learner: LearnerOpt = defaults.LEARNER,
    device: DeviceOpt = defaults.TRAIN_DEVICE,
    trials: ReproduceTrialsOpt = None,
    out: ReportDirOpt = defaults.REPORT_DIR,
    results_json: ResultsJsonOpt = None,
    model: ModelOpt = None,
    engine: EngineOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """The paper's experiment for GAIT, with the paper's budgets.

    It optimizes (250 trials for trot, 160 for pronk), evaluates the top 5 for 5 episodes each,
    trains a residual policy on the optimized CPG (TQC + gSDE, 100k steps: about an hour on a
    laptop CPU) and writes the report. With --seeds N it trains every RL arm of the gait's table
    over N seeds, --n-jobs seeds at once from one queue, and the report shows each arm's IQM over
    its seeds with a stratified-bootstrap interval. Re-running the same command resumes every
    stage (after Ctrl-C or kill -9 too) and trains no seed twice.

    Example: bertctl reproduce trot --seeds 5 --results-json results
    """
    from bertctl.pipeline import paper_request, parse_arms

    chosen = parse_arms(gait, arms) if arms is not None else ()
    request = paper_request(
        gait, n_jobs=n_jobs, rl_steps=rl_steps, rl_preset=rl_preset, seed=seed, storage=storage, out=out,
        command_line=command_line(), model=model, engine=engine, seeds=seeds, arms=chosen, trials=trials,
        results_json=results_json, rl_learner=learner, rl_device=device,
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
            on_arm=_arm_counters(display) if request.seeds is not None else None,
        )


def _arm_counters(display: ProgressDisplay) -> Callable[[ArmProgress], None]:
    """``on_arm``: one counter for the RL stage, in env steps over every arm's seeds (its rate is
    the machine's, so its ETA is the queue's), noting each arm's seeds done."""
    arms: dict[str, ArmProgress] = {}
    update: list[Update] = []

    def on_arm(p: ArmProgress) -> None:
        arms[p.arm] = p
        if not update:
            update.append(display.counter("train RL arms", "steps"))
        done, total = sum(a.steps_done for a in arms.values()), sum(a.steps_total for a in arms.values())
        update[0](done, total, "; ".join(f"{a.arm} {a.seeds_done}/{a.seeds_total} seeds" for a in arms.values()))

    return on_arm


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
                "arms": [a.as_dict() for a in result.arms],
                "stages": [s.as_dict() for s in result.timeline.stages],
                "deviations": result.deviations,
            }
        )
        return
    stdout.print(evaluation_table(result.evaluation.as_dict()))
    lines = [*pipeline_lines(result), *(verdict.lines() if verdict else [])]
    for line in lines + (_arm_lines(result) if result.arms or result.deviations else []):
        stdout.print(line, highlight=False, soft_wrap=True)


def _arm_lines(result: PipelineResult) -> list[str]:
    """``--seeds``: each table's arms (its first row's cell), each RL arm's seed group, the
    deviations from the paper's budgets and each stage's wall time."""
    lines = []
    for table in result.report.tables:
        cells = [f"{column} {table.cells[table.rows[0], column].text()}" for column in table.columns]
        lines.append(f"{table.title}: {table.rows[0]}: " + "; ".join(cells))
    for arm in result.arms:
        state = "complete" if arm.complete else "partial"
        done = f"{len(arm.finished)} of {len(arm.seeds)} seeds finished ({state})"
        where = f", trained on {' and '.join(arm.devices)}" if arm.devices else ""
        lines.append(f"{arm.arm}: seed group {arm.group}, {done}{where}")
        lines += [f"  {note}" for note in arm.notes]
    lines += [f"deviation from the paper: {d}" for d in result.deviations]
    lines.append("stages: " + ", ".join(f"{s.stage} {s.wall_s:.1f} s" for s in result.timeline.stages))
    return lines
