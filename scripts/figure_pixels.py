"""Reading a matplotlib figure's pixels: its axis box and gridlines, a linear axis calibration,
curves' extents per column, flags as intervals, and the recording files (``digitize_figure.py``
uses it; see its docstring for the method)."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

SPINE_GREY = (204, 204, 204)
SHADE = (237, 243, 252)  # the stance band over white
TOUCH_PX = 2  # an extent's end this close (same column) to a curve drawn over it counts as occluded
SAMPLE_S = 0.002
DURATION_S = 2.0


@dataclass(frozen=True)
class Axis:
    """A linear pixel -> unit map fitted to gridlines: unit = (pixel - offset_px) / px_per_unit."""

    ticks: tuple[float, ...]
    pixels: tuple[float, ...]
    offset_px: float
    px_per_unit: float

    @classmethod
    def fit(cls, ticks: tuple[float, ...], pixels: list[float]) -> Axis:
        slope, offset = np.polyfit(np.array(ticks), np.array(pixels), 1)
        return cls(ticks, tuple(float(p) for p in pixels), float(offset), float(slope))

    def unit(self, pixel: np.ndarray | float) -> np.ndarray:
        return (np.asarray(pixel, dtype=float) - self.offset_px) / self.px_per_unit

    def residual_units(self) -> float:
        """The largest gap between a gridline's reading and its tick value."""
        return float(np.max(np.abs(self.unit(np.array(self.pixels)) - np.array(self.ticks))))

    def toml(self, name: str, unit: str) -> list[str]:
        return [
            f"[calibration.{name}]",
            f"ticks_{unit} = [{', '.join(f'{t:g}' for t in self.ticks)}]",
            f"gridline_px = [{', '.join(f'{p:.2f}' for p in self.pixels)}]",
            f"px_per_{unit} = {self.px_per_unit:.4f}",
            f"zero_px = {self.offset_px:.3f}",
            f"max_residual_{unit} = {self.residual_units():.5f}",
            "",
        ]


def read_rgb(path: Path) -> np.ndarray:
    """The figure as an (H, W, 3) int array."""
    with Image.open(path) as image:
        return np.asarray(image.convert("RGB")).astype(int)


def colour_distance(image: np.ndarray, colour: tuple[int, int, int]) -> np.ndarray:
    return np.sqrt(((image - np.array(colour)) ** 2).sum(axis=2))


def measured_colour(image: np.ndarray, nominal: tuple[int, int, int], tolerance: float) -> tuple[int, int, int]:
    """The most common colour within ``tolerance`` of ``nominal`` (the figure's own value)."""
    near = image[colour_distance(image, nominal) < tolerance]
    values, counts = np.unique(near, axis=0, return_counts=True)
    return tuple(int(v) for v in values[np.argmax(counts)])


def axis_box(image: np.ndarray) -> tuple[int, int, int, int]:
    """(top, bottom, left, right) pixel of the spines: the outermost rows and columns mostly grey."""
    grey = colour_distance(image, SPINE_GREY) < 3
    rows = np.flatnonzero(grey.sum(axis=1) > 0.6 * image.shape[1])
    cols = np.flatnonzero(grey.sum(axis=0) > 0.6 * (rows[-1] - rows[0]))
    return int(rows[0]), int(rows[-1]), int(cols[0]), int(cols[-1])


def tint(image: np.ndarray) -> np.ndarray:
    """The stance shading's coverage per pixel, 0 (white) to 1 (shaded), from B - R."""
    return np.clip((image[..., 2] - image[..., 0]) / (SHADE[2] - SHADE[0]), 0.0, 1.0)


def darkness(image: np.ndarray) -> np.ndarray:
    """How much darker than its background (white, or white under the shading) a neutral pixel is."""
    background = 255.0 - (255 - SHADE[1]) * tint(image)
    neutral = np.abs(image[..., 0] - image[..., 1]) <= 8
    return np.where(neutral, np.clip(background - image[..., 1], 0.0, None), 0.0)


