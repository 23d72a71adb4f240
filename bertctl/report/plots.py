"""The report's figures (matplotlib, headless). Each function takes plain data and returns a
Figure; ``save`` writes it as PNG and SVG."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bertctl.core.metrics import velocity_ratios

__all__ = [
    "Band",
    "Curve",
    "debounced",
    "gait_pattern",
    "joint_vs_motor_velocity",
    "learning_curves",
    "optimization_history",
    "pronk_energy",
    "save",
    "stiffness_sweep",
]

LEG_NAMES = ("FR", "FL", "HR", "HL")


class _Figures:
    """``subplots`` on bare matplotlib Figures: no pyplot, no GUI backend, nothing global (and
    0.15 s less start-up)."""

    @staticmethod
    def subplots(*args: Any, figsize: tuple[float, float], **kwargs: Any) -> tuple[Any, Any]:
        from matplotlib.figure import Figure

        fig = Figure(figsize=figsize)
        return fig, fig.subplots(*args, **kwargs)


def _pyplot() -> _Figures:
    return _Figures()


def optimization_history(
    numbers: Sequence[int],
    values: Sequence[float],
    hand_tuned: float | None,
    title: str,
    ylabel: str,
    matched: tuple[int, int] | None = None,
) -> Any:
    """Every finished trial, the best so far, and the hand-tuned level (cf. paper, optim_history);
    ``matched`` (trial number, trials it took) draws a dotted line at the first trial that
    reached the hand-tuned level."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    fig.subplots_adjust(left=0.1, right=0.97, bottom=0.12, top=0.91)
    order = np.argsort(numbers)
    n, v = np.asarray(numbers)[order], np.asarray(values, dtype=float)[order]
    ax.scatter(n, v, s=10, alpha=0.6, label="trial", rasterized=len(n) > 300)  # SVG stays light
    ax.step(n, np.maximum.accumulate(v), where="post", color="C3", label="best so far")
    if hand_tuned is not None:
        ax.axhline(hand_tuned, color="k", linestyle="--", label="hand-tuned")
    if matched is not None:
        ax.axvline(matched[0], color="0.4", linestyle=":", label=f"hand-tuned reached after {matched[1]} trials")
    ax.set(xlabel="trial", ylabel=ylabel, title=title)
    ax.legend(loc="best", framealpha=0.85, fontsize="small")
    return fig


def gait_pattern(
    time_s: np.ndarray, contacts: np.ndarray, title: str, window_s: float = 2.0, min_phase_s: float = 0.02
) -> Any:
    """Stance (dark) and swing (light) of each leg over ``window_s`` (cf. pattern_trot_optimized).

    Contact chatter is debounced (``debounced``): a gap in a contact shorter than
    ``min_phase_s`` is bridged, then a contact shorter than it is dropped.
    """
    plt = _pyplot()
    start = (
        time_s[0] + max(0.0, (time_s[-1] - time_s[0]) - window_s) / 2
        if time_s[-1] - time_s[0] > window_s
        else time_s[0]
    )
    keep = (time_s >= start) & (time_s <= start + window_s)
    t, c = time_s[keep], contacts[keep].astype(bool)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.005
    c = np.stack([debounced(c[:, leg], max(1, round(min_phase_s / dt))) for leg in range(4)], axis=1)
    fig, ax = plt.subplots(figsize=(7, 2.6))
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.19, top=0.87)
    for leg in range(4):
        ax.broken_barh([(t[0], t[-1] - t[0] + dt)], (leg - 0.4, 0.8), facecolors="#dde3ea")
        runs = _runs(c[:, leg])
        ax.broken_barh([(t[a], (b - a) * dt) for a, b in runs], (leg - 0.4, 0.8), facecolors="#34495e")
    ax.set_yticks(range(4), LEG_NAMES)
    ax.invert_yaxis()
    ax.set(xlabel="time (s)", title=title)
    return fig


