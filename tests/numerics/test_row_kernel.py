"""The output-row kernel (pse_taichi.core.row_kernel) equals the NumPy observables
(pse_taichi.core.observables) on moving, remeshed states, to round-off."""
import numpy as np
import pytest

from pse_taichi import Scenario, Simulation
from pse_taichi.core import observables as obs
from pse_taichi.core import row_kernel as rk


@pytest.mark.parametrize("case, t", [("C", 300.0), ("J", 600.0), ("L", 400.0), ("single", 100.0)])
def test_row_kernel_equals_numpy_observables(case, t):
    sim = Simulation(Scenario.load(case))
    sim.advance(t)
    mesh, q, v = sim.mesh, sim.q, sim.v
    out = rk.RowEvaluator(mesh.elem_nodes, mesh.elem_prop, mesh.node_mass, sim.mu).evaluate(q, v)
    r, vc, M = obs.centre_of_mass(mesh, q, v)
    e = obs.energy(mesh, q, v, sim.mu)
    h = obs.angular_momentum(mesh, q, v)
    assert out[rk.TOTAL_MASS] == pytest.approx(M, rel=1e-14)
    np.testing.assert_allclose(out[rk.R_CM:rk.R_CM + 3], r, rtol=0, atol=1e-14 * np.linalg.norm(r))
    np.testing.assert_allclose(out[rk.V_CM:rk.V_CM + 3], vc, rtol=0, atol=1e-13 * np.linalg.norm(vc))
    for k, name in ((rk.KINETIC, "kinetic"), (rk.GRAVITY, "gravity")):
        assert out[k] == pytest.approx(e[name], rel=1e-13)
    assert out[rk.ELASTIC] == pytest.approx(e["elastic"], rel=1e-11, abs=1e-9 * abs(e["kinetic"]))
    np.testing.assert_allclose(out[rk.H:rk.H + 3], h, rtol=0, atol=1e-13 * np.linalg.norm(h))
    np.testing.assert_allclose(out[rk.TENSIONS:], obs.tensions(mesh, q), rtol=1e-10, atol=1e-9)
    assert np.any(out[rk.TENSIONS:] > 0)


def test_outputs_and_diagnostics_follow_the_state():
    """The row values follow the state: a step, a restore and a nudge change them."""
    sim = Simulation(Scenario.load("C"))
    sim.advance(50.0)
    s = sim.get_state()
    a = sim.diagnostics()["energy"], sim.outputs()["tether[1].alpha[1]"]
    sim.advance(100.0)
    b = sim.diagnostics()["energy"], sim.outputs()["tether[1].alpha[1]"]
    assert a != b
    sim.set_state(s)
    assert (sim.diagnostics()["energy"], sim.outputs()["tether[1].alpha[1]"]) == a
    fresh = Simulation(Scenario.load("C"))
    e0 = fresh.diagnostics()["energy"]
    fresh.nudge_climber(0, [1.0, 0.0, 0.0])
    assert fresh.diagnostics()["energy"] != e0
