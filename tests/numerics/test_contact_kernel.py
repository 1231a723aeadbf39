"""The per-step contact kernel against the NumPy observables (separation and along-track gap)."""
import numpy as np
import pytest

from pse_taichi import Scenario, Simulation
from pse_taichi.core import observables as obs
from pse_taichi.core.evaluators import ContactEvaluator


def numpy_reference(X, offsets):
    idx = [np.arange(offsets[j], offsets[j + 1]) for j in range(len(offsets) - 1)]
    top = X[offsets[:-1]]
    z = top.mean(axis=0)
    z /= np.linalg.norm(z)
    x = top[-1] - top[0]
    x -= (x @ z) * z
    x /= np.linalg.norm(x)
    xo, zo = X @ x, X @ z
    sep = [obs.polyline_separation(X[a], X[b])[0] for a, b in zip(idx, idx[1:])]
    gap = [obs.along_track_gap(xo[a], zo[a], xo[b], zo[b]) for a, b in zip(idx, idx[1:])]
    return np.array(sep), np.array(gap)


@pytest.mark.parametrize("tethers,elements,seed", [(2, 2, 0), (2, 8, 1), (3, 5, 2), (4, 3, 3), (2, 64, 4)])
def test_contact_kernel_matches_numpy(tethers, elements, seed):
    """Perturbed states, some with crossing tethers, and a fold; at 64 elements a tether
    most segment pairs are skipped by their bounding spheres and the gap's segments are
    found by pointers (pse_taichi.core.contact_kernel): the least distance and the gap
    are still those of all pairs and all segments."""
    rng = np.random.default_rng(seed)
    sim = Simulation(Scenario.load("C").with_overrides({"tether.count": tethers, "tether.elements": elements,
                                                        "climber.1.speed": 0.0, "climber.2.speed": 0.0}))
    offsets = sim.mesh.tether_offsets
    ev = ContactEvaluator(offsets)
    for trial in range(20):
        X = sim.q[:, :3] + rng.normal(0.0, 3e3 if trial < 10 else 2e4, (sim.mesh.n_nodes, 3))
        if trial == 19:  # a fold: the gap is undefined
            X[offsets[0] + 1] = X[offsets[0] + 2] - 5e3 * X[offsets[0]] / np.linalg.norm(X[offsets[0]])
        sep, gap = (np.array(x) for x in ev.evaluate(X))
        sep_ref, gap_ref = numpy_reference(X, offsets)
        assert np.allclose(sep, sep_ref, rtol=1e-10, atol=1e-6)
        assert np.array_equal(np.isnan(gap), np.isnan(gap_ref))
        ok = ~np.isnan(gap)
        assert np.allclose(gap[ok], gap_ref[ok], rtol=1e-10, atol=1e-6)
    assert np.isnan(gap).any()  # the fold of the last trial
    assert ev._launch.bound     # trials 2-20 took the direct launch (pse_taichi.core.launch)


def test_crossing_tethers_change_the_sign_of_the_gap():
    sim = Simulation(Scenario.load("C").with_overrides({"solver.t_end": 10.0}))
    ev = ContactEvaluator(sim.mesh.tether_offsets)
    X = sim.q[:, :3].copy()
    _sep, g0 = ev.evaluate(X)
    # move tether 2's middle node to the other side of tether 1 along the support direction
    na, nb = sim.mesh.tether_nodes(0), sim.mesh.tether_nodes(1)
    X[nb[1]] = X[na[1]] - (X[nb[0]] - X[na[0]])
    sep, g1 = ev.evaluate(X)
    assert g0[0] > 0 > g1[0]
    assert sep[0] == pytest.approx(numpy_reference(X, sim.mesh.tether_offsets)[0][0], rel=1e-10)


@pytest.mark.parametrize("parallel", [False, True])
def test_element_kernel_launch_gives_the_same_contact_geometry(parallel):
    """The step's first element-kernel launch carries the contact check of the state before
    it: the same numbers as the launch of its own, bit for bit, in both loop variants."""
    from pse_taichi.core.evaluators import ElementEvaluator

    rng = np.random.default_rng(7)
    sim = Simulation(Scenario.load("C").with_overrides({"tether.count": 3, "tether.elements": 4,
                                                        "climber.1.speed": 0.0, "climber.2.speed": 0.0}))
    m = sim.mesh
    ev = ElementEvaluator(m.elem_nodes, m.elem_prop, m.node_mass, sim.mu, parallel=parallel,
                          tether_offsets=m.tether_offsets)
    alone = ContactEvaluator(m.tether_offsets)
    z = np.zeros_like(sim.q)
    for trial in range(5):
        q = sim.q.copy()
        q[:, :3] += rng.normal(0.0, 2e4, (m.n_nodes, 3))
        ev.evaluate(sim.q, z, z, contact_q=q)
        sep, gap = ev.contact_result()
        sep_ref, gap_ref = alone.evaluate(q[:, :3])
        assert np.array_equal(sep, sep_ref) and np.array_equal(gap, gap_ref, equal_nan=True)
    before = ev.elem_res.copy()
    ev.evaluate(sim.q, z, z)                       # without contact_q: the elements alone
    assert np.array_equal(ev.elem_res, before)


def test_along_track_gap_range_is_the_gap_and_the_bow():
    """Planted polylines: B leans away from A by x = 1 + z / 10 over z = 10 .. 0 (top to
    bottom), so the gap runs from 1 at the bottom to 2 at the top; a fold is undefined."""
    from pse_taichi.core.observables import along_track_gap, along_track_gap_range

    z = np.linspace(10.0, 0.0, 6)
    zb = np.linspace(9.5, 0.5, 4)
    lo, hi = along_track_gap_range(np.zeros(6), z, 1.0 + zb / 10.0, zb)
    assert lo == along_track_gap(np.zeros(6), z, 1.0 + zb / 10.0, zb) == pytest.approx(1.05, rel=1e-15)
    assert hi == pytest.approx(1.95, rel=1e-15)
    folded = z.copy()
    folded[2] = folded[1] + 1.0
    assert all(np.isnan(along_track_gap_range(np.zeros(6), folded, 1.0 + zb / 10.0, zb)))
