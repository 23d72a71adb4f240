"""The house rules, checked on the source: wings import downward only (``bertctl/_wings.py``),
no command module imports another, no import cycle, a light core, no module over 400 lines;
and docs/architecture.md states the same wing table and the layout figures counted here.

A module refers to another by any of these, and each counts, at the top of a module or inside a
function (a lazy import still makes the importer depend on what it imports):
- an ``import`` or ``from ... import`` statement;
- a call of ``importlib.import_module``, ``__import__``, ``importlib.util.find_spec``,
  ``runpy.run_module`` or ``pkgutil.resolve_name`` (under any alias) with a name written out,
  relative names resolved;
- the lazy loader: ``lazy_exports(package, exports)`` refers to ``package.module`` for each
  module of ``exports``;
- a string constant (constant pieces joined: ``"bertctl." + "cli"``) that names a module of
  the package or a heavy library (``python -m bertctl.rl.seed_worker``, a table of libraries,
  an entry point ``"module:attribute"``).
A dynamic import whose name is not written out, and ``exec`` or ``eval``, cannot be checked:
they are refused outside ``DYNAMIC_IMPORTERS``. tests/test_architecture_rules.py proves that
each of these is caught, on small planted packages.
"""

from __future__ import annotations

import ast
import re
from collections.abc import Iterator
from dataclasses import dataclass
from functools import cache
from pathlib import Path

from bertctl._wings import FOUNDATION, WINGS, may_import

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "bertctl"
HEAVY = (
    "pybullet",
    "mujoco",
    "torch",
    "stable_baselines3",
    "sb3_contrib",
    "optuna",
    "sqlalchemy",
    "gymnasium",
    "matplotlib",
)
MAX_LINES = 400
# Modules that import a name they compute, and why that is safe.
DYNAMIC_IMPORTERS = {
    f"{PACKAGE}._lazy": "the lazy loader: what it loads are the lazy_exports tables, checked here",
    f"{PACKAGE}.rl.learners": "the --learner libraries, named as strings in LEARNERS (checked here as strings)",
}
# Core modules that name a heavy library as data, never to import it, and why.
NAMED_AS_DATA = {
    f"{PACKAGE}.core.model_fields": "ENGINES: the engines named as their packages (bertctl.robot imports them)",
}
IMPORT_FUNCTIONS = ("import_module", "__import__", "find_spec", "run_module", "resolve_name")
LAZY_LOADER = "lazy_exports"
_DOTTED = re.compile(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)*")


@dataclass(frozen=True)
class Import:
    """One reference of ``importer`` to module ``target`` at ``line``, by ``how``: ``import``, a
    dynamic import function's name, ``lazy_exports`` or ``string``."""

    importer: str
    target: str
    line: int
    how: str = "import"


def modules_of(root: Path, package: str = PACKAGE) -> dict[str, Path]:
    """Every module of ``package`` under ``root``: dotted name -> file."""
    found = {}
    for path in sorted((root / package).rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        found[".".join(parts)] = path
    return found


@cache
def _trees(root: Path, package: str) -> dict[str, ast.Module]:
    return {name: ast.parse(path.read_text(), str(path)) for name, path in modules_of(root, package).items()}


def _lazy_exports(tree: ast.Module, package: str) -> dict[str, str]:
    """A package's ``_EXPORTS = {name: module}`` literal, as name -> dotted module."""
    exports = _module_dict(tree, "_EXPORTS")
    return {name: f"{package}.{module}" for name, module in exports.items()}


def _module_dict(tree: ast.Module, name: str) -> dict[str, str]:
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == name for t in node.targets):
            try:
                return dict(ast.literal_eval(node.value))
            except (ValueError, TypeError):
                return {}
    return {}


def _constant_string(node: ast.AST) -> str | None:
    """The string ``node`` always evaluates to, where it is made of constants only."""
    if isinstance(node, ast.Constant):
        return node.value if isinstance(node.value, str) else None
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add):
        left, right = _constant_string(node.left), _constant_string(node.right)
        return None if left is None or right is None else left + right
    if isinstance(node, ast.JoinedStr):
        parts = [_constant_string(value) for value in node.values]
        return None if None in parts else "".join(p for p in parts if p is not None)
    return None


