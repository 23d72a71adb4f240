"""Digitize the paper's figures of the optimized trot into recordings bertctl reads (the pixel
helpers: ``figure_pixels.py`` beside it).

Usage::

    python scripts/digitize_figure.py velocity PATH/Motor_vel_vs_joint_vel_trotting_optimized.png [OUT_DIR]
    python scripts/digitize_figure.py footfall PATH/pattern_trot_optimized.png [OUT_DIR]

OUT_DIR defaults to ``studies/calibration/robot``. Each kind writes a CSV (the samples, on a
2 ms grid from 0 to 2 s) and a TOML sidecar of the same stem (the source figure and its SHA-256,
the axis calibration with the tick pixels it used, the method, the measured colours, the
digitizing error, the share interpolated, and checks). Deterministic: the same figure gives the
same bytes (``tests/test_trace_features.py`` re-runs it and compares).

Method (seaborn "whitegrid" figures drawn by matplotlib, read as RGB):
- the axis box: the outermost long runs of the spine grey (204, 204, 204);
- the axis calibration: the gridlines' centres (darkness against the local background, neutral
  pixels only, weighted mean over each line's columns or rows), fitted by least squares to the
  tick values; the residual is part of the stated error;
- velocity: each curve's pixels by colour (within ``COLOUR_TOLERANCE`` of the colour measured as
  the most common near the palette's), per pixel column the middle of the curve's extent; a column
  where the curve is missing or where an end of its extent touches a curve drawn over it (the
  z-order measured: ``DRAWN_OVER``) is interpolated linearly from its neighbours; the stance shading by its blue tint
  (B - R, which a grey gridline under the shading does not change), median over the column;
- footfall: per leg bar, each column's median colour over the bar's rows, its "darkness" as
  1 - min(RGB) / max(RGB) (a grey gridline seen through a light bar does not change it), stance
  where it is above the midpoint of the bar's light and dark levels; edges interpolated to a
  fraction of a pixel.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from figure_pixels import (
    DURATION_S,
    Axis,
    axis_box,
    colour_distance,
    crossings,
    curve_rows,
    darkness,
    gridline_centres,
    header_lines,
    in_intervals,
    intervals,
    measured_colour,
    read_rgb,
    sample_times,
    tint,
    toml_spans,
    write,
)

PALETTE = {"joint": (76, 114, 176), "motor": (221, 132, 82), "green": (85, 168, 104)}  # seaborn "deep"
# Drawn over each curve (measured: the joint's extent is split by the motor's in 91 columns and by
# the green's in 19, the motor's by the green's in 15, never the other way).
DRAWN_OVER = {"joint": ("motor", "green"), "motor": ("green",)}
COLOUR_TOLERANCE = 40.0  # RGB distance that still counts as the curve's colour
INSET_PX = 4  # the spines are up to 3 px wide: gridlines are looked for this far inside the box
CLIP_PX = 2  # a curve this close to the box's top or bottom edge is cut off by it
HIDDEN_PX = 5.0  # a missing joint column this close to the motor's line lies under it
VELOCITY_X_TICKS = tuple(0.25 * i for i in range(9))  # 0 .. 2 s, each a gridline inside the box
VELOCITY_Y_TICKS = tuple(float(v) for v in range(-6, 7, 2))  # the +-8 lines are the spines
FOOTFALL_X_TICKS = tuple(0.25 * i for i in range(1, 9))  # 0 s is the left spine
LEGS = ("fr", "fl", "hr", "hl")  # top to bottom: Front Right, Front Left, Rear Right, Rear Left
DEFAULT_OUT = Path(__file__).resolve().parents[1] / "studies" / "calibration" / "robot"


# The sidecars' prose, by key.
TEXT = {
    "v_what": ("front-right hip, optimized trot, 2 s: joint velocity (blue), motor velocity (orange), stance shaded"),
    "v_caption": (
        "Joint and motor velocity of the front right foot while trotting for a 2-second period. Darker "
        "background represents stance phase. Blue and orange dotted lines represent maximum joint and "
        "motor velocities, respectively."
    ),
    "v_green": (
        "a green dash-dot curve, not in the caption and not digitized: it rises in stance and drops just "
        "before the joint peak, as the text (the spring potential energy, converted into joint velocity) "
        "describes"
    ),
    "v_reading": (
        "per pixel column the middle of the curve's extent; a joint column hidden under the motor takes "
        "the motor's row; other columns missing or touching a curve drawn over them interpolated "
        "linearly; then sampled every 2 ms"
    ),
    "v_hidden": (
        "a joint column with none of its own pixels inside a stretch whose ends show the joint beside "
        "the motor's line: the joint runs under it, the motor's row taken"
    ),
    "v_clipped": (
        "columns where the curve runs into the box's edge (the joint below -8 rad/s): the edge's value, a bound"
    ),
    "v_rule": (
        "half the line width plus the axis fit's largest residual (values); half a pixel column plus the "
        "residual (time)"
    ),
    "f_what": (
        "footfall pattern of the optimized trot over 2 s: Front Right, Front Left, Rear Right, Rear "
        "Left; dark = stance, light = swing"
    ),
    "f_caption": (
        "Trotting gaits for a 2-second period. Dark colors represent stance phases, light colors swing phases."
    ),
    "f_reading": (
        "per column the median colour over the bar's rows; darkness 1 - min(RGB)/max(RGB); stance where "
        "above the midpoint of the bar's light (10th percentile) and dark (90th) levels, edges "
        "interpolated between columns; then sampled every 2 ms"
    ),
    "f_rule": ("half a pixel column plus the axis fit's largest residual"),
}


def _q(key: str, name: str) -> str:
    """A TOML line ``name = \"TEXT[key]\"``."""
    return f'{name} = "{TEXT[key]}"'


