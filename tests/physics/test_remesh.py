"""Element dividing and merging (paper II.B.6): conservation at the event, the rule, long runs."""
import numpy as np
import pytest

from pse_taichi import Scenario, Simulation, simulate
from pse_taichi.core import observables as obs
from pse_taichi.core import remesh
from pse_taichi.io import snapshot_nodes
from pse_taichi.remesh_scheduler import RemeshScheduler


def invariants(mesh, q, v, mu):
    r, vc, M = obs.centre_of_mass(mesh, q, v)
    return M, M * vc, obs.angular_momentum(mesh, q, v), obs.energy(mesh, q, v, mu)["kinetic"]


@pytest.fixture(scope="module")
def moving_J():
    sim = Simulation(Scenario.load("J"))
    sim.advance(300.0)  # climbers moving, tethers deformed: a generic state
    return sim


def test_divide_conserves_mass_momentum_angular_momentum_and_energy(moving_J):
    sim = moving_J
    c = sim.mesh.climber_node[0]
    a, b = c, c + 1  # the element below tether 1's climber
    p_new = 0.5 * (sim.q[a, 3] + sim.q[b, 3])
    before = invariants(sim.mesh, sim.q, sim.v, sim.mu)
    mesh, q, (v,), info = remesh.apply(sim.mesh, sim.params, [cl.mass for cl in sim.climbers], sim.q,
                                      [sim.v], ("divide", 0, a, b, p_new))
    after = invariants(mesh, q, v, sim.mu)
    assert mesh.n_nodes == sim.mesh.n_nodes + 1
    assert after[0] == pytest.approx(before[0], rel=1e-14)
    np.testing.assert_allclose(after[1], before[1], rtol=1e-13, atol=1e-12 * np.abs(before[1]).max())
    np.testing.assert_allclose(after[2], before[2], rtol=1e-13, atol=1e-12 * np.abs(before[2]).max())
    assert after[3] == pytest.approx(before[3], rel=1e-13)
    assert info["lengths_after"] == pytest.approx([p_new - sim.q[a, 3], sim.q[b, 3] - p_new])


def test_merge_conserves_mass_momentum_and_angular_momentum(moving_J):
    sim = moving_J
    nodes = sim.mesh.tether_nodes(0)
    c = sim.mesh.climber_node[0]
    node = c - 1  # the normal node above tether 1's climber
    assert sim.mesh.node_climber[node] < 0 and node != nodes[0]
    before = invariants(sim.mesh, sim.q, sim.v, sim.mu)
    mesh, q, (v,), info = remesh.apply(sim.mesh, sim.params, [cl.mass for cl in sim.climbers], sim.q,
                                      [sim.v], ("merge", 0, node, node - 1, node + 1))
    after = invariants(mesh, q, v, sim.mu)
    assert mesh.n_nodes == sim.mesh.n_nodes - 1
    assert after[0] == pytest.approx(before[0], rel=1e-14)
    np.testing.assert_allclose(after[1], before[1], rtol=0, atol=1e-12 * np.abs(before[1]).max())
    np.testing.assert_allclose(after[2], before[2], rtol=0, atol=1e-12 * np.abs(before[2]).max())
    assert info["velocity_correction"] > 0


@pytest.fixture(scope="module")
def run_J():
    return simulate(Scenario.load("J").with_overrides({"solver.t_end": 4000.0, "solver.output_interval": 20.0}))


