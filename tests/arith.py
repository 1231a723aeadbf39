"""Comparisons of two implementations of one computation within a bound from the arithmetic.

Two codes that evaluate the same formulas in another order (the Taichi kernels and the
NumPy oracle, a build for another CPU, Taichi's fast math) agree only to rounding, and
how far rounding carries depends on the quantity: a position to the ulps of the largest
coordinate, a velocity or an acceleration derived from it to that times the step's
rates.  :func:`assert_within` compares against such a bound and, when it fails, names the
item, where and by how much; bit-for-bit comparisons stay for the same code on the same
input (rollback, resume, determinism).
"""
from __future__ import annotations

import numpy as np

EPS = float(np.finfo(np.float64).eps)


ARITHMETIC_VARIABLES = ("PSE_FAST_MATH", "OPENBLAS_CORETYPE")   # make test-portable sets them


def arithmetic_environment() -> dict[str, str]:
    """The variables of this process that choose the arithmetic (empty in the default run),
    for a child process that must compute as this one does but has an environment of its
    own."""
    import os

    return {k: os.environ[k] for k in ARITHMETIC_VARIABLES if k in os.environ}


def ulp_of_max(x) -> float:
    """One unit in the last place, relative, of the largest |x| (same unit as x)."""
    return EPS * float(np.max(np.abs(np.asarray(x, float)))) if np.size(x) else 0.0


def assert_within(name: str, got, want, bound: float) -> float:
    """|got - want| <= bound everywhere (NaNs must match); returns the largest share of the
    bound used.  The message names ``name``, the worst index, both values and the share."""
    got, want = np.asarray(got, float), np.asarray(want, float)
    assert got.shape == want.shape, f"{name}: shape {got.shape} against {want.shape}"
    nan_g, nan_w = np.isnan(got), np.isnan(want)
    assert np.array_equal(nan_g, nan_w), f"{name}: NaN at {np.argwhere(nan_g != nan_w)[:5].tolist()} in one only"
    diff = np.where(nan_g, 0.0, np.abs(got - want))
    if diff.size == 0:
        return 0.0
    worst = np.unravel_index(int(np.argmax(diff)), diff.shape)
    d = float(diff[worst])
    assert d <= bound, (f"{name}: |difference| {d:.3g} at {tuple(int(i) for i in worst)} "
                        f"({got[worst]!r} against {want[worst]!r}) exceeds the bound {bound:.3g} "
                        f"({d / bound if bound > 0 else np.inf:.3g} of it)")
    return d / bound if bound > 0 else 0.0


def fast_math() -> bool:
    """Whether this process's kernels are compiled with Taichi's fast math (make
    test-portable; :func:`pse_taichi.core.runtime.fast_math`).  Then LLVM may round an
    entry of a vectorized loop otherwise than one of its scalar remainder, so a result can
    depend on where in an array a number sits (a batched member's block against its own
    run's arrays); without it each entry's arithmetic is the same wherever it sits."""
    from pse_taichi.core.runtime import fast_math as kernels_fast_math

    return kernels_fast_math()


def assert_close_series(name: str, got, want, rtol: float, floor: float = 1e-14) -> float:
    """:func:`assert_within` with the bound ``rtol`` times the largest finite |want| (a
    series of one quantity, whose rounding scales with its size), at least ``floor`` (the
    rounding noise of a quantity that is zero in exact arithmetic, such as the
    out-of-plane angle of a planar motion, in its own unit)."""
    finite = np.abs(np.asarray(want, float))
    finite = finite[np.isfinite(finite)]
    return assert_within(name, got, want, max(rtol * (float(finite.max()) if finite.size else 0.0), floor))
