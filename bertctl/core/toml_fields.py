"""Typed reads of a parsed TOML table's fields, each raising ``ConfigError`` that says where.

``where`` is the place a reader finds the field at (``[calibration] seeds``,
``[[target]] #2 weight``); the caller adds the file's name. Pure.
"""

from __future__ import annotations

from typing import Any

from bertctl.core.number import is_finite_number
from bertctl.errors import ConfigError

__all__ = ["check_known_keys", "number_field", "positive_field", "string_field", "table_field"]


def check_known_keys(table: dict[str, Any], allowed: set[str], where: str) -> None:
    """Raise on the first key of ``table`` (sorted) that is not in ``allowed``."""
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r}; known: {', '.join(sorted(allowed))}")


def table_field(value: Any, where: str) -> dict[str, Any]:
    """``value`` if it is a table."""
    if not isinstance(value, dict):
        raise ConfigError(f"{where} must be a table")
    return value


def string_field(value: Any, where: str) -> str:
    """``value`` if it is a string."""
    if not isinstance(value, str):
        raise ConfigError(f"{where} must be a string, got {value!r}")
    return value


def number_field(value: Any, where: str) -> float:
    """``value`` as a float, if it is a finite int or float (not a bool)."""
    if not is_finite_number(value):
        raise ConfigError(f"{where} must be a finite number, got {value!r}")
    return float(value)


def positive_field(value: Any, where: str) -> float:
    """``value`` as a float, if it is a finite number above 0."""
    number = number_field(value, where)
    if number <= 0:
        raise ConfigError(f"{where} must be above 0, got {number:g}")
    return number
