"""Initial states other than the relative equilibrium (the paper's mesh study, Table 5):
each starts the axial relaxation its name says; the equilibrium stays put."""
import numpy as np
import pytest

from pse_taichi import Scenario, Simulation
from pse_taichi.core.equilibrium import INITIAL_STATES, quasi_static_strain
from pse_taichi.scenario import ScenarioError

L = 1000e3      # m, case C's tethers


def still(elements=2, **over):
    """Case C with the climbers at rest, Backward Euler at 0.01 s (the paper's scheme)."""
    return Scenario.load("C").with_overrides({"tether.elements": elements, "climber.1.speed": 0.0,
                                              "climber.2.speed": 0.0, "solver.integrator": "euler",
                                              "solver.dt": 0.01, **over})


def rotating(sim, X):
    """Inertial positions (n, 3) in the frame turning at the start's rate, m."""
    a = -sim.omega0 * sim.t
    c, s = np.cos(a), np.sin(a)
    return X @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T


def lengths(sim):
    """Main-to-sub-satellite distance of each tether, m."""
    return np.array([np.linalg.norm(sim.q[n[-1], :3] - sim.q[n[0], :3])
                     for n in (sim.mesh.tether_nodes(j) for j in range(sim.mesh.n_tethers))])


def tensions(sim):
    out = sim.outputs()
    return np.array([out[f"tether[{j + 1}].tension_{e}"] for j in range(2) for e in ("top", "bottom")])


def climber_drift(sim, t):
    """Largest displacement of a climber node in the rotating frame from 0 to t s, m."""
    nodes = sim.mesh.climber_node
    x0 = rotating(sim, sim.q[nodes, :3])
    sim.advance(t)
    return float(np.max(np.linalg.norm(rotating(sim, sim.q[nodes, :3]) - x0, axis=1)))


def test_equilibrium_stays_put_others_move():
    """From its own equilibrium a climber at rest moves ~2 cm in 20 s (Backward Euler's
    damping of the orbit at 0.01 s); from each other start (an equilibrium of no mesh but
    the coarsest) it moves by the relaxation's ~1 m (straight: interior nodes carry a
    uniform strain, so no net elastic force, and fall at the gravity gradient's
    3 Omega^2 dx ~ 1e-2 m/s^2 until the ends' pull arrives)."""
    drift = {k: climber_drift(Simulation(still(4, initial=k)), 20.0) for k in INITIAL_STATES}
    assert drift["equilibrium"] < 0.05, drift
    for k in ("straight-unstretched", "straight-stretched", "interpolated"):
        assert drift[k] > 10 * drift["equilibrium"], (k, drift)


def test_unstretched_start_tensions_grow_from_zero_and_tethers_stretch():
    sim = Simulation(still(initial="straight-unstretched"))
    np.testing.assert_allclose(lengths(sim), L, rtol=1e-12)
    assert np.max(np.abs(tensions(sim))) < 1e-6          # N: no strain, no tension
    assert np.allclose(sim.q[:, 2], 0.0) and np.allclose(sim.q[:, :3] @ [0.0, 1.0, 0.0], sim.q[:, 1])
    sim.advance(10.0)
    t10, l10 = tensions(sim), lengths(sim)
    sim.advance(20.0)
    # N, m: ~0.4 N and ~1 m at 20 s of the ~1e2 N and ~0.7 km of the equilibrium
    assert np.all(t10 > 0.01) and np.all(tensions(sim) > 2 * t10)
    assert np.all(l10 > L + 0.01) and np.all(lengths(sim) - L > 2 * (l10 - L))


def test_stretched_start_one_strain_everywhere():
    sim = Simulation(still(4, initial="straight-stretched"))
    eps = quasi_static_strain(sim.mesh, 43164e3, sim.mu)
    assert 1e-4 < eps < 1e-2                              # the rigid PSE's tension / EA
    np.testing.assert_allclose(lengths(sim), L * (1 + eps), rtol=1e-12)
    EA = sim.mesh.elem_prop[0, 1]
    np.testing.assert_allclose(tensions(sim), EA * eps, rtol=1e-9)   # top and bottom alike: uniform
    top0 = tensions(sim)[::2].copy()
    sim.advance(20.0)
    # the strain redistributes: the top carries more than the mean, the bottom less
    assert np.all(tensions(sim)[::2] > top0 * (1 + 1e-3))


def test_interpolated_start_is_the_coarse_equilibrium():
    """On the coarsest mesh it is the equilibrium itself; on a finer one its climbers sit
    where the coarse equilibrium has them, its other nodes on the coarse elements."""
    coarse = Simulation(still(2))
    same = Simulation(still(2, initial="interpolated"))
    np.testing.assert_array_equal(same.q, coarse.q)       # same code, same input
    assert same.omega0 == coarse.omega0
    fine = Simulation(still(6, initial="interpolated"))
    np.testing.assert_array_equal(fine.q[fine.mesh.climber_node], coarse.q[coarse.mesh.climber_node])
    own = Simulation(still(6))
    gap = np.max(np.linalg.norm(fine.q[:, :3] - own.q[:, :3], axis=1))
    assert 1e-3 < gap < 1e3                               # m: close to the fine equilibrium, not on it


def test_bad_initial_state_names_the_choices():
    with pytest.raises(ScenarioError, match="initial = 'straight'.*'equilibrium', 'straight-unstretched'"):
        still(initial="straight")
