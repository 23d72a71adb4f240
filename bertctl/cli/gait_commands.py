"""The listing commands of what trials run on: ``gaits`` (the study files) and ``models`` (the
robot models)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated

import typer

from bertctl.cli.listings import comparison_rows, comparison_table, gait_rows, gaits_table, model_rows, models_table
from bertctl.cli.options import ColumnsOpt, JsonOpt, WideOpt
from bertctl.cli.output import print_json, show, stdout

if TYPE_CHECKING:
    from bertctl.core.model import RobotModel

__all__ = ["gaits", "models"]

CompareOpt = Annotated[
    str | None,
    typer.Option("--compare", metavar="A,B", help="Two models (names or files): the parameters they set apart."),
]


def gaits(
    as_json: JsonOpt = False,
) -> None:
    """List the gaits that have a study file, with their hand-tuned parameters.

    Example: bertctl gaits
    """
    from bertctl.core import gait_names, load_gait

    configs = [load_gait(name) for name in gait_names()]
    if as_json:
        print_json(gait_rows(configs))
    else:
        stdout.print(gaits_table(configs))


def models(
    wide: WideOpt = False,
    columns: ColumnsOpt = None,
    as_json: JsonOpt = False,
    compare: CompareOpt = None,
) -> None:
    """List the robot models under models/ that --model names, with their descriptions and files.

    Every command that runs trials takes --model NAME (or a model file's path) and records the
    model in what it stores; --wide adds every physical parameter (see docs/model.md).
    --compare A,B shows the parameters two models set apart (say, one fit per engine).

    Example: bertctl models --compare calibrated,calibrated-mujoco
    """
    from bertctl.core.model import load_model, model_names

    if compare is not None:
        a, b = _two_models(compare)
        show(comparison_rows(a, b), lambda shown: comparison_table(shown, a.name, b.name), as_json)
        return
    rows = model_rows([load_model(name) for name in model_names()])
    show(rows, lambda shown: models_table(shown, wide, columns), as_json)


def _two_models(compare: str) -> tuple[RobotModel, RobotModel]:
    """``--compare A,B``'s two models (``UnknownNameError``: no such model; ``ConfigError``: not two)."""
    from bertctl.core.model import load_model
    from bertctl.errors import ConfigError

    names = [n.strip() for n in compare.split(",")]
    if len(names) != 2 or not all(names):
        raise ConfigError(f"--compare takes two models, A,B; got {compare!r}")
    a, b = (load_model(n) for n in names)
    return a, b
