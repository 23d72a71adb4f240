"""Study files: one TOML file per gait under ``studies/``, validated into frozen dataclasses.

A file is data, never code: unknown keys are rejected and names map to objects through
explicit tables.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bertctl.core.cpg import CpgParams
from bertctl.core.gaits import pattern_names
from bertctl.core.paths import studies_dir
from bertctl.core.rewards import PronkWeights
from bertctl.core.search_space import SearchSpace, parse_search_space
from bertctl.core.toml_fields import read_toml
from bertctl.errors import ConfigError, UnknownNameError

__all__ = [
    "GAIT_NAME_MAX",
    "HAND_TUNED_SET",
    "METRIC_NAMES",
    "OBJECTIVES",
    "GaitConfig",
    "gait_names",
    "load_gait",
    "parse_gait",
]

OBJECTIVES: tuple[str, ...] = ("forward_speed", "pronk_reward")
# What each objective measures, by the name of the trial attribute that holds it: the study's
# metric name in Optuna (optuna-dashboard labels its axes with it).
METRIC_NAMES: dict[str, str] = {"forward_speed": "speed_mps", "pronk_reward": "pronk_reward"}
GAIT_NAME_MAX = 64
_GAIT_NAME = re.compile(rf"[A-Za-z0-9][A-Za-z0-9._-]{{0,{GAIT_NAME_MAX - 1}}}")
_TOP_KEYS = {"gait", "hand_tuned", "objective", "search_space", "param_sets"}
# The named parameter set every gait has: its [hand_tuned] table (``GaitConfig.named_params``).
HAND_TUNED_SET = "hand-tuned"


@dataclass(frozen=True)
class GaitConfig:
    """One gait's study file.

    Attributes:
        name: the gait's name (the file's stem), e.g. ``trot``.
        pattern: the phase pattern (a key of ``bertctl.core.gaits.PHASE_OFFSETS_RAD``).
        description: what the gait is for.
        hand_tuned: the hand-tuned baseline parameters.
        objective: ``forward_speed`` (mean forward speed, m/s) or ``pronk_reward``.
        pronk_weights: the reward weights (used by ``pronk_reward``; also reported for trot).
        search_space: what ``bertctl optimize`` searches; holds the hand-tuned parameters.
        paper_trials: the paper's optimization budget for the gait (the default ``--trials``).
        start_x_m: where along the treadmill (from its centre, m) the gait's trials start; None:
            the backend's default, 0.2 m from the rear end, for gaits that move forward.
        source: the file it came from.
        param_sets: the file's named parameter sets (``[param_sets.NAME]``, each all five
            parameters), besides ``hand-tuned``; ``named_params`` looks one up.
    """

    name: str
    pattern: str
    description: str
    hand_tuned: CpgParams
    objective: str
    pronk_weights: PronkWeights
    search_space: SearchSpace
    paper_trials: int
    source: Path
    param_sets: dict[str, CpgParams] = field(default_factory=dict, hash=False)
    start_x_m: float | None = None

    @property
    def metric_name(self) -> str:
        """The objective's name as a metric (``speed_mps``, ``pronk_reward``)."""
        return METRIC_NAMES[self.objective]

    @property
    def param_set_names(self) -> list[str]:
        """The names ``named_params`` knows: ``hand-tuned``, then the file's sets."""
        return [HAND_TUNED_SET, *sorted(self.param_sets)]

    def named_params(self, name: str) -> CpgParams:
        """The parameter set ``name``: ``hand-tuned`` (the ``[hand_tuned]`` table) or one of the
        file's ``[param_sets.NAME]``.

        Raises:
            UnknownNameError: the gait has no set of that name (the message lists those it has).
        """
        if name == HAND_TUNED_SET:
            return self.hand_tuned
        if name not in self.param_sets:
            known = ", ".join(self.param_set_names)
            raise UnknownNameError(f"gait {self.name!r} has no parameter set {_shown(name)}; known: {known}")
        return self.param_sets[name]


def gait_names(directory: Path | None = None) -> list[str]:
    """The gaits that have a study file."""
    return sorted(p.stem for p in (directory or studies_dir()).glob("*.toml"))


