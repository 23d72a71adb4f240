"""Where bertctl finds its data: the robot model and the study files."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["default_urdf_path", "project_root", "studies_dir"]


def project_root() -> Path:
    """The checkout bertctl runs from (``BERTCTL_HOME`` overrides it)."""
    env = os.environ.get("BERTCTL_HOME")
    return Path(env) if env else Path(__file__).resolve().parents[2]


def default_urdf_path() -> Path:
    """``urdf/bert.urdf`` of the project."""
    return project_root() / "urdf" / "bert.urdf"


def studies_dir() -> Path:
    """``studies/`` of the project: one TOML file per gait, and the study databases."""
    return project_root() / "studies"
