"""The import graph of formation, companion and sim_bridge: no cycles, and the layering.

Every module is read with ``ast`` (nothing is imported), and every import statement in
it counts: top-level ones, deferred ones inside functions, and ``if TYPE_CHECKING:`` ones.
A deferred import can hide a cycle from Python (it runs after both modules loaded) but
not from a reader: the two modules still depend on each other. Relative imports are
resolved; ``from pkg import name`` is an import of the submodule ``pkg.name`` when
there is one, else of ``pkg``. Importing ``pkg.sub.mod`` runs ``pkg/sub/__init__.py`` first,
so it is an import of the package ``pkg.sub`` as well, from any module outside that package
(inside it, the package is already being imported: its own submodules do not count it).

Layering: formation (the numeric core and the MAVLink wire constants) imports none of
companion, sim_bridge or pymavlink; sim_bridge (the simulator) never imports companion.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("formation", "mavlink_wire", "companion", "sim_bridge")


@dataclass
class ImportGraph:
    """modules: dotted name -> file; edges: importer -> imported project module -> where
    (file:line of each statement); external: importer -> {absolute name imported -> where}."""

    modules: dict[str, Path] = field(default_factory=dict)
    edges: dict[str, dict[str, list[str]]] = field(default_factory=dict)
    external: dict[str, dict[str, list[str]]] = field(default_factory=dict)


def module_files(root: Path, packages: tuple[str, ...]) -> dict[str, Path]:
    """Dotted module name -> file, for every .py file of ``packages`` under ``root``."""
    out: dict[str, Path] = {}
    for pkg in packages:
        for path in sorted((root / pkg).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


def _absolute(module: str, is_package: bool, level: int, target: str | None) -> str:
    """The absolute name of ``from <level dots><target> import ...`` written in ``module``."""
    if level == 0:
        return target or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    if level - 1 > len(base):
        raise ValueError(f"{module}: relative import beyond the top-level package")
    base = base[: len(base) - (level - 1)]
    return ".".join(base + ([target] if target else []))


def _owner(name: str, modules: dict[str, Path]) -> str | None:
    """The project module ``name`` is, or lies in (longest dotted prefix); None if outside."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        prefix = ".".join(parts[:k])
        if prefix in modules:
            return prefix
    return None


def imports_of(module: str, path: Path, modules: dict[str, Path]) -> list[tuple[str, int]]:
    """(absolute module name, line) of every import anywhere in the file, submodules resolved."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    is_package = path.name == "__init__.py"
    out: list[tuple[str, int]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = _absolute(module, is_package, node.level, node.module)
            plain = False  # some name is an attribute of ``base`` itself, not a submodule of it
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                if alias.name != "*" and sub in modules:
                    out.append((sub, node.lineno))
                else:
                    plain = True
            if plain:
                out.append((base, node.lineno))
    return out


def build_graph(root: Path = ROOT, packages: tuple[str, ...] = PACKAGES) -> ImportGraph:
    graph = ImportGraph(modules=module_files(root, packages))
    for module, path in graph.modules.items():
        edges = graph.edges.setdefault(module, {})
        external = graph.external.setdefault(module, {})
        for name, line in imports_of(module, path, graph.modules):
            where = f"{path.relative_to(root)}:{line}"
            owner = _owner(name, graph.modules)
            if owner is None:
                external.setdefault(name, []).append(where)
            elif owner != module:
                edges.setdefault(owner, []).append(where)
                for package in _packages_run(owner, module, graph.modules):
                    edges.setdefault(package, []).append(where)
    return graph


def _packages_run(imported: str, importer: str, modules: dict[str, Path]) -> list[str]:
    """The packages whose ``__init__`` importing ``imported`` runs, but for ``importer``'s own."""
    parts = imported.split(".")
    own = importer.split(".")
    return [
        package
        for k in range(1, len(parts))
        if (package := ".".join(parts[:k])) in modules and parts[:k] != own[:k] and package != importer
    ]


def components(edges: dict[str, dict[str, list[str]]]) -> list[list[str]]:
    """The strongly connected components of more than one module (each sorted, in a stable
    order): the modules that import one another, directly or not (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    for start in sorted(edges):
        if start in index:
            continue
        work = [(start, iter(sorted(edges.get(start, {}))))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(edges.get(child, {})))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return sorted(found)


def cycles(edges: dict[str, dict[str, list[str]]]) -> list[list[str]]:
    """A shortest cycle (a, b, ..., a) through the first module of each component."""
    return [_cycle_in(c, edges) for c in components(edges)]


def _cycle_in(component: list[str], edges: dict[str, dict[str, list[str]]]) -> list[str]:
    """A shortest cycle through the component's first module (breadth-first within it)."""
    members, start = set(component), component[0]
    previous: dict[str, str] = {}
    frontier = [start]
    while frontier:
        following = []
        for node in frontier:
            for child in sorted(edges.get(node, {})):
                if child not in members:
                    continue
                if child == start:
                    path = [node]
                    while path[-1] != start:
                        path.append(previous[path[-1]])
                    return [start, *reversed(path[:-1]), start]
                if child not in previous:
                    previous[child] = node
                    following.append(child)
        frontier = following
    raise AssertionError(f"no cycle through {start} in {component}")  # not a component


