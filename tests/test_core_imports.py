"""The pure-numpy core and the CLI entry point import without pybullet or torch."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CORE_MODULES = (
    "bertctl.core.actuator",
    "bertctl.core.config",
    "bertctl.core.controller",
    "bertctl.core.cpg",
    "bertctl.errors",
    "bertctl.core.gaits",
    "bertctl.core.kinematics",
    "bertctl.core.metrics",
    "bertctl.core.noise",
    "bertctl.core.paths",
    "bertctl.core.rewards",
    "bertctl.core.sensors",
)
HEAVY = ("pybullet", "torch")


def loaded_after_import(modules: tuple[str, ...], watch: tuple[str, ...] = HEAVY) -> list[str]:
    """Import ``modules`` in a fresh interpreter and return those of ``watch`` it loaded."""
    code = (
        "import importlib, sys\n"
        f"for name in {list(modules)!r}:\n"
        "    importlib.import_module(name)\n"
        f"print(','.join(m for m in {list(watch)!r} if m in sys.modules))\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60, check=False
    )
    assert result.returncode == 0, result.stderr
    return [m for m in result.stdout.strip().split(",") if m]


def test_probe_detects_loaded_modules() -> None:
    """The probe itself works: a module pulled in by an import is reported (numpy by bertctl.core.cpg)."""
    assert loaded_after_import(("bertctl.core.cpg",), watch=("numpy", "tomllib")) == ["numpy"]


def test_core_modules_do_not_import_pybullet_or_torch() -> None:
    """Importing every core module loads neither pybullet nor torch."""
    assert loaded_after_import(CORE_MODULES) == []


def test_cli_does_not_import_pybullet_or_torch() -> None:
    """Importing bertctl.cli.app (what `bertctl --help` does) loads neither pybullet nor torch."""
    assert loaded_after_import(("bertctl.cli.app",)) == []
