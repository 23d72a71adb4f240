"""The pure-numpy core and the CLI entry point import without pybullet or torch."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# Every module of the core (found on disk, so a new one is checked too), the foundation, and
# the fake backend, which must run where no simulator is installed.
CORE_MODULES = (
    "bertctl.errors",
    "bertctl.core",
    *sorted(f"bertctl.core.{p.stem}" for p in (ROOT / "bertctl" / "core").glob("*.py") if p.stem != "__init__"),
    "bertctl.robot.fake_backend",
    "bertctl.testing",
)
HEAVY = ("pybullet", "torch")
# What the core may never load (tests/test_architecture.py checks its import statements too).
CORE_FORBIDDEN = (*HEAVY, "stable_baselines3", "sb3_contrib", "optuna", "sqlalchemy", "gymnasium", "matplotlib")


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
    """Importing every core module (and the fake backend) loads no simulator, learning,
    database or plotting library."""
    assert len(CORE_MODULES) > 10
    assert loaded_after_import(CORE_MODULES, watch=CORE_FORBIDDEN) == []


def test_cli_does_not_import_pybullet_or_torch() -> None:
    """Importing bertctl.cli.app (what `bertctl --help` does) loads neither pybullet nor torch."""
    assert loaded_after_import(("bertctl.cli.app",)) == []
