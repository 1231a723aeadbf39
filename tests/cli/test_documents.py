"""The documents name only what exists, so a move or a rename cannot leave them behind.

- Every file or folder of the repository that a document, docstring or comment names
  exists.  Looked at: README.md, docs/*.md, benchmarks/README.md, the Makefile, .ci/run
  and the Python and C sources; CHANGELOG.md is history and may name paths that are
  gone.  A name is a path when it starts with one of the repository's top-level folders
  (not in the middle of a longer path, such as an FMU's ``resources/python/pse_taichi/``);
  a name with ``*`` must match at least one file.  What the project writes (a name with a
  part that .gitignore ignores, such as ``benchmarks/results/``) is exempt.
- Every ``--option`` of a ``pse ...`` command line in the documents is one that the
  command's parser has, spelled out (argparse would also take a prefix).
- Every ``--option`` of a ``python cosim/<name>.py`` or ``python benchmarks/<name>.py``
  command line in the documents is one that the script declares.
- docs/fmu.md's synopses of ``pse fmu build`` and ``build-drive`` list every option.
"""
from __future__ import annotations

import fnmatch
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
TOP = ("pse_taichi", "fmu", "cosim", "benchmarks", "tests", "examples", "docs")
PATH = re.compile(r"(?<![\w./<>-])(?:" + "|".join(TOP) + r")/[\w./*-]*")
OPTION = re.compile(r"(?<![\w-])--[a-z][a-z-]*")


def _markdown() -> list[Path]:
    """The documents for users: the READMEs and docs/."""
    return [ROOT / "README.md", ROOT / "benchmarks" / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def _documents() -> list[Path]:
    """Everything that may name a path: the documents, the Makefile, CI, the sources."""
    docs = [*_markdown(), ROOT / "Makefile", ROOT / ".ci" / "run"]
    for top in TOP:
        for ext in ("*.py", "*.c"):
            docs += sorted(p for p in (ROOT / top).rglob(ext) if "__pycache__" not in p.parts)
    return docs


def named_paths(text: str) -> list[str]:
    """The repository paths named in ``text``, less trailing punctuation."""
    return [m.group(0).rstrip(".,;:") for m in PATH.finditer(text)]


# the .gitignore patterns of what the project writes (results/, build/, *.fmu, ...)
OUTPUTS = [x.strip().rstrip("/") for x in (ROOT / ".gitignore").read_text().splitlines()
           if x.strip() and not x.startswith(("#", "!", "/"))]


def _exists(name: str) -> bool:
    """Whether the path is in the repository, or is one of its outputs (a run writes it)."""
    if any(fnmatch.fnmatch(part, pat) for part in Path(name).parts for pat in OUTPUTS):
        return True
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


def _subparser(parser, words: list[str]):
    """The (sub)parser that ``pse WORDS...`` reaches, and the words after its name."""
    while words:
        subs = [a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction"]
        if not subs or words[0] not in subs[0].choices:
            break
        parser, words = subs[0].choices[words[0]], words[1:]
    return parser, words


def _pse_lines() -> list[tuple[str, str]]:
    """(where, command) for each ``pse ...`` command line of the documents, continuation
    lines joined."""
    out = []
    for doc in _markdown():
        lines = doc.read_text().splitlines()
        i = 0
        while i < len(lines):
            line, start = lines[i].strip(), i
            while line.endswith("\\") and i + 1 < len(lines):
                i += 1
                line = line[:-1] + " " + lines[i].strip()
            if re.match(r"pse [a-z]", line):
                out.append((f"{doc.relative_to(ROOT)}:{start + 1}", line.split("#")[0]))
            i += 1
    return out


def test_documented_pse_commands_use_options_the_cli_has():
    from pse_taichi.cli import build_parser

    root = build_parser()
    lines = _pse_lines()
    assert len(lines) > 10, "the documents' pse command lines were not found"
    unknown = []
    for where, line in lines:
        parser, rest = _subparser(root, line.split()[1:])
        known = {s for a in parser._actions for s in a.option_strings}
        unknown += [f"{where}: {parser.prog} has no {flag}" for flag in OPTION.findall(" ".join(rest))
                    if flag not in known]
    assert not unknown, "\n".join(unknown)


def test_the_fmu_build_synopsis_lists_every_option():
    from pse_taichi.cli import build_parser

    root, lines = build_parser(), (ROOT / "docs" / "fmu.md").read_text().splitlines()
    for cmd in ("build", "build-drive"):
        parser, _ = _subparser(root, ["fmu", cmd])
        i = next(i for i, line in enumerate(lines) if line.split()[:3] == ["pse", "fmu", cmd])
        synopsis = lines[i]
        while lines[i + 1].strip().startswith("["):   # a synopsis wrapped onto indented lines
            i += 1
            synopsis += " " + lines[i].strip()
        for a in parser._actions:
            flags = [s for s in a.option_strings if s not in ("-h", "--help")]
            assert not flags or any(re.search(rf"\[{s}[ \]]", synopsis) for s in flags), \
                f"docs/fmu.md's synopsis of pse fmu {cmd} lacks {flags[-1]}"


SCRIPT = re.compile(r"python (?P<script>(?:cosim|benchmarks|fmu)/\w+\.py)(?P<args>[^`;|&\n]*)")


def test_documented_script_commands_use_options_the_scripts_have():
    """``python cosim/<name>.py --x`` or ``python benchmarks/<name>.py --x`` in a document:
    the script, or the ``_common.py`` beside it, declares ``--x`` (read from the source,
    without running it; argparse adds ``--help``)."""
    found, unknown = 0, []
    for doc in _markdown():
        for i, line in enumerate(doc.read_text().splitlines(), 1):
            for m in SCRIPT.finditer(line):
                found += 1
                script = ROOT / m["script"]
                common = script.parent / "_common.py"
                source = script.read_text() + (common.read_text() if common.exists() else "") + '"--help"'
                unknown += [f"{doc.relative_to(ROOT)}:{i}: {m['script']} has no {flag}"
                            for flag in OPTION.findall(m["args"])
                            if f'"{flag}"' not in source]
    assert found > 20, "the documents' script command lines were not found"
    assert not unknown, "\n".join(unknown)
