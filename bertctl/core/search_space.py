"""The search space of the CPG parameters: a TOML table per gait, and a pure sampling function.

In a study file::

    [search_space]
    ground_clearance_m = { low = 0.01, high = 0.06 }
    step_length_m = { fixed = 0.0 }

Every one of the five parameters must appear, either with bounds (sampled uniformly) or fixed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

from bertctl.core.cpg import PARAM_RANGES, CpgParams
from bertctl.core.number import is_finite_number
from bertctl.errors import ConfigError

__all__ = ["ParamRange", "SearchSpace", "TrialLike", "parse_search_space"]


class TrialLike(Protocol):
    """What ``SearchSpace.sample`` needs of an Optuna trial (``optuna.Trial``, ``FixedTrial``)."""

    def suggest_float(self, name: str, low: float, high: float) -> float: ...


@dataclass(frozen=True)
class ParamRange:
    """Bounds of one parameter, or ``low == high`` for a fixed value."""

    low: float
    high: float

    @property
    def fixed(self) -> bool:
        """Whether the parameter is not searched."""
        return self.low == self.high


@dataclass(frozen=True)
class SearchSpace:
    """Bounds for each of the five CPG parameters (SI units, as their names say)."""

    ranges: dict[str, ParamRange]

    def sample(self, trial: TrialLike) -> CpgParams:
        """Draw one set of parameters: ``suggest_float`` for each searched parameter."""
        values = {
            name: r.low if r.fixed else trial.suggest_float(name, r.low, r.high) for name, r in self.ranges.items()
        }
        return CpgParams.from_mapping(values)

    def searched(self) -> list[str]:
        """The parameters the optimizer tunes."""
        return [name for name, r in self.ranges.items() if not r.fixed]

    def searched_values(self, params: CpgParams) -> dict[str, float]:
        """``params`` restricted to the searched parameters (what Optuna stores for a trial)."""
        return {name: getattr(params, name) for name in self.searched()}

    def contains(self, params: CpgParams) -> bool:
        """Whether ``params`` lies inside the space (fixed values equal)."""
        return all(r.low <= getattr(params, name) <= r.high for name, r in self.ranges.items())

    def as_dict(self) -> dict[str, dict[str, float]]:
        """Plain data for provenance."""
        return {name: {"low": r.low, "high": r.high} for name, r in self.ranges.items()}


def _range(name: str, spec: Any, where: str) -> ParamRange:
    if not isinstance(spec, dict):
        raise ConfigError(f"{where}: {name} must be a table like {{ low = ..., high = ... }} or {{ fixed = ... }}")
    unknown = sorted(set(spec) - {"low", "high", "fixed"})
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r} for {name}")
    values = [spec["fixed"]] * 2 if "fixed" in spec else [spec.get("low"), spec.get("high")]
    if "fixed" in spec and ("low" in spec or "high" in spec):
        raise ConfigError(f"{where}: {name} is either fixed or has bounds, not both")
    if not all(map(is_finite_number, values)):
        raise ConfigError(f"{where}: {name} needs numeric low and high (or fixed)")
    low, high = (float(v) for v in values)
    limit_low, limit_high = PARAM_RANGES[name]
    if not limit_low <= low <= high <= limit_high:
        raise ConfigError(
            f"{where}: {name} range [{low:g}, {high:g}] must be ordered and inside [{limit_low:g}, {limit_high:g}]"
        )
    return ParamRange(low, high)


def parse_search_space(table: Any, where: str) -> SearchSpace:
    """Validate a ``[search_space]`` table; every parameter must be present."""
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: missing table [search_space]")
    unknown = sorted(set(table) - set(CpgParams.names()))
    if unknown:
        raise ConfigError(f"{where}: unknown parameter {unknown[0]!r} in [search_space]")
    missing = [n for n in CpgParams.names() if n not in table]
    if missing:
        raise ConfigError(f"{where}: [search_space] lacks {missing[0]!r} (give bounds or fixed)")
    return SearchSpace({name: _range(name, table[name], where) for name in CpgParams.names()})
