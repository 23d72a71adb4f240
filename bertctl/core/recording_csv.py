"""Recordings as CSV: a lab's log, or a figure digitized (``studies/calibration/robot/``), read
into the same trajectory mapping a simulated trial records.

The file: ``#`` comment lines, a header row of column names, then one row of numbers per sample.
``time_s`` is required and must increase row by row. Signal columns name their joint or leg:
``{leg}_{joint}_joint_velocity_radps`` and ``{leg}_{joint}_motor_velocity_radps`` (leg ``fr``,
``fl``, ``hr``, ``hl``; joint ``hip`` or ``knee``) fill that column of ``joint_velocity_radps`` /
``motor_velocity_radps`` (N, 8) in bertctl's joint order, ``{leg}_stance`` (0 or 1) that leg's
column of ``foot_stance`` (N, 4); columns the file lacks are NaN, so a feature that reads one
refuses the recording. Any other column name is refused. Pure.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from bertctl.errors import ConfigError

__all__ = ["MAX_CSV_BYTES", "load_csv_recording", "parse_csv_recording"]

MAX_CSV_BYTES = 16 * 1024 * 1024
_LEGS = ("fr", "fl", "hr", "hl")
_JOINTS = ("hip", "knee")


def _columns() -> dict[str, tuple[str, int, int]]:
    """column name -> (series, its width, column index)."""
    known: dict[str, tuple[str, int, int]] = {}
    for leg_index, leg in enumerate(_LEGS):
        known[f"{leg}_stance"] = ("foot_stance", 4, leg_index)
        for joint_index, joint in enumerate(_JOINTS):
            for signal in ("joint_velocity_radps", "motor_velocity_radps"):
                known[f"{leg}_{joint}_{signal}"] = (signal, 8, 2 * leg_index + joint_index)
    return known


KNOWN_COLUMNS = _columns()


def load_csv_recording(path: Path) -> dict[str, np.ndarray]:
    """The trajectory in a CSV recording.

    Raises:
        ConfigError: no such file, too large, not UTF-8 text, or any check of ``parse_csv_recording``.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"no recording {path}")
    if path.stat().st_size > MAX_CSV_BYTES:
        raise ConfigError(f"{path}: larger than {MAX_CSV_BYTES // (1024 * 1024)} MiB, not a recording")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not a readable CSV recording ({exc})") from None
    try:
        return parse_csv_recording(text)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def parse_csv_recording(text: str) -> dict[str, np.ndarray]:
    """A CSV recording's text as a trajectory (see the module's docstring).

    Raises:
        ConfigError: no header or no time_s, an unknown or repeated column, a row of another
            width, a value that is not a finite number, a stance that is not 0 or 1, fewer than
            two rows, or a time that does not increase.
    """
    lines = [(n, line.strip()) for n, line in enumerate(text.splitlines(), 1)]
    lines = [(n, line) for n, line in lines if line and not line.startswith("#")]
    if not lines:
        raise ConfigError("no header row (the column names)")
    names = [name.strip() for name in lines[0][1].split(",")]
    _check_names(names)
    rows = [_row(n, line, len(names)) for n, line in lines[1:]]
    if len(rows) < 2:
        raise ConfigError("fewer than two samples")
    table = np.array(rows)
    time_s = table[:, names.index("time_s")]
    backwards = np.flatnonzero(np.diff(time_s) <= 0)
    if len(backwards):
        raise ConfigError(f"time_s does not increase at row {backwards[0] + 2} ({time_s[backwards[0] + 1]:g} s)")
    trajectory = {"time_s": time_s}
    for column, name in enumerate(names):
        if name == "time_s":
            continue
        series, width, index = KNOWN_COLUMNS[name]
        values = table[:, column]
        if series == "foot_stance" and not np.isin(values, (0.0, 1.0)).all():
            raise ConfigError(f"{name} must be 0 or 1 in every row")
        trajectory.setdefault(series, np.full((len(table), width), np.nan))[:, index] = values
    return trajectory


def _check_names(names: list[str]) -> None:
    if "time_s" not in names:
        raise ConfigError("no time_s column")
    for name in names:
        if name != "time_s" and name not in KNOWN_COLUMNS:
            raise ConfigError(
                f"unknown column {name!r} (known: time_s, {{leg}}_stance, {{leg}}_{{joint}}_joint_velocity_radps, ...)"
            )
        if names.count(name) > 1:
            raise ConfigError(f"column {name!r} appears twice")


def _row(number: int, line: str, width: int) -> list[float]:
    fields = line.split(",")
    if len(fields) != width:
        raise ConfigError(f"line {number}: {len(fields)} fields, the header names {width}")
    try:
        values = [float(field) for field in fields]
    except ValueError:
        raise ConfigError(f"line {number}: not a row of numbers") from None
    if not all(math.isfinite(v) for v in values):
        raise ConfigError(f"line {number}: a value that is not a finite number")
    return values
