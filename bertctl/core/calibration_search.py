"""What a calibration searches: the ``[search]`` table of a target file
(``bertctl.core.calibration_targets``), robot model parameters and their ranges.

Each entry names a model parameter (``bertctl.core.model.MODEL_PARAMETERS``) or a shared name
that sets several to one value (``friction``: the four feet), with a range inside the
parameter's validity range (``log``: sampled on a log scale) or a ``fixed`` value::

    [search]
    servo_kp_nm_per_rad = { low = 30.0, high = 300.0, log = true }
    friction = { low = 0.4, high = 1.2 }
    command_hz = { fixed = 60.0 }

A parameter only one engine reads (``bertctl.core.model_fields.ENGINE_PARAMETERS``: PyBullet's
contact stiffness and damping, MuJoCo's ``solref``/``solimp``) is searched only when the fit runs
on that engine; a ``[search.ENGINE]`` table holds such entries for one engine, so one target file
fits either (``calibrate --engine mujoco`` searches ``[search]`` and ``[search.mujoco]``)::

    [search.mujoco]
    mujoco_solref_timeconst_s = { low = 0.002, high = 0.05, log = true }

A ``[nuisance.GAIT.SET]`` table names gait parameters the paper does not give for a parameter
set the targets run (``parse_nuisance``): each is searched with the model, within a range
that names its source, and the trial runs the set with the values it drew.

Pure.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from bertctl.core.model import MODEL_PARAMETERS, RobotModel
from bertctl.core.model_fields import ENGINE_PARAMETERS, ENGINES
from bertctl.core.search_space import SearchSpace
from bertctl.core.toml_fields import check_known_keys, number_field, string_field, table_field
from bertctl.errors import ConfigError, UnknownNameError

__all__ = [
    "SHARED_PARAMETERS",
    "NuisanceParameter",
    "SearchParameter",
    "check_corners",
    "parse_nuisance",
    "parse_search",
]

# Search names that set several model parameters to one value.
SHARED_PARAMETERS: dict[str, tuple[str, ...]] = {
    "friction": ("friction_fr", "friction_fl", "friction_hr", "friction_hl"),
}
_RANGE_KEYS = {"low", "high", "log"}
_NUISANCE_KEYS = {"low", "high", "source"}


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


def parse_search(table: dict[str, Any], engine: str = ENGINES[0]) -> tuple[SearchParameter, ...]:
    """The entries a fit on ``engine`` searches: ``[search]``'s, in file order, less those only
    another engine reads, then ``[search.ENGINE]``'s. Every engine's entries are checked.

    Raises:
        UnknownNameError: a name that is neither a model parameter, a shared name nor an engine.
        ConfigError: a bad range or fixed value, an ``[search.ENGINE]`` entry that engine does not
            read, two entries that set one model parameter, or no entry searched on ``engine``.
    """
    common = [_search_entry(name, spec) for name, spec in table.items() if name not in ENGINES]
    per_engine = {e: _engine_entries(e, table.get(e, {})) for e in ENGINES}
    chosen: tuple[SearchParameter, ...] = ()
    for each in ENGINES:
        entries = (*(p for p in common if _reads(each, p)), *per_engine[each])
        _check_each_set_once(entries, "" if each == ENGINES[0] else f" (on {each})")
        chosen = entries if each == engine else chosen
    if not any(e.searched for e in chosen):
        raise ConfigError(f"[search] names no parameter to search on {engine} (each is fixed, or there is none)")
    return chosen


def _reads(engine: str, entry: SearchParameter) -> bool:
    """Whether a trial on ``engine`` reads the model parameters ``entry`` sets."""
    others = {n for e, names in ENGINE_PARAMETERS.items() if e != engine for n in names}
    return not others.intersection(entry.model_names)


def _engine_entries(engine: str, spec: Any) -> tuple[SearchParameter, ...]:
    where = f"[search.{engine}]"
    table = table_field(spec, where)
    own = ENGINE_PARAMETERS[engine]
    for name in table:
        if name not in own:
            raise ConfigError(
                f"{where} {name} is not a parameter only {engine} reads ({', '.join(own)}); "
                "parameters both engines read go in [search]"
            )
    return tuple(_search_entry(name, spec, where) for name, spec in table.items())


def _check_each_set_once(entries: tuple[SearchParameter, ...], where: str) -> None:
    set_by: dict[str, str] = {}
    for entry in entries:
        for model_name in entry.model_names:
            if model_name in set_by:
                raise ConfigError(f"[search] {entry.name} and {set_by[model_name]} both set {model_name}{where}")
            set_by[model_name] = entry.name


def _search_entry(name: str, spec: Any, table: str = "[search]") -> SearchParameter:
    if name not in MODEL_PARAMETERS and name not in SHARED_PARAMETERS:
        names = ", ".join([*MODEL_PARAMETERS, *SHARED_PARAMETERS])
        raise UnknownNameError(
            f"{table} unknown model parameter {name!r}; known: {names} (and [search.ENGINE] for {', '.join(ENGINES)})"
        )
    where = f"{table} {name}"
    spec = table_field(spec, where)
    bounds = [MODEL_PARAMETERS[n] for n in SHARED_PARAMETERS.get(name, (name,))]
    low_limit, high_limit = max(b[0] for b in bounds), min(b[1] for b in bounds)
    if "fixed" in spec:
        check_known_keys(spec, {"fixed"}, where)
        value = number_field(spec["fixed"], f"{where} fixed")
        if not low_limit <= value <= high_limit:
            raise ConfigError(
                f"{where} fixed = {value:g} is outside its validity range [{low_limit:g}, {high_limit:g}]"
            )
        return SearchParameter(name, value, value, fixed=value)
    check_known_keys(spec, _RANGE_KEYS, where)
    if "low" not in spec or "high" not in spec:
        raise ConfigError(f"{where} needs low and high (or fixed)")
    low, high = number_field(spec["low"], f"{where} low"), number_field(spec["high"], f"{where} high")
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


def check_corners(base: RobotModel, search: tuple[SearchParameter, ...]) -> None:
    """Every searched parameter at its low end, then at its high end, must make a valid model
    (e.g. contact damping needs a contact stiffness).

    Raises:
        ConfigError: the corner at which ``base`` with the searched values is invalid.
    """
    for end in ("low", "high"):
        values: dict[str, float] = {}
        for entry in search:
            value = entry.fixed if entry.fixed is not None else getattr(entry, end)
            values.update(dict.fromkeys(entry.model_names, value))
        try:
            base.with_parameters(values)
        except ConfigError as exc:
            raise ConfigError(f"[search] at every range's {end} end the model {base.name} is invalid: {exc}") from None


@dataclass(frozen=True)
class NuisanceParameter:
    """One entry of a ``[nuisance.GAIT.SET]`` table: a gait parameter the paper does not give,
    searched with the model within ``[low, high]`` (``source``: where the range comes from)
    and used for every seed of the targets that run ``gait`` with the parameter set ``params``."""

    gait: str
    params: str
    name: str
    low: float
    high: float
    source: str

    @property
    def search_name(self) -> str:
        """Its name among the trial's parameters: ``GAIT/SET:NAME``."""
        return f"{self.gait}/{self.params}:{self.name}"


