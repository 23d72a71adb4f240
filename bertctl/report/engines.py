"""The sim-to-sim table: each candidate evaluated on its study's engine and on another one.

``bertctl evaluate --engine mujoco`` on a PyBullet study (``--run RUN --engine mujoco`` for a
policy) stores episodes of ``<candidate>@mujoco`` with the engine as their condition, on the
seeds of the candidate's nominal episodes. This table pairs them by seed with the nominal
episodes of the same candidate: per candidate (and, where several RL runs of one label have
them, per seed group over those runs' pooled episodes), the speed, R and falls on the engine it was
optimized or trained on ("trained on") and on the other ("evaluated on"), and the ratios other /
own of the mean speed and of the mean R with 95% bootstrap intervals
(``bertctl.core.stats.bootstrap_ratio``: each engine's episodes resampled on their own). An
episode without a counterpart of the same seed on the other engine is left out (and counted).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from bertctl.core.model_fields import ENGINES
from bertctl.core.stats import Estimate, bootstrap_mean, bootstrap_ratio
from bertctl.report.candidates import SummaryTable, interval_text
from bertctl.study.episodes import engine_suffix
from bertctl.study.schema import CONDITION_NOMINAL, Episode

__all__ = ["SIM_TO_SIM_TITLE", "engine_table"]

SIM_TO_SIM_TITLE = "Sim-to-sim: trained on one engine, evaluated on another, mean [95% bootstrap CI]"
_HEADERS = [
    "candidate", "trained on", "evaluated on", "pairs", "speed own (m/s)", "speed other (m/s)",
    "speed other/own", "R own", "R other", "R other/own", "falls own", "falls other",
]  # fmt: skip
_ESTIMATES = (
    "own_speed_mps", "other_speed_mps", "speed_ratio", "own_mean_ratio", "other_mean_ratio", "mean_ratio_ratio",
)  # fmt: skip


@dataclass(frozen=True)
class _Pairs:
    """One row's episodes: own-engine and other-engine episodes of the same seeds, in seed order."""

    name: str
    label: str
    own_engine: str
    engine: str
    own: list[Episode]
    other: list[Episode]
    unpaired: int

    def estimates(self) -> dict[str, Estimate]:
        """Speed and R on each engine, and the ratios other / own of their means."""
        own_speed, other_speed = [e.speed_mps for e in self.own], [e.speed_mps for e in self.other]
        return {
            "own_speed_mps": bootstrap_mean(own_speed),
            "other_speed_mps": bootstrap_mean(other_speed),
            "speed_ratio": bootstrap_ratio(other_speed, own_speed),
            "own_mean_ratio": bootstrap_mean(_ratios(self.own)),
            "other_mean_ratio": bootstrap_mean(_ratios(self.other)),
            "mean_ratio_ratio": bootstrap_ratio(_ratios(self.other), _ratios(self.own)),
        }

    def row(self, estimates: dict[str, Estimate]) -> dict[str, Any]:
        """The row's numbers (plain data)."""
        return {
            "candidate": self.name,
            "label": self.label,
            "trained_on": self.own_engine,
            "evaluated_on": self.engine,
            "pairs": len(self.own),
            "unpaired": self.unpaired,
            **{key: value.as_dict() for key, value in estimates.items()},
            "own_falls": sum(e.fell for e in self.own),
            "other_falls": sum(e.fell for e in self.other),
        }

    def cells(self, estimates: dict[str, Estimate]) -> list[str]:
        """The row's cell texts, in ``_HEADERS``' order."""
        shown = [interval_text(estimates[key]) for key in _ESTIMATES]
        falls = [str(sum(e.fell for e in self.own)), str(sum(e.fell for e in self.other))]
        return [self.name, self.own_engine, self.engine, str(len(self.own)), *shown, *falls]


def _ratios(episodes: Sequence[Episode]) -> list[float]:
    return [e.mean_ratio for e in episodes if e.mean_ratio is not None]


