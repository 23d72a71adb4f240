"""The RL commands: ``train-residual`` and ``train-scratch`` train a TQC policy; ``runs`` and
``presets`` list what is stored and what can be chosen.

The two training commands share a dozen options: their types and help texts are the aliases of
``bertctl.cli.options``, their defaults ``TrainRequest``'s (read from ``bertctl.defaults``), and
their parameters are named as ``TrainRequest``'s fields, so that one helper, ``_train``, builds
the request for both. With
``--seeds`` they train a seed group, one process per seed (``bertctl.rl.seeds``); ``--resume``
takes a run id or a seed group's name.
"""

from __future__ import annotations

from typing import Annotated, Any

import typer
from rich.table import Table

from bertctl import defaults
from bertctl.cli.listings import presets_table, runs_table
from bertctl.cli.options import (
    CheckpointOpt,
    ColumnsOpt,
    ControlOpt,
    DeviceOpt,
    EngineOpt,
    EvalEpisodesOpt,
    GaitArg,
    JsonOpt,
    KeepBufferOpt,
    LearnerOpt,
    ModelOpt,
    PresetOpt,
    StepsOpt,
    StorageOpt,
    StudyOpt,
    ThreadsOpt,
    TrainPushOpt,
    WideOpt,
    command_line,
)
from bertctl.cli.output import print_json, show, stderr, stdout
from bertctl.cli.progress import ProgressDisplay, progress_display
from bertctl.cli.render import add_column, fmt, new_table
from bertctl.cli.summaries import training_table
from bertctl.errors import ConfigError

__all__ = ["presets", "runs", "train_residual", "train_scratch"]

CpgOpt = Annotated[
    str,
    typer.Option(
        help="The CPG under the policy: best (evaluate's most reliable candidate), hand-tuned, or a trial number."
    ),
]
ResidualScaleOpt = Annotated[
    float, typer.Option("--residual-scale", help="Largest foot offset per axis (m) an action of 1 means.")
]
ScratchStudyOpt = Annotated[str | None, typer.Option(help="Study to store the run in (default: the gait's name).")]
SeedOpt = Annotated[
    int | None,
    typer.Option(
        "--seed",
        help="Seed of the learner (network, exploration, replay sampling) and of its training environment "
        f"(default: {defaults.TRAIN_SEED}); the final evaluation runs on the fixed evaluation seeds, "
        "as bertctl evaluate does.",
        show_default=False,
    ),
]
SeedsOpt = Annotated[
    str | None,
    typer.Option(
        "--seeds",
        metavar="A-B|A,B,C",
        help="Train one run per seed (0-4, 0,2,5 or 0-2,7), each in a process of its own: a seed group, "
        "which the report aggregates into one arm. Not with --seed.",
    ),
]
SeedJobsOpt = Annotated[int, typer.Option("--n-jobs", help="With --seeds: seeds trained at once.")]
ResumeOpt = Annotated[
    str | None,
    typer.Option(
        "--resume",
        metavar="RUN|GROUP",
        help="Continue this interrupted run (its id) from its last checkpoint, or every interrupted run of a "
        "seed group (its name, seeds-...), starting the seeds it never began; with --seeds, those seeds join "
        "the group and train what its others trained.",
    ),
]


