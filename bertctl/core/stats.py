"""Summary statistics with honest uncertainty: the mean and its bootstrap confidence interval,
the ratio of two means with its interval, the interquartile mean (IQM) of runs with its
stratified-bootstrap interval, and the precision every number is shown with.

The IQM and the stratified bootstrap follow Agarwal et al. 2021, "Deep RL at the Edge of the
Statistical Precipice" (their library, rliable, computes the same: ``scipy.stats.trim_mean(x,
0.25)`` over all runs and tasks, runs resampled with replacement within each task, percentile
intervals). They are written here in numpy because rliable 1.2 would add arch, statsmodels,
seaborn, formulaic, patsy and narwhals to the install for these few lines, and because this
module, like all of ``bertctl.core``, imports nothing but numpy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "SIGNIFICANT_DIGITS",
    "Estimate",
    "bootstrap_mean",
    "bootstrap_ratio",
    "iqm",
    "iqm_along",
    "significant",
    "stratified_bootstrap",
    "stratified_bootstrap_ratio",
]

SIGNIFICANT_DIGITS = 3


@dataclass(frozen=True)
class Estimate:
    """A point estimate over ``n`` values with its (percentile bootstrap) confidence interval.

    ``mean`` holds the point estimate: the mean (``bootstrap_mean``), a ratio of means
    (``bootstrap_ratio``) or the statistic ``stratified_bootstrap`` was given (the IQM).
    """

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
    (each sample resampled on its own, the ratio of the resampled means taken):
    ``stratified_bootstrap_ratio`` with the mean, None and non-finite values left out.

    ``n`` is the smaller sample's size; with an empty sample or a denominator mean of zero,
    everything is NaN. Seeded, as ``bootstrap_mean``.
    """
    top = [v for v in numerator if v is not None and math.isfinite(v)]
    bottom = [v for v in denominator if v is not None and math.isfinite(v)]
    ratio = stratified_bootstrap_ratio(top, bottom, "mean", confidence=confidence, resamples=resamples, seed=seed)
    if not math.isfinite(ratio.mean):
        return Estimate(math.nan, math.nan, math.nan, 0)
    return Estimate(ratio.mean, ratio.low, ratio.high, min(len(top), len(bottom)))


def iqm(values: Sequence[float]) -> float:
    """The interquartile mean of the finite ``values``: the mean of what is left once the lowest
    and the highest quarter are cut (``int(0.25 n)`` values each side, as ``scipy.stats.trim_mean``
    cuts: with fewer than 4 values nothing is cut and the IQM is the mean). NaN without values."""
    data = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    return float(iqm_along(data)) if data.size else math.nan


def iqm_along(data: np.ndarray, axis: int = -1) -> np.ndarray:
    """``iqm`` along one axis of a finite array (the resamples of a bootstrap at once)."""
    ordered = np.sort(np.asarray(data, dtype=float), axis=axis)
    n = ordered.shape[axis]
    cut = int(0.25 * n)
    return np.take(ordered, np.arange(cut, n - cut), axis=axis).mean(axis=axis)


