"""The machine line every benchmark prints first (CPU model, cores, Python), so that figures
from different machines are not compared by mistake."""

from __future__ import annotations

import os
import platform

__all__ = ["machine_line"]


def machine_line() -> str:
    """``"<CPU model>, <N> cores, Python <version>"``, from ``/proc/cpuinfo`` where it exists."""
    cpu = platform.processor() or "unknown CPU"
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as handle:
            cpu = next(line.split(":", 1)[1].strip() for line in handle if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}"
