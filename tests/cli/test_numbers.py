"""docs/check_numbers.py: every registered number is still in its document, the
comparison of each kind fails where it should, and the numbers reproduce (the cheap
ones here, all of them in the slow suite)."""
import importlib.util
import io
import math
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("check_numbers", ROOT / "docs" / "check_numbers.py")
numbers = importlib.util.module_from_spec(_spec)
sys.modules["check_numbers"] = numbers      # dataclasses look their module up there
_spec.loader.exec_module(numbers)


def test_every_registered_number_is_in_its_document():
    for e in numbers.NUMBERS:
        texts = numbers.shown(e)
        assert texts and all(t for t in texts), e.name


def test_a_document_that_loses_a_number_is_reported():
    e = numbers.Number("x", "README.md", "cmd", r"no such text (\d+) here", lambda: [1.0])
    out = io.StringIO()
    assert numbers.run([e], out) == 2 and "MISSING" in out.getvalue()


@pytest.mark.parametrize("kind, texts, fresh, ok", [
    ("digits", ["9.11"], [9.1149], True),
    ("digits", ["9.11"], [9.1201], False),          # more than one unit of the last digit
    ("digits", ["2065"], [2066.0], True),
    ("digits", ["–"], [math.nan], True),
    ("digits", ["–"], [2065.0], False),             # a contact where the document has none
    ("round-off", ["1.5e-13"], [4e-13], True),
    ("round-off", ["1.5e-13"], [2e-12], False),     # not of the same order
    ("count", ["15", "16"], [12, 16], True),        # consistent: a chaotic count moves
    ("count", ["15", "16"], [2, 16], False),
])
def test_each_kind_of_comparison(kind, texts, fresh, ok):
    e = numbers.Number("x", "README.md", "cmd", "", lambda: fresh, kind=kind, bound=1e-11)
    assert (not numbers.compare(e, texts, fresh)) == ok


@pytest.mark.parametrize("entry", [e.name for e in numbers.NUMBERS if not e.slow])
def test_cheap_numbers_reproduce(entry):
    out = io.StringIO()
    assert numbers.run([e for e in numbers.NUMBERS if e.name == entry], out) == 0, out.getvalue()


@pytest.mark.slow
@pytest.mark.parametrize("entry", [e.name for e in numbers.NUMBERS if e.slow])
def test_long_numbers_reproduce(entry):
    out = io.StringIO()
    assert numbers.run([e for e in numbers.NUMBERS if e.name == entry], out) == 0, out.getvalue()