def stratified_bootstrap(
    scores: Sequence[float] | Sequence[Sequence[float]] | np.ndarray,
    statistic: str = "iqm",
    *,
    confidence: float = 0.95,
    resamples: int = 10_000,
    seed: int = 0,
) -> Estimate:
    """A statistic of runs' scores with its stratified-bootstrap percentile interval.

    Args:
        scores: one score per run (a 1-D sequence: one task), or a runs x tasks matrix; each
            run's score is its own summary (e.g. the mean over its evaluation episodes).
        statistic: ``iqm`` (over every run and task at once) or ``mean``.
        confidence: the interval's coverage.
        resamples: bootstrap resamples (seeded, so the same scores give the same interval).
        seed: the resampling's seed.

    Returns:
        The statistic in ``mean``, its interval, and ``n`` the number of runs. Runs are resampled
        with replacement within each task (the strata), as rliable's ``StratifiedBootstrap``
        does. With one run the interval is its score; without runs (or with a non-finite score)
        everything is NaN, ``n`` the finite runs (0).

    Raises:
        ValueError: an unknown statistic, or scores that are neither 1-D nor 2-D.
    """
    if statistic not in ("iqm", "mean"):
        raise ValueError(f"unknown statistic {statistic!r}; known: iqm, mean")
    data = np.asarray(scores, dtype=float)
    data = data[:, None] if data.ndim == 1 else data
    if data.ndim != 2:
        raise ValueError(f"scores must be runs or runs x tasks, got shape {data.shape}")
    if data.shape[0] == 0 or not np.isfinite(data).all():
        return Estimate(math.nan, math.nan, math.nan, int(np.isfinite(data).all(axis=1).sum()))
    point = float(iqm_along(data.ravel())) if statistic == "iqm" else float(data.mean())
    runs, tasks = data.shape
    if runs == 1:
        return Estimate(point, point, point, 1)
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, runs, size=(resamples, runs, tasks))  # within each task's column
    flat = data[picks, np.arange(tasks)].reshape(resamples, runs * tasks)
    values = iqm_along(flat) if statistic == "iqm" else flat.mean(axis=1)
    tail = (1.0 - confidence) / 2.0
    low, high = np.quantile(values, [tail, 1.0 - tail])
    return Estimate(point, float(low), float(high), runs)


def stratified_bootstrap_ratio(
    run_scores: Sequence[float],
    baseline: Sequence[float],
    statistic: str = "iqm",
    *,
    confidence: float = 0.95,
    resamples: int = 10_000,
    seed: int = 0,
) -> Estimate:
    """A statistic of runs' scores over the mean of a baseline's samples, with its interval.

    What "CPG+RL is 1.2x the CPG" means when the CPG+RL arm is several seeds (each seed's score
    its mean over its episodes) and the CPG arm is episodes of one gait: the runs are resampled
    with replacement as ``stratified_bootstrap`` resamples them (one task), the baseline's
    samples on their own as ``bootstrap_ratio`` does, and the interval is the percentile
    interval of statistic(runs) / mean(baseline) over the resamples.

    Args:
        run_scores: one score per run.
        baseline: the baseline's samples (e.g. the CPG's evaluation episodes).
        statistic: ``iqm`` or ``mean`` of the runs.
        confidence, resamples, seed: as ``stratified_bootstrap``.

    Returns:
        The ratio in ``mean``, its interval, ``n`` the number of runs. NaN throughout (``n`` the
        finite runs) without runs or baseline samples, with a non-finite value, or a baseline
        mean of zero. With one run only the baseline is resampled.

    Raises:
        ValueError: an unknown statistic.
    """
    if statistic not in ("iqm", "mean"):
        raise ValueError(f"unknown statistic {statistic!r}; known: iqm, mean")
    runs = np.asarray(run_scores, dtype=float).ravel()
    base = np.asarray(baseline, dtype=float).ravel()
    nan = Estimate(math.nan, math.nan, math.nan, int(np.isfinite(runs).sum()))
    if runs.size == 0 or base.size == 0 or not (np.isfinite(runs).all() and np.isfinite(base).all()):
        return nan
    if base.mean() == 0:
        return nan
    point = (float(iqm_along(runs)) if statistic == "iqm" else float(runs.mean())) / float(base.mean())
    rng = np.random.default_rng(seed)
    picked = runs[rng.integers(0, runs.size, size=(resamples, runs.size))]
    tops = iqm_along(picked) if statistic == "iqm" else picked.mean(axis=1)
    bottoms = base[rng.integers(0, base.size, size=(resamples, base.size))].mean(axis=1)
    ratios = tops[bottoms != 0] / bottoms[bottoms != 0]
    tail = (1.0 - confidence) / 2.0
    low, high = np.quantile(ratios, [tail, 1.0 - tail])
    return Estimate(point, float(low), float(high), int(runs.size))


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
