"""The demo's verdict: did CPG+RL end at or above the optimized CPG it trained on?

Two lines of at most 100 characters, the numbers first, in the same words on every run of the
same study (a re-run that reuses the finished RL run says what the first run said); why a
residual adds little speed on this model is explained in the report (``report.html``, the note
under the table), not here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["MAX_LINE_CHARS", "Verdict", "rl_verdict"]

MAX_LINE_CHARS = 100
_SPEED_ROW = "Speed (m/s)"
_CPG, _CPG_RL = "CPG optimized", "CPG+RL optimized"
_WHY = "why: the note under report.html's table"


@dataclass(frozen=True)
class Verdict:
    """CPG+RL's mean speed against its CPG's over the same evaluation seeds.

    Attributes:
        rl_mps, cpg_mps: the two arms' mean speeds.
        ratio: CPG+RL's speed over its CPG's; ``ratio_low``/``ratio_high`` its 95% interval
            (None where the table holds none).
        episodes: CPG+RL's evaluation episodes.
        rl_steps: the RL stage's budget.
        outcome: ``at or above``, ``not a measured loss`` (below, within the intervals) or
            ``a measured loss``.
    """

    rl_mps: float
    cpg_mps: float
    ratio: float
    ratio_low: float | None
    ratio_high: float | None
    episodes: int
    rl_steps: int
    outcome: str

    def lines(self) -> list[str]:
        """The two lines the demo ends with."""
        interval = f" [{self.ratio_low:.3f}, {self.ratio_high:.3f}]" if self.ratio_high is not None else ""
        numbers = (
            f"CPG+RL {self.rl_mps:.3f} m/s vs CPG {self.cpg_mps:.3f} m/s: {self.ratio:.3f}x{interval}, "
            f"{self.episodes} episode{'s' if self.episodes != 1 else ''}, {self.rl_steps} RL steps"
        )
        if self.outcome == "at or above":
            words = "CPG+RL is at or above the CPG it started from"
        else:
            words = f"CPG+RL is below its CPG: {self.outcome}; {_WHY}"
        return [numbers, words]

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-able data, the lines included."""
        return {
            "rl_mps": self.rl_mps,
            "cpg_mps": self.cpg_mps,
            "ratio": self.ratio,
            "ratio_low": self.ratio_low,
            "ratio_high": self.ratio_high,
            "episodes": self.episodes,
            "rl_steps": self.rl_steps,
            "outcome": self.outcome,
            "lines": self.lines(),
        }


def rl_verdict(result: Any) -> Verdict | None:
    """The verdict on a ``PipelineResult``: None without both speed cells (no RL stage, or a gait
    whose table has no speed row). Where the table holds the speed ratio's interval, it decides
    whether a shortfall is measured; else whether the two arms' intervals overlap."""
    table = next((t for t in result.report.tables if "push" not in t.title), None)
    if table is None or _SPEED_ROW not in table.rows:
        return None
    rl, cpg = table.cells.get((_SPEED_ROW, _CPG_RL)), table.cells.get((_SPEED_ROW, _CPG))
    if rl is None or cpg is None or rl.estimate is None or cpg.estimate is None or not rl.episodes:
        return None
    ours, base = rl.estimate, cpg.estimate
    interval = table.speed_vs_cpg.get(_CPG_RL) or {}
    low, high = interval.get("ci_low"), interval.get("ci_high")
    ratio = interval["ratio"] if high is not None else ours.mean / base.mean
    if ours.mean >= base.mean:
        outcome = "at or above"
    elif high is not None:
        outcome = "a measured loss" if high < 1.0 else "not a measured loss"
    else:
        outcome = "a measured loss" if ours.high < base.low else "not a measured loss"
    return Verdict(ours.mean, base.mean, ratio, low, high, ours.n, result.rl_steps, outcome)
