"""The solved initial relative equilibrium stays put for one orbit with the climbers at rest."""
import math

import numpy as np
import pytest

from pse_taichi import Scenario, Simulation, simulate

ORBIT = 2 * math.pi * math.sqrt(43164e3 ** 3 / 3.986004418e14)  # ~89 245 s


def at_rest(case, **over):
    sc = Scenario.load(case)
    rest = {f"climber.{i + 1}.speed": 0.0 for i in range(len(sc.data["climber"]))}
    return sc.with_overrides({**rest, "solver.t_end": ORBIT, "solver.dt": 20.0,
                              "solver.output_interval": ORBIT / 20, **over})


def check_stays_put(r, zero_angles):
    for n in r.names:
        x = r[n]
        if ".alpha[" in n or ".beta[" in n:
            ref = 0.0 if zero_angles else x[0]
            assert np.max(np.abs(x - ref)) < 1e-6, n
        if ".tension_" in n:
            assert np.max(np.abs(x / x[0] - 1)) < 1e-6, n


def test_single_tether_equilibrium_for_one_orbit():
    r = simulate(at_rest("single"))
    assert r.status == "completed"
    check_stays_put(r, zero_angles=True)


def test_parallel_tethers_equilibrium_for_one_orbit():
    """Two tethers D/2 off the CoM vertical bow by ~1e-5 rad in equilibrium; that shape holds."""
    r = simulate(at_rest("C"))
    check_stays_put(r, zero_angles=False)
    assert np.max(np.abs(r["separation[1]"] / r["separation[1]"][0] - 1)) < 1e-5


def test_rotation_rate_is_solved_not_keplerian():
    sim = Simulation(at_rest("single", **{"solver.dt": 1.0}))
    kepler = math.sqrt(3.986004418e14 / 43164e3 ** 3)
    assert sim.omega0 != kepler
    assert abs(sim.omega0 / kepler - 1) < 1e-5  # an extended body: close to, not at, the Kepler rate
    r_cm = sim.diagnostics()["cm_radius"]
    assert abs(r_cm - 43164e3) < 1e-6
    # every node's net force in the rotating frame vanishes: the first step barely moves it
    q0 = sim.q.copy()
    sim.advance(1.0)
    rot = np.array([[math.cos(sim.omega0), -math.sin(sim.omega0)], [math.sin(sim.omega0), math.cos(sim.omega0)]])
    moved = sim.q[:, :2] - q0[:, :2] @ rot.T
    assert np.max(np.abs(moved)) < 1e-5  # m, after one second (a 1 s Euler step would err by 0.1 m)


@pytest.mark.parametrize("count", [3])
def test_three_tethers_rigid_support(count):
    """m >= 3: the outer satellites keep (m-1) D, the inner ones stay on the beam between them."""
    sc = Scenario({"tether": {"count": count}, "solver": {"t_end": 50.0},
                   "climber": [{"tether": 2, "start": 900e3, "stop": 100e3, "speed": 50.0}]})
    sim = Simulation(sc)
    sim.advance(50.0)
    top = sim.mesh.top_nodes()
    X = sim.q[top, :3]
    assert abs(np.linalg.norm(X[-1] - X[0]) - (count - 1) * 10e3) < 1e-6
    assert np.linalg.norm(X[1] - 0.5 * (X[0] + X[2])) < 1e-6
