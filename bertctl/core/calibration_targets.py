"""Calibration target files: what ``bertctl calibrate`` fits the robot model to, as TOML.

A target file (``studies/calibration/NAME.toml``) names the model to start from (unsearched
parameters keep its values), the model parameters to search and the features to reproduce::

    [calibration]
    description = "..."
    model = "nominal"        # the base model (models/NAME.toml, or a path relative to this file)
    seeds = 3                # simulated trials per gait and parameter set (their features are averaged)
    noise = true             # trial noise on (false: one deterministic trial, seeds = 1)
    duration_s = 5.0         # trial length (the paper's 5 s)

    [search]                 # model parameter -> range (bertctl.core.calibration_search)
    servo_kp_nm_per_rad = { low = 30.0, high = 300.0, log = true }
    friction = { low = 0.4, high = 1.2 }       # one value for all four friction_* parameters
    command_hz = { fixed = 60.0 }              # set, not searched

    [[target]]               # a feature of a named parameter set's trials ...
    gait = "trot"
    params = "hand-tuned"    # a named set of the gait's study file (default: hand-tuned)
    feature = "speed_mps"    # bertctl.core.features.FEATURES
    value = 0.15
    scale = 0.01             # one unit of error (default: 10% of |value|); weight defaults to 1
    over_seeds = "mean"      # how the seeds' values combine: mean (default) or median (of the seeds
                             # that define the feature; undefined if fewer than half do)

    [[target]]               # ... or of a recording (a .npz of bertctl's trajectory format)
    trajectory = "run.npz"   # relative to this file; the target value is the feature of the recording,
    feature = "joint_velocity_rms_radps"   # and the model runs the recording's gait, parameters and seed

    [[target]]               # ... or of a .csv recording (a log, a digitized figure: bertctl.core.recording_csv),
    trajectory = "robot/trot-optimized-fr-velocity.csv"   # which names no gait: the target does
    gait = "trot"
    params = "paper-optimized"
    feature = "fr_hip_joint_peak_radps"

    [nuisance.trot.hand-tuned]   # gait parameters the paper does not give, searched with the model
    ground_clearance_m = { low = 0.01, high = 0.048, source = "the slides' foot ellipse" }

A calibration minimises sum(weight * ((simulated - value) / scale)^2) over the targets.
Everything is checked at load, before anything runs or is stored: an unknown key, feature, model
parameter, gait or parameter set, a range outside a parameter's validity range (the ``[search]``
and ``[nuisance]`` tables are read by ``bertctl.core.calibration_search``), a missing recording, a value, weight or
scale that is not a positive finite number. Pure.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from bertctl.core.calibration_search import (
    NuisanceParameter,
    SearchParameter,
    check_corners,
    parse_nuisance,
    parse_search,
)
from bertctl.core.config import load_gait
from bertctl.core.cpg import CpgParams
from bertctl.core.features import compute_feature, feature, load_recording
from bertctl.core.model import is_model_file, load_model
from bertctl.core.model_fields import ENGINES
from bertctl.core.toml_fields import (
    check_known_keys,
    number_field,
    positive_field,
    read_toml_text,
    string_field,
    table_field,
)
from bertctl.errors import BertctlError, ConfigError

__all__ = ["CalibrationTargets", "Run", "Target", "load_targets", "parse_targets"]

_TOP_KEYS = {"calibration", "search", "target", "nuisance"}
_HEADER_KEYS = {"description", "model", "seeds", "noise", "duration_s"}
_VALUE_KEYS = {"label", "gait", "params", "feature", "value", "weight", "scale", "over_seeds"}
_RECORDING_KEYS = {"label", "trajectory", "feature", "weight", "scale", "gait", "params", "over_seeds"}
DEFAULT_RELATIVE_SCALE = 0.1
OVER_SEEDS = ("mean", "median")


@dataclass(frozen=True)
class Run:
    """One simulated trial setup that targets share: a gait, its parameters, a seed (None: each
    of the calibration's seeds), the noise on or off, the trial length, and the name of the
    gait's parameter set it runs (None: a .npz recording's own parameters)."""

    gait: str
    params: CpgParams
    seed: int | None
    noise: bool
    duration_s: float
    params_name: str | None = None


@dataclass(frozen=True)
class Target:
    """One ``[[target]]``: the feature of ``run``'s trials should be ``value`` (``scale``: one unit
    of error; ``source``: the named parameter set or the recording it came from; ``over_seeds``:
    how the seeds' values combine, ``combine``)."""

    label: str
    feature: str
    value: float
    weight: float
    scale: float
    run: Run
    source: str
    over_seeds: str = "mean"

    def error(self, simulated: float) -> float:
        """The normalised error (simulated - value) / scale."""
        return (simulated - self.value) / self.scale

    def combine(self, per_seed: list[float]) -> float:
        """The seeds' values as one: their mean (NaN if one is NaN), or the median of the finite
        ones (NaN if fewer than half are finite: a feature most seeds leave undefined)."""
        if self.over_seeds == "mean":
            return sum(per_seed) / len(per_seed)
        finite = sorted(v for v in per_seed if math.isfinite(v))
        if not finite or 2 * len(finite) < len(per_seed):
            return math.nan
        middle = len(finite) // 2
        return finite[middle] if len(finite) % 2 else (finite[middle - 1] + finite[middle]) / 2


