"""What every table of the CLI is made of: numbers, paths, headers, columns.

One rule for numbers (``fmt``: 3 significant digits), one for paths (``short_path``: relative
to the working directory where possible), one for headers (``label``: a name's unit suffix
shown as a unit), and one way to build a table that fits 80 characters: few columns by
default, ``--wide`` or ``--columns a,b,c`` for others (``pick_columns``), and cells that fold
instead of being cut with an ellipsis (``new_table``, ``add_column``).

A listing's cells and headers hold what a storage holds (study names, trial attributes), so
they are plain ``Text``, never read as rich markup (a study named ``loss[/]`` is shown as it
is), and a cell longer than ``MAX_CELL_CHARS`` (a path or a description: ``LONG_CELL_CHARS``)
is cut with an ellipsis (``plain``): a 10 MB attribute took ``trials`` 4 min and 69 MB of
output. ``--json`` gives every value whole.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from rich.table import Table
from rich.text import Text

from bertctl.errors import ConfigError

__all__ = [
    "LONG_CELL_CHARS",
    "MAX_CELL_CHARS",
    "Column",
    "add_column",
    "fmt",
    "label",
    "listing_table",
    "new_table",
    "pick_columns",
    "plain",
    "short_path",
]

MAX_CELL_CHARS = 80
LONG_CELL_CHARS = 4096  # PATH_MAX: a column of paths or descriptions folds them whole, up to this


_UNITS = {"_mps": "m/s", "_radps": "rad/s", "_nm_per_rad": "Nm/rad", "_hz": "Hz", "_m": "m", "_s": "s"}


def fmt(value: Any) -> str:
    """A number as every bertctl table shows it (``bertctl.core.stats.significant``: 3 significant
    digits, an em dash for a missing value); anything else as ``str``. ``--json`` gives full
    precision."""
    from bertctl.core.stats import significant  # numpy: loaded by the time a table is drawn

    return significant(value)


def short_path(path: str | Path | None) -> str:
    """A file path relative to the working directory where it lies below it (else with ``~``
    for the home folder); a SQLite URL as its file (what ``--storage`` takes); another URL
    with its password masked."""
    if path is None or path == "":
        return "—"
    text = str(path)
    if "://" in text:
        if not text.startswith("sqlite:///"):
            return re.sub(r"://([^:/@]+):[^@/]+@", r"://\1:***@", text)
        text = text.removeprefix("sqlite:///")
    target = Path(text)
    if not target.is_absolute():
        return text
    for base, prefix in ((Path.cwd(), ""), (Path.home(), "~/")):
        try:
            return prefix + str(target.relative_to(base))
        except ValueError:
            continue
    return text


def label(name: str) -> str:
    """A header for a field name: ``step_length_m`` -> ``step length (m)``."""
    for suffix, unit in _UNITS.items():
        if name.endswith(suffix) and len(name) > len(suffix):
            return f"{name.removesuffix(suffix).replace('_', ' ')} ({unit})"
    return name.replace("_", " ")


def plain(text: Any, max_chars: int = MAX_CELL_CHARS) -> Text:
    """Text shown as it is (no rich markup), cut to ``max_chars`` with an ellipsis."""
    text = str(text)
    return Text(text if len(text) <= max_chars else text[: max_chars - 1] + "…")


def new_table(title: str | None = None, **options: Any) -> Table:
    """A table whose title and cells wrap rather than being cut."""
    return Table(title=title, **options)


def add_column(table: Table, header: str | Text, justify: Literal["left", "right"] = "left", **options: Any) -> None:
    """A column that folds a cell (and its header) too long for its width: never an ellipsis."""
    table.add_column(header, justify=justify, overflow="fold", **options)


@dataclass(frozen=True)
class Column:
    """A column of a listing: ``key`` is the name ``--columns`` takes (a field of ``--json``),
    ``value`` reads the cell from a row, ``default`` says whether it shows without ``--wide``."""

    key: str
    header: str
    value: Callable[[dict[str, Any]], Any]
    default: bool = True
    justify: Literal["left", "right"] = "right"
    ratio: int | None = None  # a share of the width left over (for long text such as a description)
    max_chars: int = MAX_CELL_CHARS  # a longer cell is cut with an ellipsis (``plain``)


def pick_columns(
    columns: Sequence[Column],
    wide: bool,
    names: str | None,
    extra: Callable[[str], Column | None] | None = None,
) -> list[Column]:
    """The columns to show: the default ones, all with ``wide``, or the comma-separated
    ``names`` in their order (``extra`` builds a column for a name not in ``columns``).

    Raises:
        ConfigError: a name that is no column.
    """
    if not names:
        return [c for c in columns if wide or c.default]
    by_key = {c.key: c for c in columns}
    picked = []
    for name in (n.strip() for n in names.split(",") if n.strip()):
        column = by_key.get(name) or (extra(name) if extra else None)
        if column is None:
            raise ConfigError(f"--columns: unknown column {name!r}; choose from {', '.join(by_key)}")
        picked.append(column)
    return picked


def listing_table(title: str, columns: Iterable[Column], rows: Iterable[dict[str, Any]]) -> Table:
    """One row per item, one column per ``Column``, every cell through ``fmt`` and ``plain``."""
    table = new_table(title)
    columns = list(columns)
    for column in columns:
        add_column(table, plain(column.header), column.justify, ratio=column.ratio)
    for row in rows:
        table.add_row(*(plain(fmt(column.value(row)), column.max_chars) for column in columns))
    return table
