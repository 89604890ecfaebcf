"""The import structure of the library: no cycles, and imports flow usvopt <- controllers <-
benchmarks only (read from the source with ast, every import statement, top level or not)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("usvopt", "controllers")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def _import_nodes(tree: ast.Module, top_level: bool):
    """The import statements of a module: all of them, or those run on import (outside
    function bodies)."""
    if not top_level:
        yield from ast.walk(tree)
        return
    todo = list(tree.body)
    while todo:
        node = todo.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            continue
        yield node
        todo.extend(ast.iter_child_nodes(node))


def _imports(name: str, path: Path, *, top_level: bool = False) -> set[str]:
    """Absolute names of the modules ``path`` imports (``from a import b`` gives ``a`` and,
    if it is a module, ``a.b``); ``top_level``: only the imports run on import."""
    is_pkg = path.name == "__init__.py"
    here = name.split(".") if is_pkg else name.split(".")[:-1]
    out = set()
    for node in _import_nodes(ast.parse(path.read_text(), str(path)), top_level):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[:len(here) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names)
    return out


def import_graph(*, top_level: bool = False) -> dict[str, set[str]]:
    """Edges between the modules of usvopt/ and controllers/."""
    mods = _modules()
    return {name: {d for d in _imports(name, path, top_level=top_level)
                   if d in mods and d != name}
            for name, path in mods.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle (a list of modules, first == last), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if m not in graph:
                continue
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state:
                found = visit(m)
                if found:
                    return found
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state:
            found = visit(n)
            if found:
                return found
    return None


def test_the_cycle_finder_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b", "numpy"}, "b": set()}) is None
    assert find_cycle({"a": {"a"}}) == ["a", "a"]


def test_graph_sees_relative_and_function_level_imports(tmp_path):
    src = tmp_path / "m.py"
    src.write_text("from .problem import X\nfrom ..base import B\nif X:\n    import usvopt.a\n"
                   "def f():\n    from . import codegen\n")
    assert _imports("controllers.ocp.m", src) >= {
        "controllers.ocp.problem", "controllers.base", "controllers.ocp.codegen", "usvopt.a"}
    top = _imports("controllers.ocp.m", src, top_level=True)
    assert "controllers.ocp.codegen" not in top and "usvopt.a" in top


def test_no_import_cycles_at_import_time():
    graph = import_graph(top_level=True)
    assert "controllers.ocp.hpipm_direct" in graph["controllers.ocp.rti"]
    assert "controllers.ocp.codegen" in graph["controllers.ocp.hpipm_direct"]
    cycle = find_cycle(graph)
    assert cycle is None, f"import cycle: {' -> '.join(cycle)}"


def test_the_ocp_package_has_no_cycle_even_through_function_level_imports():
    graph = import_graph()
    ocp = {m for m in graph if m == "controllers.ocp" or m.startswith("controllers.ocp.")}
    cycle = find_cycle({m: {d for d in graph[m] if d in ocp} for m in ocp})
    assert cycle is None, f"import cycle: {' -> '.join(cycle)}"
    # The package imports at the top only: a function-level import hides a cycle.
    for m in ocp:
        path = _modules()[m]
        assert _imports(m, path) == _imports(m, path, top_level=True), m


@pytest.mark.parametrize("package, forbidden", [("usvopt", {"controllers", "benchmarks"}),
                                                ("controllers", {"benchmarks"})])
def test_imports_flow_one_way(package, forbidden):
    bad = {m: sorted(d for d in _imports(m, p) if d.split(".")[0] in forbidden)
           for m, p in _modules().items() if m.split(".")[0] == package}
    assert not {m: d for m, d in bad.items() if d}
    assert any(m.startswith(package + ".") for m in _modules())


def test_the_ocp_package_keeps_its_names():
    import controllers.ocp as O

    for name in O.__all__:
        assert hasattr(O, name), name
    # Names other modules import from controllers.ocp, private ones included.
    for name in ("_ReferenceTable", "OBS_SIZE", "FAR_AWAY", "select_obstacle_slots",
                 "obstacle_parameters", "select_obstacles", "cache_dir", "TrackingOCP",
                 "IpoptSolver", "RTISolver", "with_residual", "nominal_dynamics"):
        assert hasattr(O, name), name
