"""The package's modules import one way: no import cycle, counting imports made inside functions.

An import inside a function hides a cycle from Python's start-up (the cycle only bites when the
function first runs, in whatever order), so the graph here is built from every ``import`` and
``from ... import`` statement anywhere in a module, resolved like Python resolves them. A
package's ``__init__`` counts as a module of its own; ``from .x import y`` is an edge to the
submodule ``x.y`` when that is a module, else to ``x``.
"""

from __future__ import annotations

import ast
import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "backend"


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def import_graph(root: Path, package: str = "chaincal") -> dict[str, set[str]]:
    """Edges module -> modules of ``package`` it imports (anywhere in its source)."""
    files = {_module_name(p, root): p for p in (root / package).rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in files.items():
        is_pkg = path.name == "__init__.py"
        edges: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = (name if is_pkg else name.rpartition(".")[0]).split(".")
                    base = base[: len(base) - (node.level - 1)]
                    mod = ".".join(base + ([node.module] if node.module else []))
                else:
                    mod = node.module or ""
                targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in files else mod
                           for a in node.names]
            # ``import a.b.c`` also runs a and a.b: the nearest known module is the edge
            for t in targets:
                while t and t not in files:
                    t = t.rpartition(".")[0]
                if t and t != name:
                    edges.add(t)
        graph[name] = edges
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    for start in graph:
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    found.append(sorted(comp))
    return found


def _describe(graph: dict[str, set[str]], comp: list[str]) -> str:
    inside = set(comp)
    return "; ".join(f"{m} -> {', '.join(sorted(graph[m] & inside))}" for m in comp)


def test_no_import_cycle_in_the_package():
    graph = import_graph(ROOT)
    assert len(graph) > 50  # the whole package was read
    found = cycles(graph)
    assert not found, "import cycles: " + " | ".join(_describe(graph, c) for c in found)


def test_the_cycle_test_finds_a_cycle_made_inside_a_function(tmp_path):
    root = tmp_path / "backend"
    shutil.copytree(ROOT / "chaincal", root / "chaincal",
                    ignore=shutil.ignore_patterns("static", "__pycache__"))
    assert not cycles(import_graph(root))
    db = root / "chaincal" / "service" / "db.py"
    db.write_text(db.read_text() + "\n\ndef _late():\n    from .maintenance import backup\n")
    found = cycles(import_graph(root))
    assert found and {"chaincal.service.db", "chaincal.service.maintenance"} <= set(found[0])


def test_the_graph_resolves_relative_and_submodule_imports(tmp_path):
    pkg = tmp_path / "chaincal"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from .sub import b\n")
    (pkg / "sub" / "__init__.py").write_text("from .. import a\n")
    (pkg / "sub" / "b.py").write_text("import chaincal.sub\n")
    graph = import_graph(tmp_path)
    assert graph["chaincal.a"] == {"chaincal.sub.b"}
    assert graph["chaincal.sub"] == {"chaincal.a"}
    assert graph["chaincal.sub.b"] == {"chaincal.sub"}
    assert cycles(graph) == [["chaincal.a", "chaincal.sub", "chaincal.sub.b"]]
