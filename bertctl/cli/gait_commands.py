"""The gait commands: ``simulate`` (one trial) and ``gaits`` (the study files)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from bertctl.cli.listings import gait_rows, gaits_table
from bertctl.cli.options import GaitArg, JsonOpt, default_of
from bertctl.cli.output import print_json, stderr, stdout
from bertctl.cli.summaries import metrics_table
from bertctl.core import gait_names, load_gait
from bertctl.errors import ConfigError
from bertctl.robot import SimulationRequest, save_trajectory, simulate_trial

__all__ = ["gaits", "simulate"]

ParamOpt = Annotated[
    list[str] | None, typer.Option("--param", "-p", help="Override a CPG parameter, NAME=VALUE (SI units).")
]
SecondsOpt = Annotated[float, typer.Option(help="Trial timeout in seconds (the paper's: 5).")]
NoiseSeedOpt = Annotated[int, typer.Option(help="Seed of the trial noise.")]
DeterministicOpt = Annotated[bool, typer.Option("--deterministic", help="Turn all trial noise off.")]
StiffnessOpt = Annotated[
    str | None, typer.Option(help="Spring stiffness in Nm/rad, or 'rigid' for the no-spring ablation.")
]
UrdfOpt = Annotated[Path | None, typer.Option(help="Robot model (default: urdf/bert.urdf).")]
TrajectoryOpt = Annotated[
    Path | None, typer.Option("--save-trajectory", help="Write the time series to this .npz file.")
]


def simulate(
    gait: GaitArg,
    param: ParamOpt = None,
    seconds: SecondsOpt = default_of(SimulationRequest, "seconds"),
    seed: NoiseSeedOpt = default_of(SimulationRequest, "seed"),
    deterministic: DeterministicOpt = default_of(SimulationRequest, "deterministic"),
    stiffness: StiffnessOpt = None,
    urdf: UrdfOpt = None,
    trajectory_path: TrajectoryOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Run one trial of GAIT in simulation and print its metrics.

    Example: bertctl simulate trot --param step_length_m=0.04 --seed 3 --json
    """
    stiffness_nm_per_rad, rigid = _parse_stiffness(stiffness)
    _check_trajectory_path(trajectory_path)
    request = SimulationRequest(
        gait=gait,
        overrides=_parse_params(param or []),
        seconds=seconds,
        seed=seed,
        deterministic=deterministic,
        stiffness_nm_per_rad=stiffness_nm_per_rad,
        rigid=rigid,
        urdf_path=urdf,
        record=trajectory_path is not None,
    )
    result = simulate_trial(request)
    if trajectory_path is not None:
        written = save_trajectory(result, trajectory_path)
        if not as_json:
            stderr.print(f"trajectory written to {written}")
    if as_json:
        print_json(result.as_dict())
    else:
        stdout.print(metrics_table([result.as_dict()]))


def gaits(
    as_json: JsonOpt = False,
) -> None:
    """List the gaits that have a study file, with their hand-tuned parameters.

    Example: bertctl gaits
    """
    configs = [load_gait(name) for name in gait_names()]
    if as_json:
        print_json(gait_rows(configs))
    else:
        stdout.print(gaits_table(configs))


def _parse_params(pairs: list[str]) -> dict[str, float]:
    """``--param NAME=VALUE`` pairs into overrides."""
    values: dict[str, float] = {}
    for pair in pairs:
        name, sep, raw = pair.partition("=")
        if not sep or not name:
            raise ConfigError(f"--param expects NAME=VALUE, got {pair!r}")
        try:
            values[name.strip()] = float(raw)
        except ValueError:
            raise ConfigError(f"--param {name}: {raw!r} is not a number") from None
    return values


def _parse_stiffness(raw: str | None) -> tuple[float | None, bool]:
    """``--stiffness``: a number in Nm/rad, ``rigid``, or not given."""
    if raw is None:
        return None, False
    if raw.lower() == "rigid":
        return None, True
    try:
        value = float(raw)
    except ValueError:
        raise ConfigError(f"--stiffness expects a number in Nm/rad or 'rigid', got {raw!r}") from None
    return value, False


def _check_trajectory_path(path: Path | None) -> None:
    """Refuse a folder, or a file in a missing folder, before the trial runs."""
    if path is not None and (path.is_dir() or not path.parent.is_dir()):
        raise ConfigError(f"--save-trajectory {path}: give a file in an existing folder")
