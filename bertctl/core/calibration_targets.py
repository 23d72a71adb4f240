"""Calibration target files: what ``bertctl calibrate`` fits the robot model to, as TOML.

A target file (``studies/calibration/NAME.toml``) names the model to start from (unsearched
parameters keep its values), the model parameters to search and the features to reproduce::

    [calibration]
    description = "..."
    model = "nominal"        # the base model (models/NAME.toml, or a path relative to this file)
    seeds = 3                # simulated trials per gait and parameter set (their features are averaged)
    noise = true             # trial noise on (false: one deterministic trial, seeds = 1)
    duration_s = 5.0         # trial length (the paper's 5 s)

    [search]                 # model parameter (bertctl.core.model.MODEL_PARAMETERS) -> range
    servo_kp_nm_per_rad = { low = 30.0, high = 300.0, log = true }
    friction = { low = 0.4, high = 1.2 }       # one value for all four friction_* parameters
    command_hz = { fixed = 60.0 }              # set, not searched

    [[target]]               # a feature of a named parameter set's trials ...
    gait = "trot"
    params = "hand-tuned"    # a named set of the gait's study file (default: hand-tuned)
    feature = "speed_mps"    # bertctl.core.features.FEATURES
    value = 0.15
    scale = 0.01             # one unit of error (default: 10% of |value|); weight defaults to 1

    [[target]]               # ... or of a recording (a .npz of bertctl's trajectory format)
    trajectory = "run.npz"   # relative to this file; the target value is the feature of the recording,
    feature = "joint_velocity_rms_radps"   # and the model runs the recording's gait, parameters and seed

A calibration minimises sum(weight * ((simulated - value) / scale)^2) over the targets.
Everything is checked here, before anything runs or is stored: an unknown key, feature, model
parameter, gait or parameter set, a range outside a parameter's validity range, a missing
recording, a value, weight or scale that is not a positive finite number. Pure.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from bertctl.core.config import load_gait
from bertctl.core.cpg import CpgParams
from bertctl.core.features import compute_feature, feature, load_recording
from bertctl.core.model import MODEL_PARAMETERS, is_model_file, load_model
from bertctl.core.number import is_finite_number
from bertctl.errors import ConfigError, UnknownNameError

__all__ = [
    "SHARED_PARAMETERS",
    "CalibrationTargets",
    "Run",
    "SearchParameter",
    "Target",
    "load_targets",
    "parse_targets",
]

# Search names that set several model parameters to one value.
SHARED_PARAMETERS: dict[str, tuple[str, ...]] = {
    "friction": ("friction_fr", "friction_fl", "friction_hr", "friction_hl"),
}
_TOP_KEYS = {"calibration", "search", "target"}
_HEADER_KEYS = {"description", "model", "seeds", "noise", "duration_s"}
_RANGE_KEYS = {"low", "high", "log"}
_VALUE_KEYS = {"label", "gait", "params", "feature", "value", "weight", "scale"}
_RECORDING_KEYS = {"label", "trajectory", "feature", "weight", "scale"}
DEFAULT_RELATIVE_SCALE = 0.1


@dataclass(frozen=True)
class SearchParameter:
    """One entry of ``[search]``: a range (``log``: sampled on a log scale) or a ``fixed`` value."""

    name: str
    low: float
    high: float
    log: bool = False
    fixed: float | None = None

    @property
    def model_names(self) -> tuple[str, ...]:
        """The model parameters this entry sets (several for a shared name such as ``friction``)."""
        return SHARED_PARAMETERS.get(self.name, (self.name,))

    @property
    def searched(self) -> bool:
        """Whether the calibration searches it (else it is fixed)."""
        return self.fixed is None


@dataclass(frozen=True)
class Run:
    """One simulated trial setup that targets share: a gait, its parameters, a seed (None: each
    of the calibration's seeds), the noise on or off, the trial length."""

    gait: str
    params: CpgParams
    seed: int | None
    noise: bool
    duration_s: float


@dataclass(frozen=True)
class Target:
    """One ``[[target]]``: the feature of ``run``'s trials should be ``value`` (``scale``: one unit
    of error; ``source``: the named parameter set or the recording it came from)."""

    label: str
    feature: str
    value: float
    weight: float
    scale: float
    run: Run
    source: str

    def error(self, simulated: float) -> float:
        """The normalised error (simulated - value) / scale."""
        return (simulated - self.value) / self.scale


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

    def runs(self) -> list[Run]:
        """The distinct simulated trial setups, in the order targets first name them."""
        return list(dict.fromkeys(t.run for t in self.targets))

    def as_dict(self) -> dict[str, Any]:
        """JSON-able summary (the study's provenance stores it beside ``text``)."""
        return {
            "name": self.name,
            "source": str(self.source),
            "model": self.model,
            "seeds": self.seeds,
            "noise": self.noise,
            "duration_s": self.duration_s,
            "search": [asdict(p) for p in self.search],
            "targets": [
                {**asdict(t), "run": {**asdict(t.run), "params": t.run.params.as_dict()}} for t in self.targets
            ],
        }


def load_targets(path: str | Path) -> CalibrationTargets:
    """Read and validate a target file.

    Raises:
        ConfigError: no such file, not TOML, or any check of ``parse_targets``.
        UnknownNameError: an unknown feature, model parameter, gait, parameter set or model.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"no calibration target file {path}")
    try:
        text = path.read_text(encoding="utf-8")
        data = tomllib.loads(text)
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{path}: not a readable TOML file: {exc}") from None
    return parse_targets(data, path, text)


def parse_targets(data: dict[str, Any], source: Path, text: str = "") -> CalibrationTargets:
    """Validate a target file's TOML (see the module's docstring); errors name the file."""
    try:
        return _parse(data, Path(source), text)
    except ConfigError as exc:
        raise type(exc)(f"{source}: {exc}") from None


def _parse(data: dict[str, Any], source: Path, text: str) -> CalibrationTargets:
    _known_keys(data, _TOP_KEYS, "the file")
    header = _table(data.get("calibration", {}), "[calibration]")
    _known_keys(header, _HEADER_KEYS, "[calibration]")
    description = _string(header.get("description", ""), "[calibration] description")
    model_name = _model_spec(_string(header.get("model", "nominal"), "[calibration] model"), source.parent)
    seeds = header.get("seeds", 1)
    if isinstance(seeds, bool) or not isinstance(seeds, int) or not 1 <= seeds <= 100:
        raise ConfigError(f"[calibration] seeds must be an integer in 1..100, got {seeds!r}")
    noise = header.get("noise", True)
    if not isinstance(noise, bool):
        raise ConfigError(f"[calibration] noise must be true or false, got {noise!r}")
    if not noise and seeds != 1:
        raise ConfigError("[calibration] with noise = false every seed gives the same trial: set seeds = 1")
    duration_s = _number(header.get("duration_s", 5.0), "[calibration] duration_s")
    if not 0 < duration_s <= 60:
        raise ConfigError(f"[calibration] duration_s must be in (0, 60] s, got {duration_s:g}")
    search = _search(_table(data.get("search", {}), "[search]"))
    _check_corners(load_model(model_name), search)
    entries = data.get("target", [])
    if not isinstance(entries, list) or not entries:
        raise ConfigError("no [[target]]: name at least one feature to fit")
    default_run = (seeds, noise, duration_s)
    targets = tuple(_target(i + 1, entry, source.parent, default_run) for i, entry in enumerate(entries))
    labels = [t.label for t in targets]
    duplicate = next((name for name in labels if labels.count(name) > 1), None)
    if duplicate is not None:
        raise ConfigError(f'two targets share the label {duplicate!r}; give one a label = "..."')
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
    )


def _search(table: dict[str, Any]) -> tuple[SearchParameter, ...]:
    entries = []
    set_by: dict[str, str] = {}
    for name, spec in table.items():
        known = name in MODEL_PARAMETERS or name in SHARED_PARAMETERS
        if not known:
            names = ", ".join([*MODEL_PARAMETERS, *SHARED_PARAMETERS])
            raise UnknownNameError(f"[search] unknown model parameter {name!r}; known: {names}")
        entry = _search_entry(name, _table(spec, f"[search] {name}"))
        for model_name in entry.model_names:
            if model_name in set_by:
                raise ConfigError(f"[search] {name} and {set_by[model_name]} both set {model_name}")
            set_by[model_name] = name
        entries.append(entry)
    if not any(e.searched for e in entries):
        raise ConfigError("[search] names no parameter to search (each is fixed, or there is none)")
    return tuple(entries)


def _search_entry(name: str, spec: dict[str, Any]) -> SearchParameter:
    where = f"[search] {name}"
    bounds = [MODEL_PARAMETERS[n] for n in SHARED_PARAMETERS.get(name, (name,))]
    low_limit, high_limit = max(b[0] for b in bounds), min(b[1] for b in bounds)
    if "fixed" in spec:
        _known_keys(spec, {"fixed"}, where)
        value = _number(spec["fixed"], f"{where} fixed")
        if not low_limit <= value <= high_limit:
            raise ConfigError(
                f"{where} fixed = {value:g} is outside its validity range [{low_limit:g}, {high_limit:g}]"
            )
        return SearchParameter(name, value, value, fixed=value)
    _known_keys(spec, _RANGE_KEYS, where)
    if "low" not in spec or "high" not in spec:
        raise ConfigError(f"{where} needs low and high (or fixed)")
    low, high = _number(spec["low"], f"{where} low"), _number(spec["high"], f"{where} high")
    log = spec.get("log", False)
    if not isinstance(log, bool):
        raise ConfigError(f"{where} log must be true or false")
    if not low < high:
        raise ConfigError(f"{where} needs low < high, got [{low:g}, {high:g}]")
    if low < low_limit or high > high_limit:
        raise ConfigError(
            f"{where} range [{low:g}, {high:g}] leaves its validity range [{low_limit:g}, {high_limit:g}]"
        )
    if log and low <= 0:
        raise ConfigError(f"{where} is searched on a log scale: low must be above 0, got {low:g}")
    return SearchParameter(name, low, high, log)


def _check_corners(base: Any, search: tuple[SearchParameter, ...]) -> None:
    """Every searched parameter at its low end, then at its high end, must make a valid model
    (e.g. contact damping needs a contact stiffness)."""
    for end in ("low", "high"):
        values: dict[str, float] = {}
        for entry in search:
            value = entry.fixed if entry.fixed is not None else getattr(entry, end)
            values.update(dict.fromkeys(entry.model_names, value))
        try:
            base.with_parameters(values)
        except ConfigError as exc:
            raise ConfigError(f"[search] at every range's {end} end the model {base.name} is invalid: {exc}") from None


def _target(index: int, entry: Any, folder: Path, default_run: tuple[int, bool, float]) -> Target:
    where = f"[[target]] #{index}"
    entry = _table(entry, where)
    if "trajectory" in entry:
        _known_keys(entry, _RECORDING_KEYS, where)
    else:
        _known_keys(entry, _VALUE_KEYS, where)
    if "feature" not in entry:
        raise ConfigError(f"{where} needs a feature")
    name = _string(entry["feature"], f"{where} feature")
    wanted = feature(name)
    if "trajectory" in entry:
        recording = folder / _string(entry["trajectory"], f"{where} trajectory")
        metrics, arrays = load_recording(recording)
        run = _recording_run(metrics, recording)
        try:
            value = compute_feature(name, metrics, arrays)
        except ConfigError as exc:
            raise ConfigError(f"{where} {recording.name}: {exc}") from None
        source, label = recording.name, f"{recording.stem} {name}"
    else:
        if "gait" not in entry or "value" not in entry:
            raise ConfigError(f"{where} needs a gait and a value (or a trajectory)")
        gait = load_gait(_string(entry["gait"], f"{where} gait"))
        source = _string(entry.get("params", "hand-tuned"), f"{where} params")
        _, noise, duration_s = default_run
        run = Run(gait.name, gait.named_params(source), None, noise, duration_s)
        if wanted.objective is not None and gait.objective != wanted.objective:
            raise ConfigError(f"{where} feature {name} needs a {wanted.objective} gait, not {gait.objective}")
        value = _number(entry["value"], f"{where} value")
        label = f"{gait.name}/{source} {name}"
    if not math.isfinite(value):
        raise ConfigError(f"{where} the recording's {name} is not a finite number")
    label = _string(entry.get("label", label), f"{where} label")
    weight = _positive(entry.get("weight", 1.0), f"{where} weight")
    if "scale" in entry:
        scale = _positive(entry["scale"], f"{where} scale")
    elif value == 0:
        raise ConfigError(f"{where} its value is 0: give a scale (the error that counts as one unit)")
    else:
        scale = DEFAULT_RELATIVE_SCALE * abs(value)
    return Target(label, name, value, weight, scale, run, source)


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
    duration_s = _number(metrics["duration_s"], f"{path.name} duration_s")
    if not 0 < duration_s <= 3600:
        raise ConfigError(f"{path}: its duration_s must be in (0, 3600] s, got {duration_s:g}")
    return Run(gait.name, params, seed, not bool(metrics["deterministic"]), duration_s)


def _known_keys(table: dict[str, Any], allowed: set[str], where: str) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r}; known: {', '.join(sorted(allowed))}")


def _table(value: Any, where: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ConfigError(f"{where} must be a table")
    return value


def _string(value: Any, where: str) -> str:
    if not isinstance(value, str):
        raise ConfigError(f"{where} must be a string, got {value!r}")
    return value


def _number(value: Any, where: str) -> float:
    if not is_finite_number(value):
        raise ConfigError(f"{where} must be a finite number, got {value!r}")
    return float(value)


def _positive(value: Any, where: str) -> float:
    number = _number(value, where)
    if number <= 0:
        raise ConfigError(f"{where} must be above 0, got {number:g}")
    return number