def debounced(mask: np.ndarray, min_samples: int) -> np.ndarray:
    """``mask`` with its False runs shorter than ``min_samples`` filled (a foot that bounces
    off for a sample is still in stance), then its True runs shorter than it cleared (a touch
    of a few samples is no stance)."""
    out = np.asarray(mask, dtype=bool).copy()
    for value in (False, True):
        for a, b in _runs(out == value):
            if b - a < min_samples and a > 0 and b < len(out):  # a run cut by the window stays
                out[a:b] = not value
    return out


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Start and end indices of the True runs of ``mask``."""
    padded = np.concatenate([[False], mask, [False]]).astype(int)
    edges = np.flatnonzero(np.diff(padded))
    return list(zip(edges[0::2], edges[1::2], strict=True))


def joint_vs_motor_velocity(
    time_s: np.ndarray,
    joint_radps: np.ndarray,
    motor_radps: np.ndarray,
    stance: np.ndarray,
    title: str,
    labels: Sequence[str] = ("hip", "knee"),
) -> Any:
    """Joint (blue) against motor (orange) velocity of one leg, stance shaded, the time of each
    curve's positive peak dashed, and R = max q̇ / max θ̇ from the signed peaks, as eq. ratio
    and the paper's figure (cf. Motor_vel_vs_joint_vel_trotting_optimized)."""
    plt = _pyplot()
    fig, axes = plt.subplots(len(labels), 1, figsize=(7, 2.4 * len(labels)), sharex=True)
    fig.subplots_adjust(left=0.1, right=0.97, bottom=0.2, top=0.88, hspace=0.35)
    for i, ax in enumerate(np.atleast_1d(axes)):
        # one shaded collection per axis (not one span per stance phase: hundreds of artists)
        ax.fill_between(
            time_s, 0, 1, where=stance.astype(bool), step="post", color="0.9", lw=0, transform=ax.get_xaxis_transform()
        )
        ax.plot(time_s, joint_radps[:, i], color="C0", label="joint velocity q̇")
        ax.plot(time_s, motor_radps[:, i], color="C1", label="motor velocity θ̇")
        for series, color, name in ((joint_radps[:, i], "C0", "q̇"), (motor_radps[:, i], "C1", "θ̇")):
            peak = time_s[int(np.argmax(series))]  # the positive peak: eq. ratio has no absolute value
            ax.axvline(peak, color=color, linestyle="--", lw=1, label=f"time of max {name} (positive peak)")
        ratio = float(velocity_ratios(np.max(joint_radps[:, i]), np.max(motor_radps[:, i])))
        shown = f"R = {ratio:.2f}" if np.isfinite(ratio) else "R = — (the motor never turned forward)"
        ax.set(ylabel=f"{labels[i]} (rad/s)", title=f"{labels[i]}: {shown}" if i else f"{title}\n{labels[i]}: {shown}")
    handles, names = np.atleast_1d(axes)[0].get_legend_handles_labels()
    fig.legend(handles, names, loc="lower center", ncol=2, fontsize=8, frameon=False)  # below the axes
    np.atleast_1d(axes)[-1].set_xlabel("time (s), stance shaded")
    return fig


