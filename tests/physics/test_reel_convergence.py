"""A reel run converges in the time step (at the generalized-alpha integrator's order 2)
and in the mesh (SPEC section 7), as the climbers' runs do (test_timestep_convergence.py).

The run: examples/single-reel.toml (case single's climber, the sub-satellite's reel) over
its first 2000 s, the reel paying out faster (10 m/s after a 1000 s ramp: 15 km by the
end) so that the reel's share of the motion is large.  The climber speeds up at
0.05 m/s^2 instead of starting at once: an instantaneous start is a kink of the
prescribed motion, which caps the observed order at small steps (test_timestep_convergence.py
says the same of case C).  The mesh is fixed, as the issue asks, so the climber stops at
850 km (on a fixed mesh it stays between its neighbouring nodes, up to 16 elements here).
"""
import numpy as np
import pytest

from pse_taichi import Scenario, simulate

# the coarse steps here are meant not to resolve the motion as well as the reference
pytestmark = pytest.mark.filterwarnings("ignore:.*energy balance is off:RuntimeWarning")

REEL = {"reel.1.profile": [[0.0, 0.0], [1000.0, 10.0]], "climber.1.accel": 0.05, "climber.1.stop": 850e3,
        "solver.output_interval": 20.0, "solver.tolerance": 1e-13}


def angles(dt, elements=2, t_end=2000.0):
    """The libration outputs (the lines' alpha and the chord's pitch, rad) of the run, one
    row per output, and the run's free length (m)."""
    r = simulate(Scenario.load("examples/single-reel.toml").with_overrides(
        {**REEL, "solver.t_end": t_end, "solver.dt": dt, "tether.elements": elements}))
    return np.array([r[n] for n in r.names if ".alpha[" in n or n.endswith(".pitch")]), r["tether[1].length"]


def step_order(steps, t_end):
    """log2 of the ratio of the errors at steps h and h/2 against a run at a quarter of
    the smallest step (rad), with the errors."""
    ref, length = angles(steps[-1] / 4, t_end=t_end)
    errors = [float(np.max(np.abs(angles(h, t_end=t_end)[0] - ref))) for h in steps]
    return [float(np.log2(a / b)) for a, b in zip(errors, errors[1:])], errors, length


def test_reel_run_converges_in_the_step_at_order_two():
    orders, errors, length = step_order([2.0, 1.0], 2000.0)
    assert length[-1] == pytest.approx(1e6 + 15e3, rel=1e-12)       # the reel did pay out
    assert all(e > 0 for e in errors)
    assert 1.75 < orders[0] < 2.35, (errors, orders)


@pytest.mark.slow
def test_reel_run_converges_in_the_step_over_longer_runs_and_finer_steps():
    orders, errors, _length = step_order([1.0, 0.5, 0.25], 4000.0)
    assert all(1.75 < p < 2.35 for p in orders), (errors, orders)


def mesh_differences(levels, dt=0.5):
    """The largest difference (rad) of the libration outputs between successive meshes
    of ``levels`` elements."""
    runs = [angles(dt, elements=n)[0] for n in levels]
    return [float(np.max(np.abs(b - a))) for a, b in zip(runs, runs[1:])]


def test_reel_run_converges_in_the_mesh():
    d = mesh_differences([2, 4, 8])
    # each doubling at least halves the change (4.2e-3, then 5.6e-4 rad: 7.5 times)
    assert d[0] > 2.0 * d[1] > 0, d
    assert d[1] < 1e-3, d


@pytest.mark.slow
def test_reel_run_converges_in_the_mesh_to_sixteen_elements():
    d = mesh_differences([2, 4, 8, 16])
    assert all(a > 2.0 * b > 0 for a, b in zip(d, d[1:])), d
