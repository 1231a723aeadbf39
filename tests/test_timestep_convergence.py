"""Libration converges at the integrator's order as the time step is refined (SPEC section 7).

Case C with slower climbers (10 m/s): the instantaneous start still slackens the lower
elements now and then (a tension kink, which caps the observed order at small h), but
less often than at 50 m/s.
"""
import numpy as np
import pytest

from pse_taichi import Scenario, simulate

T_END = 300.0


def alphas(integrator, dt, **overrides):
    r = simulate(Scenario.load("C").with_overrides(
        {"climber.1.speed": 10.0, "climber.2.speed": -10.0, "solver.t_end": T_END, "solver.dt": dt, "solver.integrator": integrator, "solver.output_interval": 20.0,
         "solver.tolerance": 1e-13, **overrides}))
    return np.array([r[n] for n in r.names if ".alpha[" in n])


@pytest.fixture(scope="module")
def reference():
    return alphas("bdf2", 0.0625)


@pytest.mark.parametrize("integrator,order", [("euler", 1), ("bdf2", 2)])
def test_libration_converges_at_integrator_order(reference, integrator, order):
    e1 = np.max(np.abs(alphas(integrator, 2.0) - reference))
    e2 = np.max(np.abs(alphas(integrator, 1.0) - reference))
    assert e1 > 0 and e2 > 0
    rate = np.log2(e1 / e2)
    assert order - 0.25 < rate < order + 0.35, (e1, e2, rate)


def test_sdirk3_is_third_order_once_slack_switches_are_located():
    """Each slack/taut switch is a kink of the axial force: a step across it has an
    O(h^3) local error whatever the method, which caps SDIRK3 at order 2.  Ending the
    steps at the switches restores order 3 (measured: rates 3.1, 3.2; unlocated 2.0, 1.8)."""
    ref = alphas("sdirk3", 0.25)
    hs = (10.0, 5.0, 2.5)
    located = [np.max(np.abs(alphas("sdirk3", h) - ref)) for h in hs]
    rates = np.log2(np.array(located[:-1]) / np.array(located[1:]))
    assert np.all(rates > 2.7), (located, rates)
    plain = [np.max(np.abs(alphas("sdirk3", h, **{"solver.locate_switches": False}) - ref)) for h in hs[:2]]
    assert np.log2(plain[0] / plain[1]) < 2.4, plain
    assert plain[1] > 10 * located[1], (plain, located)  # the kinks dominate the error
