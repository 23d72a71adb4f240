"""What a calibration study holds, read back from the storage alone: its summary (each target
against the base model's and the best trial's simulated value, each parameter's range and fit)
and the model file of its best trial.

Everything here comes from the study's provenance (the target file as validated, the base model)
and its trials' attributes, so a finished study exports its model even if the target file or
the base model's file changed since.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from bertctl.calibrate.fit_trial import FAILURE_ATTR, FEATURE_PREFIX, GAITS_ATTR, MODEL_ATTR
from bertctl.core.model import RobotModel, model_from_dict, write_model
from bertctl.errors import ConfigError, StudyError
from bertctl.study.metadata import study_config

if TYPE_CHECKING:
    import optuna
    from optuna.trial import FrozenTrial

    from bertctl.core.param_set import ParamSet

__all__ = [
    "CALIBRATION_ATTR",
    "CalibrationSummary",
    "best_trial",
    "calibrated_model",
    "calibration_config",
    "identified_param_sets",
    "summarize",
    "write_calibrated_model",
    "write_identified_param_sets",
]

# The one study attribute of a calibration study: the target file's name (optuna-dashboard
# shows it); its metric is ``calibration_error``, minimised.
CALIBRATION_ATTR = "bertctl_calibration"


@dataclass
class CalibrationSummary:
    """Where a calibration study stands (also when interrupted).

    ``targets``: one row per target (``label``, ``feature``, ``value``, ``scale``, ``weight``,
    ``base``: the base model's simulated value, with the file's fixed parameters; ``best``: the
    best trial's; ``error``: the best trial's (best - value) / scale). ``parameters``: one row per
    ``[search]`` entry (``name``, ``low``, ``high``, ``log``, ``fixed``, ``base``, ``best``).
    ``nuisance``: one row per nuisance parameter (``name``: ``GAIT/SET:NAME``, ``gait``,
    ``params``, ``parameter``, ``low``, ``high``, ``source``, ``base``: the set's own value,
    ``best``: the value the best trial identified). ``failures``: why each pruned trial was
    (``trial``, ``reason``). ``param_paths``: the parameter-set files of the identified values.
    """

    study: str
    storage: str
    targets_file: str
    base_model: str
    target: int
    finished: int
    complete: int
    pruned: int
    failed: int
    running: int
    run_now: int
    best_trial: int | None
    best_value: float | None
    base_value: float | None
    targets: list[dict[str, Any]] = field(default_factory=list)
    parameters: list[dict[str, Any]] = field(default_factory=list)
    failures: list[dict[str, Any]] = field(default_factory=list)
    nuisance: list[dict[str, Any]] = field(default_factory=list)
    model_path: str | None = None
    param_paths: list[str] = field(default_factory=list)
    reaped_trials: list[int] = field(default_factory=list)
    interrupted: bool = False
    wall_s: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-able data."""
        return asdict(self)


def calibration_config(study: optuna.Study) -> dict[str, Any]:
    """The study's calibration provenance (``targets``, ``targets_file``, ``base_model``,
    ``study_seed``).

    Raises:
        StudyError: the study is not a calibration study.
    """
    config = study_config(study)
    if CALIBRATION_ATTR not in study.user_attrs or config.get("kind") != "calibration":
        gait = study.user_attrs.get("bertctl_gait")
        what = f"an optimization study of {gait}" if gait else "not a calibration study"
        raise StudyError(f"study {study.study_name!r} is {what}; choose another --study")
    return config


def best_trial(study: optuna.Study) -> FrozenTrial | None:
    """The finished trial with the smallest error, or None."""
    from optuna.trial import TrialState

    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    return min(complete, key=lambda t: t.value, default=None)


def summarize(study: optuna.Study, storage: str, target: int, before: int = 0, **extra: Any) -> CalibrationSummary:
    """The study's summary (``before``: finished trials before this command; ``extra``: the
    fields a command adds, ``reaped_trials``, ``interrupted``, ``wall_s``, ``model_path``)."""
    from optuna.trial import TrialState

    config = calibration_config(study)
    trials = study.get_trials(deepcopy=False)
    states = [t.state for t in trials]
    best = best_trial(study)
    base = config.get("base_result", {})
    finished = states.count(TrialState.COMPLETE) + states.count(TrialState.PRUNED)
    failures = [
        {"trial": t.number, "reason": str(t.user_attrs[FAILURE_ATTR])}
        for t in trials
        if t.state == TrialState.PRUNED and FAILURE_ATTR in t.user_attrs
    ]
    return CalibrationSummary(
        study=study.study_name,
        storage=storage,
        targets_file=config["targets"]["source"],
        base_model=config["base_model"]["name"],
        target=target,
        finished=finished,
        complete=states.count(TrialState.COMPLETE),
        pruned=states.count(TrialState.PRUNED),
        failed=states.count(TrialState.FAIL),
        running=states.count(TrialState.RUNNING),
        run_now=finished - before,
        best_trial=best.number if best else None,
        best_value=best.value if best else None,
        base_value=base.get("error"),
        targets=[_target_row(row, base, best) for row in config["targets"]["targets"]],
        parameters=[_parameter_row(row, config["base_model"], best) for row in config["targets"]["search"]],
        failures=failures,
        nuisance=[_nuisance_row(row, best) for row in config["targets"].get("nuisance", [])],
        **extra,
    )


def _feature(trial: FrozenTrial | None, label: str) -> float | None:
    if trial is None:
        return None
    value = trial.user_attrs.get(f"{FEATURE_PREFIX}{label}")
    return float(value) if value is not None else None


