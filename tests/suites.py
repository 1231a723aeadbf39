"""Which part of a test's matrix the default suite runs.

The default suite (``make test``) runs a short version of every property: one or a few
points of each test's matrix.  The rest of the matrix is marked ``slow`` and runs in
``make test-slow``, which CI runs too, so nothing is lost, only moved.
"""
from __future__ import annotations

import pytest


def matrix(values, default, ids=None) -> list:
    """``values`` as pytest parameters, each not in ``default`` marked slow.

    ``values``: the test's parameter values (tuples for several arguments); ``default``:
    the ones the default suite runs (each must be one of ``values``).
    """
    values, default = list(values), list(default)
    unknown = [d for d in default if d not in values]
    if unknown or not default:
        raise ValueError(f"default points {unknown or default} are not a part of the matrix {values}")
    marks = lambda v: () if v in default else (pytest.mark.slow,)   # noqa: E731
    if ids is None:
        return [pytest.param(*(v if isinstance(v, tuple) else (v,)), marks=marks(v)) for v in values]
    return [pytest.param(*(v if isinstance(v, tuple) else (v,)), marks=marks(v), id=i) for v, i in zip(values, ids)]