def test_remeshing_follows_the_rule_and_conserves_through_a_run(run_J):
    r = run_J
    kinds = [e.kind for e in r.events]
    assert kinds.count("merge") >= 2 and kinds.count("divide") >= 1
    assert r.stats["remesh_merge"] == kinds.count("merge")
    rule = Simulation(r.scenario).rule
    for e in r.events:
        j = e.detail["tether"] - 1
        lo, hi = rule.bounds(j)
        if e.kind == "divide":
            assert e.detail["lengths_before"][0] > hi
            assert rule.standard[j] in [pytest.approx(x) for x in e.detail["lengths_after"]]
        elif e.kind == "merge":
            assert min(e.detail["lengths_before"]) < lo
            # accepted once the node is on the chord, or forced at the floor
            assert e.detail["chord_offset"] <= rule.delta or min(e.detail["lengths_before"]) < rule.FLOOR * lo
    # between events every element next to a climber stays within [L_min, L_max] (+- delta)
    for k in range(len(r.time)):
        s = snapshot_nodes(r.snapshots, k)
        for j in (0, 1):
            nodes = np.flatnonzero(s["node_tether"] == j)
            p = s["node_p"][nodes]
            lo, hi = rule.bounds(j)
            inner = np.flatnonzero(s["node_mass"][nodes][1:-1] > 0) + 1
            for c in inner:
                for length in (p[c] - p[c - 1], p[c + 1] - p[c]):
                    assert length <= hi + 1.0
                    if 0 < c - 1 and c + 1 < len(p) - 1:
                        assert length >= rule.FLOOR * lo - 60.0  # one step of 50 m/s past the forced merge
    # the events conserve it to round-off (tests above); what remains is the integrator's
    # error in the transients that merges start
    h = r["angular_momentum_z"]
    assert np.max(np.abs(h - h[0])) < 1e-9 * abs(h[0])
    assert np.all(np.diff(r.snapshots["snap_offsets"]) >= 2 * (2 + 4))


def test_two_climbers_per_tether_move_together():
    r = simulate(Scenario.load("L").with_overrides({"solver.t_end": 600.0}))
    assert r.status in ("completed", "contact")
    names = [n for n in r.names if ".alpha[" in n]
    assert len(names) == 6  # w + 1 = 3 lines per tether
    p1 = r["tether[1].climber[1].position"]
    p2 = r["tether[1].climber[2].position"]
    np.testing.assert_allclose(p2 - p1, 10e3, rtol=1e-12)
    assert p1[-1] == pytest.approx(900e3 - 50 * 600)


def test_mesh_refinement_trend_of_table5():
    """Paper Table 5: the climber-position ratio R falls as the mesh is refined."""
    from pse_taichi.analysis.studies import mesh_study

    rows = mesh_study(echo=lambda *a: None)
    last = rows[-1]
    for c in (1, 2):
        r = [last[f"R{a},{b} climber {c} %"] for a, b in ((4, 8), (8, 12), (12, 16), (16, 24))]
        assert all(x > y for x, y in zip(r, r[1:])), r
        assert r[0] > 10 * r[-1]


def test_climbers_driven_into_each_other_stop_the_run():
    """Speeds given step by step (the FMU's way) can bring two climbers together: the run
    stops with a message and keeps its last good state."""
    from pse_taichi import SimulationStopped

    sim = Simulation(Scenario.load("L").with_overrides({"solver.t_end": 1000.0}))
    sim.set_climber_speed(0, 0.0)       # the upper climber of tether 1 stops ...
    sim.set_climber_speed(1, 50.0)      # ... the lower one climbs into it (10 km in 200 s)
    with pytest.raises(SimulationStopped, match="meet"):
        sim.advance(400.0)
    assert 190.0 < sim.t < 200.0
    assert sim.events[-1].kind == "climber_collision"


def test_fine_mesh_forced_merges_get_bounded_corrections():
    """128 elements per tether: forced merges next to a climber, up to ~280 m off the chord.
    An ill-conditioned direction of their 6 x 6 momentum system, if the least-squares solve
    keeps it, gives the two neighbours velocity corrections of 1e3-1e5 m/s and the run
    blows up (|alpha| 42 deg by 2000 s).  A merge far off the chord needs tens of m/s;
    which merges happen, and how far off, differs from one machine's rounding to another's
    (the moving mesh is chaotic), so the bound is the one both sides of that are far from:
    100 m/s, with the libration staying small (the energy balance of such a mesh at the preset step: see
    docs/validation.md §5)."""
    L, n = 1e6, 128
    # at the preset step this mesh's energy balance is off by ~13 % (docs/validation.md §5), and the run says so
    with pytest.warns(RuntimeWarning, match="energy balance is off"):
        r = simulate(Scenario.load("J").with_overrides(
            {"tether.elements": n, "mesh.standard_length": [1.028 * L / n, 1.228 * L / n], "solver.t_end": 1300.0,
             "solver.output_interval": 50.0}))
    assert r.stats["energy_imbalance"] > 0.05
    merges = [e for e in r.events if e.kind == "merge"]
    assert len(merges) >= 10 and max(e.detail["chord_offset"] for e in merges) > 100.0   # forced, far off
    worst = max(merges, key=lambda e: e.detail["velocity_correction"])
    assert worst.detail["velocity_correction"] < 100.0, f"{len(merges)} merges, the largest correction: {worst}"
    alpha = max(np.max(np.abs(r[k])) for k in r.names if ".alpha[" in k)
    assert alpha < np.radians(10.0), np.degrees(alpha)


