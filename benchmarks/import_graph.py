"""The package's import graph: which module imports which, the circles, and the layer rule.

    python benchmarks/import_graph.py            # the graph, one module a line
    python benchmarks/import_graph.py --check    # exit 1 on a circle or an upward import

Read from the source with :mod:`ast` (nothing is imported), so it also counts imports
made inside functions.  The layers, from the bottom: ``pse_taichi.core`` (arrays and
numbers only) < the top-level modules (scenario, outputs, simulation, io, plotting) <
``pse_taichi.analysis`` < ``pse_taichi.cli``.  A module may import its own layer or
lower ones; the core imports nothing of the package outside it.
"""
from __future__ import annotations

import argparse
import ast
import sys
from pathlib import Path

PACKAGE = "pse_taichi"
ROOT = Path(__file__).resolve().parent.parent / PACKAGE


def layer(module: str) -> int:
    parts = module.split(".")
    if len(parts) > 1 and parts[1] == "core":
        return 0
    if len(parts) > 1 and parts[1] == "analysis":
        return 2
    if module == f"{PACKAGE}.cli":
        return 3
    return 1


def modules(root: Path = ROOT) -> dict[str, Path]:
    out = {}
    for f in sorted(root.rglob("*.py")):
        rel = f.relative_to(root.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = f
    return out


def imports_of(module: str, path: Path, known: set[str]) -> set[str]:
    """The package modules that ``module`` imports (relative imports resolved)."""
    tree = ast.parse(path.read_text(), str(path))
    is_pkg = path.name == "__init__.py"
    base = module.split(".") if is_pkg else module.split(".")[:-1]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                stem = base[:len(base) - node.level + 1]
                target = ".".join(stem + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            names = [target] + [f"{target}.{a.name}" for a in node.names]
        else:
            continue
        for n in names:
            # the longest known module that the name starts with
            while n and n not in known:
                n = n.rpartition(".")[0]
            if n and n != module and n.startswith(PACKAGE):
                found.add(n)
    return found


def graph(root: Path = ROOT) -> dict[str, set[str]]:
    mods = modules(root)
    known = set(mods)
    g = {m: imports_of(m, p, known) for m, p in mods.items()}
    # a package's __init__ that only re-exports lazily is no edge worth counting
    return g


def cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in g.get(v, ()):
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

    for v in sorted(g):
        if v not in index:
            visit(v)
    return out


def upward(g: dict[str, set[str]]) -> list[tuple[str, str]]:
    """Imports of a higher layer than the importer's (the package root's lazy face excepted)."""
    return sorted((a, b) for a, bs in g.items() for b in bs
                  if a != PACKAGE and b != PACKAGE and layer(b) > layer(a))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--check", action="store_true", help="exit 1 on a circle or an upward import")
    a = p.parse_args(argv)
    g = graph()
    for m in sorted(g):
        print(f"{m} -> {', '.join(sorted(x.removeprefix(PACKAGE + '.') for x in g[m])) or '-'}")
    cyc, up = cycles(g), upward(g)
    print(f"circles: {cyc or 'none'}")
    print(f"upward imports: {up or 'none'}")
    return 1 if a.check and (cyc or up) else 0


if __name__ == "__main__":
    sys.exit(main())