class _References:
    """Every reference of one module (see the module's docstring), and the dynamic imports
    whose name is not written out."""

    def __init__(self, module: str, is_package: bool, tree: ast.Module, modules: set[str]) -> None:
        self.module, self.tree, self.modules = module, tree, modules
        self.package = module if is_package else module.rpartition(".")[0]
        self.found: list[Import] = []
        self.unchecked: list[str] = []
        self._consumed: set[int] = set()
        self._aliases = {
            alias.asname or alias.name: alias.name
            for node in ast.walk(tree)
            if isinstance(node, ast.ImportFrom)
            for alias in node.names
            if alias.name in (*IMPORT_FUNCTIONS, LAZY_LOADER)
        }
        for node in ast.walk(tree):
            if isinstance(node, ast.Call):
                self._call(node)
        self._strings(tree)

    def _call(self, node: ast.Call) -> None:
        func = node.func
        name = func.id if isinstance(func, ast.Name) else func.attr if isinstance(func, ast.Attribute) else ""
        if isinstance(func, ast.Name) and name in ("exec", "eval"):
            self.unchecked.append(f"{self.module}:{node.lineno} {name}(...)")
            return
        name = self._aliases.get(name, name) if isinstance(func, ast.Name) else name
        if name == LAZY_LOADER:
            self._lazy_call(node)
        elif name in IMPORT_FUNCTIONS:
            self._import_call(node, name)

    def _consume(self, node: ast.Call) -> None:
        """The call's arguments are read here: no second finding for their strings."""
        arguments = [*node.args, *(k.value for k in node.keywords)]
        self._consumed.update(id(n) for arg in arguments for n in ast.walk(arg))

    def _argument(self, node: ast.Call, index: int, keyword: str) -> ast.expr | None:
        if len(node.args) > index:
            return node.args[index]
        return next((k.value for k in node.keywords if k.arg == keyword), None)

    def _name_of(self, node: ast.expr | None) -> str | None:
        """A written-out module name (``__name__`` and ``__package__`` included)."""
        if isinstance(node, ast.Name) and node.id in ("__name__", "__package__"):
            return self.module if node.id == "__name__" else self.package
        return None if node is None else _constant_string(node)

    def _import_call(self, node: ast.Call, how: str) -> None:
        self._consume(node)
        target = self._name_of(self._argument(node, 0, "name"))
        if target is not None and target.startswith("."):
            anchor = self._name_of(self._argument(node, 1, "package"))
            level = len(target) - len(target.lstrip("."))
            base = None if anchor is None else anchor.rsplit(".", level - 1)[0] if level > 1 else anchor
            target = None if base is None else f"{base}.{target.lstrip('.')}".rstrip(".")
        if target is not None:
            target = target.partition(":")[0]  # pkgutil.resolve_name's "module:attribute"
        if target is None:
            self.unchecked.append(
                f"{self.module}:{node.lineno} {how}({ast.unparse(node.args[0]) if node.args else ''})"
            )
            return
        self.found.append(Import(self.module, target, node.lineno, how))
        fromlist = self._argument(node, 3, "fromlist") if how == "__import__" else None
        if isinstance(fromlist, (ast.List, ast.Tuple)):
            names = [_constant_string(e) for e in fromlist.elts]
            self.found += [Import(self.module, f"{target}.{n}", node.lineno, how) for n in names if n]

    def _lazy_call(self, node: ast.Call) -> None:
        package, exports_node = self._name_of(self._argument(node, 0, "package")), self._argument(node, 1, "exports")
        self._consume(node)
        if isinstance(exports_node, ast.Name):
            exports = _module_dict(self.tree, exports_node.id)
        else:
            try:
                exports = dict(ast.literal_eval(exports_node)) if exports_node is not None else {}
            except (ValueError, TypeError):
                exports = {}
        if package is None or not exports:
            self.unchecked.append(f"{self.module}:{node.lineno} {LAZY_LOADER}(...) of tables not written out")
            return
        for module in sorted(set(exports.values())):
            self.found.append(Import(self.module, f"{package}.{module}", node.lineno, LAZY_LOADER))

    def _strings(self, node: ast.AST) -> None:
        text = None if id(node) in self._consumed else _constant_string(node)
        if text is None:
            for child in ast.iter_child_nodes(node):
                self._strings(child)
        elif _DOTTED.fullmatch(text := text.partition(":")[0]) and (target := self._module_named(text)) is not None:
            self.found.append(Import(self.module, target, getattr(node, "lineno", 0), "string"))

    def _module_named(self, text: str) -> str | None:
        if text.split(".")[0] in HEAVY:
            return text
        parts = text.split(".")
        prefixes = (".".join(parts[:n]) for n in range(len(parts), 0, -1))
        found = next((p for p in prefixes if p in self.modules), None)
        return None if found is None or (found == text.split(".")[0] and "." in text) else found


