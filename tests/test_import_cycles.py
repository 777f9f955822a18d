"""No import circle among the modules issue #39 untangled (item 6).

Every module under neuroplan/ is parsed with ``ast``; each ``import`` and ``from ... import``
in it, at module level or inside a function or class (a deferred import is an edge all the
same), becomes an edge to the module it names, relative imports resolved, a package's
``__init__.py`` counting as the package. ``from pkg import name`` is an edge to ``pkg.name``
when that is a module, else to ``pkg``. (The parent packages Python initialises on the way
are not counted as edges: every submodule would otherwise close a circle with its own
package's ``__init__``.)
"""

from __future__ import annotations

import ast
from pathlib import Path

import neuroplan

ROOT = Path(neuroplan.__file__).resolve().parent

#: the three two-file circles of issue #39 item 6, broken by leaf modules
UNTANGLED = (
    "neuroplan.bench.bank", "neuroplan.bench.harness",
    "neuroplan.problems.horizon", "neuroplan.problems.shooting_derivatives",
    "neuroplan.results.io", "neuroplan.results.plans",
)


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(ROOT.rglob("*.py")):
        parts = ("neuroplan",) + path.relative_to(ROOT).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def import_graph() -> dict[str, set[str]]:
    """module -> the neuroplan modules it imports (module-level and deferred imports alike)."""
    mods = _modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}

    def known(name: str) -> str | None:  # the longest prefix of a dotted name that is a module
        parts = name.split(".")
        for i in range(len(parts), 0, -1):
            if ".".join(parts[:i]) in mods:
                return ".".join(parts[:i])
        return None

    for mod, path in mods.items():
        is_pkg = path.name == "__init__.py"
        package = mod if is_pkg else mod.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")
                    base = base[: len(base) - (node.level - 1)]
                    src = ".".join(base + ([node.module] if node.module else []))
                else:
                    src = node.module or ""
                for a in node.names:
                    sub = f"{src}.{a.name}"
                    targets.append(sub if sub in mods else src)
            for t in targets:
                k = known(t)
                if k is not None and k != mod:
                    graph[mod].add(k)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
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

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def a_cycle(graph: dict[str, set[str]], comp: list[str]) -> list[str]:
    """One circle through the component's first module: [a, b, ..., a]."""
    members = set(comp)
    start = comp[0]
    prev = {start: None}
    queue = [start]
    while queue:  # breadth first, inside the component, back to start
        v = queue.pop(0)
        for w in sorted(graph[v] & members):
            if w == start:
                path = [v]
                while prev[path[-1]] is not None:
                    path.append(prev[path[-1]])
                return path[::-1] + [start]
            if w not in prev:
                prev[w] = v
                queue.append(w)
    return comp


def test_graph_sees_deferred_and_relative_imports():
    g = import_graph()
    assert "neuroplan.results" in g and "neuroplan.results.io" in g["neuroplan.results"]  # __init__ as the package
    assert "neuroplan.problems" in g["neuroplan.bench.harness"]  # `from ..problems import HorizonProblem`, deferred
    assert "neuroplan.solvers.ipopt" in {w for v in g for w in g[v]}


def test_no_cycle_through_the_untangled_modules():
    g = import_graph()
    bad = [c for c in cycles(g) if set(c) & set(UNTANGLED)]
    assert not bad, "import cycles through issue #39's modules: " + "; ".join(
        " -> ".join(a_cycle(g, c)) + f" (component of {len(c)}: {', '.join(c)})" for c in bad)


def test_no_import_cycle_anywhere_in_the_package():
    """The last circle, experiments/driver <-> experiments/sweep (through clean_stale_temp), is
    broken by the leaf experiments/tempfiles.py: no module of neuroplan is on a cycle."""
    g = import_graph()
    found = cycles(g)
    assert not found, "import cycles: " + "; ".join(" -> ".join(a_cycle(g, c)) for c in found)


if __name__ == "__main__":  # lists every circle the package still has
    G = import_graph()
    for comp in cycles(G):
        print(" -> ".join(a_cycle(G, comp)), f"[{len(comp)} modules]")
