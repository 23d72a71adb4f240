"""The study commands: ``optimize`` and ``evaluate`` fill a study; ``studies`` and ``trials`` show
it; ``export`` writes a trial's parameters to a parameter set file."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from bertctl import defaults
from bertctl.cli.listings import studies_table, trials_table
from bertctl.cli.options import (
    BackendOpt,
    ColumnsOpt,
    EngineOpt,
    GaitArg,
    JobsOpt,
    JsonOpt,
    ModelOpt,
    RobotOpt,
    StiffnessOpt,
    StorageOpt,
    StudyOpt,
    TokenOpt,
    WideOpt,
    command_line,
    parse_engine,
    parse_stiffness,
)
from bertctl.cli.output import show, stderr
from bertctl.cli.progress import progress_display
from bertctl.cli.summaries import evaluation_table, optimize_table, param_set_table, run_evaluation_table
from bertctl.errors import ConfigError, InterruptError

__all__ = ["evaluate", "export", "optimize", "studies", "trials"]

TrialsOpt = Annotated[
    int | None, typer.Option(help="Finished trials the study should hold in total (default: the paper's budget).")
]
SamplerOpt = Annotated[str, typer.Option(help="Optuna's sampler: tpe (multivariate), cmaes or random.")]
SamplerSeedOpt = Annotated[int, typer.Option(help="Seed of the sampler and of the trials' noise.")]
TopOpt = Annotated[int, typer.Option(help="How many of the best finished trials to re-evaluate.")]
EpisodesOpt = Annotated[int, typer.Option(help="New episodes per candidate (and for the hand-tuned gait).")]
RunOpt = Annotated[
    int | None, typer.Option("--run", help="Re-evaluate this RL run's policy instead (see bertctl runs).")
]
EvaluateEngineOpt = Annotated[
    Any,
    typer.Option(
        "--engine",
        parser=parse_engine,
        metavar="pybullet|mujoco",
        help="Physics engine to evaluate on (default: the study's, or the run's). Another one than the "
        "study's runs the same candidates there, stored apart as <candidate>@<engine> (sim-to-sim).",
        show_default=False,
    ),
]
PushesOpt = Annotated[
    bool | None,
    typer.Option(
        "--pushes/--no-pushes",
        help="One random lateral push per episode, stored apart (@push). Default: none; with --run, as it trained.",
    ),
]


def optimize(
    gait: GaitArg,
    trials: TrialsOpt = None,
    storage: StorageOpt = None,
    study: Annotated[str | None, typer.Option(help="Study name (default: the gait's name).")] = None,
    sampler: SamplerOpt = defaults.OPTIMIZE_SAMPLER,
    seed: SamplerSeedOpt = defaults.OPTIMIZE_SEED,
    n_jobs: JobsOpt = defaults.OPTIMIZE_N_JOBS,
    backend: BackendOpt = defaults.OPTIMIZE_BACKEND,
    robot: RobotOpt = None,
    token: TokenOpt = None,
    model: ModelOpt = None,
    engine: EngineOpt = None,
    stiffness: StiffnessOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Optimize GAIT's five CPG parameters with Optuna, every trial kept in the study.

    Re-running the command resumes the study until it holds --trials finished trials, on the
    robot model it was started on. Ctrl-C or SIGTERM stops it with a summary (exit 130);
    finished trials are never lost. --model and --stiffness set the robot a new study runs on
    (a stiffness sweep: one study per stiffness).

    Example: bertctl optimize trot --trials 250 --n-jobs 2

    Example: bertctl optimize trot --stiffness 5.5 --study trot-k5.5
    """
    from bertctl.core import load_gait
    from bertctl.optimize import OptimizeRequest
    from bertctl.optimize import optimize as run_optimization

    stiffness_nm_per_rad, rigid = parse_stiffness(stiffness)
    request = OptimizeRequest(
        gait=gait,
        trials=trials if trials is not None else load_gait(gait).paper_trials,
        storage=storage,
        study=study,
        sampler=sampler,
        seed=seed,
        n_jobs=n_jobs,
        backend=backend,
        robot=robot,
        token=token,
        command_line=command_line(),
        model=model,
        engine=engine,
        stiffness_nm_per_rad=stiffness_nm_per_rad,
        rigid=rigid,
    )
    try:
        with progress_display(stderr) as display:
            summary = run_optimization(request, display.trials(f"optimize {request.study_name}"))
    except InterruptError as exc:  # the summary of what finished, then exit 130
        show(exc.summary.as_dict(), optimize_table, as_json, to_stderr=not as_json)  # type: ignore[attr-defined]
        raise
    show(summary.as_dict(), optimize_table, as_json)