def _curve(masks: dict[str, np.ndarray], name: str, box: tuple[int, int, int, int], over: np.ndarray | None):
    """A curve's row per column of the box (``over``: the row of the curve drawn over it, where
    read), with how each was found: 0 read, 1 hidden under ``over`` (its row taken), 2
    interpolated, 3 clipped at the box's edge (the edge's row: a bound, not a reading)."""
    top, bottom, left, right = box
    own = masks[name][top : bottom + 1, left : right + 1]
    others = np.zeros_like(own)
    for other in DRAWN_OVER[name]:
        others |= masks[other][top : bottom + 1, left : right + 1]
    rows, read = curve_rows(own, others)
    how = np.where(read, 0, 2)
    edge = own[: CLIP_PX + 1].any(axis=0), own[-CLIP_PX - 1 :].any(axis=0)
    rows = np.where(edge[0], 0.0, np.where(edge[1], float(bottom - top), rows))
    how = np.where(edge[0] | edge[1], 3, how)
    columns = np.arange(left, right + 1, dtype=float)
    if over is not None:
        hidden = _hidden_under(own, over - top)
        rows, how = np.where(hidden, over - top, rows), np.where(hidden, 1, how)
    known = how != 2
    filled = np.interp(columns, columns[known], rows[known]) + top
    drawn = np.flatnonzero(own.any(axis=0))
    inside = slice(drawn[0], drawn[-1] + 1)
    return columns[inside], filled[inside], how[inside]


def _hidden_under(own: np.ndarray, over: np.ndarray) -> np.ndarray:
    """Columns with none of the curve's pixels inside a stretch whose last columns before and after
    show the curve within ``HIDDEN_PX`` of the line drawn over it (row ``over``): the curve runs
    under that line there."""
    present = own.any(axis=0)
    hidden = np.zeros(len(present), dtype=bool)
    edges = np.flatnonzero(np.diff(present.astype(int)))
    first = 0 if present[0] else 1  # a leading stretch without the curve has no column before it
    for start, stop in zip(edges[first::2], edges[first + 1 :: 2], strict=False):
        before, after = start, stop + 1  # the last column with the curve before and the first after
        if all(_near(own[:, c], over[c]) for c in (before, after)):
            hidden[before + 1 : after] = True
    return hidden


