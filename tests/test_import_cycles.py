"""No import cycles in taskpose: between its modules, nor between its subpackages.

The imports are read with ``ast`` (nothing is imported): module-level and function-level,
absolute and relative, ``import a.b`` and ``from a import b`` (``b`` a module or a name in
``a``). A module imports its package too (``import taskpose.x.y`` runs ``taskpose/x/__init__``),
but that edge is Python's, not the module's, and is left out; what a package's ``__init__``
imports counts as the package's.
"""
from __future__ import annotations

import ast
from pathlib import Path

import taskpose

ROOT = Path(taskpose.__file__).parent


def _module_names() -> dict[str, Path]:
    out = {}
    for path in sorted(ROOT.rglob("*.py")):
        parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _resolve(module: str, is_package: bool, level: int, name: str | None) -> str:
    """The absolute name of ``from <level dots><name> import ...`` written in ``module``."""
    if level == 0:
        return name or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[:len(base) - (level - 1)] if level > 1 else base
    return ".".join(base + ([name] if name else []))


def _target(name: str, modules) -> str | None:
    """The taskpose module ``name`` refers to: itself, or the longest module prefix of it."""
    while name:
        if name in modules:
            return name
        name = name.rpartition(".")[0]
    return None


def import_graph() -> dict[str, set[str]]:
    """module -> the taskpose modules it imports (at any depth of its code)."""
    modules = _module_names()
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for module, path in modules.items():
        is_package = path.name == "__init__.py"
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
            names = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = _resolve(module, is_package, node.level, node.module)
                # ``from pkg import sub`` imports the module pkg.sub when there is one, else a name of pkg
                names = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base
                         for alias in node.names]
            for name in names:
                target = _target(name, modules)
                if target is not None and target != module:
                    graph[module].add(target)
    return graph


def package_graph(graph) -> dict[str, set[str]]:
    """taskpose.X -> the other taskpose.Y it imports (top-level modules count as their own)."""
    def top(m):
        return ".".join(m.split(".")[:2])

    out: dict[str, set[str]] = {}
    for module, targets in graph.items():
        out.setdefault(top(module), set())
        for t in targets:
            if top(t) != top(module) and top(module) != "taskpose" and top(t) != "taskpose":
                out[top(module)].add(top(t))
    return out


def cycles(graph) -> list[list[str]]:
    """Every strongly connected component of more than one node (Tarjan), each as one cycle through it."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def connect(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(_a_cycle(graph, set(component)))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return sorted(found)


def _a_cycle(graph, component: set[str]) -> list[str]:
    """A shortest cycle through the component's first node, by breadth-first search inside it."""
    start = min(component)
    paths = {start: [start]}
    queue = [start]
    while queue:
        v = queue.pop(0)
        for w in sorted(graph.get(v, ()) & component):
            if w == start:
                return paths[v] + [start]
            if w not in paths:
                paths[w] = paths[v] + [w]
                queue.append(w)
    return sorted(component)  # pragma: no cover - a strongly connected component always has one


def _describe(found, graph) -> str:
    """Each cycle, and every module of its strongly connected component with what it imports there."""
    out = []
    for c in found:
        members = set(c)
        changed = True
        while changed:  # the whole component: nodes reachable from the cycle that reach back into it
            changed = False
            for v in graph:
                if v not in members and graph[v] & members and _reaches(graph, members, v):
                    members.add(v)
                    changed = True
        edges = ", ".join(f"{v} imports {', '.join(sorted(graph[v] & members))}" for v in sorted(members))
        out.append(f"{' -> '.join(c)} (in the cycle: {edges})")
    return "; ".join(out)


def _reaches(graph, members, v) -> bool:
    """Whether ``members`` import ``v`` (directly or through others)."""
    seen, todo = set(), list(members)
    while todo:
        u = todo.pop()
        for w in graph.get(u, ()):
            if w == v:
                return True
            if w not in seen and w not in members:
                seen.add(w)
                todo.append(w)
    return False


def test_the_walk_reads_relative_and_function_level_imports():
    graph = import_graph()
    assert "taskpose.errors" in graph["taskpose.estimators.run"]        # from ..errors import InputError
    assert "taskpose.estimators.scene" in graph["taskpose.estimators.run"]  # inside a function
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle_between_modules():
    graph = import_graph()
    found = cycles(graph)
    assert not found, f"import cycles between modules: {_describe(found, graph)}"


def test_no_import_cycle_between_subpackages():
    graph = package_graph(import_graph())
    found = cycles(graph)
    assert not found, f"import cycles between subpackages: {_describe(found, graph)}"