@cache
def _references(root: Path, package: str) -> tuple[tuple[Import, ...], tuple[str, ...]]:
    modules = modules_of(root, package)
    found: list[Import] = []
    unchecked: list[str] = []
    for name, tree in _trees(root, package).items():
        refs = _References(name, modules[name].name == "__init__.py", tree, set(modules))
        found += refs.found
        unchecked += refs.unchecked
    return tuple(found), tuple(unchecked)


def imports_of(root: Path, package: str = PACKAGE) -> list[Import]:
    """Every reference in the package to one of its modules, resolved (``from a.b import c`` is
    ``a.b.c`` where that is a module or a lazily exported name of package ``a.b``)."""
    modules = modules_of(root, package)
    trees = _trees(root, package)
    exports = {name: _lazy_exports(tree, name) for name, tree in trees.items() if modules[name].name == "__init__.py"}
    found = []
    for name, tree in trees.items():
        is_package = modules[name].name == "__init__.py"
        for node in ast.walk(tree):
            for target in _targets(node, name, is_package, modules, exports):
                found.append(Import(name, target, node.lineno))
    found += _references(root, package)[0]
    return [i for i in found if i.target == package or i.target.startswith(f"{package}.")]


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
    """Every reference to a heavy library (``HEAVY``) anywhere in the package."""
    found = []
    for name, tree in _trees(root, package).items():
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                targets = [node.module]
            else:
                continue
            found += [Import(name, t, node.lineno) for t in targets]
    found += _references(root, package)[0]
    return [i for i in found if i.target.split(".")[0] in HEAVY]


def unchecked_imports(root: Path, package: str = PACKAGE) -> list[str]:
    """Dynamic imports of a name not written out, and ``exec``/``eval``, outside ``DYNAMIC_IMPORTERS``."""
    return [u for u in _references(root, package)[1] if u.split(":")[0] not in DYNAMIC_IMPORTERS]


def wing_of(module: str) -> str:
    """The wing a module belongs to: ``foundation``, one of ``WINGS``, or ``cli`` for
    ``bertctl.__main__`` (the CLI's ``python -m`` face)."""
    if module in FOUNDATION:
        return "foundation"
    if module == f"{PACKAGE}.__main__":
        return "cli"
    parts = module.split(".")
    if len(parts) >= 2 and parts[1] in dict(WINGS):
        return parts[1]
    raise AssertionError(f"{module} belongs to no wing: move it into one, or add it to the foundation")


def wing_violations(root: Path, package: str = PACKAGE) -> list[str]:
    """Upward and sideways references between wings (the foundation refers only to the foundation)."""
    found = []
    for imp in imports_of(root, package):
        importer, target = wing_of(imp.importer), wing_of(imp.target)
        allowed = {"foundation"} if importer == "foundation" else {"foundation", importer, *may_import(importer)}
        if target not in allowed:
            by = "" if imp.how == "import" else f" by {imp.how}"
            found.append(f"{imp.importer}:{imp.line} ({importer}) imports {imp.target} ({target}){by}")
    return sorted(set(found), key=lambda f: (f.split(":")[0], int(f.split(":")[1].split(" ")[0]), f))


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


