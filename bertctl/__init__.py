"""bertctl: learning legged locomotion on DLR's elastic quadruped bert.

Heavy dependencies (pybullet, torch) are imported lazily by the modules that need them, and so is
``__version__``: importlib.metadata takes 0.07-0.09 s to import, a quarter of ``bertctl --help``.
"""

from __future__ import annotations

from typing import Any

__all__ = ["__version__"]


def __getattr__(name: str) -> Any:
    """``__version__``, the installed distribution's, looked up on first use."""
    if name != "__version__":
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from importlib.metadata import PackageNotFoundError, version

    try:
        found = version("bertctl")
    except PackageNotFoundError:  # running from a checkout that was never installed
        found = "0.0.0+unknown"
    globals()["__version__"] = found
    return found
