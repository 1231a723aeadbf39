"""README.md cannot drift from the code: every fenced code block in it runs, as written.

- ```sh blocks run in bash (``set -e``), ```python blocks as a script file, in a scratch
  folder that holds a symbolic link to every top-level entry of the repository (so
  ``.venv``, ``cosim/``, the Makefile are where the README says) and receives the files
  the block writes; blocks run in order in the same folder, so a later block may use an
  earlier block's files.
- ```toml blocks must be valid scenarios; one preceded by ``<!-- readme-test: file NAME -->``
  is also written to NAME in the scratch folder, for the blocks after it.
- A block may be exempted only by the comment ``<!-- readme-test: skip REASON -->`` on
  the line before it; the test command itself is the one such block.
- The scenario-key and output tables in the README are the ones the code generates.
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
    out = []
    for m in FENCE.finditer(text):
        line = text.count("\n", 0, m.start()) + 1
        out.append({"lang": m["lang"], "body": m["body"], "skip": m["skip"], "file": m["file"], "line": line})
    return out


def test_readme_blocks_are_known_kinds_and_skips_have_reasons():
    bs = blocks()
    assert bs, "README.md has no fenced code blocks"
    assert {b["lang"] for b in bs} <= {"sh", "python", "toml", "text"}
    skipped = [b for b in bs if b["skip"] is not None]
    assert all(b["skip"].strip() for b in skipped)
    # only the test command may be exempt: running it here would run this test again
    assert [b["body"].strip() for b in skipped] == ["make test"]


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    # the blocks' make targets use the repository's .venv through a link: bring it up to
    # date here first (a no-op after make test), or make would try to build it in the link
    subprocess.run(["make", "-C", str(ROOT), "venv"], check=True, capture_output=True, timeout=1800)
    d = tmp_path_factory.mktemp("readme")
    for entry in ROOT.iterdir():
        if entry.name not in (".git", "results", "PSE.fmu") and not entry.name.startswith(".pytest"):
            (d / entry.name).symlink_to(entry)
    return d


# the blocks the default suite runs in a short version (the slow suite runs them as written)
SHORT = {"make demo": "make demo DEMO_ARGS='--t-end 2000'"}


@pytest.mark.parametrize("as_written", matrix([False, True], default=[False]), ids=["short", "as-written"])
def test_readme_blocks_run(scratch, as_written):
    env = dict(os.environ, MPLBACKEND="Agg", TI_SKIP_VERSION_CHECK="ON")
    env.pop("PYTHONPATH", None)
    ran = 0
    for b in blocks():
        if not as_written:
            b["body"] = SHORT.get(b["body"].strip(), b["body"])
        where = f"README.md line {b['line']} ({b['lang']})"
        if b["skip"] is not None or b["lang"] == "text":
            continue
        if b["lang"] == "toml":
            _check_scenario(b["body"], where)
            if b["file"]:
                (scratch / b["file"]).write_text(b["body"] + "\n")
            continue
        if b["lang"] == "sh":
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
    assert ran >= 4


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
    assert schema_markdown(ranges=False) in text, "the README's key table differs from schema_markdown(ranges=False)"
    assert markdown_table() in text, "the output table differs from pse_taichi.outputs.markdown_table()"
    ref = (ROOT / "docs" / "scenarios.md").read_text()
    assert schema_markdown() in ref, "docs/scenarios.md's key table differs from schema_markdown()"
    assert limits_markdown() in ref, "docs/scenarios.md's limits differ from limits_markdown()"


if __name__ == "__main__":  # print the generated tables, to paste into the README
    sys.path.insert(0, str(ROOT))
    from pse_taichi.outputs import markdown_table
    from pse_taichi.scenario import schema_markdown

    print(schema_markdown(ranges=False), "\n")
    print(markdown_table())
