"""The house rules, checked on the source: wings import downward only, no command module imports
another, no import cycle, a light core, no module over 400 lines (docs/architecture.md).

Every ``import`` statement counts, at the top of a module or inside a function: a lazy import
still makes the importer depend on what it imports.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "bertctl"
# Anyone may import these: BertctlError and its exit codes, the lazy exports, ``__version__``.
FOUNDATION = frozenset({"bertctl", "bertctl.errors", "bertctl._lazy"})
WINGS = ("core", "hardware", "robot", "study", "optimize", "calibrate", "rl", "report", "testing", "cli")
# What each wing may import besides itself and the foundation: the wings below it
# (core < hardware < robot < study < optimize < calibrate, optimize | rl < report < cli; testing
# sits beside study, above robot). optimize and rl are siblings: neither imports the other;
# calibrate reuses optimize's seeding; both run trials through study.trial_workers.
ALLOWED: dict[str, frozenset[str]] = {
    "core": frozenset(),
    "hardware": frozenset({"core"}),
    "robot": frozenset({"core", "hardware"}),
    "testing": frozenset({"core", "hardware", "robot"}),
    "study": frozenset({"core", "hardware", "robot"}),
    "optimize": frozenset({"core", "hardware", "robot", "study"}),
    "calibrate": frozenset({"core", "hardware", "robot", "study", "optimize"}),
    "rl": frozenset({"core", "hardware", "robot", "study"}),
    "report": frozenset({"core", "hardware", "robot", "study", "rl", "calibrate"}),
    "cli": frozenset(WINGS),
}
HEAVY = ("pybullet", "torch", "stable_baselines3", "sb3_contrib", "optuna", "sqlalchemy", "gymnasium", "matplotlib")
MAX_LINES = 400


@dataclass(frozen=True)
class Import:
    """One import statement's target, resolved to a module name (``from a.b import c`` is
    ``a.b.c`` where that is a module or a lazily exported name of package ``a.b``)."""

    importer: str
    target: str
    line: int


def modules_of(root: Path, package: str = PACKAGE) -> dict[str, Path]:
    """Every module of ``package`` under ``root``: dotted name -> file."""
    found = {}
    for path in sorted((root / package).rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        found[".".join(parts)] = path
    return found


def _lazy_exports(tree: ast.Module, package: str) -> dict[str, str]:
    """A package's ``_EXPORTS = {name: module}`` literal, as name -> dotted module."""
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "_EXPORTS" for t in node.targets):
            try:
                exports = ast.literal_eval(node.value)
            except ValueError:
                return {}
            return {name: f"{package}.{module}" for name, module in exports.items()}
    return {}


def imports_of(root: Path, package: str = PACKAGE) -> list[Import]:
    """Every import statement in the package that names one of its modules, resolved."""
    modules = modules_of(root, package)
    trees = {name: ast.parse(path.read_text(), str(path)) for name, path in modules.items()}
    exports = {name: _lazy_exports(tree, name) for name, tree in trees.items() if modules[name].name == "__init__.py"}
    found = []
    for name, tree in trees.items():
        is_package = modules[name].name == "__init__.py"
        for node in ast.walk(tree):
            for target in _targets(node, name, is_package, modules, exports):
                if target == package or target.startswith(f"{package}."):
                    found.append(Import(name, target, node.lineno))
    return found


def _targets(
    node: ast.AST, module: str, is_package: bool, modules: dict[str, Path], exports: dict[str, dict[str, str]]
) -> Iterator[str]:
    if isinstance(node, ast.Import):
        yield from (alias.name for alias in node.names)
    elif isinstance(node, ast.ImportFrom):
        base = node.module or ""
        if node.level:  # relative: from .x import y
            anchor = module.split(".") if is_package else module.split(".")[:-1]
            anchor = anchor[: len(anchor) - node.level + 1]
            base = ".".join([*anchor, base] if base else anchor)
        for alias in node.names:
            full = f"{base}.{alias.name}"
            yield full if full in modules else exports.get(base, {}).get(alias.name, base)


def heavy_imports_of(root: Path, package: str = PACKAGE) -> list[Import]:
    """Every import of a heavy library (``HEAVY``) anywhere in the package."""
    found = []
    for name, path in modules_of(root, package).items():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                targets = [node.module]
            else:
                continue
            found += [Import(name, t, node.lineno) for t in targets if t.split(".")[0] in HEAVY]
    return found


def wing_of(module: str) -> str:
    """The wing a module belongs to: ``foundation``, one of ``WINGS``, or ``cli`` for
    ``bertctl.__main__`` (the CLI's ``python -m`` face)."""
    if module in FOUNDATION:
        return "foundation"
    if module == f"{PACKAGE}.__main__":
        return "cli"
    parts = module.split(".")
    if len(parts) >= 2 and parts[1] in WINGS:
        return parts[1]
    raise AssertionError(f"{module} belongs to no wing: move it into one, or add it to the foundation")


