"""The RL commands: ``train-residual`` and ``train-scratch`` train a TQC policy; ``runs`` and
``presets`` list what is stored and what can be chosen.

The two training commands share a dozen options: their types and help texts are the aliases of
``bertctl.cli.options``, their defaults ``TrainRequest``'s, and their parameters are named as
``TrainRequest``'s fields, so that one helper, ``_train``, builds the request for both.
"""

from __future__ import annotations

from typing import Annotated, Any

import typer

from bertctl.cli.listings import presets_table, runs_table
from bertctl.cli.options import (
    CheckpointOpt,
    ColumnsOpt,
    ControlOpt,
    DeviceOpt,
    EvalEpisodesOpt,
    GaitArg,
    JsonOpt,
    KeepBufferOpt,
    ModelOpt,
    PresetOpt,
    ResumeOpt,
    StepsOpt,
    StorageOpt,
    StudyOpt,
    ThreadsOpt,
    TrainPushOpt,
    TrainSeedOpt,
    WideOpt,
    command_line,
    default_of,
)
from bertctl.cli.output import show, stderr, stdout
from bertctl.cli.progress import progress_display
from bertctl.cli.summaries import training_table
from bertctl.rl import PRESETS, TrainRequest, list_runs, train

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


def train_residual(
    study: StudyOpt = None,
    storage: StorageOpt = None,
    cpg: CpgOpt = default_of(TrainRequest, "cpg"),
    steps: StepsOpt = default_of(TrainRequest, "steps"),
    seed: TrainSeedOpt = default_of(TrainRequest, "seed"),
    preset: PresetOpt = None,
    resume: ResumeOpt = None,
    eval_episodes: EvalEpisodesOpt = default_of(TrainRequest, "eval_episodes"),
    checkpoint_every: CheckpointOpt = default_of(TrainRequest, "checkpoint_every"),
    control_hz: ControlOpt = default_of(TrainRequest, "control_hz"),
    residual_scale_m: ResidualScaleOpt = default_of(TrainRequest, "residual_scale_m"),
    pushes: TrainPushOpt = default_of(TrainRequest, "pushes"),
    torch_threads: ThreadsOpt = None,
    device: DeviceOpt = default_of(TrainRequest, "device"),
    keep_replay_buffer: KeepBufferOpt = default_of(TrainRequest, "keep_replay_buffer"),
    model: ModelOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Learn residual foot offsets on top of a CPG with TQC + gSDE (default preset: the RL Zoo's).

    The run, its learning curve and its artefacts are kept in the study; it ends with an
    evaluation of the deterministic policy. Ctrl-C saves a checkpoint and exits 130. The run
    trains on the robot model its study was optimized on (--model, if given, must name it).

    Example: bertctl train-residual --study trot --steps 100000
    """
    _train("residual", **locals())


def train_scratch(
    gait: GaitArg,
    study: ScratchStudyOpt = None,
    storage: StorageOpt = None,
    steps: StepsOpt = default_of(TrainRequest, "steps"),
    seed: TrainSeedOpt = default_of(TrainRequest, "seed"),
    preset: PresetOpt = None,
    resume: ResumeOpt = None,
    eval_episodes: EvalEpisodesOpt = default_of(TrainRequest, "eval_episodes"),
    checkpoint_every: CheckpointOpt = default_of(TrainRequest, "checkpoint_every"),
    control_hz: ControlOpt = default_of(TrainRequest, "control_hz"),
    pushes: TrainPushOpt = default_of(TrainRequest, "pushes"),
    torch_threads: ThreadsOpt = None,
    device: DeviceOpt = default_of(TrainRequest, "device"),
    keep_replay_buffer: KeepBufferOpt = default_of(TrainRequest, "keep_replay_buffer"),
    model: ModelOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Train the RL baseline without a CPG: TQC whose actions are foot targets.

    The foot targets lie in the CPG's workspace; the default preset, scratch, takes 10 gradient
    steps per environment step.

    Example: bertctl train-scratch trot --steps 100000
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
    show(list_runs(storage, study), lambda rows: runs_table(rows, wide, columns), as_json)


def presets(
    wide: WideOpt = False,
    columns: ColumnsOpt = None,
) -> None:
    """List the TQC presets of train-residual and train-scratch (see docs/rl.md).

    Example: bertctl presets --wide
    """
    stdout.print(presets_table(PRESETS.values(), wide, columns))


def _train(kind: str, as_json: bool, **fields: Any) -> None:
    """Train a run of ``kind`` from the command's options (every one but ``as_json`` a
    ``TrainRequest`` field of the same name), showing the training, then the evaluation."""
    request = TrainRequest(kind=kind, **fields, command_line=command_line())
    label = f"resume run-{request.resume}" if request.resume is not None else f"train {request.kind}"
    with progress_display(stderr) as display:
        result = train(request, display.steps(label), display.episodes("evaluate policy"))
    show(result.as_dict(), training_table, as_json)
