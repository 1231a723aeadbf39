"""The process's Taichi runtime (pse_taichi/core/runtime.py): the lighter front end gives
Taichi's front end the same text as Taichi's own code, and its error messages keep the source."""
import random
import textwrap
from pathlib import Path

import pytest

from pse_taichi.core import runtime
from pse_taichi.core.runtime import ti
from pse_taichi.core.taichi_private import OneLineWrapper

TAICHI_LANG = Path(ti.__file__).parent / "lang"
PACKAGE = Path(runtime.__file__).parent.parent


def _caret_lines(line: str, rng: random.Random) -> list[str]:
    """Caret lines as Taichi's get_pos_info makes them for a node on ``line``: spaces to
    the node's column, carets to its end, padded with spaces to the line's length."""
    out = []
    for _ in range(3):
        a = rng.randrange(len(line) + 1)
        b = rng.randrange(a, len(line) + 1)
        hint = " " * a + "^" * (b - a)
        out.append(hint + " " * (len(line) - len(hint)))
    return out


def test_the_one_line_wrapper_wraps_every_source_and_caret_line_as_textwrap_does():
    rng = random.Random(7)
    texts = []
    for path in sorted(PACKAGE.rglob("*.py")) + sorted(TAICHI_LANG.rglob("*.py")):
        for line in path.read_text(encoding="utf-8").splitlines():
            texts.append(line)
            texts.extend(_caret_lines(line, rng))
    texts += ["", " ", " " * 200, "x" * 80, "x" * 81, "x" * 79 + "   ", "x" * 80 + " " * 5, " " * 78 + "yz",
              "\tindented(a, b)", "a\tb", "a = 1\n", "trailing tab\t", "a\rb", "a\x0bb", "a\x0cb",
              "x = 1 \u2003", "x = 1\u2003", "\u2003x", "µs = 1e-6  # µs", "a\xa0", "word-with-hyphens " * 4,
              "    return  a   +   b    "]
    alphabet = "ab -_.,(\t\u2003\xa0^ "
    texts += ["".join(rng.choice(alphabet) for _ in range(rng.randrange(0, 120))) for _ in range(3000)]
    fast, slow = OneLineWrapper(width=80), textwrap.TextWrapper(width=80)
    assert len(texts) > 20000
    for t in texts:
        assert fast.wrap(t) == slow.wrap(t), repr(t)


def test_taichi_front_end_uses_it_and_reads_a_function_s_source_once():
    from taichi.lang import kernel_impl
    from taichi.lang.ast import ast_transformer_utils

    assert ast_transformer_utils.TextWrapper is OneLineWrapper
    read = kernel_impl.getsourcelines
    before = read.reads.cache_info()

    def some_function():
        return 1

    first = read(some_function)
    assert read(some_function) is first and first[0][0].lstrip().startswith("def some_function")
    after = read.reads.cache_info()
    assert (after.misses, after.hits) == (before.misses + 1, before.hits + 1)


def test_a_kernel_that_does_not_compile_still_names_its_line_with_carets():
    runtime.init_taichi()

    @ti.kernel
    def broken() -> ti.f64:
        return 1.0 + not_defined_anywhere  # noqa: F821

    with pytest.raises(ti.TaichiNameError) as err:
        broken()
    msg = str(err.value)
    src = "        return 1.0 + not_defined_anywhere  # noqa: F821"
    col = src.index("not_defined")
    assert f"in broken:\n{src}\n" in msg
    assert "\n" + " " * col + "^" * len("not_defined_anywhere") in msg
    assert 'Name "not_defined_anywhere" is not defined' in msg
