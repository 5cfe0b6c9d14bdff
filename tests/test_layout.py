"""The package's layout: what ``import ndob`` loads, no import cycles, no private-name imports
across modules, no two modules for one name.

The imports are read from the sources with :mod:`ast` (nothing is imported), so a violation
is reported with the file and line that makes it.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = SRC / "ndob"

#: what ``import ndob`` must not load: the paper's apparatus and the heavy optional packages
NOT_LOADED_BY_IMPORT = (
    "ndob.sim",
    "ndob.studies",
    "ndob.validation",
    "mujoco",
    "matplotlib",
    "numba",
)

# Known violations, left to the branches that are removing them right now (issue 18, item 3:
# detection becomes one package, the io readers lose their cycle, calibration stops importing
# the top-level package). Each entry must go when that work merges; the tests fail on any
# violation not listed here, and on an entry that no longer occurs (delete it then).
#
# (importer, imported) import edges allowed to close a cycle through a function-level import
ALLOWED_DEFERRED_CYCLE_EDGES: set[tuple[str, str]] = set()
# (importer, module, name): private names imported from another module
ALLOWED_PRIVATE_IMPORTS: set[tuple[str, str, str]] = set()
# (package, name): a module ``_name`` beside a module or package ``name``
ALLOWED_NAME_COLLISIONS: set[tuple[str, str]] = set()


@dataclass(frozen=True)
class Import:
    importer: str  # dotted module name
    target: str  # dotted name of the module that the statement executes
    names: tuple[str, ...]  # the names taken from it (empty for ``import x``)
    line: int
    deferred: bool  # inside a function (or a class body's method)


def _module_name(path: Path) -> tuple[str, bool]:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    is_pkg = parts[-1] == "__init__"
    return ".".join(parts[:-1] if is_pkg else parts), is_pkg


def _modules() -> dict[str, tuple[Path, bool]]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        name, is_pkg = _module_name(path)
        out[name] = (path, is_pkg)
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _import_nodes(tree: ast.Module):
    """(node, deferred) for every import statement, skipping ``if TYPE_CHECKING:`` bodies."""

    def walk(node: ast.AST, deferred: bool):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child.test):
                for sub in child.orelse:
                    yield from walk_one(sub, deferred)
                continue
            yield from walk_one(child, deferred)

    def walk_one(node: ast.AST, deferred: bool):
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield node, deferred
            return
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for sub in node.orelse:
                yield from walk_one(sub, deferred)
            return
        inner = deferred or isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
        yield from walk(node, inner)

    yield from walk(tree, False)


def _resolve(importer: str, is_pkg: bool, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    base = importer.split(".") if is_pkg else importer.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join([*base, *([node.module] if node.module else [])])


def _owning_module(name: str, modules: dict) -> str:
    while name and name not in modules:
        name = name.rpartition(".")[0]
    return name


def _imports() -> list[Import]:
    modules = _modules()
    out = []
    for mod, (path, is_pkg) in modules.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node, deferred in _import_nodes(tree):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name == "ndob" or alias.name.startswith("ndob."):
                        target = _owning_module(alias.name, modules)
                        out.append(Import(mod, target, (), node.lineno, deferred))
                continue
            base = _resolve(mod, is_pkg, node)
            if not (base == "ndob" or base.startswith("ndob.")):
                continue
            plain = []
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                if sub in modules:  # ``from pkg import submodule``
                    out.append(Import(mod, sub, (), node.lineno, deferred))
                else:
                    plain.append(alias.name)
            if plain:
                target = _owning_module(base, modules)
                out.append(Import(mod, target, tuple(plain), node.lineno, deferred))
    return out


IMPORTS = _imports()


def _graph(deferred: bool, drop: frozenset = frozenset()) -> dict[str, dict[str, Import]]:
    graph: dict[str, dict[str, Import]] = {m: {} for m in _modules()}
    for imp in IMPORTS:
        if imp.target == imp.importer or (imp.deferred and not deferred):
            continue
        if (imp.importer, imp.target) in drop:
            continue
        graph[imp.importer].setdefault(imp.target, imp)
    return graph


def find_cycle(graph: dict[str, dict[str, Import]]) -> list[Import] | None:
    """One cycle of ``graph`` as the imports that make it, or None if it is acyclic."""
    done: set[str] = set()
    nodes: list[str] = []  # the current depth-first path
    edges: list[Import] = []  # edges[i]: nodes[i] -> nodes[i + 1]

    def visit(node: str) -> list[Import] | None:
        nodes.append(node)
        for target, imp in sorted(graph[node].items()):
            if target in nodes:
                return [*edges[nodes.index(target) :], imp]
            if target not in done:
                edges.append(imp)
                found = visit(target)
                if found:
                    return found
                edges.pop()
        nodes.pop()
        done.add(node)
        return None

    for node in sorted(graph):
        if node not in done:
            found = visit(node)
            if found:
                return found
    return None


def _describe(cycle: list[Import]) -> str:
    steps = [f"{e.importer} -> {e.target} (line {e.line}{', deferred' if e.deferred else ''})"
             for e in cycle]  # fmt: skip
    return "import cycle:\n  " + "\n  ".join(steps)


def test_import_ndob_loads_neither_the_apparatus_nor_heavy_optional_packages():
    """Neither ``import ndob`` (which loads only ndob.errors: the other names are loaded on
    first use) nor every name of ``ndob.__all__`` once used loads the apparatus or a heavy
    optional package."""
    code = (
        "import json, sys, ndob\n"
        "bare = sorted(sys.modules)\n"
        "for name in ndob.__all__:\n"
        "    getattr(ndob, name)\n"
        "print(json.dumps([bare, sorted(sys.modules)]))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    ).stdout
    bare, loaded = json.loads(out.splitlines()[-1])
    assert [m for m in bare if m.startswith("ndob")] == ["ndob", "ndob.errors"]
    bad = [m for m in loaded if any(m == p or m.startswith(p + ".") for p in NOT_LOADED_BY_IMPORT)]
    assert not bad, f"`import ndob` and its names loaded {bad}"
    assert "ndob.models" in loaded and "ndob.observers" in loaded  # the check sees ndob's modules


def test_the_core_commands_load_no_apparatus():
    """``ndob replay|detect|calibrate|convert`` do not import the studies or MuJoCo (only
    ``ndob reproduce`` and ``ndob validate`` do)."""
    code = (
        "import contextlib, io, json, sys\n"
        "from ndob.cli import main\n"
        "for cmd in ('replay', 'detect', 'calibrate', 'convert'):\n"
        "    with contextlib.suppress(SystemExit), contextlib.redirect_stdout(io.StringIO()):\n"
        "        main([cmd, '--help'])\n"
        "print(json.dumps(sorted(sys.modules)))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    ).stdout
    loaded = json.loads(out.splitlines()[-1])
    apparatus = ("ndob.sim", "ndob.studies", "ndob.validation", "mujoco")
    bad = [m for m in loaded if any(m == p or m.startswith(p + ".") for p in apparatus)]
    assert not bad, f"the core commands loaded {bad}"
    assert "ndob.commands.replay" in loaded and "ndob.commands.convert" in loaded


def test_core_never_imports_the_apparatus():
    """No module outside sim/, studies/, validation/ (and the CLI commands that run them)
    imports those packages, at module level or inside a function."""
    apparatus = ("ndob.sim", "ndob.studies", "ndob.validation")
    drivers = {"ndob.commands.table2", "ndob.commands.table4", "ndob.commands.validate"}
    bad = [
        f"{i.importer}:{i.line} imports {i.target}"
        for i in IMPORTS
        if i.target.startswith(apparatus)
        and not i.importer.startswith(apparatus)
        and i.importer not in drivers
    ]
    assert not bad, "\n".join(bad)


def test_no_import_cycles_at_module_level():
    cycle = find_cycle(_graph(deferred=False))
    assert cycle is None, _describe(cycle)


def test_no_import_cycles_through_function_level_imports():
    """Function-level imports are for heavy optional packages, not for hiding a cycle
    between two of ndob's modules."""
    cycle = find_cycle(_graph(deferred=True, drop=frozenset(ALLOWED_DEFERRED_CYCLE_EDGES)))
    assert cycle is None, _describe(cycle)
    stale = sorted(e for e in ALLOWED_DEFERRED_CYCLE_EDGES if e[1] not in _graph(True)[e[0]])
    assert not stale, f"no longer imported, remove from ALLOWED_DEFERRED_CYCLE_EDGES: {stale}"