@dataclass(frozen=True)
class CalibrationTargets:
    """A validated target file (``text``: its content, stored in the study's provenance)."""

    name: str
    source: Path
    text: str
    description: str
    model: str
    seeds: int
    noise: bool
    duration_s: float
    search: tuple[SearchParameter, ...]
    targets: tuple[Target, ...]
    nuisance: tuple[NuisanceParameter, ...] = ()
    engine: str = ENGINES[0]  # the physics engine the search is for (``[search.ENGINE]``)

    @property
    def searched(self) -> tuple[SearchParameter, ...]:
        """The entries the calibration searches, in file order."""
        return tuple(p for p in self.search if p.searched)

    def model_values(self, sampled: dict[str, float]) -> dict[str, float]:
        """The model parameters a trial sets: the fixed entries and ``sampled`` (search name ->
        value), shared names expanded."""
        values: dict[str, float] = {}
        for entry in self.search:
            value = entry.fixed if entry.fixed is not None else sampled.get(entry.name)
            if value is not None:
                values.update(dict.fromkeys(entry.model_names, float(value)))
        return values

    def run_params(self, run: Run, nuisance: dict[str, float]) -> CpgParams:
        """The parameters ``run`` is simulated with: its set's, with the values ``nuisance``
        (``NuisanceParameter.search_name`` -> value) gives its nuisance parameters."""
        drawn = {
            p.name: nuisance[p.search_name]
            for p in self.nuisance
            if (p.gait, p.params) == (run.gait, run.params_name) and p.search_name in nuisance
        }
        return CpgParams.from_mapping({**run.params.as_dict(), **drawn}) if drawn else run.params

    def nuisance_sets(self) -> dict[tuple[str, str], CpgParams]:
        """The (gait, parameter set) pairs with nuisance parameters, and each set's own values."""
        sets = {(r.gait, r.params_name): r.params for r in self.runs() if r.params_name is not None}
        return {(p.gait, p.params): sets[(p.gait, p.params)] for p in self.nuisance}

    def _nuisance_rows(self) -> list[dict[str, Any]]:
        """The nuisance parameters as data, each with its search name and its set's own value."""
        sets = self.nuisance_sets()
        return [
            {**asdict(p), "search_name": p.search_name, "base": getattr(sets[(p.gait, p.params)], p.name)}
            for p in self.nuisance
        ]

    def runs(self) -> list[Run]:
        """The distinct simulated trial setups, in the order targets first name them."""
        return list(dict.fromkeys(t.run for t in self.targets))

    def reads_as(self, text: Any) -> bool:
        """Whether a target file's ``text`` (a study's stored one) is this file, or reads the same
        for this fit: a file that gained another engine's ``[search.ENGINE]`` (say) still
        resumes the studies started with it."""
        if text == self.text:
            return True
        if not isinstance(text, str):
            return False
        try:
            before = parse_targets(tomllib.loads(text), self.source, text, self.engine)
        except (tomllib.TOMLDecodeError, BertctlError):
            return False
        return before.as_dict() == self.as_dict()

    def as_dict(self) -> dict[str, Any]:
        """JSON-able summary (the study's provenance stores it beside ``text``)."""
        return {
            "name": self.name,
            "source": str(self.source),
            "model": self.model,
            "seeds": self.seeds,
            "noise": self.noise,
            "duration_s": self.duration_s,
            **({"engine": self.engine} if self.engine != ENGINES[0] else {}),  # older studies: unchanged
            "search": [asdict(p) for p in self.search],
            **({"nuisance": self._nuisance_rows()} if self.nuisance else {}),
            "targets": [
                {**asdict(t), "run": {**asdict(t.run), "params": t.run.params.as_dict()}} for t in self.targets
            ],
        }