def wing_violations(root: Path, package: str = PACKAGE) -> list[str]:
    """Upward and sideways imports between wings (the foundation imports only the foundation)."""
    found = []
    for imp in imports_of(root, package):
        importer, target = wing_of(imp.importer), wing_of(imp.target)
        allowed = {"foundation"} if importer == "foundation" else {"foundation", importer, *ALLOWED[importer]}
        if target not in allowed:
            found.append(f"{imp.importer}:{imp.line} ({importer}) imports {imp.target} ({target})")
    return found


def is_command_module(module: str) -> bool:
    """A CLI command group: ``bertctl/cli/*_commands.py``."""
    parts = module.split(".")
    return len(parts) == 3 and parts[1] == "cli" and parts[2].endswith("_commands")


def command_violations(root: Path, package: str = PACKAGE) -> list[str]:
    """Command modules that import another command module."""
    return [
        f"{imp.importer}:{imp.line} imports {imp.target}"
        for imp in imports_of(root, package)
        if is_command_module(imp.importer) and is_command_module(imp.target) and imp.importer != imp.target
    ]


def import_cycles(root: Path, package: str = PACKAGE) -> list[list[str]]:
    """The package's import cycles: each strongly connected set of modules, sorted (Tarjan)."""
    graph: dict[str, set[str]] = {name: set() for name in modules_of(root, package)}
    for imp in imports_of(root, package):
        if imp.target in graph and imp.target != imp.importer:
            graph[imp.importer].add(imp.target)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        for other in sorted(graph[node]):
            if other not in index:
                visit(other)
                low[node] = min(low[node], low[other])
            elif other in stack:
                low[node] = min(low[node], index[other])
        if low[node] == index[node]:
            members = []
            while (member := stack.pop()) != node:
                members.append(member)
            if members:
                cycles.append(sorted([node, *members]))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return sorted(cycles)


def core_heavy_violations(root: Path, package: str = PACKAGE) -> list[str]:
    """Heavy libraries imported by the core (or the foundation)."""
    return [
        f"{imp.importer}:{imp.line} imports {imp.target}"
        for imp in heavy_imports_of(root, package)
        if wing_of(imp.importer) in ("core", "foundation")
    ]


def long_modules(root: Path, package: str = PACKAGE, limit: int = MAX_LINES) -> list[str]:
    """Modules longer than ``limit`` lines."""
    lengths = {name: len(path.read_text().splitlines()) for name, path in modules_of(root, package).items()}
    return [f"{name}: {n} lines" for name, n in sorted(lengths.items()) if n > limit]


# -- the rules, on bertctl ---------------------------------------------------------------------
def _listed(found: list) -> str:
    return "\n".join(map(str, found))


def test_wings_import_downward_only() -> None:
    found = wing_violations(ROOT)
    assert not found, _listed(found)


def test_no_command_module_imports_another() -> None:
    found = command_violations(ROOT)
    assert not found, _listed(found)


def test_no_import_cycles() -> None:
    found = import_cycles(ROOT)
    assert not found, _listed(found)


def test_the_core_imports_no_heavy_library() -> None:
    """Statically: no import statement of the core names a heavy library (tests/test_core_imports.py
    checks the same in a fresh interpreter)."""
    found = core_heavy_violations(ROOT)
    assert not found, _listed(found)


def test_no_module_is_over_400_lines() -> None:
    found = long_modules(ROOT)
    assert not found, _listed(found)


def test_every_module_belongs_to_a_wing() -> None:
    for module in modules_of(ROOT):
        wing_of(module)


# -- the checker catches what it should ----------------------------------------------------------
def _write(root: Path, files: dict[str, str]) -> Path:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root


@pytest.fixture
def planted(tmp_path: Path) -> Path:
    """A small ``bertctl`` with one violation of each rule, and allowed imports beside them."""
    return _write(
        tmp_path,
        {
            "bertctl/__init__.py": "__version__ = '0'\n",
            "bertctl/errors.py": "class BertctlError(Exception): ...\n",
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
            "bertctl/optimize/__init__.py": "",
            "bertctl/optimize/optimizer.py": "import bertctl.rl.training\n",
            "bertctl/rl/__init__.py": "",
            "bertctl/rl/training.py": "from ..robot import trial\n",
            "bertctl/cli/__init__.py": "",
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
    assert long_modules(planted) == [f"bertctl.cli.render: {MAX_LINES + 1} lines"]


def test_imports_resolve_lazy_exports_and_relative_imports(planted: Path) -> None:
    targets = {(i.importer, i.target) for i in imports_of(planted)}
    assert ("bertctl.robot.trial", "bertctl.core.cpg") in targets  # through core's _EXPORTS
    assert ("bertctl.rl.training", "bertctl.robot.trial") in targets  # from ..robot import trial
    assert ("bertctl.core.b", "bertctl.core.a") in targets  # from . import a
    assert ("bertctl.robot.trial", "bertctl") in targets  # the foundation