def _own_engine(episode: Episode, default: str) -> str:
    """The engine the episode's candidate was optimized or trained on, as its config recorded."""
    try:
        value = json.loads(episode.config_json).get("own_engine")
    except (ValueError, AttributeError):
        value = None
    return value if isinstance(value, str) else default


def _pairs(episodes: Sequence[Episode], study_engine: str) -> list[_Pairs]:
    """Each other-engine candidate's episodes beside its nominal ones of the same seeds."""
    nominal: dict[tuple[str, int], Episode] = {
        (e.candidate, e.seed): e for e in episodes if e.condition == CONDITION_NOMINAL
    }
    groups: dict[tuple[str, str], list[Episode]] = {}
    for episode in episodes:
        suffix = engine_suffix(episode.condition)
        if episode.condition in ENGINES and episode.candidate.endswith(suffix):
            groups.setdefault((episode.candidate[: -len(suffix)], episode.condition), []).append(episode)
    found = []
    for (name, engine), others in groups.items():
        others = sorted(others, key=lambda e: e.seed)
        matched = [(nominal[name, e.seed], e) for e in others if (name, e.seed) in nominal]
        own_count = sum(1 for key in nominal if key[0] == name)
        unpaired = len(others) - len(matched) + own_count - len(matched)
        found.append(
            _Pairs(
                name,
                others[0].label,
                _own_engine(others[0], study_engine),
                engine,
                [own for own, _ in matched],
                [other for _, other in matched],
                unpaired,
            )
        )
    return found


def _by_group(rows: Sequence[_Pairs], groups: dict[str, str]) -> list[_Pairs]:
    """One pooled row per seed group (``groups``: run name to group name) and engine pair where
    several of the group's runs have rows; runs of different groups are never pooled."""
    members: dict[tuple[str, str, str, str], list[_Pairs]] = {}
    for pairs in rows:
        if pairs.name in groups:  # a run's final evaluation, not a checkpoint's (``run-<id>@step<k>``)
            members.setdefault((groups[pairs.name], pairs.label, pairs.own_engine, pairs.engine), []).append(pairs)
    pooled = []
    for (group, label, own_engine, engine), runs in members.items():
        if len(runs) > 1:
            own, other = [e for m in runs for e in m.own], [e for m in runs for e in m.other]
            name = f"{label}, group {group} ({len(runs)} runs)"
            pooled.append(_Pairs(name, label, own_engine, engine, own, other, sum(m.unpaired for m in runs)))
    return pooled


def engine_table(
    study: str, study_engine: str, episodes: Sequence[Episode], groups: dict[str, str] | None = None
) -> SummaryTable | None:
    """The study's sim-to-sim table, None where no episode ran on another engine.

    Args:
        study: the study's name.
        study_engine: the engine it was optimized on (for episodes whose config lacks it).
        episodes: the study's episodes, every condition.
        groups: each RL run's seed group (``run-<id>`` to the group's name; a run trained alone
            left out), for the pooled rows.
    """
    rows = _pairs(episodes, study_engine)  # in the order their first episode on the other engine was stored
    if not rows:
        return None
    shown = [*rows, *_by_group(rows, groups or {})]
    estimates = [p.estimates() for p in shown]
    table = SummaryTable(
        study=study,
        title=SIM_TO_SIM_TITLE,
        headers=list(_HEADERS),
        rows=[p.cells(e) for p, e in zip(shown, estimates, strict=True)],
        data={"rows": [p.row(e) for p, e in zip(shown, estimates, strict=True)]},
    )
    table.notes.append(
        "own: the engine the candidate was optimized or trained on; other: bertctl evaluate --engine; "
        "pairs: episodes of the same seed on both; ratios: other / own of the two means, each engine's "
        "episodes resampled on their own; a seed group's row pools its runs' pairs"
    )
    unpaired = sum(p.unpaired for p in rows)
    if unpaired:
        table.notes.append(f"{unpaired} episode(s) without a counterpart of the same seed left out")
    return table