def import_graph(root: Path, package: str = PACKAGE) -> dict[str, set[str]]:
    """Module -> the modules it imports (import statements and dynamic imports, not strings)."""
    graph: dict[str, set[str]] = {name: set() for name in modules_of(root, package)}
    for imp in imports_of(root, package):
        if imp.target in graph and imp.target != imp.importer and imp.how != "string":
            graph[imp.importer].add(imp.target)
    return graph


def import_cycles(root: Path, package: str = PACKAGE) -> list[list[str]]:
    """The package's import cycles: each strongly connected set of modules, sorted (Tarjan)."""
    graph = import_graph(root, package)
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
    """Heavy libraries referred to by the core (or the foundation)."""
    return [
        f"{imp.importer}:{imp.line} imports {imp.target}" + ("" if imp.how == "import" else f" by {imp.how}")
        for imp in heavy_imports_of(root, package)
        if wing_of(imp.importer) in ("core", "foundation")
        and not (imp.how == "string" and imp.importer in NAMED_AS_DATA)
    ]


def module_lengths(root: Path, package: str = PACKAGE) -> dict[str, int]:
    """Each module's file -> its number of lines."""
    return {
        path.relative_to(root).as_posix(): len(path.read_text().splitlines())
        for path in modules_of(root, package).values()
    }


def long_modules(root: Path, package: str = PACKAGE, limit: int = MAX_LINES) -> list[str]:
    """Modules longer than ``limit`` lines."""
    return [f"{name}: {n} lines" for name, n in sorted(module_lengths(root, package).items()) if n > limit]


def import_layers(root: Path, package: str = PACKAGE) -> int:
    """The longest chain of wings each importing the next (core alone is 1)."""
    beneath: dict[str, set[str]] = {wing: set() for wing, _ in WINGS}
    for imp in imports_of(root, package):
        importer, target = wing_of(imp.importer), wing_of(imp.target)
        if "foundation" not in (importer, target) and importer != target:
            beneath[importer].add(target)

    @cache
    def height(wing: str, seen: frozenset[str] = frozenset()) -> int:
        below = [height(w, seen | {wing}) for w in beneath[wing] if w not in seen | {wing}]
        return 1 + max(below, default=0)

    return max(height(wing) for wing in beneath)


def layout_figures(root: Path, package: str = PACKAGE) -> dict[str, str]:
    """The figures docs/architecture.md states, counted on the source."""
    lengths = module_lengths(root, package)
    largest = max(lengths, key=lambda name: (lengths[name], name))
    return {
        f"modules (`.py` files in `{package}/`)": str(len(lengths)),
        "wings": str(len(WINGS)),
        "import layers (the longest chain of wings, each importing the next)": str(import_layers(root, package)),
        "import cycles": str(len(import_cycles(root, package))),
        f"modules over {MAX_LINES} lines": str(len(long_modules(root, package))),
        "largest module": f"`{largest}`, {lengths[largest]} lines",
    }


# -- the rules, on bertctl ---------------------------------------------------------------------
def _listed(found: list) -> str:
    return "\n".join(map(str, found))


def test_wings_import_downward_only() -> None:
    found = wing_violations(ROOT)
    assert not found, _listed(found)


def test_every_import_names_what_it_imports() -> None:
    """No dynamic import of a computed name, no exec or eval, outside ``DYNAMIC_IMPORTERS``."""
    found = unchecked_imports(ROOT)
    assert not found, _listed(found)


def test_no_command_module_imports_another() -> None:
    found = command_violations(ROOT)
    assert not found, _listed(found)


def test_no_import_cycles() -> None:
    found = import_cycles(ROOT)
    assert not found, _listed(found)