@pytest.mark.parametrize("case", ["J", "L"])
def test_the_rule_is_not_looked_at_while_no_element_can_reach_a_bound(case, monkeypatch):
    """Between the times the margin to the rule's bounds allows, _remesh skips the
    survey, and makes only the test of a merge that waits for its node to come near the
    chord: far fewer surveys than steps, and the same events and state, bit for bit, as a
    run that surveys after every step."""
    calls = [0]
    survey = remesh.survey_waiting

    def counted(*a):
        calls[0] += 1
        return survey(*a)

    monkeypatch.setattr(remesh, "survey_waiting", counted)

    def run():
        calls[0] = 0
        sim = Simulation(Scenario.load(case))
        sim.advance(3000.0)
        return sim, calls[0]

    skipping, n_skipping = run()
    monkeypatch.setattr(RemeshScheduler, "quiet_time", lambda self, margin: self.sim.t)
    every, n_every = run()
    steps = skipping.stats["steps"]
    assert n_every >= steps and n_skipping < 0.1 * steps, (n_skipping, n_every, steps)   # (again after an op)
    assert [str(e) for e in skipping.events] == [str(e) for e in every.events]
    assert any(e.kind == "divide" for e in skipping.events) and any(e.kind == "merge" for e in skipping.events)
    assert np.array_equal(skipping.q, every.q) and np.array_equal(skipping.v, every.v)


def test_margin_is_zero_while_a_merge_waits_and_the_distance_to_a_bound_otherwise(moving_J):
    sim = moving_J
    ops, m = remesh.survey(sim.mesh, sim.q, sim.rule)
    assert not ops
    lo, hi = sim.rule.bounds(0)
    c = sim.mesh.climber_node[0]
    lengths = [sim.q[c, 3] - sim.q[c - 1, 3], sim.q[c + 1, 3] - sim.q[c, 3]]
    assert 0.0 < m <= min(hi - max(lengths), min(lengths) - lo) + 1e-9
    q = sim.q.copy()
    q[c, 3] = q[c - 1, 3] + 0.9 * lo            # an element shorter than L_min, its node removable
    assert remesh.survey(sim.mesh, q, sim.rule)[1] == 0.0


def test_operations_on_both_tethers_at_once_keep_every_climber():
    """A divide on tether 1 and a merge on tether 2 due at the same time (J's mesh: tether
    2's climber next to its main satellite, as at 2695 s of the run below).  The survey
    numbers both in the mesh it saw; the divide renumbers tether 2's nodes, so the merge,
    made after it, would remove tether 2's climber node instead of its neighbour."""
    sim = Simulation(Scenario.load("J"))
    mesh, q = sim.mesh, sim.q.copy()
    c0, c1 = mesh.climber_node.tolist()
    assert mesh.node_climber[c1 + 1] < 0 and c1 + 2 < mesh.tether_offsets[2]
    p_new = 0.5 * (q[c0 - 1, 3] + q[c0, 3])
    plan = sim.recorder.plan.row_names
    sim.remesher.remesh([("divide", 0, c0 - 1, c0, p_new), ("merge", 1, c1 + 1, c1, c1 + 2)])
    made = {(e.kind, e.detail["tether"], e.detail["p"]) for e in sim.events[:2]}
    assert made == {("divide", 1, p_new), ("merge", 2, q[c1 + 1, 3])}
    m = sim.mesh
    for i, c in enumerate(sim.climbers):      # each climber keeps its node, on its tether, at its p
        n = m.climber_node[i]
        assert n >= 0 and m.node_climber[n] == i and m.node_tether[n] == c.tether
        assert sim.q[n, 3] == q[mesh.climber_node[i], 3]
    assert [len(m.climber_anchor_nodes(j)) for j in range(2)] == [3, 3]
    for j in range(2):
        assert np.all(np.diff(sim.q[m.tether_nodes(j), 3]) > 0)
    assert sim.recorder.plan.row_names == plan


