"""Summary statistics with honest uncertainty: the mean and its bootstrap confidence interval,
the ratio of two means with its interval, and the precision every number is shown with."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["SIGNIFICANT_DIGITS", "Estimate", "bootstrap_mean", "bootstrap_ratio", "significant"]

SIGNIFICANT_DIGITS = 3


@dataclass(frozen=True)
class Estimate:
    """A mean over ``n`` values with its (percentile bootstrap) confidence interval."""

    mean: float
    low: float
    high: float
    n: int

    def as_dict(self) -> dict[str, float | int | None]:
        """Plain data; NaN becomes None."""

        def clean(v: float) -> float | None:
            return v if math.isfinite(v) else None

        return {"mean": clean(self.mean), "low": clean(self.low), "high": clean(self.high), "n": self.n}


def bootstrap_mean(
    values: Sequence[float], *, confidence: float = 0.95, resamples: int = 10_000, seed: int = 0
) -> Estimate:
    """Mean of the finite ``values`` and its percentile bootstrap interval.

    With one value the interval is that value; with none, everything is NaN. The resampling is
    seeded, so the same values always give the same interval.
    """
    data = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if data.size == 0:
        return Estimate(math.nan, math.nan, math.nan, 0)
    mean = float(data.mean())
    if data.size == 1:
        return Estimate(mean, mean, mean, 1)
    rng = np.random.default_rng(seed)
    means = data[rng.integers(0, data.size, size=(resamples, data.size))].mean(axis=1)
    tail = (1.0 - confidence) / 2.0
    low, high = np.quantile(means, [tail, 1.0 - tail])
    return Estimate(mean, float(low), float(high), int(data.size))


def bootstrap_ratio(
    numerator: Sequence[float],
    denominator: Sequence[float],
    *,
    confidence: float = 0.95,
    resamples: int = 10_000,
    seed: int = 0,
) -> Estimate:
    """The ratio of the means of two independent samples and its percentile bootstrap interval
    (each sample resampled on its own, the ratio of the resampled means taken).

    ``n`` is the smaller sample's size; with an empty sample or a denominator mean of zero,
    everything is NaN. Seeded, as ``bootstrap_mean``.
    """
    top = np.asarray([v for v in numerator if v is not None and math.isfinite(v)], dtype=float)
    bottom = np.asarray([v for v in denominator if v is not None and math.isfinite(v)], dtype=float)
    if top.size == 0 or bottom.size == 0 or bottom.mean() == 0:
        return Estimate(math.nan, math.nan, math.nan, 0)
    rng = np.random.default_rng(seed)
    tops = top[rng.integers(0, top.size, size=(resamples, top.size))].mean(axis=1)
    bottoms = bottom[rng.integers(0, bottom.size, size=(resamples, bottom.size))].mean(axis=1)
    ratios = tops[bottoms != 0] / bottoms[bottoms != 0]
    tail = (1.0 - confidence) / 2.0
    low, high = np.quantile(ratios, [tail, 1.0 - tail])
    return Estimate(float(top.mean() / bottom.mean()), float(low), float(high), int(min(top.size, bottom.size)))


def significant(value: Any, digits: int = SIGNIFICANT_DIGITS) -> str:
    """A number with ``digits`` significant digits: ``0.0273``, ``29.1``, ``1234`` (never fewer
    digits than the integer part), ``1.23e-05`` below 0.001; integers as they are; None or NaN
    as an em dash; anything else as ``str``. The one precision rule of every table bertctl shows.
    """
    if value is None:
        return "—"
    if isinstance(value, bool) or not isinstance(value, (float, np.floating)):
        return str(value)
    value = float(value)
    if not math.isfinite(value):
        return "—"
    if value == 0:
        return "0"
    if abs(value) >= 10 ** (digits - 1):
        return f"{value:.0f}"
    rounded = float(f"{value:.{digits}g}")
    magnitude = math.floor(math.log10(abs(rounded)))
    if magnitude < -3:
        return f"{value:.{digits - 1}e}"
    return f"{rounded:.{max(0, digits - 1 - magnitude)}f}"