def train_residual(
    study: StudyOpt = None,
    storage: StorageOpt = None,
    cpg: CpgOpt = defaults.TRAIN_CPG,
    steps: StepsOpt = defaults.TRAIN_STEPS,
    seed: SeedOpt = None,
    seeds: SeedsOpt = None,
    n_jobs: SeedJobsOpt = 1,
    preset: PresetOpt = None,
    resume: ResumeOpt = None,
    eval_episodes: EvalEpisodesOpt = defaults.TRAIN_EVAL_EPISODES,
    checkpoint_every: CheckpointOpt = defaults.TRAIN_CHECKPOINT_EVERY,
    control_hz: ControlOpt = defaults.CONTROL_HZ,
    residual_scale_m: ResidualScaleOpt = defaults.RESIDUAL_SCALE_M,
    pushes: TrainPushOpt = False,
    torch_threads: ThreadsOpt = None,
    device: DeviceOpt = defaults.TRAIN_DEVICE,
    learner: LearnerOpt = defaults.LEARNER,
    keep_replay_buffer: KeepBufferOpt = False,
    model: ModelOpt = None,
    engine: EngineOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Learn residual foot offsets on top of a CPG with TQC + gSDE (default preset: authors, the Zoo's TQC for bert).

    The run, its learning curve and its artefacts are kept in the study; it ends with an
    evaluation of the deterministic policy. Ctrl-C saves a checkpoint and exits 130. The run
    trains on the robot model its study was optimized on (--model and --engine, if given, must
    name it).
    With --seeds, one run per seed, --n-jobs at a time; a seed that fails leaves the others
    running, and the exit status and the last lines say which failed.

    Example: bertctl train-residual --study trot --steps 100000

    Example: bertctl train-residual --study trot --seeds 0-4 --n-jobs 2
    """
    _train("residual", **locals())


def train_scratch(
    gait: GaitArg,
    study: ScratchStudyOpt = None,
    storage: StorageOpt = None,
    steps: StepsOpt = defaults.TRAIN_STEPS,
    seed: SeedOpt = None,
    seeds: SeedsOpt = None,
    n_jobs: SeedJobsOpt = 1,
    preset: PresetOpt = None,
    resume: ResumeOpt = None,
    eval_episodes: EvalEpisodesOpt = defaults.TRAIN_EVAL_EPISODES,
    checkpoint_every: CheckpointOpt = defaults.TRAIN_CHECKPOINT_EVERY,
    control_hz: ControlOpt = defaults.CONTROL_HZ,
    pushes: TrainPushOpt = False,
    torch_threads: ThreadsOpt = None,
    device: DeviceOpt = defaults.TRAIN_DEVICE,
    learner: LearnerOpt = defaults.LEARNER,
    keep_replay_buffer: KeepBufferOpt = False,
    model: ModelOpt = None,
    engine: EngineOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Train the RL baseline without a CPG: TQC, with DroQ's regularised critics, whose actions are foot targets.

    The foot targets lie in the CPG's workspace; the default preset, scratch, takes 10 gradient
    steps per environment step. --seeds and --n-jobs as for train-residual.

    Example: bertctl train-scratch trot --steps 100000 --seeds 0-2 --n-jobs 2
    """
    _train("scratch", **locals())


def runs(
    study: Annotated[str | None, typer.Option(help="Only this study's runs.")] = None,
    storage: StorageOpt = None,
    wide: WideOpt = False,
    columns: ColumnsOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """List the RL runs with their status, steps and last training return.

    --wide adds the CPG, preset, seed, wall time and folder. Runs whose process died are marked
    interrupted on the way.

    Example: bertctl runs --study trot
    """
    from bertctl.rl import list_runs

    show(list_runs(storage, study), lambda rows: runs_table(rows, wide, columns), as_json)


def presets(
    wide: WideOpt = False,
    columns: ColumnsOpt = None,
) -> None:
    """List the TQC presets of train-residual and train-scratch (see docs/rl.md).

    Example: bertctl presets --wide
    """
    from bertctl.rl import PRESETS

    stdout.print(presets_table(PRESETS.values(), wide, columns))


def _train(kind: str, as_json: bool, seed: int | None, seeds: str | None, n_jobs: int, resume: str | None,
           **fields: Any) -> None:  # fmt: skip
    """Train a run (or a seed group) of ``kind`` from the command's options (every one in
    ``fields`` a ``TrainRequest`` field of the same name), showing the training, then the evaluation."""
    from bertctl.rl import TrainRequest, train
    from bertctl.rl.seeds import is_group_name, parse_seeds, resume_group, train_seeds

    if seed is not None and seeds is not None:
        raise ConfigError("give --seed or --seeds, not both")
    if n_jobs < 1:
        raise ConfigError(f"--n-jobs must be at least 1, got {n_jobs}")
    group = resume if resume is not None and is_group_name(resume) else None
    if resume is not None and group is None and not (resume.isascii() and resume.isdigit()):
        raise ConfigError(f"--resume takes a run id or a seed group's name (seeds-...), got {resume!r}")
    if resume is not None and group is None and seeds is not None:
        raise ConfigError("--resume RUN continues that run's seed; leave out --seeds (a seed group takes more)")
    chosen = parse_seeds(seeds) if seeds is not None else None
    request = TrainRequest(
        kind=kind,
        seed=defaults.TRAIN_SEED if seed is None else seed,
        resume=int(resume) if resume is not None and group is None else None,
        **fields,
        command_line=command_line(),
    )
    if group is None and chosen is None:
        label = f"resume run-{request.resume}" if request.resume is not None else f"train {request.kind}"
        with progress_display(stderr) as display:
            result = train(request, display.steps(label), display.episodes("evaluate policy"))
        show(result.as_dict(), training_table, as_json)
        return
    with progress_display(stderr) as display:
        on_event = _seed_progress(display, "resume" if group else f"train {kind}")
        if group is not None:
            outcome = resume_group(request, group, n_jobs, on_event, add_seeds=chosen or ())
        else:
            outcome = train_seeds(request, chosen or (), n_jobs, on_event)
    _show_group(outcome.as_dict(), as_json)
    if outcome.exit_code:
        raise typer.Exit(outcome.exit_code)


def _seed_progress(display: ProgressDisplay, doing: str) -> Any:
    """The seeds' events shown as one bar (or line) per seed and stage."""
    stages: dict[tuple[int, str], Any] = {}

    def on_event(seed: int, event: dict[str, Any]) -> None:
        kind = event.get("event")
        if kind == "progress":
            if (seed, kind) not in stages:
                stages[seed, kind] = display.steps(f"seed {seed}: {doing}")
            stages[seed, kind](event["steps"], event["target"], event.get("recent_return"))
        elif kind == "episode":
            if (seed, kind) not in stages:
                stages[seed, kind] = display.episodes(f"seed {seed}: evaluate policy")
            stages[seed, kind](event["done"], event["total"])

    return on_event


def _show_group(result: dict[str, Any], as_json: bool) -> None:
    """The group's table (or JSON), then its notes; last, the seeds interrupted and failed."""
    if as_json:
        print_json(result)
    else:
        stdout.print(_group_table(result))
    for note in result["notes"]:
        stderr.print(note, highlight=False, markup=False, soft_wrap=True)
    seeds = {o["seed"]: o for o in result["seeds"]}
    if result["interrupted_seeds"] or any(o["status"] == "not started" for o in seeds.values()):
        stderr.print(
            f"seed group {result['group']} stopped; continue it with --resume {result['group']}",
            highlight=False,
            soft_wrap=True,
        )
    failed = result["failed_seeds"]
    if failed:
        for s in failed:
            stderr.print(f"seed {s} failed: {seeds[s]['error']}", highlight=False, markup=False, soft_wrap=True)
        stderr.print(f"failed seeds: {', '.join(map(str, failed))} of {len(seeds)}", highlight=False)


def _group_table(result: dict[str, Any]) -> Table:
    """One row per seed of the group: its run, how it ended, its steps and its evaluation."""
    table = new_table(f"RL seed group {result['group']}")
    for header, justify in (("seed", "right"), ("run", "left"), ("status", "left"), ("steps", "right"),
                            ("speed (m/s)", "right"), ("falls", "right")):  # fmt: skip
        add_column(table, header, justify)  # type: ignore[arg-type]
    for o in result["seeds"]:
        evaluation = o["evaluation"] or {}
        speed = (evaluation.get("speed_mps") or {}).get("mean")
        steps = f"{o['steps_done']}/{o['steps_target']}" if o["steps_target"] else fmt(o["steps_done"])
        table.add_row(str(o["seed"]), o["run"] or "—", o["status"], steps, fmt(speed), fmt(evaluation.get("falls")))
    return table