def _near(column: np.ndarray, row: float) -> bool:
    rows = np.flatnonzero(column)
    return bool(np.isfinite(row) and len(rows) and np.min(np.abs(rows - row)) <= HIDDEN_PX)


def _line_width_px(mask: np.ndarray) -> float:
    """The median vertical extent of a curve over its flattest columns (its drawn width)."""
    extents = [int(c.sum()) for c in mask.T if c.any()]
    return float(np.percentile(extents, 10))


def _dashed_line_value(
    image: np.ndarray, colour: tuple[int, int, int], box: tuple[int, int, int, int], y: Axis
) -> float:
    """The value of a dashed horizontal line in a light tint of ``colour``: its rows, weighted by
    how far each is from white along the tint."""
    top, bottom, left, right = box
    tint = np.array(colour, dtype=float)
    region = image[top + 1 : bottom, left + 1 : right].astype(float)
    # a light tint of colour: (255 - pixel) proportional to (255 - colour)
    along = ((255 - region) * (255 - tint)).sum(axis=2) / ((255 - tint) ** 2).sum()
    residual = np.abs((255 - region) - along[..., None] * (255 - tint)).max(axis=2)
    weight = np.where((residual < 6) & (along > 0.05) & (along < 0.5), along, 0.0).sum(axis=1)
    rows = np.arange(top + 1, bottom, dtype=float)
    peak = int(np.argmax(weight))
    window = slice(max(peak - 3, 0), peak + 4)
    return float(y.unit((rows[window] * weight[window]).sum() / weight[window].sum()))