def load_gait(name: str, directory: Path | None = None) -> GaitConfig:
    """Load ``studies/<name>.toml``.

    A name is letters, digits, ``.``, ``_`` and ``-`` (at most ``GAIT_NAME_MAX``): it names a file,
    and a study after it.

    Raises:
        UnknownNameError: no study file for ``name`` (or a name no file can have).
        ConfigError: the file is broken or holds an invalid value.
    """
    directory = directory or studies_dir()
    path = directory / f"{name}.toml"
    if not _GAIT_NAME.fullmatch(name) or not path.is_file():
        known = ", ".join(gait_names(directory)) or "none"
        raise UnknownNameError(f"unknown gait {_shown(name)}; known: {known}")
    return parse_gait(name, read_toml(path, str(path)), path)


def _shown(name: str, limit: int = 40) -> str:
    """``repr(name)``, cut to ``limit`` characters: a message stays one short line."""
    return repr(name) if len(name) <= limit else f"{name[:limit]!r}... ({len(name)} characters)"


def _table(data: dict[str, Any], key: str, allowed: set[str], where: Path) -> dict[str, Any]:
    table = data.get(key)
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: missing table [{key}]")
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r} in [{key}]")
    return table


def parse_gait(name: str, data: dict[str, Any], source: Path) -> GaitConfig:
    """Validate the parsed TOML of one study file."""
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise ConfigError(f"{source}: unknown table {unknown[0]!r}")
    gait = _table(data, "gait", {"pattern", "description", "paper_trials", "start_x_m"}, source)
    start_x_m = gait.get("start_x_m")
    if start_x_m is not None and (
        isinstance(start_x_m, bool) or not isinstance(start_x_m, (int, float)) or not -1.5 < start_x_m < 1.5
    ):
        raise ConfigError(f"{source}: [gait] start_x_m must be a number inside the treadmill (-1.5, 1.5) m")
    trials = gait.get("paper_trials", 100)
    if not isinstance(trials, int) or isinstance(trials, bool) or trials < 1:
        raise ConfigError(f"{source}: [gait] paper_trials must be a positive integer")
    pattern = gait.get("pattern")
    if pattern not in pattern_names():
        raise UnknownNameError(f"{source}: unknown pattern {pattern!r}; known: {', '.join(pattern_names())}")
    hand = _table(data, "hand_tuned", set(CpgParams.names()), source)
    try:
        params = CpgParams.from_mapping(hand)
    except ConfigError as exc:
        raise ConfigError(f"{source}: [hand_tuned] {exc}") from None
    objective = _table(data, "objective", {"kind", "weights"}, source)
    kind = objective.get("kind")
    if kind not in OBJECTIVES:
        raise UnknownNameError(f"{source}: unknown objective {kind!r}; known: {', '.join(OBJECTIVES)}")
    weights = _table(objective, "weights", {"z_velocity", "angular_velocity", "drift"}, source)
    try:
        pronk_weights = PronkWeights(**weights)
    except TypeError:
        raise ConfigError(f"{source}: [objective.weights] needs z_velocity, angular_velocity and drift") from None
    space = parse_search_space(data.get("search_space"), str(source))
    if not space.contains(params):
        raise ConfigError(f"{source}: the hand-tuned parameters lie outside [search_space]")
    return GaitConfig(
        name=name,
        pattern=pattern,
        description=str(gait.get("description", "")),
        hand_tuned=params,
        objective=kind,
        pronk_weights=pronk_weights,
        search_space=space,
        paper_trials=trials,
        start_x_m=float(start_x_m) if start_x_m is not None else None,
        source=source,
        param_sets=_param_sets(data.get("param_sets", {}), source),
    )


def _param_sets(tables: Any, source: Path) -> dict[str, CpgParams]:
    """The ``[param_sets.NAME]`` tables: each all five parameters, under a name like a gait's."""
    if not isinstance(tables, dict):
        raise ConfigError(f"{source}: param_sets must be tables [param_sets.NAME]")
    sets = {}
    for name, table in tables.items():
        if not _GAIT_NAME.fullmatch(name) or name == HAND_TUNED_SET:
            raise ConfigError(
                f"{source}: [param_sets] {_shown(name)}: a set is named with letters, digits, '.', '_' and '-', "
                f"and {HAND_TUNED_SET!r} is the [hand_tuned] table"
            )
        if not isinstance(table, dict):
            raise ConfigError(f"{source}: param_sets.{name} must be a table [param_sets.{name}]")
        try:
            sets[name] = CpgParams.from_mapping(table)
        except ConfigError as exc:
            raise type(exc)(f"{source}: [param_sets.{name}] {exc}") from None
    return sets
