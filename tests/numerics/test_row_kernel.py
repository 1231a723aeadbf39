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


@pytest.mark.parametrize("case, t", [("C", 300.0), ("L", 400.0)])
def test_row_kernel_angles_and_gathered_outputs(case, t):
    """The kernel's libration angles are eq. (7) in the orbital frame (NumPy, to round-off),
    and outputs() gathers them, the climber coordinates and the end tensions by name."""
    sim = Simulation(Scenario.load(case))
    sim.advance(t)
    out = sim.outputs()
    ends = sim.recorder.plan.ends
    row = sim.row_ev.evaluate(sim.q, sim.v)
    R = obs.orbital_frame(row[rk.R_CM:rk.R_CM + 3], row[rk.V_CM:rk.V_CM + 3])
    X = sim.q[:, :3]
    al, be = obs.libration_angles((X[ends[:, 1]] - X[ends[:, 0]]) @ R.T)
    np.testing.assert_allclose(sim.row_ev.angles(), np.stack([al, be], axis=1), rtol=0, atol=1e-14)
    assert out["tether[1].alpha[1]"] == sim.row_ev.angles()[0, 0]
    for j in range(sim.mesh.n_tethers):
        climbers = sim.mesh.climber_anchor_nodes(j)[1:-1]
        assert [out[f"tether[{j + 1}].climber[{k + 1}].position"] for k in range(len(climbers))] == \
            sim.q[climbers, 3].tolist()
    ten = obs.tensions(sim.mesh, sim.q)
    first = np.flatnonzero(sim.mesh.elem_tether == 0)[0]
    assert out["tether[1].tension_top"] == pytest.approx(ten[first], rel=1e-10, abs=1e-9)


def test_a_state_evaluated_again_is_not_launched_again():
    """diagnostics() after outputs() of the same state reuses the launch; any change of
    the state (a step, a nudge of one coordinate by one ulp) launches again."""
    sim = Simulation(Scenario.load("C"))
    sim.advance(20.0)
    ev = sim.row_ev
    launches = []
    inner = ev._launch
    ev._launch = lambda: (launches.append(1), inner())[1]
    sim.outputs()
    sim.diagnostics()
    assert len(launches) == 1
    sim.advance(30.0)
    sim.diagnostics()
    assert len(launches) == 2
    sim.q[3, 0] = np.nextafter(sim.q[3, 0], np.inf)
    sim.outputs()
    assert len(launches) == 3


def test_simulate_columns_equal_outputs_and_diagnostics_at_each_row():
    """simulate() keeps raw row records and makes the columns at the end: they equal what
    outputs(), diagnostics() and snapshot() give at each row, bit for bit (L: remeshing,
    two climbers per tether)."""
    from pse_taichi import simulate
    seen = []

    def look(sim):
        seen.append((sim.outputs(reset_window=False), sim.diagnostics(), sim.snapshot()))

    r = simulate(Scenario.load("L"), t_end=3000.0, callback=look)
    assert len(seen) == len(r.time) and r.diagnostics["nodes"][-1] != r.diagnostics["nodes"][0]  # it remeshed
    off = r.snapshots["snap_offsets"]
    for k, (o, d, snap) in enumerate(seen):
        assert all(r.series[n][k] == float(o[n]) for n in r.names if n != "separation_min")
        assert all(r.diagnostics[n][k] == d[n] for n in d)
        for n, arr in snap.items():
            assert np.array_equal(r.snapshots[n][off[k]:off[k + 1]], arr)


@pytest.mark.parametrize("change", ["speed", "limits", "time step", "state"])
def test_a_simulate_callback_that_changes_the_run_stops_it_with_an_error(change):
    """simulate()'s callback runs between two steps of a run whose next step has started:
    a callback that changes the drives, the time step or the state would not be followed
    by the steps planned already, so the run stops with a RuntimeError that says so; the
    sink gets the rows so far as failed.  A callback that only looks runs to the end."""
    from pse_taichi import simulate
    sc = Scenario.load("C")
    saved = {}

    def meddle(sim):
        if sim.t < 100.0:
            saved.setdefault("state", sim.get_state())
            return
        if change == "speed":
            sim.set_climber_speed(0, 3.0)
        elif change == "limits":
            lo, hi = sim.climber_limits(0)
            sim.set_climber_limits(0, lo, 0.5 * (lo + hi) + 1.0e3)
        elif change == "time step":
            sim.set_time_step(0.25)
        else:
            sim.set_state(saved["state"])

    got = []
    with pytest.raises(RuntimeError, match="the callback changed the drives, the state or the time step at t = 100 s"):
        simulate(sc, t_end=300.0, output_interval=50.0, callback=meddle, sink=got.append)
    assert got[-1].status == "failed" and got[-1].time[-1] == 100.0
    r = simulate(sc, t_end=300.0, output_interval=50.0, callback=lambda sim: sim.outputs(reset_window=False))
    assert r.status == "completed" and r.time[-1] == 300.0
