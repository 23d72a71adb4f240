"""Where the CLI writes: the two consoles, JSON on stdout, and ``show`` (JSON or a table)."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from typing import Any

from rich.console import Console
from rich.table import Table

__all__ = ["json_safe", "print_json", "show", "stderr", "stdout"]

stdout = Console()
stderr = Console(stderr=True)


def json_safe(value: Any) -> Any:
    """NaN and infinities are not JSON: write them as null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value


def print_json(data: Any) -> None:
    """``data`` as one line of JSON on stdout, and nothing else there."""
    print(json.dumps(json_safe(data)))


def show(data: Any, table: Callable[[Any], Table], as_json: bool, to_stderr: bool = False) -> None:
    """``data`` as JSON on stdout, or as ``table(data)`` on stdout (stderr with ``to_stderr``)."""
    if as_json:
        print_json(data)
    else:
        (stderr if to_stderr else stdout).print(table(data))