def test_an_operation_numbered_in_another_mesh_is_refused():
    sim = Simulation(Scenario.load("J"))
    c1 = int(sim.mesh.climber_node[1])
    masses = [cl.mass for cl in sim.climbers]
    for op in (("merge", 1, c1, c1 - 1, c1 + 1),                  # a climber's node
               ("merge", 1, int(sim.mesh.tether_offsets[1]), c1 - 2, c1),   # a satellite
               ("divide", 1, c1, c1 + 1, sim.q[c1, 3] - 1.0)):      # p_new outside the element
        with pytest.raises(ValueError, match="does not fit tether 2"):
            remesh.apply(sim.mesh, sim.params, masses, sim.q, [sim.v], op)


def test_a_divide_and_a_merge_on_both_tethers_at_once_in_a_run():
    """J with the climbers accelerating (finite accel): at 2695 s a divide on tether 1 and
    a merge on tether 2 fall due together.  Made in the survey's numbering one after the
    other, the merge removed tether 2's climber node: its drive then moved the last node,
    a false contact stopped the run and its last row had a libration line fewer than the
    others (columns() failed)."""
    r = simulate(Scenario.load("J").with_overrides(["climber.1.accel=0.0550069769010154",
                                                    "climber.2.accel=0.09134184006256639",
                                                    "solver.t_end=2800.0"]))
    assert r.status == "completed", r.message
    assert not any(e.kind == "contact" for e in r.events)
    assert len([n for n in r.names if ".alpha[" in n]) == 4 and r.time[-1] == 2800.0
    for nm in r.names:
        assert r[nm].shape == r.time.shape


def test_a_row_of_another_layout_is_refused_by_columns():
    from pse_taichi.output_recorder import columns

    sim = Simulation(Scenario.load("J"))
    plan = sim.recorder.plan
    rec = sim._row_record()
    short = rec._replace(values=rec.values[1:], row_names=plan.row_names[1:])
    series, _d, _s = columns(plan.row_names, plan.names, [0.0, 10.0], [rec, rec])
    assert all(len(x) == 2 for x in series.values())
    missing = r"\(missing \['tether\[1\]\.alpha\[1\]'\]\)"
    with pytest.raises(ValueError, match=r"the output row at t = 10 s has 20 values " + missing):
        columns(plan.row_names, plan.names, [0.0, 10.0], [rec, short])


def test_chord_offsets_of_many_triples_are_chord_offsets_own():
    """The batch's waiting-merge test (analysis.batch._WaitingMerges) takes the chord
    offsets of every member's waiting merges at once; a merge falls due there exactly
    where its member's own test says so only if each offset is chord_offset's value: the
    same operations in the same order, so within one ulp of the offset (IEEE operations)."""
    rng = np.random.default_rng(3)
    X = rng.normal(scale=1e5, size=(40, 3)) + np.array([4.2e7, 0.0, 0.0])
    a = rng.integers(0, 40, 200)
    i = rng.integers(0, 40, 200)
    b = (a + 1 + rng.integers(0, 38, 200)) % 40              # never a: a chord of two nodes
    got = remesh.chord_offsets(X, a, i, b)
    want = np.array([remesh.chord_offset(X, *t) for t in zip(a.tolist(), i.tolist(), b.tolist())])
    np.testing.assert_array_max_ulp(got, want, maxulp=1)
    assert want.min() >= 0.0 and want.max() > 1e4
