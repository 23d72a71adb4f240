"""Two robot models side by side, parameter by parameter: which values two fits (say, one per
physics engine) agree on, which they do not, and which only one engine reads.

Pure: ``bertctl.core.model`` and the standard library.
"""

from __future__ import annotations

from dataclasses import dataclass

from bertctl.core.model import MODEL_PARAMETERS, RobotModel
from bertctl.core.model_fields import ENGINE_PARAMETERS

__all__ = ["AGREEMENT", "ParameterComparison", "compare_models"]

# Two values agree when they differ by at most this share of the larger: issue 28's bar for a
# disagreement between the engines that needs a measured cause (chosen there, reused here).
AGREEMENT = 0.2


@dataclass(frozen=True)
class ParameterComparison:
    """One parameter of two models: both values, their relative difference ``|b - a| / max(|a|,
    |b|)`` (0 for two zeros) and the verdict: ``same``, ``agree`` (within ``AGREEMENT``),
    ``differ``, or ``only ENGINE reads`` where only one engine reads it (not comparable)."""

    name: str
    a: float
    b: float
    relative_difference: float
    verdict: str


def compare_models(a: RobotModel, b: RobotModel, changed_only: bool = True) -> list[ParameterComparison]:
    """Every parameter of ``a`` and ``b`` (``changed_only``: those where either differs from the
    other or, read by one engine only, from nothing), in ``MODEL_PARAMETERS`` order."""
    only = {name: engine for engine, names in ENGINE_PARAMETERS.items() for name in names}
    engines = {a.engine, b.engine}
    rows = []
    for name in MODEL_PARAMETERS:
        x, y = float(getattr(a, name)), float(getattr(b, name))
        largest = max(abs(x), abs(y))
        difference = abs(y - x) / largest if largest > 0 else 0.0
        if name in only and len(engines) > 1:
            verdict = f"only {only[name]} reads"
        elif x == y:
            verdict = "same"
        else:
            verdict = "agree" if difference <= AGREEMENT else "differ"
        if changed_only and verdict == "same":
            continue
        rows.append(ParameterComparison(name, x, y, difference, verdict))
    return rows
