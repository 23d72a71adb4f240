"""The listing commands of what trials run on: ``gaits`` (the study files) and ``models`` (the
robot models)."""

from __future__ import annotations

from bertctl.cli.listings import gait_rows, gaits_table, model_rows, models_table
from bertctl.cli.options import ColumnsOpt, JsonOpt, WideOpt
from bertctl.cli.output import print_json, show, stdout

__all__ = ["gaits", "models"]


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
) -> None:
    """List the robot models under models/ that --model names, with their descriptions and files.

    Every command that runs trials takes --model NAME (or a model file's path) and records the
    model in what it stores; --wide adds every physical parameter (see docs/model.md).

    Example: bertctl models --columns model,stiffness_nm_per_rad,command_hz
    """
    from bertctl.core.model import load_model, model_names

    rows = model_rows([load_model(name) for name in model_names()])
    show(rows, lambda shown: models_table(shown, wide, columns), as_json)
