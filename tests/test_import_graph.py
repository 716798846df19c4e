"""The import graph of the project's modules: no circle, and the layers point down only
(nico_sim <- collect <- model).

Read with ``ast`` from the source, without importing anything. Counted are the imports a
module runs when it is imported: those at module level, including those under
``if``/``try`` (``if TYPE_CHECKING:`` too, so a type-only import cannot close a circle
either); imports inside functions run later, on demand, and are left out.
"""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("nico_sim", "collect", "model")
# which top-level packages each layer may import
ALLOWED = {"nico_sim": {"nico_sim"}, "collect": {"nico_sim", "collect"}, "model": {"nico_sim", "collect", "model"}}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _module_level_imports(tree: ast.Module):
    """Import statements not inside a function or class body."""
    todo = list(tree.body)
    while todo:
        node = todo.pop()
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        elif isinstance(node, (ast.If, ast.Try, ast.With)):
            for field in ("body", "orelse", "finalbody", "handlers"):
                todo.extend(getattr(node, field, []))
        elif isinstance(node, ast.ExceptHandler):
            todo.extend(node.body)


def _resolve(node: ast.ImportFrom, module: str, is_package: bool) -> str:
    if not node.level:
        return node.module or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def import_graph() -> dict[str, set[str]]:
    """{module: the project modules it imports at module level}."""
    files = {_module_name(p): p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in files.items():
        deps: set[str] = set()
        for node in _module_level_imports(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                base = _resolve(node, name, path.name == "__init__.py")
                # `from pkg import mod` imports the module pkg.mod where there is one
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in files else base for a in node.names]
            for target in targets:
                while target and target not in files:  # a.b.c of a module a.b
                    target = target.rpartition(".")[0]
                if target and target != name:
                    deps.add(target)
                # importing a.b.c runs a/__init__ and a/b/__init__ first
                parent = target.rpartition(".")[0]
                while parent:
                    if parent in files and parent != name and not name.startswith(parent + "."):
                        deps.add(parent)
                    parent = parent.rpartition(".")[0]
        graph[name] = deps
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle as [a, b, ..., a], or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for dep in sorted(graph.get(node, ())):
            if state.get(dep) == 1:
                return path[path.index(dep):] + [dep]
            if dep not in state and (found := visit(dep)):
                return found
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_find_cycle_finds_a_circle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_the_graph_sees_relative_and_package_imports():
    graph = import_graph()
    assert "collect.layout" in graph["collect.packed"]
    assert any(dep.startswith("nico_sim.") for dep in graph["nico_sim.world"])


def test_no_import_circle():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import circle: " + " -> ".join(cycle)


def test_layers_import_only_downwards():
    wrong = sorted(f"{name} imports {dep}" for name, deps in import_graph().items() for dep in deps
                   if dep.split(".")[0] not in ALLOWED[name.split(".")[0]])
    assert not wrong, "\n".join(wrong)


def test_layers_import_only_downwards_inside_functions_too():
    """The layering holds for every import, not only those at module level."""
    wrong = []
    for pkg in ("nico_sim", "collect"):
        for path in (ROOT / pkg).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, ast.Import):
                    tops = [a.name.split(".")[0] for a in node.names]
                elif isinstance(node, ast.ImportFrom) and not node.level:
                    tops = [(node.module or "").split(".")[0]]
                else:
                    continue
                wrong += [f"{path.relative_to(ROOT)}:{node.lineno} imports {t}" for t in tops
                          if t in PACKAGES and t not in ALLOWED[pkg]]
    assert not wrong, "\n".join(wrong)