def velocity(figure: Path, out_dir: Path) -> None:
    image = read_rgb(figure)
    box = top, bottom, left, right = axis_box(image)
    grey = darkness(image)[top + INSET_PX : bottom - INSET_PX + 1, left + INSET_PX : right - INSET_PX + 1]
    x = Axis.fit(VELOCITY_X_TICKS, gridline_centres(grey.sum(axis=0), left + INSET_PX, len(VELOCITY_X_TICKS)))
    y_pixels = gridline_centres(grey.sum(axis=1), top + INSET_PX, len(VELOCITY_Y_TICKS))[::-1]
    y = Axis.fit(VELOCITY_Y_TICKS, y_pixels)
    colours = {name: measured_colour(image, nominal, COLOUR_TOLERANCE) for name, nominal in PALETTE.items()}
    masks = {name: colour_distance(image, colour) < COLOUR_TOLERANCE for name, colour in colours.items()}
    time_s = sample_times()
    columns, values, shares = {"time_s": time_s}, {}, {}
    motor_row = np.full(right - left + 1, np.nan)
    for name, over in (("motor", None), ("joint", motor_row)):
        cols, rows, how = _curve(masks, name, box, over)
        if name == "motor":
            motor_row[cols.astype(int) - left] = np.where(how == 0, rows, np.nan)
        values[name] = np.interp(time_s, x.unit(cols), y.unit(rows))
        window = (x.unit(cols) >= 0) & (x.unit(cols) <= DURATION_S)
        shares[name] = tuple(float(np.mean(how[window] == k)) for k in (1, 2, 3))
    for name in ("joint", "motor"):
        columns[f"fr_hip_{name}_velocity_radps"] = values[name]
    shade = np.median(tint(image[top + INSET_PX : bottom - INSET_PX + 1, left : right + 1]), axis=0)
    edges = [(float(x.unit(left + i)), sign) for i, sign in crossings(shade, 0.5)]
    stance = intervals(edges, 0.0, DURATION_S, bool(shade[round(x.offset_px) - left] > 0.5))
    columns["fr_stance"] = in_intervals(time_s, stance).astype(int)
    width_px = _line_width_px(masks["joint"][top:bottom, left:right])
    y_error = 0.5 * width_px / abs(y.px_per_unit) + y.residual_units()
    t_error = 0.5 / x.px_per_unit + x.residual_units()
    dashed = {name: _dashed_line_value(image, colours[name], box, y) for name in ("joint", "motor")}
    spine = [float(y.unit(top)), float(y.unit(bottom))]
    sidecar = [
        *header_lines(figure, "velocity"),
        "[figure]",
        _q("v_what", "what"),
        _q("v_caption", "caption"),
        _q("v_green", "green_curve"),
        "",
        "[calibration]",
        f"axis_box_px = {{ top = {top}, bottom = {bottom}, left = {left}, right = {right} }}",
        f"spines_radps = [{spine[0]:.4f}, {spine[1]:.4f}]  # the box's edges on the fit (ticks +8, -8)",
        "",
        *x.toml("time", "s"),
        *y.toml("velocity", "radps"),
        "[method]",
        f"colours_rgb = {{ {', '.join(f'{name} = {list(colour)}' for name, colour in colours.items())} }}",
        f"colour_tolerance = {COLOUR_TOLERANCE:g}",
        _q("v_reading", "reading"),
        f"line_width_px = {width_px:g}",
        _q("v_hidden", "hidden"),
        f"hidden_share = {{ joint = {shares['joint'][0]:.4f}, motor = {shares['motor'][0]:.4f} }}",
        f"interpolated_share = {{ joint = {shares['joint'][1]:.4f}, motor = {shares['motor'][1]:.4f} }}",
        _q("v_clipped", "clipped"),
        f"clipped_share = {{ joint = {shares['joint'][2]:.4f}, motor = {shares['motor'][2]:.4f} }}",
        "",
        "[error]",
        _q("v_rule", "rule"),
        f"velocity_radps = {y_error:.3f}",
        f"time_s = {t_error:.4f}",
        "",
        "[check]",
        'what = "the dashed lines mark the trace maxima; the digitized maxima beside them"',
        f"dashed_joint_max_radps = {dashed['joint']:.3f}",
        f"digitized_joint_max_radps = {values['joint'].max():.3f}",
        f"dashed_motor_max_radps = {dashed['motor']:.3f}",
        f"digitized_motor_max_radps = {values['motor'].max():.3f}",
        "",
        "[stance]",
        toml_spans("fr_s", stance),
    ]
    formats = {
        "time_s": "%.3f",
        "fr_hip_joint_velocity_radps": "%.3f",
        "fr_hip_motor_velocity_radps": "%.3f",
        "fr_stance": "%d",
    }
    write(out_dir, "trot-optimized-fr-velocity", columns, formats, sidecar)


def _bands(image: np.ndarray, box: tuple[int, int, int, int]) -> list[tuple[int, int]]:
    """The bars' row ranges, top to bottom: rows where most of the box's columns are coloured."""
    top, bottom, left, right = box
    region = image[top + INSET_PX : bottom - INSET_PX + 1, left + INSET_PX : right - INSET_PX + 1]
    coloured = (_darkness_of_bar(region) > 0.05).mean(axis=1) > 0.5
    edges = np.flatnonzero(np.diff(np.concatenate([[0], coloured.astype(int), [0]])))
    bands = [(top + INSET_PX + a + 2, top + INSET_PX + b - 3) for a, b in zip(edges[::2], edges[1::2], strict=True)]
    if len(bands) != len(LEGS):
        raise SystemExit(f"digitize_figure: found {len(bands)} bars, expected {len(LEGS)}")
    return bands


def _darkness_of_bar(pixels: np.ndarray) -> np.ndarray:
    """1 - min(RGB) / max(RGB): 0 for white and greys, high for a saturated bar."""
    return 1.0 - pixels.min(axis=-1) / np.maximum(pixels.max(axis=-1), 1)


