"""The options several commands share, declared once as ``Annotated`` types.

A command writes ``storage: StorageOpt = None`` and gets the same flag and help text as every
other command. Defaults that the library has an opinion on are read from ``bertctl.defaults``
(``defaults.TRAIN_STEPS``), where the library's requests read them too, never restated here:
that module imports nothing, so ``--help`` loads no library.
"""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from bertctl import defaults
from bertctl.errors import ConfigError

if TYPE_CHECKING:
    from bertctl.core.model import RobotModel

__all__ = [
    "BackendOpt",
    "CheckpointOpt",
    "ColumnsOpt",
    "ControlOpt",
    "DeviceOpt",
    "EngineOpt",
    "EvalEpisodesOpt",
    "GaitArg",
    "JobsOpt",
    "JsonOpt",
    "KeepBufferOpt",
    "LearnerOpt",
    "ModelOpt",
    "PresetOpt",
    "ReportDirOpt",
    "ResumeOpt",
    "RobotOpt",
    "StepsOpt",
    "StiffnessOpt",
    "StorageOpt",
    "StudyOpt",
    "ThreadsOpt",
    "TokenOpt",
    "TrainPushOpt",
    "TrainSeedOpt",
    "WideOpt",
    "command_line",
    "parse_engine",
    "parse_model",
    "parse_stiffness",
]

# Where and what.
GaitArg = Annotated[str, typer.Argument(help="Gait name: a study file studies/<GAIT>.toml (trot, pronk, ...).")]
StorageOpt = Annotated[str | None, typer.Option(help="Storage URL or SQLite file (default: studies/bertctl.db).")]
StudyOpt = Annotated[str | None, typer.Option(help="Study name (default: the storage's only study).")]
TrainSeedOpt = Annotated[
    int,
    typer.Option(
        "--seed",
        help="Seed of the learner (network, exploration, replay sampling) and of its training environment; "
        "the final evaluation runs on the fixed evaluation seeds, as bertctl evaluate does.",
    ),
]
JobsOpt = Annotated[int, typer.Option("--n-jobs", help="Simulation processes on this machine.")]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print the result as JSON on stdout.")]
ReportDirOpt = Annotated[Path, typer.Option(help="Folder for the tables, figures and report.html.")]

# How a listing is shown.
WideOpt = Annotated[bool, typer.Option("--wide", help="Show every column; the default ones fit 80 characters.")]
ColumnsOpt = Annotated[
    str | None,
    typer.Option("--columns", metavar="A,B,C", help="Show these columns, in this order: the field names of --json."),
]

# The robot trials run on.
BackendOpt = Annotated[
    str,
    typer.Option(
        help="Where trials run: sim (PyBullet), hardware (a robot driver) or fake (a numpy stand-in for "
        "testing the tooling)."
    ),
]
RobotOpt = Annotated[str | None, typer.Option(help="The robot driver's HOST:PORT (with --backend hardware).")]
TokenOpt = Annotated[str | None, typer.Option(help="Shared token of the robot driver.", envvar="BERTCTL_ROBOT_TOKEN")]


def parse_model(raw: str) -> RobotModel:
    """``--model``: the robot model a name or a ``.toml`` file names, resolved here, once; the
    library receives the ``RobotModel``.

    Raises:
        UnknownNameError, ConfigError: no such model, a broken model file.
    """
    from bertctl.core.model import resolve_model

    return resolve_model(raw)


# a RobotModel or None: typer reads the type at run time, and bertctl.core.model (numpy) loads
# only where --model is given (``parse_model``)
ModelOpt = Annotated[
    Any,
    typer.Option(
        "--model",
        parser=parse_model,
        metavar="NAME|FILE.toml",
        help="Robot model: a model under models/ (bertctl models lists them) or a model file; recorded in the "
        f"study. Default: {defaults.MODEL}, or the model a study was optimized on, which a command on that study "
        "must keep.",
        show_default=False,
    ),
]


def parse_engine(raw: str) -> str:
    """``--engine``: one of the physics engines (``bertctl.core.model_fields.ENGINES``).

    Raises:
        UnknownNameError: another name.
    """
    from bertctl.core.model_fields import ENGINES
    from bertctl.errors import UnknownNameError

    if raw not in ENGINES:
        raise UnknownNameError(f"unknown engine {raw!r}; known: {', '.join(ENGINES)}")
    return raw


EngineOpt = Annotated[
    Any,
    typer.Option(
        "--engine",
        parser=parse_engine,
        metavar="pybullet|mujoco",
        help="Physics engine of the robot model (default: the model's own, pybullet unless its file names "
        "another); recorded in the study with the model, which a command on that study must keep.",
        show_default=False,
    ),
]
StiffnessOpt = Annotated[
    str | None,
    typer.Option(
        help="Spring stiffness in Nm/rad on top of the model, or 'rigid' for the no-spring ablation.",
        show_default=False,
    ),
]

# RL training: train-residual and train-scratch.
PresetOpt = Annotated[
    str | None,
    typer.Option(
        help="TQC settings: authors, zoo, zoo-residual, cpu-light, scratch, scratch-crossq or smoke (bertctl presets)."
    ),
]
StepsOpt = Annotated[int, typer.Option(help="Environment steps in total.")]
ResumeOpt = Annotated[
    int | None, typer.Option("--resume", help="Continue this interrupted run from its last checkpoint.")
]
EvalEpisodesOpt = Annotated[int, typer.Option(help="Episodes of the final evaluation (deterministic policy).")]
CheckpointOpt = Annotated[int, typer.Option(help="Steps between checkpoints (model and replay buffer).")]
ThreadsOpt = Annotated[int | None, typer.Option(help="torch CPU threads (default: torch's choice).")]
ControlOpt = Annotated[
    float,
    typer.Option(
        help="Control rate (Hz): the policy acts every 2nd control period in training (30 Hz) "
        "and every one in evaluation (60 Hz)."
    ),
]
TrainPushOpt = Annotated[bool, typer.Option("--pushes", help="Random lateral pushes in training and evaluation.")]
DeviceOpt = Annotated[
    str,
    typer.Option(
        help="Where the learner's gradient steps run: auto (a GPU where torch sees one), cpu or cuda[:N]; SBX "
        "learners run on JAX's default backend. Each run records the device it used."
    ),
]
LearnerOpt = Annotated[
    str,
    typer.Option(
        help="The RL library: sb3-tqc (sb3-contrib's TQC), sbx-tqc or sbx-crossq (SBX, JAX: pip install -e .\\[sbx]), "
        "sb3-crossq; see docs/rl.md."
    ),
]
KeepBufferOpt = Annotated[
    bool,
    typer.Option(
        "--keep-replay-buffer",
        help="Keep the replay buffer file once the run has finished (by default it is deleted after the "
        "final evaluation; an interrupted run always keeps it for its resume).",
    ),
]


def command_line() -> str:
    """The command as typed, stored with what it wrote (provenance)."""
    return shlex.join(["bertctl", *sys.argv[1:]])


def parse_stiffness(raw: str | None) -> tuple[float | None, bool]:
    """``--stiffness``: (a number in Nm/rad, False), (None, True) for ``rigid``, (None, False) if not given.

    Raises:
        ConfigError: neither a number nor ``rigid``.
    """
    if raw is None:
        return None, False
    if raw.lower() == "rigid":
        return None, True
    try:
        value = float(raw)
    except ValueError:
        raise ConfigError(f"--stiffness expects a number in Nm/rad or 'rigid', got {raw!r}") from None
    return value, False
