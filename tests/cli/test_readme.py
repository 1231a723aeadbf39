"""README.md cannot drift from the code: every fenced code block in it runs, as written.

- ```sh blocks run in bash (``set -e``), ```python blocks as a script file, in a scratch
  folder that holds a symbolic link to every top-level entry of the repository (so
  ``.venv``, ``cosim/``, the Makefile are where the README says) and receives the files
  the block writes; the blocks of one section (``## `` heading) run in order in one
  folder, so a later block may use an earlier block's files of its section; sections
  are independent and run as tests of their own (in parallel under pytest-xdist).
- ```toml blocks must be valid scenarios; one preceded by ``<!-- readme-test: file NAME -->``
  is also written to NAME in the scratch folder, for the blocks after it.
- A block may be exempted only by the comment ``<!-- readme-test: skip REASON -->`` on
  the line before it; the test command itself is the one such block.
- The output table in the README and the key table of docs/scenarios.md are the ones the code generates.
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from suites import matrix

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
FENCE = re.compile(r"(?:<!-- readme-test: (?:skip (?P<skip>[^>]*?)|file (?P<file>[\w.-]+)) -->\n)?"
                   r"```(?P<lang>\w+)\n(?P<body>.*?)\n```", re.S)
BLOCK_TIMEOUT = 600  # s, the longest block is the demo (a full case C transfer with figures)


def blocks() -> list[dict]:
    text = README.read_text()
    heads = [(m.start(), m.group(1)) for m in re.finditer(r"^## (.+)$", text, re.M)]
    out = []
    for m in FENCE.finditer(text):
        line = text.count("\n", 0, m.start()) + 1
        section = ([h for at, h in heads if at < m.start()] or [""])[-1]
        out.append({"lang": m["lang"], "body": m["body"], "skip": m["skip"], "file": m["file"], "line": line,
                    "section": section})
    return out


def sections() -> list[str]:
    """The README's sections that hold a block to run, in order."""
    return list(dict.fromkeys(b["section"] for b in blocks() if b["skip"] is None and b["lang"] != "text"))


def test_readme_blocks_are_known_kinds_and_skips_have_reasons():
    bs = blocks()
    assert bs, "README.md has no fenced code blocks"
    assert {b["lang"] for b in bs} <= {"sh", "python", "toml", "text"}
    skipped = [b for b in bs if b["skip"] is not None]
    assert all(b["skip"].strip() for b in skipped)
    # only the test command may be exempt: running it here would run this test again
    assert [b["body"].strip() for b in skipped] == ["make test"]


@pytest.fixture
def scratch(tmp_path):
    # the blocks' make targets use the repository's .venv through a link: bring it up to
    # date here first (a no-op after make test), or make would try to build it in the link
    subprocess.run(["make", "-C", str(ROOT), "venv"], check=True, capture_output=True, timeout=1800)
    for entry in ROOT.iterdir():
        if entry.name not in (".git", "results", "PSE.fmu") and not entry.name.startswith(".pytest"):
            (tmp_path / entry.name).symlink_to(entry)
    return tmp_path


# the blocks the default suite runs in a short version (the slow suite runs them as written):
# whole blocks replaced, the spans of the runs shortened, and the sweep and the ensemble
# in the calling process (their worker processes, which import Taichi, cost most of the
# sections' time)
SHORT = {"make demo": "make demo DEMO_ARGS='--t-end 500'"}
SHORT_SPANS = {"--t-end 1000 ": "--t-end 200 ", "--t-end 3000 ": "--t-end 600 ",
               "--workers 2 --out d.csv": "--workers 1 --out d.csv", "jobs=2)": "jobs=1)",
               '{"solver.t_end": 2000.0}': '{"solver.t_end": 500.0}',
               "--step 10 --out fmu-result.csv": "--step 10 --stop-time 2000 --out fmu-result.csv"}


def short(body: str) -> str:
    """``body`` as the default suite runs it."""
    body = SHORT.get(body.strip(), body)
    for written, shorter in SHORT_SPANS.items():
        body = body.replace(written, shorter)
    return body


ACTIVATE = ". .venv/bin/activate"