def pronk_energy(time_s: np.ndarray, energies: dict[str, np.ndarray], title: str) -> Any:
    """Spring potential, gravitational and kinetic energy over a pronking cycle (cf. the paper's
    energy figure)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.5))
    fig.subplots_adjust(left=0.1, right=0.97, bottom=0.14, top=0.9)
    names = {
        "spring_potential_j": "spring potential",
        "gravitational_j": "gravitational (from start)",
        "kinetic_j": "kinetic (trunk translation)",
    }
    for key, label in names.items():
        ax.plot(time_s, energies[key], label=label)
    ax.set(xlabel="time (s)", ylabel="energy (J)", title=title)
    ax.legend(loc="best", fontsize=8, framealpha=0.85)
    return fig


# the longest legend label that still fits one of two columns across a 7 in figure, small font
_LEGEND_COLUMN_CHARS = 44


def save(fig: Any, folder: Path, stem: str) -> list[Path]:
    # Fixed margins (subplots_adjust) rather than constrained layout: the layout engine draws
    # every figure twice, which doubled the report's figure time.
    """Write ``stem.png`` and ``stem.svg`` into ``folder``; close the figure."""
    paths = [folder / f"{stem}.png", folder / f"{stem}.svg"]
    fig.savefig(paths[0], dpi=110)
    fig.savefig(paths[1])
    return paths


@dataclass(frozen=True)
class Curve:
    """One RL run's learning curve: ``[step, mean_return, mean_length, wall_s]`` points as
    ``RlRun.curve`` stores them, and the step where learning starts (the preset's
    ``learning_starts``; None if unknown)."""

    name: str
    points: Sequence[Sequence[float]]
    learning_starts: int | None = None


@dataclass(frozen=True)
class Band:
    """A seed group's learning curve, in the plotted unit: at each step the IQM over its seeds
    and its 95% interval (``bertctl.report.media`` computes them)."""

    name: str
    steps: Sequence[float]
    center: Sequence[float]
    low: Sequence[float]
    high: Sequence[float]
    learning_starts: int | None = None


def learning_curves(
    curves: Sequence[Curve],
    title: str,
    ylabel: str,
    per_step: bool = False,
    references: Sequence[tuple[str, float]] = (),
    bands: Sequence[Band] = (),
) -> Any:
    """Mean training-episode return against environment steps, one line per RL run (and per seed
    group, with a shaded band over its seeds), a dotted line where each run's learning starts
    and a dashed line per reference level.

    Args:
        curves: the runs' curves.
        title, ylabel: the axes' title and y label.
        per_step: plot the mean return per policy step (return / length) instead of the return
            (for ``curves``; a band is given in the plotted unit).
        references: (label, level) of horizontal reference lines, e.g. the CPG alone.
        bands: seed groups: a line at their IQM over seeds and the band of its interval.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.4))  # resized to its legend below
    for i, curve in enumerate(curves):
        data = np.asarray(curve.points, dtype=float)
        y = data[:, 1] / np.maximum(data[:, 2], 1.0) if per_step else data[:, 1]
        ax.plot(data[:, 0], y, color=f"C{i}", marker="." if len(data) < 20 else None, label=curve.name)
        if curve.learning_starts is not None:
            ax.axvline(
                curve.learning_starts,
                color=f"C{i}",
                linestyle=":",
                lw=1.2,
                label=f"learning starts ({curve.name.split()[0]})",
            )
    for i, band in enumerate(bands, start=len(curves)):
        ax.fill_between(band.steps, band.low, band.high, color=f"C{i}", alpha=0.25, lw=0)
        ax.plot(band.steps, band.center, color=f"C{i}", label=band.name)
        if band.learning_starts is not None:
            ax.axvline(band.learning_starts, color=f"C{i}", linestyle=":", lw=1.2)
    for j, (label, level) in enumerate(references):
        ax.axhline(level, color="k", linestyle=("--", "-.", ":")[j % 3], lw=1, label=label)
    ax.set(xlabel="environment steps", ylabel=ylabel, title=title)
    handles, names = ax.get_legend_handles_labels()
    # two columns where the labels fit the figure's width, else one; the figure grows to hold them
    ncol = 2 if max((len(n) for n in names), default=0) <= _LEGEND_COLUMN_CHARS else 1
    rows = -(-len(names) // ncol)
    legend_in, axes_in, top_in = 0.55 + 0.19 * rows, 3.3, 0.35
    height_in = legend_in + axes_in + top_in
    fig.set_size_inches(7, height_in)
    fig.subplots_adjust(left=0.1, right=0.97, bottom=legend_in / height_in, top=1 - top_in / height_in)
    fig.legend(handles, names, loc="lower center", ncol=ncol, fontsize="small", frameon=False)
    return fig


def stiffness_sweep(
    stiffness_nm_per_rad: Sequence[float | None],
    panels: Sequence[tuple[str, Sequence[float | None], bool]],
    title: str,
    reference_nm_per_rad: float | None = None,
) -> Any:
    """Panels of values against the spring stiffness k (log axis), one point per study; a rigid
    study (k None) is drawn at the right end, apart, and labelled ``rigid``.

    Args:
        stiffness_nm_per_rad: each study's k, None for a rigid one.
        panels: (y label, one value per study (None: none), whether to draw the natural-period
            guide ``∝ 1/√k`` through the spring studies' values).
        title: the figure's title.
        reference_nm_per_rad: a k to mark (the paper's springs), dotted.
    """
    ks = [k for k in stiffness_nm_per_rad if k is not None]
    rigid_x = 3.0 * max(ks) if ks else 1.0
    xs = np.array([rigid_x if k is None else k for k in stiffness_nm_per_rad], dtype=float)
    spring = np.array([k is not None for k in stiffness_nm_per_rad])
    plt = _pyplot()
    fig, axes = plt.subplots(len(panels), 1, figsize=(6.5, 2.2 * len(panels) + 0.6), sharex=True)
    fig.subplots_adjust(left=0.13, right=0.97, bottom=0.1, top=0.93, hspace=0.15)
    for ax, (label, values, guide) in zip(np.atleast_1d(axes), panels, strict=True):
        y = np.array([np.nan if v is None else v for v in values], dtype=float)
        order = np.argsort(xs[spring])
        ax.plot(xs[spring][order], y[spring][order], "o-", color="C0", label="spring studies")
        if (~spring).any():
            ax.plot(xs[~spring], y[~spring], "s", color="C3", label="rigid")
        ok = spring & np.isfinite(y) & (y > 0)
        if guide and len(set(xs[ok])) >= 2:
            scale = float(np.exp(np.mean(np.log(y[ok]) + 0.5 * np.log(xs[ok]))))
            grid = np.geomspace(xs[ok].min(), xs[ok].max(), 50)
            ax.plot(grid, scale / np.sqrt(grid), ":", color="0.4", label="∝ 1/√k (natural period)")
        if reference_nm_per_rad is not None:
            ax.axvline(
                reference_nm_per_rad, color="C2", linestyle="--", lw=1, label=f"paper k = {reference_nm_per_rad:g}"
            )
        if ks and (~spring).any():
            ax.axvline(np.sqrt(max(ks) * rigid_x), color="0.85", lw=0.8)  # springs | rigid
        ax.set_xscale("log")
        ax.set_ylabel(label)
    ticks = sorted(set(ks)) + ([rigid_x] if (~spring).any() else [])
    last = np.atleast_1d(axes)[-1]
    last.set_xticks(ticks, [f"{t:g}" for t in sorted(set(ks))] + (["rigid"] if (~spring).any() else []))
    last.minorticks_off()  # shared: every panel's
    last.set_xlabel("spring stiffness k (Nm/rad, log scale)")
    np.atleast_1d(axes)[0].set_title(title)
    np.atleast_1d(axes)[0].legend(loc="best", fontsize=7, framealpha=0.85)
    return fig