def footfall(figure: Path, out_dir: Path) -> None:
    image = read_rgb(figure)
    box = top, bottom, left, right = axis_box(image)
    bands = _bands(image, box)
    gaps = np.ones(bottom - top - 2 * INSET_PX + 1, dtype=bool)
    for a, b in bands:
        gaps[a - 4 - (top + INSET_PX) : b + 5 - (top + INSET_PX)] = False
    grey = darkness(image)[top + INSET_PX : bottom - INSET_PX + 1, left + INSET_PX : right - INSET_PX + 1][gaps]
    x = Axis.fit(FOOTFALL_X_TICKS, gridline_centres(grey.sum(axis=0), left + INSET_PX, len(FOOTFALL_X_TICKS)))
    time_s = sample_times()
    columns, spans, levels, colours = {"time_s": time_s}, {}, {}, {}
    for leg, (a, b) in zip(LEGS, bands, strict=True):
        bar = np.median(image[a : b + 1, left : right + 1], axis=0)
        level = _darkness_of_bar(bar)
        drawn = np.flatnonzero(level > 0.02)
        light, dark = np.percentile(level[drawn], [10, 90])
        first = left + drawn[0]
        edges = [
            (float(x.unit(first + i)), sign)
            for i, sign in crossings(level[drawn[0] : drawn[-1] + 1], 0.5 * (light + dark))
        ]
        # the bars start under the left spine, at the first tick (0 s)
        start_s, stop_s = 0.0, float(x.unit(left + drawn[-1] + 0.5))
        spans[leg] = intervals(edges, start_s, min(stop_s, DURATION_S), bool(level[drawn[0]] > 0.5 * (light + dark)))
        levels[leg] = (float(light), float(dark))
        dark_pixels = bar[drawn][level[drawn] > 0.5 * (light + dark)]
        colours[leg] = [int(v) for v in np.median(dark_pixels, axis=0)]
        columns[f"{leg}_stance"] = in_intervals(time_s, spans[leg]).astype(int)
    t_error = 0.5 / x.px_per_unit + x.residual_units()
    sidecar = [
        *header_lines(figure, "footfall"),
        "[figure]",
        _q("f_what", "what"),
        _q("f_caption", "caption"),
        "",
        "[calibration]",
        f"axis_box_px = {{ top = {top}, bottom = {bottom}, left = {left}, right = {right} }}",
        f"left_spine_s = {float(x.unit(left)):.4f}  # the box's left edge, read on the fit (the first tick says 0)",
        f"bar_rows_px = {{ {', '.join(f'{leg} = [{a}, {b}]' for leg, (a, b) in zip(LEGS, bands, strict=True))} }}",
        "",
        *x.toml("time", "s"),
        "[method]",
        _q("f_reading", "reading"),
        f"stance_colours_rgb = {{ {', '.join(f'{leg} = {colours[leg]}' for leg in LEGS)} }}",
        f"darkness_levels = {{ {', '.join(f'{leg} = [{levels[leg][0]:.3f}, {levels[leg][1]:.3f}]' for leg in LEGS)} }}",
        "",
        "[error]",
        _q("f_rule", "rule"),
        f"time_s = {t_error:.4f}",
        "",
        "[stance]",
        *(toml_spans(f"{leg}_s", spans[leg]) for leg in LEGS),
    ]
    formats = {name: "%.3f" if name == "time_s" else "%d" for name in columns}
    write(out_dir, "trot-optimized-footfall", columns, formats, sidecar)


KINDS = {"velocity": velocity, "footfall": footfall}


def main(argv: list[str]) -> int:
    if len(argv) not in (2, 3) or argv[0] not in KINDS:
        print(__doc__.split("\n\n")[1], file=sys.stderr)
        return 2
    figure = Path(argv[1])
    if not figure.is_file():
        print(f"digitize_figure: no figure {figure}", file=sys.stderr)
        return 2
    KINDS[argv[0]](figure, Path(argv[2]) if len(argv) == 3 else DEFAULT_OUT)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