def test_no_private_names_imported_across_modules():
    found = {
        (i.importer, i.target, name): i.line
        for i in IMPORTS
        for name in i.names
        if name.startswith("_") and not name.startswith("__") and i.target != i.importer
    }
    new = sorted(f"{k[0]}:{line} imports {k[2]} from {k[1]}" for k, line in found.items()
                 if k not in ALLOWED_PRIVATE_IMPORTS)  # fmt: skip
    assert not new, "private names imported from another module:\n" + "\n".join(new)
    stale = sorted(ALLOWED_PRIVATE_IMPORTS - set(found))
    assert not stale, f"no longer imported, remove from ALLOWED_PRIVATE_IMPORTS: {stale}"


def test_no_private_module_beside_a_public_one_of_the_same_name():
    found = set()
    for directory in [PACKAGE, *(p for p in PACKAGE.rglob("*") if p.is_dir())]:
        names = {p.stem for p in directory.glob("*.py")} | {
            p.name for p in directory.iterdir() if (p / "__init__.py").is_file()
        }
        pkg = ".".join(directory.relative_to(SRC).parts)
        found |= {(pkg, n[1:]) for n in names if n.startswith("_") and n[1:] in names}
    assert found <= ALLOWED_NAME_COLLISIONS, (
        f"_x beside x: {sorted(found - ALLOWED_NAME_COLLISIONS)}"
    )
    stale = sorted(ALLOWED_NAME_COLLISIONS - found)
    assert not stale, f"gone, remove from ALLOWED_NAME_COLLISIONS: {stale}"


@pytest.mark.parametrize(
    ("sources", "cyclic"),
    [
        ({"a": "from . import b\n", "b": "def f():\n    from .a import x\n"}, "deferred"),
        ({"a": "from .b import y\n", "b": "from .a import x\n"}, "module"),
        (
            {
                "a": "from .b import y\n",
                "b": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .a import x\n",
            },
            None,
        ),  # fmt: skip
    ],
)
def test_the_checks_see_cycles(tmp_path, monkeypatch, sources, cyclic):
    """The cycle check on a tiny package: it finds the cycles it should and only those."""
    pkg = tmp_path / "ndob"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    for name, text in sources.items():
        (pkg / f"{name}.py").write_text(text)
    monkeypatch.setattr(sys.modules[__name__], "SRC", tmp_path)
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", pkg)
    monkeypatch.setattr(sys.modules[__name__], "IMPORTS", _imports())
    module_level = find_cycle(_graph(deferred=False))
    any_level = find_cycle(_graph(deferred=True))
    assert (module_level is not None) == (cyclic == "module")
    assert (any_level is not None) == (cyclic is not None)
    if any_level:
        assert {e.importer for e in any_level} == {"ndob.a", "ndob.b"}
        assert "ndob.a -> ndob.b" in _describe(any_level)
