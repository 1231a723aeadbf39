"""The integration formulas themselves: order conditions, stability on the oscillation axis."""
import numpy as np
import pytest

from pse_taichi.integrators import DIRK, bdf_coefficients, order_condition_residuals, stability_function


@pytest.mark.parametrize("name", sorted(DIRK))
def test_dirk_order_conditions_and_stiff_accuracy(name):
    d = DIRK[name]
    assert max(order_condition_residuals(d)) < 1e-14
    assert np.allclose(np.diag(d.A), d.gamma) and np.allclose(np.triu(d.A, 1), 0.0)
    assert d.c[-1] == pytest.approx(1.0)  # stiffly accurate: the last stage is the step


@pytest.mark.parametrize("name", sorted(DIRK))
def test_dirk_damps_oscillations_and_is_l_stable(name):
    """An undamped mode at h*omega = y must not grow; a stiff one must be killed."""
    d = DIRK[name]
    ys = np.linspace(1e-3, 50.0, 2000)
    amp = np.array([abs(stability_function(d, 1j * y)) for y in ys])
    assert np.all(amp <= 1.0 + 1e-14)
    assert abs(stability_function(d, -1e8)) < 1e-6
    # order 3: the amplitude error at small y is O(y^4), the phase error O(y^4)
    y = 0.05
    r = stability_function(d, 1j * y)
    assert abs(r - np.exp(1j * y)) < 0.1 * y ** 4


def test_bdf2_coefficients_reduce_to_constant_step_and_fall_back_to_euler():
    assert bdf_coefficients("bdf2", 1.0, 1.0, 5) == pytest.approx((1.5, -2.0, 0.5))
    assert bdf_coefficients("bdf2", 1.0, 1.0, 1) == (1.0, -1.0, 0.0)    # no history yet
    assert bdf_coefficients("bdf2", 3.0, 1.0, 5) == (1.0, -1.0, 0.0)    # ratio outside [0.5, 2]
    assert bdf_coefficients("euler", 1.0, 1.0, 5) == (1.0, -1.0, 0.0)
    c0, c1, c2 = bdf_coefficients("bdf2", 0.7, 1.0, 5)
    # exact for quadratics: q = t^2 at t = -1, 0, 0.7 (h = 0.7, h_prev = 1) gives qdot(0.7) = 1.4
    assert (c0 * 0.49 + c1 * 0.0 + c2 * 1.0) / 0.7 == pytest.approx(1.4)
