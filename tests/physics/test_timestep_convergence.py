"""Libration converges at the integrator's order as the time step is refined (SPEC section 7).

Case C with slower climbers (10 m/s): the instantaneous start still slackens the lower
elements now and then (a tension kink, which caps the observed order at small h), but
less often than at 50 m/s.
"""
import numpy as np
import pytest

from pse_taichi import Scenario, simulate

# the coarse steps and Backward Euler runs here are meant not to resolve the motion; that
# their energy does not balance (the run's RuntimeWarning) is expected
pytestmark = pytest.mark.filterwarnings("ignore:.*energy balance is off:RuntimeWarning")

T_END = 300.0


def alphas(integrator, dt, **overrides):
    r = simulate(Scenario.load("C").with_overrides(
        {"climber.1.speed": 10.0, "climber.2.speed": -10.0, "solver.t_end": T_END, "solver.dt": dt, "solver.integrator": integrator, "solver.output_interval": 20.0,
         "solver.tolerance": 1e-13, **overrides}))
    return np.array([r[n] for n in r.names if ".alpha[" in n])


@pytest.fixture(scope="module")
def reference():
    return alphas("bdf2", 0.0625)


@pytest.mark.parametrize("integrator,order", [("euler", 1), ("bdf2", 2), ("generalized_alpha", 2)])
def test_libration_converges_at_integrator_order(reference, integrator, order):
    e1 = np.max(np.abs(alphas(integrator, 2.0) - reference))
    e2 = np.max(np.abs(alphas(integrator, 1.0) - reference))
    assert e1 > 0 and e2 > 0
    rate = np.log2(e1 / e2)
    assert order - 0.25 < rate < order + 0.35, (e1, e2, rate)