def test_the_core_imports_no_heavy_library() -> None:
    """Statically: nothing in the core refers to a heavy library (tests/test_core_imports.py
    checks the same in a fresh interpreter)."""
    found = core_heavy_violations(ROOT)
    assert not found, _listed(found)


def test_no_module_is_over_400_lines() -> None:
    found = long_modules(ROOT)
    assert not found, _listed(found)


def test_every_module_belongs_to_a_wing() -> None:
    for module in modules_of(ROOT):
        wing_of(module)


def test_the_dynamic_importers_exist() -> None:
    """An allowance for a module that is gone would let its successor in unchecked."""
    assert set(DYNAMIC_IMPORTERS) <= set(modules_of(ROOT))


# -- docs/architecture.md states what the code is ------------------------------------------------
DOC = ROOT / "docs" / "architecture.md"


def doc_table(text: str, header: str) -> list[list[str]]:
    """The rows (cells stripped) of the markdown table whose header row starts with ``header``."""
    lines = text.splitlines()
    start = next((i for i, line in enumerate(lines) if line.startswith(header)), None)
    assert start is not None, f"{DOC.name} has no table headed {header!r}"
    rows = []
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        rows.append([cell.strip() for cell in line.strip().strip("|").split("|")])
    return rows


def _ticked(cell: str) -> tuple[str, ...]:
    return tuple(re.findall(r"`([^`]+)`", cell))


def wing_rows() -> list[tuple[str, tuple[str, ...], tuple[str, ...]]]:
    """``bertctl/_wings.py`` as the doc's wing table must state it: wing, stands on, may import."""
    order = [wing for wing, _ in WINGS]
    return [(wing, below, tuple(w for w in order if w in may_import(wing))) for wing, below in WINGS]


def _markdown(rows: list[tuple[str, ...]]) -> str:
    return "\n".join("| " + " | ".join(row) + " |" for row in rows)


def test_the_doc_states_the_wing_order() -> None:
    rows = doc_table(DOC.read_text(), "| wing | stands on | may import |")
    stated = [(_ticked(row[0])[0].rstrip("/"), _ticked(row[1]), _ticked(row[2])) for row in rows]
    expected = wing_rows()
    table = _markdown(
        [
            (f"`{w}/`", ", ".join(f"`{b}`" for b in below) or "—", ", ".join(f"`{m}`" for m in may) or "—")
            for w, below, may in expected
        ]
    )
    assert stated == expected, f"{DOC.name}'s wing table disagrees with bertctl/_wings.py; its first columns:\n{table}"


def test_the_doc_states_the_foundation_and_the_heavy_libraries() -> None:
    text = DOC.read_text()
    foundation = re.search(r"\*\*The foundation\*\* \(([^)]*)\)", text)
    heavy = re.search(r"\*\*The heavy libraries\*\* \(([^)]*)\)", text)
    assert foundation and heavy, f"{DOC.name} names no **The foundation** (...) or **The heavy libraries** (...)"
    files = tuple(
        f"{name.replace('.', '/')}/__init__.py" if name == PACKAGE else f"{name.replace('.', '/')}.py"
        for name in FOUNDATION
    )
    assert _ticked(foundation.group(1)) == files
    assert _ticked(heavy.group(1)) == HEAVY


def test_the_doc_states_the_layout_figures() -> None:
    """The doc's figures are counted here: when the code changes, paste the table this prints."""
    rows = doc_table(DOC.read_text(), "| layout figure | value |")
    figures = layout_figures(ROOT)
    table = _markdown(list(figures.items()))
    assert {row[0]: row[1] for row in rows} == figures, f"{DOC.name}'s layout figures are now:\n{table}"


def test_the_doc_draws_every_wing_once() -> None:
    """The picture at the top of the doc (its first code block) names each wing once."""
    picture = DOC.read_text().split("```")[1]
    for wing, _ in WINGS:
        assert len(re.findall(rf"\b{wing}\b", picture)) == 1, wing
