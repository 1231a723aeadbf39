"""Every file or folder of the repository that a document, docstring or comment names
exists: a module moved or a test renamed leaves no pointer to where it used to be.

Looked at: README.md, docs/*.md, benchmarks/README.md, the Makefile, .ci/run and the
Python and C sources.  CHANGELOG.md is history and may name paths that are gone.  A
name is a path when it starts with one of the repository's top-level folders (not in
the middle of a longer path, such as an FMU's ``resources/python/pse_taichi/``); a name
with ``*`` must match at least one file.
"""
from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
TOP = ("pse_taichi", "fmu", "cosim", "benchmarks", "tests", "examples", "docs")
PATH = re.compile(r"(?<![\w./<>-])(?:" + "|".join(TOP) + r")/[\w./*-]*")


def _documents() -> list[Path]:
    docs = [ROOT / "README.md", ROOT / "benchmarks" / "README.md", ROOT / "Makefile", ROOT / ".ci" / "run"]
    docs += sorted((ROOT / "docs").glob("*.md"))
    for top in TOP:
        for ext in ("*.py", "*.c"):
            docs += sorted(p for p in (ROOT / top).rglob(ext) if "__pycache__" not in p.parts)
    return docs


def named_paths(text: str) -> list[str]:
    """The repository paths named in ``text``, less trailing punctuation."""
    return [m.group(0).rstrip(".,;:") for m in PATH.finditer(text)]


def _exists(name: str) -> bool:
    if "*" in name:
        return any(ROOT.glob(name))
    return (ROOT / name).exists()


def test_the_path_pattern_finds_paths_and_only_at_their_start():
    text = ("see `tests/fmu/test_fmu.py`, tests/physics/*.py and docs/fmu.md. Also "
            "resources/python/pse_taichi/ and <out>/2.0/cs/linux64/pse_taichi/<version>/")
    assert named_paths(text) == ["tests/fmu/test_fmu.py", "tests/physics/*.py", "docs/fmu.md"]


def test_every_path_a_document_names_exists():
    missing = []
    for doc in _documents():
        for i, line in enumerate(doc.read_text(errors="replace").splitlines(), 1):
            missing += [f"{doc.relative_to(ROOT)}:{i}: {name}" for name in named_paths(line) if not _exists(name)]
    assert not missing, "paths named but not in the repository:\n" + "\n".join(missing)
