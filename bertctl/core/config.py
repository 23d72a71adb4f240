"""Study files: one TOML file per gait under ``studies/``, validated into frozen dataclasses.

A file is data, never code: unknown keys are rejected and names map to objects through
explicit tables.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bertctl.core.cpg import CpgParams
from bertctl.core.gaits import pattern_names
from bertctl.core.paths import studies_dir
from bertctl.core.rewards import PronkWeights
from bertctl.core.search_space import SearchSpace, parse_search_space
from bertctl.errors import ConfigError, UnknownNameError

__all__ = ["OBJECTIVES", "GaitConfig", "gait_names", "load_gait", "parse_gait"]

OBJECTIVES: tuple[str, ...] = ("forward_speed", "pronk_reward")
_TOP_KEYS = {"gait", "hand_tuned", "objective", "search_space"}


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
        source: the file it came from.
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


def gait_names(directory: Path | None = None) -> list[str]:
    """The gaits that have a study file."""
    return sorted(p.stem for p in (directory or studies_dir()).glob("*.toml"))


def load_gait(name: str, directory: Path | None = None) -> GaitConfig:
    """Load ``studies/<name>.toml``.

    Raises:
        UnknownNameError: no study file for ``name``.
        ConfigError: the file is broken or holds an invalid value.
    """
    directory = directory or studies_dir()
    path = directory / f"{name}.toml"
    if not name or "/" in name or not path.is_file():
        known = ", ".join(gait_names(directory)) or "none"
        raise UnknownNameError(f"unknown gait {name!r}; known: {known}")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    return parse_gait(name, data, path)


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
    gait = _table(data, "gait", {"pattern", "description", "paper_trials"}, source)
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
        source=source,
    )