def load_targets(path: str | Path, engine: str | None = None) -> CalibrationTargets:
    """Read and validate a target file, its search for ``engine`` (None: the engine of the
    file's model).

    Raises:
        ConfigError: no such file, not TOML, or any check of ``parse_targets``.
        UnknownNameError: an unknown feature, model parameter, gait, parameter set or model.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"no calibration target file {path}")
    text, data = read_toml_text(path, f"{path}: not a readable TOML file")
    return parse_targets(data, path, text, engine)


def parse_targets(data: dict[str, Any], source: Path, text: str = "", engine: str | None = None) -> CalibrationTargets:
    """Validate a target file's TOML (see the module's docstring) for a fit on ``engine`` (None:
    its model's engine); errors name the file."""
    try:
        return _parse(data, Path(source), text, engine)
    except ConfigError as exc:
        raise type(exc)(f"{source}: {exc}") from None


def _parse(data: dict[str, Any], source: Path, text: str, engine: str | None) -> CalibrationTargets:
    check_known_keys(data, _TOP_KEYS, "the file")
    header = table_field(data.get("calibration", {}), "[calibration]")
    check_known_keys(header, _HEADER_KEYS, "[calibration]")
    description = string_field(header.get("description", ""), "[calibration] description")
    model_name = _model_spec(string_field(header.get("model", "nominal"), "[calibration] model"), source.parent)
    seeds = header.get("seeds", 1)
    if isinstance(seeds, bool) or not isinstance(seeds, int) or not 1 <= seeds <= 100:
        raise ConfigError(f"[calibration] seeds must be an integer in 1..100, got {seeds!r}")
    noise = header.get("noise", True)
    if not isinstance(noise, bool):
        raise ConfigError(f"[calibration] noise must be true or false, got {noise!r}")
    if not noise and seeds != 1:
        raise ConfigError("[calibration] with noise = false every seed gives the same trial: set seeds = 1")
    duration_s = number_field(header.get("duration_s", 5.0), "[calibration] duration_s")
    if not 0 < duration_s <= 60:
        raise ConfigError(f"[calibration] duration_s must be in (0, 60] s, got {duration_s:g}")
    base = load_model(model_name).with_engine(engine)
    search = parse_search(table_field(data.get("search", {}), "[search]"), base.engine)
    check_corners(base, search)
    entries = data.get("target", [])
    if not isinstance(entries, list) or not entries:
        raise ConfigError("no [[target]]: name at least one feature to fit")
    default_run = (seeds, noise, duration_s)
    targets = tuple(_target(i + 1, entry, source.parent, default_run) for i, entry in enumerate(entries))
    labels = [t.label for t in targets]
    duplicate = next((name for name in labels if labels.count(name) > 1), None)
    if duplicate is not None:
        raise ConfigError(f'two targets share the label {duplicate!r}; give one a label = "..."')
    used = {(t.run.gait, t.run.params_name) for t in targets if t.run.params_name is not None}
    nuisance = parse_nuisance(data.get("nuisance", {}), used, lambda gait: load_gait(gait).search_space)
    return CalibrationTargets(
        name=source.stem,
        source=source,
        text=text,
        description=description,
        model=model_name,
        seeds=seeds,
        noise=noise,
        duration_s=duration_s,
        search=search,
        targets=targets,
        nuisance=nuisance,
        engine=base.engine,
    )


def _target(index: int, entry: Any, folder: Path, default_run: tuple[int, bool, float]) -> Target:
    where = f"[[target]] #{index}"
    entry = table_field(entry, where)
    if "trajectory" in entry:
        check_known_keys(entry, _RECORDING_KEYS, where)
    else:
        check_known_keys(entry, _VALUE_KEYS, where)
    if "feature" not in entry:
        raise ConfigError(f"{where} needs a feature")
    name = string_field(entry["feature"], f"{where} feature")
    wanted = feature(name)
    if "trajectory" in entry:
        recording = folder / string_field(entry["trajectory"], f"{where} trajectory")
        metrics, arrays = load_recording(recording)
        if recording.suffix.lower() == ".csv":  # a log or a digitized figure: the target names its gait
            if "gait" not in entry:
                raise ConfigError(f"{where} a .csv recording holds no gait: name the gait (and params) it ran")
            run = _named_run(entry, where, default_run)
        elif "gait" in entry or "params" in entry:
            raise ConfigError(f"{where} a .npz recording names its own gait and parameters: drop gait and params")
        else:
            run = _recording_run(metrics, recording)
        try:
            value = compute_feature(name, metrics, arrays)
        except ConfigError as exc:
            raise ConfigError(f"{where} {recording.name}: {exc}") from None
        source, label = recording.name, f"{recording.stem} {name}"
    else:
        if "gait" not in entry or "value" not in entry:
            raise ConfigError(f"{where} needs a gait and a value (or a trajectory)")
        run = _named_run(entry, where, default_run)
        source = string_field(entry.get("params", "hand-tuned"), f"{where} params")
        value = number_field(entry["value"], f"{where} value")
        label = f"{run.gait}/{source} {name}"
    objective = load_gait(run.gait).objective if wanted.objective is not None else None
    if objective != wanted.objective:
        raise ConfigError(f"{where} feature {name} needs a {wanted.objective} gait, not {objective}")
    if not math.isfinite(value):
        raise ConfigError(f"{where} the recording's {name} is not a finite number")
    label = string_field(entry.get("label", label), f"{where} label")
    weight = positive_field(entry.get("weight", 1.0), f"{where} weight")
    if "scale" in entry:
        scale = positive_field(entry["scale"], f"{where} scale")
    elif value == 0:
        raise ConfigError(f"{where} its value is 0: give a scale (the error that counts as one unit)")
    else:
        scale = DEFAULT_RELATIVE_SCALE * abs(value)
    over_seeds = string_field(entry.get("over_seeds", "mean"), f"{where} over_seeds")
    if over_seeds not in OVER_SEEDS:
        raise ConfigError(f"{where} over_seeds {over_seeds[:40]!r}: use one of {', '.join(OVER_SEEDS)}")
    return Target(label, name, value, weight, scale, run, source, over_seeds)


def _named_run(entry: dict[str, Any], where: str, default_run: tuple[int, bool, float]) -> Run:
    """The run of a target that names its gait and parameter set (default: hand-tuned)."""
    gait = load_gait(string_field(entry["gait"], f"{where} gait"))
    source = string_field(entry.get("params", "hand-tuned"), f"{where} params")
    _, noise, duration_s = default_run
    return Run(gait.name, gait.named_params(source), None, noise, duration_s, source)


def _model_spec(spec: str, folder: Path) -> str:
    """A model's name as given; a relative model file's path from the target file's folder."""
    if not is_model_file(spec) or Path(spec).is_absolute():
        return spec
    return str(folder / spec)


def _recording_run(metrics: dict[str, Any], path: Path) -> Run:
    """The trial a recording ran: its gait, parameters and seed, noise as it had it, as long."""
    missing = [k for k in ("gait", "params", "seed", "deterministic", "duration_s") if k not in metrics]
    if missing:
        raise ConfigError(f"{path}: its metrics_json has no {missing[0]!r}")
    gait = load_gait(str(metrics["gait"]))
    params = CpgParams.from_mapping(dict(metrics["params"]))
    seed = metrics["seed"]
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"{path}: its seed must be an integer >= 0, got {seed!r}")
    duration_s = number_field(metrics["duration_s"], f"{path.name} duration_s")
    if not 0 < duration_s <= 3600:
        raise ConfigError(f"{path}: its duration_s must be in (0, 3600] s, got {duration_s:g}")
    return Run(gait.name, params, seed, not bool(metrics["deterministic"]), duration_s)
