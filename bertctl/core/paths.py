"""Where bertctl finds its data (the robot model and the study files), and whether it can write
an output file where it is asked to."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from bertctl.errors import ConfigError

__all__ = ["check_output_file", "default_urdf_path", "project_root", "studies_dir"]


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


def check_output_file(path: Path, flag: str) -> None:
    """Refuse, before any work, an output file that could not be written: a folder, a file in a
    missing folder, or in a folder where no file can be created (a read-only filesystem, no
    permission). The probe is an unnamed temporary file (``O_TMPFILE`` where the system has it):
    nothing is left behind.

    Raises:
        ConfigError: ``flag`` and ``path``, and why.
    """
    path = Path(path)
    if path.is_dir() or not path.parent.is_dir():
        raise ConfigError(f"{flag} {path}: give a file in an existing folder")
    try:
        with tempfile.TemporaryFile(dir=path.parent):
            pass
    except OSError as exc:
        raise ConfigError(f"{flag} {path}: cannot write in {path.parent}: {exc.strerror or exc}") from None