def gridline_centres(profile: np.ndarray, first: int, count: int) -> list[float]:
    """Weighted centres of the profile's peaks (each a run of columns above a fifth of the highest);
    exactly ``count`` expected."""
    strong = profile > 0.2 * profile.max()
    edges = np.flatnonzero(np.diff(np.concatenate([[0], strong.astype(int), [0]])))
    centres = []
    for start, stop in zip(edges[::2], edges[1::2], strict=True):
        window = np.arange(start - 1, stop + 1)
        weights = profile[window]
        centres.append(first + float((window * weights).sum() / weights.sum()))
    if len(centres) != count:
        raise SystemExit(f"digitize_figure: found {len(centres)} gridlines, expected {count}")
    return centres


def _run_ends(mask: np.ndarray) -> tuple[int, int] | None:
    rows = np.flatnonzero(mask)
    return (int(rows[0]), int(rows[-1])) if len(rows) else None


def curve_rows(own: np.ndarray, others: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per column, the middle row of the curve's extent and whether it was read (False: missing or
    an end touching a curve drawn over it)."""
    centre = np.full(own.shape[1], np.nan)
    for column in range(own.shape[1]):
        ends = _run_ends(own[:, column])
        if ends is None:
            continue
        top, bottom = ends
        near = (
            others[max(top - TOUCH_PX, 0) : top, column].any()
            or others[bottom + 1 : bottom + TOUCH_PX + 1, column].any()
        )
        if not near:
            centre[column] = 0.5 * (top + bottom)
    return centre, np.isfinite(centre)


def crossings(values: np.ndarray, level: float) -> list[tuple[float, int]]:
    """Fractional indices where ``values`` crosses ``level`` (linear interpolation), with the sign
    of the crossing (+1 rising)."""
    found = []
    above = values > level
    for i in np.flatnonzero(above[1:] != above[:-1]):
        fraction = (level - values[i]) / (values[i + 1] - values[i])
        found.append((float(i + fraction), 1 if above[i + 1] else -1))
    return found


def intervals(
    edges_s: list[tuple[float, int]], start_s: float, stop_s: float, first_on: bool
) -> list[tuple[float, float]]:
    """[start, stop] intervals where a flag is on, from its sorted edges."""
    spans, opened = [], start_s if first_on else None
    for time_s, sign in edges_s:
        if sign > 0:
            opened = time_s
        elif opened is not None:
            spans.append((opened, time_s))
            opened = None
    if opened is not None:
        spans.append((opened, stop_s))
    return spans


def sample_times() -> np.ndarray:
    return np.round(np.arange(0, round(DURATION_S / SAMPLE_S) + 1) * SAMPLE_S, 6)


def in_intervals(time_s: np.ndarray, spans: list[tuple[float, float]]) -> np.ndarray:
    flag = np.zeros(len(time_s), dtype=bool)
    for start, stop in spans:
        flag |= (time_s >= start) & (time_s < stop)
    return flag


def toml_spans(name: str, spans: list[tuple[float, float]]) -> str:
    return f"{name} = [{', '.join(f'[{a:.4f}, {b:.4f}]' for a, b in spans)}]"


def header_lines(figure: Path, kind: str) -> list[str]:
    digest = hashlib.sha256(figure.read_bytes()).hexdigest()
    return [
        "# Written by scripts/digitize_figure.py; do not edit (re-run it on the figure).",
        "[source]",
        f'figure = "{figure.name}"',
        f'sha256 = "{digest}"',
        f'kind = "{kind}"',
        'paper = "Raffin et al., Learning to Exploit Elastic Actuators for Quadruped Locomotion, ICRA 2023"',
        "",
    ]


def write(
    out_dir: Path, stem: str, columns: dict[str, np.ndarray], formats: dict[str, str], sidecar: list[str]
) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    names = list(columns)
    lines = [
        f"# digitized from a figure of the paper: its source and axis calibration and error in {stem}.toml",
        ",".join(names),
    ]
    for row in range(len(columns[names[0]])):
        lines.append(",".join(formats[n] % columns[n][row] for n in names))
    (out_dir / f"{stem}.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    (out_dir / f"{stem}.toml").write_text("\n".join(sidecar) + "\n", encoding="utf-8")
