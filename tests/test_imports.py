"""The dependency direction of DESIGN.md, checked on the source: the module graph of every import
(top-level or function-local) under ``src/sahorizon``, read with ``ast`` (nothing is imported).

A package's ``__init__`` is the module ``pkg``. An edge goes to the module an import names
(``from a.b import c`` goes to ``a.b.c`` when that is a module, else to ``a.b``); importing
``a.b.c`` also runs ``a.b``'s ``__init__``, but that edge is left out, since a submodule of
``a.b`` importing a sibling would otherwise always close a cycle through its own package.

Cycles are looked for twice: between modules, and between the parts of the package
(``sahorizon.attention``, ``sahorizon.horizon``, ...: every module folded into its top-level
part), since the dependency direction of DESIGN.md is stated between parts.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
ROOT = "sahorizon"

# Import cycles allowed for now, each named by the one import that closes it:
# (graph, importer, imported) with graph "modules" or "parts", e.g.
# ("parts", "sahorizon.attention", "sahorizon.training"), with a comment saying who removes it.
# The tests drop these edges and ask for an acyclic graph; an entry whose edge is gone or no
# longer closes a cycle fails too, so that the list only shrinks. Empty: the cycles issue E
# found (policies <-> checkpoint, evaluate <-> jobs, horizon <-> execution, attention ->
# training -> evaluation -> ... -> attention) are gone.
KNOWN_CYCLES: tuple[tuple[str, str, str], ...] = ()


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted((SRC / ROOT).rglob("*.py"))}


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The longest prefix of dotted ``name`` that is one of our modules."""
    parts = name.split(".")
    while parts:
        candidate = ".".join(parts)
        if candidate in MODULES:
            return candidate
        parts.pop()
    return None


def _imports(module: str, path: Path) -> Iterator[tuple[str, int]]:
    """``(imported module, line)`` for every import of one of our modules in ``path``."""
    is_package = path.name == "__init__.py"
    package = module if is_package else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            # `from a import b` names the module a.b when there is one, else something in a
            names = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in MODULES else base for alias in node.names]
        else:
            continue
        for name in names:
            target = _resolve(name) if name.split(".")[0] == ROOT else None
            if target is not None and target != module:
                yield target, node.lineno


GRAPH: dict[str, dict[str, int]] = {}
for _name, _path in MODULES.items():
    GRAPH[_name] = {}
    for _target, _line in _imports(_name, _path):
        GRAPH[_name].setdefault(_target, _line)


def _components(graph: dict[str, dict[str, int]]) -> list[frozenset[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[frozenset[str]] = []
    for root, deps in graph.items():
        if root in index:
            continue
        work = [(root, iter(deps))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(graph[child])))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                members = set()
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    members.add(member)
                    if member == node:
                        break
                if len(members) > 1:
                    found.append(frozenset(members))
    return found


def _part(module: str) -> str:
    return ".".join(module.split(".")[:2])


# part -> part -> (module, imported module, line) of one import that makes the edge
PARTS: dict[str, dict[str, tuple[str, str, int]]] = {_part(m): {} for m in GRAPH}
for _name, _deps in GRAPH.items():
    for _target, _line in _deps.items():
        if _part(_target) != _part(_name):
            PARTS[_part(_name)].setdefault(_part(_target), (_name, _target, _line))


PART_GRAPH = {a: {b: line for b, (_, _, line) in deps.items()} for a, deps in PARTS.items()}


def _describe(component: frozenset[str], parts: bool) -> str:
    if parts:
        edges = [f"{a} -> {b}, e.g. {m} -> {t} (line {line})" for a in sorted(component)
                 for b, (m, t, line) in sorted(PARTS[a].items()) if b in component]
    else:
        edges = [f"{a} -> {b} (line {GRAPH[a][b]})" for a in sorted(component) for b in sorted(GRAPH[a]) if b in component]
    return "\n    ".join(edges)


def _violations(sources: str, targets: tuple[str, ...]) -> list[str]:
    def inside(module: str, package: str) -> bool:
        return module == package or module.startswith(package + ".")

    return [f"{a} imports {b} (line {line})" for a, deps in GRAPH.items() if inside(a, sources)
            for b, line in deps.items() if any(inside(b, t) for t in targets)]


def test_graph_is_read():
    assert "sahorizon.policies" in MODULES and "sahorizon.tasks" in MODULES
    assert "sahorizon.data.hdf5" in GRAPH["sahorizon.data.dataset"]
    assert "sahorizon.policies.checkpoint" in GRAPH["sahorizon.policies"]


def _without_known(graph: dict[str, dict[str, int]], kind: str) -> dict[str, dict[str, int]]:
    known = {(a, b) for k, a, b in KNOWN_CYCLES if k == kind}
    return {a: {b: line for b, line in deps.items() if (a, b) not in known} for a, deps in graph.items()}


@pytest.mark.parametrize("kind", ["modules", "parts"])
def test_no_import_cycles_but_the_known(kind):
    graph = GRAPH if kind == "modules" else PART_GRAPH
    found = _components(_without_known(graph, kind))
    assert not found, f"import cycles between {kind}:\n  " + "\n  ".join(_describe(c, kind == "parts") for c in found)


def test_known_cycles_are_still_there():
    def closes(kind: str, importer: str, imported: str) -> bool:
        graph = GRAPH if kind == "modules" else PART_GRAPH
        return imported in graph.get(importer, {}) and any(importer in c and imported in c for c in _components(graph))

    stale = [f"{a} -> {b}" for kind, a, b in KNOWN_CYCLES if not closes(kind, a, b)]
    assert not stale, f"{stale} no longer close an import cycle: remove them from KNOWN_CYCLES"


def test_library_does_not_import_cli():
    bad = [v for v in _violations(ROOT, (f"{ROOT}.cli",)) if not v.startswith(f"{ROOT}.cli")]
    assert not bad, bad


@pytest.mark.parametrize(("package", "forbidden"), [
    ("data", ("envs",)),
    ("attention", ("envs", "experts", "evaluation")),
    ("policies", ("envs", "evaluation", "attention")),
    ("tasks", ("data", "envs", "attention", "policies", "evaluation", "experts", "training")),
])
def test_dependency_direction(package, forbidden):
    bad = _violations(f"{ROOT}.{package}", tuple(f"{ROOT}.{f}" for f in forbidden))
    assert not bad, bad
