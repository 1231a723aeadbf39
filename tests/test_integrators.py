"""The integration formulas themselves."""
import numpy as np
import pytest

from pse_taichi.integrators import bdf_coefficients


def test_bdf2_coefficients_reduce_to_constant_step_and_fall_back_to_euler():
    assert bdf_coefficients("bdf2", 1.0, 1.0, 5) == pytest.approx((1.5, -2.0, 0.5))
    assert bdf_coefficients("bdf2", 1.0, 1.0, 1) == (1.0, -1.0, 0.0)    # no history yet
    assert bdf_coefficients("bdf2", 3.0, 1.0, 5) == (1.0, -1.0, 0.0)    # ratio outside [0.5, 2]
    assert bdf_coefficients("euler", 1.0, 1.0, 5) == (1.0, -1.0, 0.0)
    c0, c1, c2 = bdf_coefficients("bdf2", 0.7, 1.0, 5)
    # exact for quadratics: q = t^2 at t = -1, 0, 0.7 (h = 0.7, h_prev = 1) gives qdot(0.7) = 1.4
    assert (c0 * 0.49 + c1 * 0.0 + c2 * 1.0) / 0.7 == pytest.approx(1.4)


def test_bdf3_would_amplify_an_undamped_oscillation():
    """Why the formulas stop at BDF2: BDF3's roots leave the unit circle on the imaginary axis."""
    for y in (0.05, 0.3, 1.0):
        z = 1j * y
        bdf2 = np.abs(np.roots([1.5 - z, -2.0, 0.5])).max()
        bdf3 = np.abs(np.roots([11 / 6 - z, -3.0, 1.5, -1 / 3])).max()
        assert bdf2 < 1.0 < bdf3
