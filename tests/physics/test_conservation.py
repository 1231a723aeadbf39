"""Invariants of the continuous model and their discrete drift (SPEC section 7, conservation).

- Angular momentum about the Earth's centre is conserved while the climbers move (the
  drive is internal); its drift shrinks at the integrator's order.
- With the climbers at rest and no damping the energy drift does the same.
- With the climbers moving, E(t2) - E(t1) = -int lambda_c pdot_c dt (the drive's work);
  a wrong transport force F_p or a wrong p-row breaks it.
"""
import numpy as np
import pytest

from pse_taichi import Scenario, Simulation, simulate

# the coarse steps and Backward Euler runs here are meant not to resolve the motion; that
# their energy does not balance (the run's RuntimeWarning) is expected
pytestmark = pytest.mark.filterwarnings("ignore:.*energy balance is off:RuntimeWarning")


def drift_H(integrator, dt, t_end):
    r = simulate(Scenario.load("C").with_overrides(
        {"solver.t_end": t_end, "solver.dt": dt, "solver.integrator": integrator, "solver.output_interval": 32.0}))
    h = r["angular_momentum_z"]
    assert np.all(np.abs(r["angular_momentum_x"]) < 1e-9 * abs(h[0]))  # planar case
    return abs(h[-1] - h[0]) / abs(h[0])


@pytest.mark.parametrize("integrator,order,dt,t_end,bound", [
    ("euler", 1, 1.0, 100.0, 1e-6),
    # BDF2's drift is at round-off over short runs with h ~ 1 s; over a whole transfer
    # with large steps it shows (the short Backward Euler restarts at the climber's start
    # and stop, h/16 each, contribute an O(h^2) part)
    ("bdf2", 2, 32.0, 16000.0, 2e-7),
    ("generalized_alpha", 2, 32.0, 16000.0, 2e-7),
])
def test_angular_momentum_drift_order_with_moving_climbers(integrator, order, dt, t_end, bound):
    d1, d2 = drift_H(integrator, dt, t_end), drift_H(integrator, dt / 2, t_end)
    ratio = d1 / d2
    assert 2 ** order * 0.85 < ratio < 2 ** (order + 1) * 1.15, (d1, d2)
    assert d1 < bound


def perturbed_energy_drift(integrator, dt, t_end=200.0):
    sc = Scenario.load("C").with_overrides({"climber.1.speed": 0.0, "climber.2.speed": 0.0,
                                            "solver.dt": dt, "solver.integrator": integrator,
                                            "solver.tolerance": 1e-13})
    sim = Simulation(sc)
    n = sim.mesh.climber_node[0]
    sim.v[n, 1] += 2.0  # kick the climber along-track: a libration/transverse oscillation
    sim.depth = 0  # the kicked state has no smooth history
    e0 = sim.diagnostics()["energy"]
    sim.advance(t_end)
    return abs(sim.diagnostics()["energy"] - e0), sim.diagnostics()["energy_kinetic"]


# generalized-alpha barely damps this oscillation: its drift at dt = 0.5 s (~1e2 J) is at
# the round-off floor of the energy (~1e-11 of 9e13 J), so it is measured at 2 s and 1 s
@pytest.mark.parametrize("integrator,order,dt", [("euler", 1, 1.0), ("bdf2", 2, 1.0), ("generalized_alpha", 2, 2.0)])
def test_energy_drift_order_climbers_at_rest(integrator, order, dt):
    d1, _ = perturbed_energy_drift(integrator, dt)
    d2, _ = perturbed_energy_drift(integrator, dt / 2)
    assert d1 / d2 > 2 ** order * 0.85, (d1, d2)
    assert d1 / d2 < 2 ** (order + 1) * 1.15, (d1, d2)


def test_energy_balance_with_moving_climbers():
    r = simulate(Scenario.load("C").with_overrides(
        {"solver.t_end": 200.0, "solver.dt": 0.5, "solver.output_interval": 50.0, "solver.tolerance": 1e-13}))
    E, W = r["energy"], r["climber_work"]
    dE = E[-1] - E[1]          # from t = 50 s, after the impulsive start
    dW = W[-1] - W[1]
    assert abs(dE) > 1e6       # the drive does real work (J)
    assert abs(dE - dW) < 1e-4 * abs(dE)


@pytest.mark.parametrize("case", ["C", "J"])
def test_presets_balance_their_energy_and_do_not_warn(case, recwarn):
    """Over 3000 s (J: remeshing, slack elements) the balance stays far inside the 1 %
    at which a run warns (over full transfers C's is ~0.002 % and J's ~0.12 %, so the
    0.2 % bound holds with room)."""
    r = simulate(Scenario.load(case).with_overrides({"solver.t_end": 3000.0, "solver.output_interval": 50.0}))
    assert 0.0 < r.stats["energy_imbalance"] < 2e-3, r.stats["energy_imbalance"]
    assert not [w for w in recwarn if "energy balance" in str(w.message)]
    at_rest = simulate(Scenario.load(case).with_overrides(
        {"solver.t_end": 100.0, "climber.1.speed": 0.0, "climber.2.speed": 0.0}))
    assert np.isnan(at_rest.stats["energy_imbalance"])   # no work: nothing to balance