def pse_commands(body: str) -> list[str] | None:
    """The ``pse`` command lines of a sh block made of nothing else (and the activation),
    else None.  The default suite runs such a block's commands one after another in one
    Python process, through ``pse_taichi.cli.main`` as the ``pse`` script calls it: each
    ``pse`` process would spend most of a short run starting up (importing Taichi and
    Matplotlib, compiling the step kernel), which the slow suite still pays as written."""
    lines = [line.strip() for line in body.splitlines() if line.strip() and line.strip() != ACTIVATE]
    if len(lines) < 2 or not all(line.startswith("pse ") for line in lines):
        return None
    return lines


PSE_IN_ONE_PROCESS = """\
import shlex
import sys

from pse_taichi.cli import main

if __name__ == "__main__":   # Dask's worker processes import this file again
    for line in sys.argv[1:]:
        code = main(shlex.split(line)[1:])
        if code:
            sys.exit(f"{line}: exit {code}")
"""


@pytest.mark.parametrize("section", sections())
@pytest.mark.parametrize("as_written", matrix([False, True], default=[False]), ids=["short", "as-written"])
def test_readme_blocks_run(scratch, as_written, section):
    env = dict(os.environ, MPLBACKEND="Agg", TI_SKIP_VERSION_CHECK="ON")
    env.pop("PYTHONPATH", None)
    ran = 0
    for b in (b for b in blocks() if b["section"] == section):
        if not as_written:
            b["body"] = short(b["body"])
        where = f"README.md line {b['line']} ({b['lang']})"
        if b["skip"] is not None or b["lang"] == "text":
            continue
        if b["lang"] == "toml":
            _check_scenario(b["body"], where)
            if b["file"]:
                (scratch / b["file"]).write_text(b["body"] + "\n")
            continue
        commands = None if as_written or b["lang"] != "sh" else pse_commands(b["body"])
        if commands:
            script = scratch / f"readme_block_{b['line']}.py"
            script.write_text(PSE_IN_ONE_PROCESS)
            cmd = [str(ROOT / ".venv" / "bin" / "python"), script.name, *commands]
        elif b["lang"] == "sh":
            cmd = ["bash", "-e", "-c", b["body"]]
        else:
            script = scratch / f"readme_block_{b['line']}.py"
            script.write_text(b["body"] + "\n")
            cmd = [str(ROOT / ".venv" / "bin" / "python"), script.name]
        t0 = time.perf_counter()
        p = subprocess.run(cmd, cwd=scratch, env=env, capture_output=True, text=True, timeout=BLOCK_TIMEOUT)
        print(f"{where}: {time.perf_counter() - t0:.1f} s")
        assert p.returncode == 0, f"{where} failed ({p.returncode}):\n{b['body']}\n--- stdout\n{p.stdout[-3000:]}\n--- stderr\n{p.stderr[-3000:]}"
        ran += 1
    assert ran >= 1


def test_every_section_with_a_block_runs():
    """The parametrization above finds the blocks: the README's runnable blocks lie in
    these sections, and there are at least four of them to run."""
    runnable = [b for b in blocks() if b["skip"] is None and b["lang"] in ("sh", "python")]
    assert len(runnable) >= 4
    assert {b["section"] for b in runnable} <= set(sections())


def test_each_short_version_is_of_a_block_of_the_readme():
    """SHORT and SHORT_SPANS change blocks that the README has (else the short run would
    silently be the run as written)."""
    bodies = [b["body"] for b in blocks() if b["skip"] is None]
    assert all(any(b.strip() == whole for b in bodies) for whole in SHORT)
    assert all(any(written in b for b in bodies) for written in SHORT_SPANS)


def _check_scenario(text: str, where: str) -> None:
    import tomllib

    from pse_taichi.scenario import Scenario

    try:
        Scenario(tomllib.loads(text), where)
    except Exception as exc:  # noqa: BLE001 - any failure is the finding
        pytest.fail(f"{where}: not a valid scenario: {exc}")


def test_readme_tables_are_the_generated_ones():
    from pse_taichi.outputs import markdown_table
    from pse_taichi.scenario import limits_markdown, schema_markdown

    text = README.read_text()
    assert markdown_table() in text, "the output table differs from pse_taichi.outputs.markdown_table()"
    ref = (ROOT / "docs" / "scenarios.md").read_text()
    assert schema_markdown() in ref, "docs/scenarios.md's key table differs from schema_markdown()"
    assert limits_markdown() in ref, "docs/scenarios.md's limits differ from limits_markdown()"


if __name__ == "__main__":  # print the generated output table, to paste into the README
    sys.path.insert(0, str(ROOT))
    from pse_taichi.outputs import markdown_table

    print(markdown_table())
