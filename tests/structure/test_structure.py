"""Structure of the package: short functions, no import cycles, control/ does not reach into evaluate/, one
enum-member style.

Measured statically (``ast``), so these tests import nothing heavy and take well under a second.
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[2] / "costmap_data"
MAX_FUNCTION_LINES = 100
"""The hard limit (80 is the aim, see docs/ARCHITECTURE.md)."""
KNOWN_LONG: dict[str, str] = {}
"""Functions over the limit that their owners still have to split, with why (none left)."""
KNOWN_CYCLES: list[list[str]] = []
"""Import cycles still to break (any other cycle fails)."""


@functools.cache
def _modules() -> dict[str, ast.Module]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = ast.parse(path.read_text(encoding="utf-8"), str(path))
    return out


def function_lengths() -> list[tuple[int, str]]:
    """(lines, "module:function") of every function and method, longest first."""
    found = []
    for name, tree in _modules().items():
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                assert node.end_lineno is not None
                found.append((node.end_lineno - node.lineno + 1, f"{name}:{node.name}"))
    return sorted(found, reverse=True)


def import_graph() -> dict[str, set[str]]:
    """Module -> the package modules it imports (at any depth: function-level imports count too)."""
    modules = _modules()
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for name, tree in modules.items():
        for node in ast.walk(tree):
            targets: list[str] = []
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            for t in targets:
                if t in modules and t != name:
                    graph[name].add(t)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def _package_edges(graph: dict[str, set[str]]) -> set[tuple[str, str]]:
    return {(a, b) for a, bs in graph.items() for b in bs}


def test_no_function_over_the_limit() -> None:
    long = [(n, f) for n, f in function_lengths() if n > MAX_FUNCTION_LINES and f not in KNOWN_LONG]
    assert not long, f"functions over {MAX_FUNCTION_LINES} lines: {long}"


def test_no_import_cycle() -> None:
    graph = import_graph()
    # A package's __init__ re-exporting its own modules is not a cycle between concerns.
    for name in graph:
        graph[name] = {t for t in graph[name] if not (name.startswith(t + ".") or t.startswith(name + "."))}
    assert [c for c in cycles(graph) if c not in KNOWN_CYCLES] == []


def test_control_does_not_import_evaluate() -> None:
    bad = sorted((a, b) for a, b in _package_edges(import_graph())
                 if a.startswith("costmap_data.control") and b.startswith("costmap_data.evaluate"))
    assert bad == []


def test_enum_members_are_lower_case() -> None:
    """One member style across the package: members spelled like their (lower-case) values."""
    bad = []
    for name, tree in _modules().items():
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef) and any(getattr(b, "id", getattr(b, "attr", "")) == "Enum"
                                                      for b in node.bases):
                bad += [f"{name}.{node.name}.{t.id}" for st in node.body if isinstance(st, ast.Assign)
                        for t in st.targets if isinstance(t, ast.Name) and t.id != t.id.lower()]
    assert bad == []


if __name__ == "__main__":  # python tests/structure/test_structure.py: the 15 longest functions and any cycle
    for n, f in function_lengths()[:15]:
        print(f"{n:4d}  {f}")
    print("cycles:", cycles(import_graph()))
