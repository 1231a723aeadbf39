"""The largest classes and functions of the package and the FMU, in lines.

    python benchmarks/code_sizes.py                 # this checkout
    python benchmarks/code_sizes.py --root DIR --most 10

Walks the AST of ``pse_taichi/**/*.py`` and ``fmu/*.py`` under ``--root`` (a checkout or
a ``git worktree`` of another revision) and prints the ``--most`` largest classes and
functions (methods and nested functions included), each as ``lines file:name``.
"""
from __future__ import annotations

import argparse
import ast
from pathlib import Path


def sizes(root: Path) -> tuple[list, list]:
    """(classes, functions): lists of (lines, "file:name"), largest first."""
    classes, functions = [], []
    for path in sorted([*root.glob("pse_taichi/**/*.py"), *root.glob("fmu/*.py")]):
        for node in ast.walk(ast.parse(path.read_text())):
            where = f"{path.relative_to(root)}:{getattr(node, 'name', '')}"
            if isinstance(node, ast.ClassDef):
                classes.append((node.end_lineno - node.lineno + 1, where))
            elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                functions.append((node.end_lineno - node.lineno + 1, where))
    return sorted(classes, reverse=True), sorted(functions, reverse=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", type=Path, default=Path(__file__).resolve().parent.parent,
                    help="the checkout to measure (default: this one)")
    ap.add_argument("--most", type=int, default=6, help="how many of each to print")
    a = ap.parse_args(argv)
    classes, functions = sizes(a.root)
    for title, rows in (("classes", classes), ("functions", functions)):
        print(f"{title}: " + "; ".join(f"{k} {n}" for k, n in rows[:a.most]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