def describe(cycle: list[str], edges: dict[str, dict[str, list[str]]]) -> str:
    steps = [f"  {a} -> {b}  ({', '.join(edges[a][b])})" for a, b in zip(cycle, cycle[1:])]
    return " -> ".join(cycle) + "\n" + "\n".join(steps)


def _imports_from(graph: ImportGraph, importer_pkg: str, forbidden: tuple[str, ...]) -> list[str]:
    """'module imports name (where)' for each import of a ``forbidden`` top-level package
    by a module of ``importer_pkg``."""
    out = []
    for module in sorted(graph.modules):
        if module.split(".")[0] != importer_pkg:
            continue
        names = {**graph.edges[module], **graph.external[module]}
        for name, where in sorted(names.items()):
            if name.split(".")[0] in forbidden:
                out.append(f"{module} imports {name} ({', '.join(where)})")
    return out


@pytest.fixture(scope="module")
def graph() -> ImportGraph:
    return build_graph()


def test_the_walk_sees_every_kind_of_import(graph):
    """Sanity of the walk on the project itself: modules are found and deferred imports count."""
    assert {"formation.mission", "formation.graph", "companion.cli", "companion.live.entry", "sim_bridge.cli"} <= set(
        graph.modules
    )
    assert "formation.graph" in graph.edges["formation.plan"]
    assert "companion.live.entry" in graph.edges["companion.cli"]  # a deferred import (pymavlink on demand)
    assert "numpy" in graph.external["formation.graph"]


def test_the_walk_on_a_made_up_package(tmp_path):
    """Deferred, TYPE_CHECKING, relative and ``from pkg import submodule`` imports all make edges."""
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    files = {
        "__init__.py": "",
        "a.py": "def f():\n    from pkg import b\n",
        "b.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .sub.c import C\n",
        "sub/__init__.py": "from ..d import VALUE\n",
        "sub/c.py": "import os\nfrom .. import a\nC = 1\n",
        "d.py": "VALUE = 1\n",
    }
    for name, text in files.items():
        (pkg / name).write_text(text)
    g = build_graph(tmp_path, ("pkg",))
    assert set(g.edges["pkg.a"]) == {"pkg.b"}
    assert set(g.edges["pkg.b"]) == {"pkg.sub.c", "pkg.sub"}  # importing pkg.sub.c runs pkg/sub/__init__.py
    assert set(g.edges["pkg.sub.c"]) == {"pkg.a"}
    assert set(g.edges["pkg.sub"]) == {"pkg.d"}
    assert g.edges["pkg.b"]["pkg.sub"] == ["pkg/b.py:3"]
    assert set(g.external["pkg.sub.c"]) == {"os"}
    assert cycles(g.edges) == [["pkg.a", "pkg.b", "pkg.sub.c", "pkg.a"]]
    assert "pkg/b.py:3" in describe(cycles(g.edges)[0], g.edges)


def test_no_import_cycles(graph):
    found = components(graph.edges)
    assert not found, "import cycles (deferred and TYPE_CHECKING imports included):\n" + "\n".join(
        f"{describe(_cycle_in(c, graph.edges), graph.edges)}\n  (all of {', '.join(c)} import one another)"
        if len(c) > 2
        else describe(_cycle_in(c, graph.edges), graph.edges)
        for c in found
    )


def test_sim_bridge_never_imports_companion(graph):
    assert _imports_from(graph, "sim_bridge", ("companion",)) == []


def test_formation_imports_neither_companion_nor_sim_bridge_nor_the_wire_nor_pymavlink(graph):
    """The numeric core knows nothing of MAVLink."""
    assert _imports_from(graph, "formation", ("companion", "sim_bridge", "mavlink_wire", "pymavlink")) == []


def test_the_wire_layer_imports_neither_the_core_nor_its_users_nor_pymavlink(graph):
    """mavlink_wire carries the MAVLink numbers and layouts as plain Python, for both programs."""
    assert _imports_from(graph, "mavlink_wire", ("formation", "companion", "sim_bridge", "pymavlink")) == []


def test_the_companion_names_its_mavlink_dialect_in_one_module(graph):
    """companion.live.dialect is the companion's only import of pymavlink: the codec and the
    forwarder decode with the same dialect (a second import of another one had them disagree
    on which PX4 messages are known)."""
    found = _imports_from(graph, "companion", ("pymavlink",))
    assert [line.split(" imports ")[0] for line in found] == ["companion.live.dialect"], found