def _target_row(target: dict[str, Any], base: dict[str, Any], best: Any | None) -> dict[str, Any]:
    best_value = _feature(best, target["label"])
    error = None if best_value is None else (best_value - target["value"]) / target["scale"]
    return {
        "label": target["label"],
        "feature": target["feature"],
        "value": target["value"],
        "scale": target["scale"],
        "weight": target["weight"],
        "base": base.get("values", {}).get(target["label"]),
        "best": best_value,
        "error": error,
    }


def _parameter_row(entry: dict[str, Any], base_model: dict[str, Any], best: Any | None) -> dict[str, Any]:
    name = entry["name"]
    first = _model_names(name)[0]
    fitted = best.user_attrs.get(MODEL_ATTR, {}).get(first) if best is not None else None
    return {
        "name": name,
        "low": entry["low"],
        "high": entry["high"],
        "log": entry["log"],
        "fixed": entry["fixed"],
        "base": base_model.get(first),
        "best": fitted,
    }


def _nuisance_row(entry: dict[str, Any], best: FrozenTrial | None) -> dict[str, Any]:
    found = best.params.get(entry["search_name"]) if best is not None else None
    return {
        "name": entry["search_name"],
        **{key: entry[key] for key in ("gait", "params", "low", "high", "source", "base")},
        "parameter": entry["name"],
        "best": found,
    }


def _model_names(name: str) -> tuple[str, ...]:
    from bertctl.core.calibration_search import SHARED_PARAMETERS

    return SHARED_PARAMETERS.get(name, (name,))


def calibrated_model(study: optuna.Study, name: str) -> tuple[RobotModel, dict[str, str]]:
    """The model of the study's best trial, called ``name``, and a comment per parameter: where
    its value came from.

    Raises:
        StudyError: not a calibration study, or no finished trial yet.
    """
    config = calibration_config(study)
    best = best_trial(study)
    if best is None:
        raise StudyError(f"study {study.study_name!r} has no finished trial to write a model from")
    base = model_from_dict(config["base_model"])
    values = dict(best.user_attrs.get(MODEL_ATTR, {}))
    file_name = Path(config["targets"]["source"]).name
    comments = {n: f"from model {base.name}" for n in base.as_dict() if n not in ("name", "description")}
    for entry in config["targets"]["search"]:
        for model_name in _model_names(entry["name"]):
            if entry["fixed"] is not None:
                comments[model_name] = f"fixed by {file_name}"
            else:
                lo, hi = entry["low"], entry["high"]
                comments[model_name] = (
                    f"calibrated: study {study.study_name} trial {best.number}, range [{lo:g}, {hi:g}]"
                )
    description = (
        f"Calibrated against {file_name} (study {study.study_name}, trial {best.number}, "
        f"error {_short(best.value)}) from model {base.name}."
    )
    identified = [f"{row['search_name']} = {best.params[row['search_name']]:.6g}" for row in _nuisance(config)]
    if identified:  # the gait values the model was fitted with belong beside it
        description += f" Gait parameters identified with it: {', '.join(identified)}."
    return base.with_parameters(values, name=name, description=description, source=""), comments


def write_calibrated_model(study: optuna.Study, path: Path) -> Path:
    """Write the best trial's model to ``path`` (``models/NAME.toml``); returns the path.

    Raises:
        StudyError: not a calibration study, or no finished trial yet.
    """
    path = Path(path)
    model, comments = calibrated_model(study, path.stem)
    return write_model(model, path, comments)


def _short(value: float) -> str:
    return f"{value:.4g}" if math.isfinite(value) else str(value)


def _nuisance(config: dict[str, Any]) -> list[dict[str, Any]]:
    return list(config["targets"].get("nuisance", []))


def identified_param_sets(study: optuna.Study, storage: str) -> list[ParamSet]:
    """The parameter sets of the best trial: each set with nuisance parameters, as it ran, named
    ``<gait>-<set>-<study>-trial<N>``, its provenance naming the study, the trial and each
    identified value's range and source (the other values are the set's own).

    Raises:
        StudyError: not a calibration study, or no finished trial yet.
        ConfigError: the study's target file has no nuisance parameters.
    """
    import datetime as dt

    from bertctl import __version__
    from bertctl.core.cpg import CpgParams
    from bertctl.core.param_set import ParamSet

    config = calibration_config(study)
    rows = _nuisance(config)
    if not rows:
        raise ConfigError(
            f"study {study.study_name!r} identified no gait parameters (its target file has no [nuisance])"
        )
    best = best_trial(study)
    if best is None:
        raise StudyError(f"study {study.study_name!r} has no finished trial to identify gait parameters from")
    sets = []
    for key, params in best.user_attrs[GAITS_ATTR].items():
        gait, set_name = key.split("/", 1)
        mine = [row for row in rows if (row["gait"], row["params"]) == (gait, set_name)]
        provenance = {
            "source": f"identified by calibration study {study.study_name} ({storage}), trial {best.number}",
            "study": study.study_name,
            "storage": storage,
            "trial": best.number,
            "value": best.value,
            "metric": "calibration_error",
            "base_set": set_name,
            "identified": {r["name"]: f"searched in [{r['low']!r}, {r['high']!r}]: {r['source']}" for r in mine},
            "bertctl_version": __version__,
            "created_at": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        }
        name = f"{gait}-{set_name}-{study.study_name}-trial{best.number}"
        sets.append(ParamSet(gait, name, CpgParams.from_mapping(params), provenance))
    return sets


def write_identified_param_sets(study: optuna.Study, storage: str, folder: Path) -> list[Path]:
    """Write ``identified_param_sets`` into ``folder``, one ``NAME.toml`` each; returns the paths.

    Raises:
        StudyError, ConfigError: as ``identified_param_sets``; a file that cannot be written.
    """
    from bertctl.core.param_set import write_param_set

    return [write_param_set(s, Path(folder) / f"{s.name}.toml") for s in identified_param_sets(study, storage)]