def parse_nuisance(
    table: dict[str, Any], used: set[tuple[str, str]], spaces: Callable[[str], SearchSpace]
) -> tuple[NuisanceParameter, ...]:
    """The ``[nuisance]`` tables, in file order::

        [nuisance.trot.hand-tuned]
        ground_clearance_m = { low = 0.01, high = 0.048, source = "the slides' foot ellipse" }

    Args:
        table: the file's ``nuisance`` table.
        used: the (gait, parameter set) pairs the file's targets run.
        spaces: a gait's ``[search_space]`` (the bounds a range must stay inside).

    Raises:
        ConfigError: a table for a pair no target runs, an entry without low, high or source,
            ``low >= high``, a range outside the gait's search space.
        UnknownNameError: a name that is not one of the five gait parameters.
    """
    entries = []
    for gait, sets in table_field(table, "[nuisance]").items():
        for params, spec in table_field(sets, f"[nuisance.{gait}]").items():
            where = f"[nuisance.{gait}.{params}]"
            if (gait, params) not in used:
                raise ConfigError(f"{where}: no target runs gait {gait} with parameter set {params}")
            space = spaces(gait)
            for name, entry in table_field(spec, where).items():
                entries.append(_nuisance_entry(gait, params, name, table_field(entry, f"{where} {name}"), space))
    return tuple(entries)


def _nuisance_entry(gait: str, params: str, name: str, spec: dict[str, Any], space: SearchSpace) -> NuisanceParameter:
    where = f"[nuisance.{gait}.{params}] {name}"
    if name not in space.ranges:
        raise UnknownNameError(f"{where}: unknown gait parameter {name!r}; known: {', '.join(space.ranges)}")
    check_known_keys(spec, _NUISANCE_KEYS, where)
    if "low" not in spec or "high" not in spec:
        raise ConfigError(f"{where} needs a range: low and high")
    low, high = number_field(spec["low"], f"{where} low"), number_field(spec["high"], f"{where} high")
    if not low < high:
        raise ConfigError(f"{where} needs low < high, got [{low:g}, {high:g}]")
    bounds = space.ranges[name]
    if low < bounds.low or high > bounds.high:
        raise ConfigError(
            f"{where} range [{low:g}, {high:g}] leaves the {gait} search space [{bounds.low:g}, {bounds.high:g}]"
        )
    source = string_field(spec.get("source", ""), f"{where} source").strip()
    if not source:
        raise ConfigError(f'{where} needs a source = "..." (where its range comes from)')
    return NuisanceParameter(gait, params, name, low, high, source)
