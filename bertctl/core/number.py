"""What a configuration file's number must be: an int or a float, not a bool, finite as a float."""

from __future__ import annotations

import math
from typing import Any

__all__ = ["is_finite_number"]


def is_finite_number(value: Any) -> bool:
    """Whether ``value`` is an int or float (a bool is neither) that is finite as a float.

    A TOML integer too large for a float (``10**400``) is not: ``math.isfinite`` would raise
    ``OverflowError`` on it instead of answering.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:
        return False
