"""The research beside the product, not inside it (docs/architecture.md; issue 26, item 4).

- No product file (the package, the studies, the models) names a path under ``research/`` or
  the old ``docs/results/``: the product never reads an analysis or its results.
- Benchmarks and analyses reach bertctl through its public face: no ``x._name`` attribute, no
  ``getattr(x, "_name")``, no ``from m import _name`` in ``bench/`` or ``research/``. A knob an
  analysis needs is a public method or property of the model or the backend
  (``PyBulletSim.world``).
- A benchmark imports no analysis: nothing in ``bench/`` imports a ``research/`` script.
"""

from __future__ import annotations

import ast
import re
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PRODUCT = ("bertctl", "studies", "models")  # what users run, and the data it reads
SCRIPTS = ("bench", "research")
RESEARCH_PATH = re.compile(r"research/|docs/results/")
TEXT_SUFFIXES = frozenset({".py", ".toml", ".json", ".md", ".txt", ".csv", ".yaml", ".yml", ".cfg", ".ini"})


def _files(root: Path, folders: tuple[str, ...], suffixes: frozenset[str]) -> Iterator[Path]:
    for folder in folders:
        for path in sorted((root / folder).rglob("*")):
            if path.is_file() and path.suffix in suffixes and "__pycache__" not in path.parts:
                yield path


def product_reads_of_research(root: Path) -> list[str]:
    """``file:line`` of every product line that names a path under ``research/`` or ``docs/results/``."""
    found = []
    for path in _files(root, PRODUCT, TEXT_SUFFIXES):
        for number, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
            if RESEARCH_PATH.search(line):
                found.append(f"{path.relative_to(root).as_posix()}:{number}")
    return found


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def private_reaches(root: Path) -> list[str]:
    """``file:line what`` for every reach into a private name in the bench and research scripts."""
    found: list[tuple[str, int, str]] = []
    for path in _files(root, SCRIPTS, frozenset({".py"})):
        where = path.relative_to(root).as_posix()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if isinstance(node, ast.Attribute) and _private(node.attr):
                found.append((where, node.lineno, ast.unparse(node)))
            elif isinstance(node, ast.ImportFrom):
                names = [a.name for a in node.names if _private(a.name)]
                found += [(where, node.lineno, f"from {node.module} import {n}") for n in names]
            elif (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Name)
                and node.func.id in {"getattr", "setattr", "hasattr"}
                and len(node.args) > 1
                and isinstance(node.args[1], ast.Constant)
                and isinstance(node.args[1].value, str)
                and _private(node.args[1].value)
            ):
                found.append((where, node.lineno, ast.unparse(node)))
    return [f"{where}:{line} {what}" for where, line, what in sorted(found)]


def bench_imports_of_research(root: Path) -> list[str]:
    """``file:line module`` for every import in ``bench/`` of a ``research/`` script (or of a
    ``research`` package)."""
    analyses = {p.stem for p in (root / "research").glob("*.py")} | {"research"}
    found = []
    for path in _files(root, ("bench",), frozenset({".py"})):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if isinstance(node, ast.Import):
                modules = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                modules = [node.module]
            else:
                continue
            found += [
                f"{path.relative_to(root).as_posix()}:{node.lineno} {m}" for m in modules if m.split(".")[0] in analyses
            ]
    return found


def test_no_product_file_reads_the_research() -> None:
    assert product_reads_of_research(ROOT) == []


def test_bench_and_research_reach_no_private_name() -> None:
    assert private_reaches(ROOT) == []


def test_no_benchmark_imports_an_analysis() -> None:
    assert bench_imports_of_research(ROOT) == []


def test_the_research_lives_in_research() -> None:
    """The analyses' results moved with them: ``docs/results/`` is gone, ``research/results/``
    holds them; the benchmarks stay in ``bench/``."""
    assert not list((ROOT / "docs").glob("results/*"))
    assert any((ROOT / "research" / "results").iterdir())
    assert (ROOT / "bench" / "sim_figures.py").is_file()


@pytest.fixture
def planted(tmp_path: Path) -> Path:
    files = {
        "bertctl/core/a.py": 'PATH = "research/results/model.toml"\n',
        "bertctl/core/b.py": '"""See docs/results.md."""\n',  # the document, not the folder
        "studies/calibration/x.toml": 'model = "../../docs/results/model.toml"\n',
        "models/ok.toml": 'name = "ok"\n',
        "research/hip_width.py": "def run():\n    return 1\n",
        "research/results/hip-width.json": "{}\n",
        "bench/bench_a.py": (
            "from bench_b import _machine\n"
            "import hip_width\n"
            "from research.hip_width import run\n"
            "from bertctl import __version__\n"
            "def f(sim):\n"
            "    sim._client.stepSimulation()\n"
            "    return getattr(sim, '_robot'), sim.__class__, sim.world.client\n"
        ),
        "research/model_damping.py": "def f(sim):\n    return sim.world.set_joint_dry_friction(0.01), sim._pb\n",
    }
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    return tmp_path


def test_the_checks_fail_on_planted_violations(planted: Path) -> None:
    assert product_reads_of_research(planted) == ["bertctl/core/a.py:1", "studies/calibration/x.toml:1"]
    assert private_reaches(planted) == [
        "bench/bench_a.py:1 from bench_b import _machine",
        "bench/bench_a.py:6 sim._client",
        "bench/bench_a.py:7 getattr(sim, '_robot')",
        "research/model_damping.py:2 sim._pb",
    ]
    assert bench_imports_of_research(planted) == [
        "bench/bench_a.py:2 hip_width",
        "bench/bench_a.py:3 research.hip_width",
    ]
