"""The package's imports form no cycle, among modules or among packages.

Every import statement of ``python/wmaudit`` counts as an edge, at module level or inside a
function (a lazy import is still a dependency), except those under ``if TYPE_CHECKING:``.
``from pkg import name`` is an edge to ``pkg.name`` when that is a module of the package, else
to ``pkg`` (its ``__init__``). A package is a directory's modules collapsed into one node; the
top directory's modules (``errors``, ``protocol``, ``cli`` ...) are each their own node, since
that directory holds the package's base and its entry points alike.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "python"
PACKAGE = "wmaudit"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules() -> dict[str, Path]:
    """Every module of the package: its sources, and compiled ones by their stubs (``_core.pyi``)."""
    found = {_module_name(p): p for p in sorted((ROOT / PACKAGE).rglob("*.pyi"))}
    return found | {_module_name(p): p for p in sorted((ROOT / PACKAGE).rglob("*.py"))}


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(tree: ast.AST) -> Iterator[ast.Import | ast.ImportFrom]:
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for child in node.orelse:
                yield from _imports_in(child)
            continue
        yield from _imports_in(node)


def _imports_in(node: ast.AST) -> Iterator[ast.Import | ast.ImportFrom]:
    if isinstance(node, (ast.Import, ast.ImportFrom)):
        yield node
    else:
        yield from _imports(node)


def _targets(name: str, path: Path, node: ast.Import | ast.ImportFrom, known: dict[str, Path]) -> Iterator[str]:
    if isinstance(node, ast.Import):
        for alias in node.names:
            yield alias.name
        return
    base = node.module or ""
    if node.level:
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for _ in range(node.level - 1):
            package = package.rpartition(".")[0]
        base = f"{package}.{base}" if base else package
    for alias in node.names:
        yield f"{base}.{alias.name}" if f"{base}.{alias.name}" in known else base


def module_graph() -> dict[str, set[str]]:
    known = modules()
    graph: dict[str, set[str]] = {name: set() for name in known}
    for name, path in known.items():
        for node in _imports(ast.parse(path.read_text(), str(path))):
            for target in _targets(name, path, node, known):
                if target in known and target != name:
                    graph[name].add(target)
    return graph


def package_of(module: str, known: dict[str, Path]) -> str:
    """The directory a module lives in (a package's ``__init__`` is in its own directory); the top
    directory's modules stand alone."""
    directory = module if known[module].name == "__init__.py" else module.rpartition(".")[0]
    return module if directory == PACKAGE else directory


def package_graph() -> dict[str, set[str]]:
    known = modules()
    graph: dict[str, set[str]] = {}
    for source, targets in module_graph().items():
        here = package_of(source, known)
        graph.setdefault(here, set())
        graph[here] |= {package_of(t, known) for t in targets} - {here}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle per strongly connected component of more than one node (Tarjan), as a path
    ``a → b → … → a`` found inside the component."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[set[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.add(w)
                if w == v:
                    break
            if len(component) > 1:
                components.append(component)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return [_cycle_in(graph, component) for component in components]


def _cycle_in(graph: dict[str, set[str]], component: set[str]) -> list[str]:
    """The shortest cycle through the component's first node (breadth first)."""
    start = min(component)
    paths = {start: [start]}
    frontier = [start]
    while frontier:
        following = []
        for v in frontier:
            for w in sorted(graph.get(v, set()) & component):
                if w == start:
                    return [*paths[v], start]
                if w not in paths:
                    paths[w] = [*paths[v], w]
                    following.append(w)
        frontier = following
    raise AssertionError(f"no cycle through {start}")


def _describe(found: list[list[str]]) -> str:
    return "; ".join(" → ".join(cycle) for cycle in found)


def test_the_walk_sees_lazy_and_relative_imports() -> None:
    graph = module_graph()
    assert "wmaudit.adapters" in graph["wmaudit.pipeline.run"]
    # a function-level import counts
    assert "wmaudit.pipeline.develop" in graph["wmaudit.pipeline.run"]
    assert "wmaudit._core" in graph["wmaudit.stats.bootstrap"]


def test_the_cycle_finder_names_a_cycle() -> None:
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_module_imports_itself_through_others() -> None:
    found = cycles(module_graph())
    assert not found, f"module import cycles: {_describe(found)}"


def test_no_package_imports_itself_through_others() -> None:
    found = cycles(package_graph())
    assert not found, f"package import cycles: {_describe(found)}"