def evaluate(
    study: StudyOpt = None,
    top: TopOpt = defaults.EVALUATE_TOP,
    episodes: EpisodesOpt = defaults.EVALUATE_EPISODES,
    storage: StorageOpt = None,
    backend: BackendOpt = defaults.EVALUATE_BACKEND,
    robot: RobotOpt = None,
    token: TokenOpt = None,
    run_id: RunOpt = None,
    pushes: PushesOpt = None,
    model: ModelOpt = None,
    engine: EvaluateEngineOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Re-evaluate the best trials of a study and the hand-tuned gait for more episodes.

    Prints each candidate's mean and 95% bootstrap interval and names the most reliable
    one, which later commands use as the optimized CPG. Running it again adds episodes.
    Episodes run on the robot model the study was optimized on (--model, if given, must name it).
    With --run RUN it evaluates a stored RL policy instead (deterministic actions). --engine
    naming another engine than the study's (or the run's) runs the same candidates there, on the
    same model and seeds, stored apart as <candidate>@<engine> (sim-to-sim; not with --pushes).

    Example: bertctl evaluate --study trot --top 5 --episodes 5 --engine mujoco
    """
    if run_id is not None:
        if model is not None:
            raise ConfigError("--model does not apply to --run: the policy runs on the model it trained on")
        _evaluate_policy(storage, run_id, episodes, pushes, as_json, engine)
        return
    from bertctl.optimize import EvaluateRequest
    from bertctl.optimize import evaluate as run_evaluation

    request = EvaluateRequest(
        study=study,
        storage=storage,
        top=top,
        episodes=episodes,
        backend=backend,
        robot=robot,
        token=token,
        pushes=bool(pushes),
        command_line=command_line(),
        model=model,
        engine=engine,
    )
    with progress_display(stderr) as display:
        summary = run_evaluation(request, display.episodes(f"evaluate {study}" if study else "evaluate"))
    show(summary.as_dict(), evaluation_table, as_json)


def _evaluate_policy(
    storage: str | None, run_id: int, episodes: int, pushes: bool | None, as_json: bool, engine: str | None
) -> None:
    """``evaluate --run``: the stored RL policy's deterministic episodes (on ``engine``)."""
    from bertctl.rl import evaluate_stored_run

    with progress_display(stderr) as display:
        progress = display.episodes(f"evaluate run-{run_id}")
        result = evaluate_stored_run(storage, run_id, episodes, pushes, progress, engine=engine)
    show(result.summary(), run_evaluation_table, as_json)


def studies(
    storage: StorageOpt = None,
    wide: WideOpt = False,
    columns: ColumnsOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """List the studies in a storage with their gait, trial and episode counts.

    Example: bertctl studies --storage studies/bertctl.db
    """
    from bertctl.study import list_studies

    show(list_studies(storage), lambda rows: studies_table(rows, wide, columns), as_json)


def trials(
    study: StudyOpt = None,
    top: Annotated[int | None, typer.Option(help="Only the K best finished trials.")] = None,
    storage: StorageOpt = None,
    wide: WideOpt = False,
    columns: ColumnsOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """List a study's trials with their metrics, best first with --top.

    --wide adds the CPG parameters; --columns picks any field of --json, such as
    --columns number,value,step_length_m.

    Example: bertctl trials --study trot --top 10 --wide
    """
    from bertctl.study import list_trials

    show(list_trials(storage, study, top), lambda rows: trials_table(rows, wide, columns), as_json)


ExportTrialOpt = Annotated[
    str,
    typer.Option(
        "--trial",
        metavar="N|best",
        help="The trial: its number, or best (evaluate's most reliable candidate; before any evaluation, "
        "Optuna's best trial).",
    ),
]
SetNameOpt = Annotated[str | None, typer.Option(help="The set's name (default: <gait>-<study>-trial<N>).")]
OutOpt = Annotated[Path | None, typer.Option("--out", help="The file to write (default: studies/params/<NAME>.toml).")]


def export(
    study: StudyOpt = None,
    trial: ExportTrialOpt = "best",
    name: SetNameOpt = None,
    out: OutOpt = None,
    storage: StorageOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Write a trial's five CPG parameters to a parameter set file (TOML), with where they came from.

    The file names the gait and records the study, the storage, the trial, its value and its
    evaluate statistics. bertctl simulate --params FILE.toml runs it; bertctl train-residual
    --cpg FILE.toml puts a policy on it.

    Example: bertctl export --study trot --trial best
    """
    from bertctl.core.param_set import default_param_path, write_param_set
    from bertctl.rl.train_request import is_trial_number
    from bertctl.study.export import BEST, export_param_set

    if trial != BEST and not is_trial_number(trial):
        raise ConfigError(f"--trial takes a trial number or {BEST}, got {trial!r}")
    param_set = export_param_set(storage, study, int(trial) if trial != BEST else BEST, name)
    path = write_param_set(param_set, out or default_param_path(param_set.name))
    written = {
        "path": str(path),
        "gait": param_set.gait,
        "name": param_set.name,
        "params": param_set.params.as_dict(),
        "provenance": param_set.provenance,
    }
    show(written, param_set_table, as_json)
