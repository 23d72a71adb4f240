"""tests/test_architecture.py's checker catches what it should: on small planted ``bertctl``
trees (tmp_path), each rule's violation, and each way of hiding an import from it."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from bertctl._wings import WINGS, may_import
from tests.test_architecture import (
    MAX_LINES,
    command_violations,
    core_heavy_violations,
    import_cycles,
    import_layers,
    imports_of,
    long_modules,
    unchecked_imports,
    wing_violations,
)


def _write(root: Path, files: dict[str, str]) -> Path:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root


# The frame every planted tree shares: the foundation and one module per wing used below.
FRAME = {
    "bertctl/__init__.py": "__version__ = '0'\n",
    "bertctl/errors.py": "class BertctlError(Exception): ...\n",
    "bertctl/_lazy.py": (
        "import importlib\n\ndef lazy_exports(package, exports):\n"
        "    return lambda name: importlib.import_module(f'{package}.{exports[name]}'), None\n"
    ),
    "bertctl/core/__init__.py": "",
    "bertctl/core/cpg.py": "x = 1\n",
    "bertctl/optimize/__init__.py": "",
    "bertctl/rl/__init__.py": "",
    "bertctl/rl/training.py": "import torch\n",
    "bertctl/cli/__init__.py": "",
    "bertctl/cli/app.py": "main = None\n",
}


@pytest.fixture
def planted(tmp_path: Path) -> Path:
    """A small ``bertctl`` with one violation of each rule, and allowed imports beside them."""
    return _write(
        tmp_path,
        {
            **FRAME,
            "bertctl/core/__init__.py": "_EXPORTS = {'step': 'cpg'}\n",
            "bertctl/core/cpg.py": (
                "import numpy\nfrom bertctl.errors import BertctlError\n\n"
                "def step():\n    from bertctl.robot.backend import Backend  # upward, inside a function\n"
            ),
            "bertctl/core/noise.py": "def draw():\n    import torch\n",
            "bertctl/core/a.py": "from bertctl.core import b\n",
            "bertctl/core/b.py": "from . import a\n",
            "bertctl/robot/__init__.py": "",
            "bertctl/robot/backend.py": "class Backend: ...\n",
            "bertctl/robot/trial.py": "from bertctl.core import step\nfrom bertctl import __version__\n",
            "bertctl/optimize/optimizer.py": "import bertctl.rl.training\n",
            "bertctl/rl/training.py": "from ..robot import trial\n",
            "bertctl/cli/gait_commands.py": "from bertctl.cli import study_commands\nfrom bertctl.cli import render\n",
            "bertctl/cli/study_commands.py": "from bertctl.optimize.optimizer import x\n",
            "bertctl/cli/render.py": "x = 1\n" * (MAX_LINES + 1),
        },
    )


def test_the_checker_fails_on_planted_violations(planted: Path) -> None:
    assert wing_violations(planted) == [
        "bertctl.core.cpg:5 (core) imports bertctl.robot.backend (robot)",
        "bertctl.optimize.optimizer:1 (optimize) imports bertctl.rl.training (rl)",
    ]
    assert command_violations(planted) == ["bertctl.cli.gait_commands:1 imports bertctl.cli.study_commands"]
    assert import_cycles(planted) == [["bertctl.core.a", "bertctl.core.b"]]
    assert core_heavy_violations(planted) == ["bertctl.core.noise:2 imports torch"]
    assert long_modules(planted) == [f"bertctl/cli/render.py: {MAX_LINES + 1} lines"]
    assert unchecked_imports(planted) == []  # the planted _lazy.py is the allowed dynamic importer


def test_imports_resolve_lazy_exports_and_relative_imports(planted: Path) -> None:
    targets = {(i.importer, i.target) for i in imports_of(planted)}
    assert ("bertctl.robot.trial", "bertctl.core.cpg") in targets  # through core's _EXPORTS
    assert ("bertctl.rl.training", "bertctl.robot.trial") in targets  # from ..robot import trial
    assert ("bertctl.core.b", "bertctl.core.a") in targets  # from . import a
    assert ("bertctl.robot.trial", "bertctl") in targets  # the foundation


# -- ways of hiding an import: each is caught ----------------------------------------------------
Check = Callable[[Path], list[str]]
TRICKS: list[tuple[str, str, Check, list[str]]] = [
    (
        "import_module",
        "import importlib\n\ndef run():\n    importlib.import_module('bertctl.cli.app')\n",
        wing_violations,
        ["bertctl.core.trick:4 (core) imports bertctl.cli.app (cli) by import_module"],
    ),
    (
        "__import__ of a heavy library",
        "def run():\n    return __import__('torch')\n",
        core_heavy_violations,
        ["bertctl.core.trick:2 imports torch by __import__"],
    ),
    (
        "__import__ with a fromlist",
        "cli = __import__('bertctl.cli', fromlist=['app'])\n",
        wing_violations,
        [
            "bertctl.core.trick:1 (core) imports bertctl.cli (cli) by __import__",
            "bertctl.core.trick:1 (core) imports bertctl.cli.app (cli) by __import__",
        ],
    ),
    (
        "find_spec",
        "import importlib.util\n\nHAS_CLI = importlib.util.find_spec('bertctl.cli') is not None\n",
        wing_violations,
        ["bertctl.core.trick:3 (core) imports bertctl.cli (cli) by find_spec"],
    ),
    (
        "an aliased import function",
        "from importlib import import_module as load\n\nload('bertctl.rl.training')\n",
        wing_violations,
        ["bertctl.core.trick:3 (core) imports bertctl.rl.training (rl) by import_module"],
    ),
    (
        "a relative name",
        "import importlib\n\napp = importlib.import_module('.app', package='bertctl.cli')\n",
        wing_violations,
        ["bertctl.core.trick:3 (core) imports bertctl.cli.app (cli) by import_module"],
    ),
    (
        "the lazy loader pointed at another wing",
        "from bertctl._lazy import lazy_exports\n\n__getattr__, _ = lazy_exports('bertctl.cli', {'main': 'app'})\n",
        wing_violations,
        ["bertctl.core.trick:3 (core) imports bertctl.cli.app (cli) by lazy_exports"],
    ),
    (
        "pkgutil.resolve_name",
        "import pkgutil\n\nmain = pkgutil.resolve_name('bertctl.cli.app:main')\n",
        wing_violations,
        ["bertctl.core.trick:3 (core) imports bertctl.cli.app (cli) by resolve_name"],
    ),
    (
        "an entry point string",
        "ENTRY = {'console_scripts': ['bertctl = bertctl.cli.app:main']}\nMAIN = 'bertctl.cli.app:main'\n",
        wing_violations,
        ["bertctl.core.trick:2 (core) imports bertctl.cli.app (cli) by string"],
    ),
    (
        "a name in a variable",
        "import importlib\n\nTARGET = 'bertctl.cli.app'\nimportlib.import_module(TARGET)\n",
        wing_violations,
        ["bertctl.core.trick:3 (core) imports bertctl.cli.app (cli) by string"],
    ),
    (
        "a name joined from pieces",
        "import importlib\n\nimportlib.import_module('bertctl.' + 'cli' + f'.app')\n",
        wing_violations,
        ["bertctl.core.trick:3 (core) imports bertctl.cli.app (cli) by import_module"],
    ),
    (
        "a module run in a subprocess",
        "import sys\n\nCOMMAND = (sys.executable, '-m', 'bertctl.cli.app')\n",
        wing_violations,
        ["bertctl.core.trick:3 (core) imports bertctl.cli.app (cli) by string"],
    ),
    (
        "a heavy library named in a table",
        "LIBRARIES = {'plots': 'matplotlib.pyplot'}\n",
        core_heavy_violations,
        ["bertctl.core.trick:1 imports matplotlib.pyplot by string"],
    ),
    (
        "a computed name",
        "import importlib\n\ndef load(wing):\n    return importlib.import_module(f'bertctl.{wing}')\n",
        unchecked_imports,
        ["bertctl.core.trick:4 import_module(f'bertctl.{wing}')"],
    ),
    (
        "exec",
        "exec('import torch')\n",
        unchecked_imports,
        ["bertctl.core.trick:1 exec(...)"],
    ),
]


@pytest.mark.parametrize(("code", "check", "expected"), [t[1:] for t in TRICKS], ids=[t[0] for t in TRICKS])
def test_a_hidden_import_is_caught(tmp_path: Path, code: str, check: Check, expected: list[str]) -> None:
    root = _write(tmp_path, {**FRAME, "bertctl/core/trick.py": code})
    assert check(root) == expected


def test_the_foundations_lazy_exports_count_as_its_imports(tmp_path: Path) -> None:
    """``bertctl/__init__.py`` exporting the CLI lazily makes the foundation import the CLI."""
    init = "from bertctl._lazy import lazy_exports\n\n_EXPORTS = {'main': 'cli.app'}\n"
    root = _write(
        tmp_path, {**FRAME, "bertctl/__init__.py": init + "__getattr__, _ = lazy_exports(__name__, _EXPORTS)\n"}
    )
    assert wing_violations(root) == ["bertctl:4 (foundation) imports bertctl.cli.app (cli) by lazy_exports"]


def test_allowed_references_pass(tmp_path: Path) -> None:
    """A wing's own module imported by name, a heavy library named where it may be, a string
    that names no module, and a dynamic import of an allowed importer: no finding."""
    files = {
        **FRAME,
        "bertctl/core/own.py": "import importlib\n\nimportlib.import_module('bertctl.core.cpg')\nDB = 'bertctl.db'\n",
        "bertctl/rl/learners.py": (
            "import importlib\n\nLIBRARY = 'torch'\n\ndef load(m):\n    return importlib.import_module(m)\n"
        ),
    }
    root = _write(tmp_path, files)
    assert (wing_violations(root), core_heavy_violations(root), unchecked_imports(root)) == ([], [], [])


def test_a_dynamic_import_counts_toward_cycles(tmp_path: Path) -> None:
    files = {
        **FRAME,
        "bertctl/core/a.py": "import importlib\n\ndef f():\n    importlib.import_module('bertctl.core.b')\n",
        "bertctl/core/b.py": "import bertctl.core.a\n",
    }
    assert import_cycles(_write(tmp_path, files)) == [["bertctl.core.a", "bertctl.core.b"]]


# -- the wing table -------------------------------------------------------------------------------
def test_each_wing_stands_only_on_wings_listed_before_it() -> None:
    """The table reads bottom to top, and no wing lies beneath itself."""
    order = [wing for wing, _ in WINGS]
    assert len(set(order)) == len(order)
    for index, (wing, below) in enumerate(WINGS):
        assert set(below) <= set(order[:index]), wing
        assert wing not in may_import(wing)


def test_may_import_follows_the_wings_beneath() -> None:
    assert may_import("core") == frozenset()
    assert may_import("calibrate") == {"optimize", "study", "robot", "hardware", "core"}
    assert may_import("rl") == {"study", "robot", "hardware", "core"}  # neither optimize nor testing
    assert may_import("cli") == {wing for wing, _ in WINGS} - {"cli"}


def test_import_layers_count_the_longest_chain(planted: Path) -> None:
    """cli -> optimize -> rl -> robot -> core in the planted tree (the optimize -> rl import is
    sideways, but a link of the chain all the same)."""
    assert import_layers(planted) == 5
