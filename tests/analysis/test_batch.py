"""Members of one scenario stepped as one stacked batch (pse_taichi.analysis.batch) against
their single runs.  A member of a batch makes its single run's steps, Newton iterations
and factorized matrices (core/blocks.py) with the same arithmetic, so its rows, events and
status are its single run's bit for bit: the same code on the same input on this machine,
so the comparisons here are exact.  Remeshing members leave the batch where their
remeshing falls due and are regrouped; scenarios that cannot batch run singly."""
import numpy as np
import pytest

from pse_taichi import Scenario, simulate
from pse_taichi.analysis.batch import run_batch
from pse_taichi.analysis.ensemble import nudges
from arith import assert_close_series, fast_math


def nudged(members: int, eps: float = 1e-3):
    return [lambda s, d=d: s.nudge_climber(0, d) for d in nudges(members, eps, seed=0)]


# Under Taichi's fast math (make test-portable) a member's block rounds otherwise than its
# own run's arrays (tests/arith.py: fast_math); the members then agree with their single
# runs to rounding, carried over these spans (J's chaos included) to below this share of
# each series' size, with the same events (their times to 1e-9 s).
FAST_MATH_RTOL = 1e-7


def _scale(name: str, diagnostics: dict) -> float:
    """The size a diagnostic's rounding follows: an energy (the work and the remeshing
    energy are differences of energies) that of the largest energy term, a component of
    the angular momentum or of the centre of mass that of the largest component."""
    groups = (("energy", "climber_work", "remesh_energy"), ("angular_momentum",), ("cm_v",), ("cm_",))
    for group in groups:
        if name.startswith(group):
            return max(float(np.nanmax(np.abs(v), initial=0.0)) for k, v in diagnostics.items()
                       if k.startswith(group) and not (group == ("cm_",) and k.startswith("cm_v")))
    return 0.0


def assert_single_runs(batch, singles):
    """Each member's rows (outputs and diagnostics: the drives' work, the energy balance),
    events, status and steps are its single run's: exactly, the same arithmetic on the same
    input (within FAST_MATH_RTOL under fast math); the first difference is named."""
    exact = not fast_math()
    for i, (b, s) in enumerate(zip(batch, singles, strict=True)):
        assert (b.status, len(b.time)) == (s.status, len(s.time)), (i, b.status, s.status, len(b.time), len(s.time))
        np.testing.assert_array_equal(b.time, s.time, err_msg=f"member {i}")
        for kind, got, want in (("", b.series, s.series), ("diagnostics ", b.diagnostics, s.diagnostics)):
            for name in want:            # the outputs; the drives' work, the remeshing energy, the balances
                if exact:
                    np.testing.assert_array_equal(got[name], want[name], err_msg=f"member {i}: {kind}{name}")
                else:
                    assert_close_series(f"member {i}: {kind}{name}", got[name], want[name], FAST_MATH_RTOL,
                                        FAST_MATH_RTOL * _scale(name, want) if kind else 1e-14)
        if exact:
            assert b.events == s.events, i
        else:
            assert [(e.kind, round(e.time, 9)) for e in b.events] == [(e.kind, round(e.time, 9)) for e in s.events], i
        assert b.stats["steps"] == s.stats["steps"], i


def test_a_batch_of_one_is_its_single_run_bit_for_bit():
    sc = Scenario.load("C")
    prep = nudged(2)[1:]
    (rb,), info = run_batch(sc, prep, t_end=200.0)
    rs = simulate(sc, 200.0, prepare=prep[0])
    assert info["batched"]
    assert_single_runs([rb], [rs])
    assert (rb.stats["newton_iterations"], rb.stats["factorizations"]) == \
        (rs.stats["newton_iterations"], rs.stats["factorizations"])


def test_members_are_their_single_runs_bit_for_bit_over_1000_s():
    sc = Scenario.load("C")
    preps = nudged(4, eps=1.0)
    rb, info = run_batch(sc, preps, t_end=1000.0)
    rs = [simulate(sc, 1000.0, prepare=p) for p in preps]
    assert info["batched"] and rb[0].stats["batch_members"] == 4
    assert_single_runs(rb, rs)
    # each member is its own run (the nudges show), and the members' own Newton decisions
    # differ (their single runs' iteration counts do): the batch follows each one's
    assert np.abs(rb[1]["tether[1].alpha[1]"] - rb[0]["tether[1].alpha[1]"]).max() > 1e-9
    assert len({r.stats["newton_iterations"] for r in rs}) > 1
    assert rb[0].stats["newton_iterations"] >= max(r.stats["newton_iterations"] for r in rs)


def test_the_stacked_kernel_is_the_variant_of_the_members_own_runs(monkeypatch):
    """Members below the element count of the parallel kernel variant are stepped by the
    serial one also where the stacked model's elements reach that count: the variants
    round an element alike only to a few ulps, and the members stay their single runs."""
    from pse_taichi import Simulation
    from pse_taichi.core import evaluators

    sc = Scenario.load("C")
    ne = Simulation(sc).mesh.elem_nodes.shape[0]
    monkeypatch.setattr(evaluators, "PARALLEL_MIN_ELEMENTS", ne + 1)   # one member serial, four stacked not
    built = []
    init = evaluators.ElementEvaluator.__init__

    def spy(self, *a, **kw):
        init(self, *a, **kw)
        built.append((self.buf.shape[0], self.parallel))

    monkeypatch.setattr(evaluators.ElementEvaluator, "__init__", spy)
    preps = nudged(4, eps=1.0)
    rb, info = run_batch(sc, preps, t_end=300.0)
    rs = [simulate(sc, 300.0, prepare=p) for p in preps]
    assert info["batched"] and len({size for size, _ in built}) == 2     # the members' and the stack's
    assert not any(parallel for _, parallel in built)
    assert_single_runs(rb, rs)


def test_members_with_their_own_masses_are_batched():
    sc = Scenario.load("C")
    scs = [sc.with_overrides({"climber.1.mass": m, "satellites.sub_mass": sm})
           for m, sm in ((1500.0, 10000.0), (1450.0, 10400.0), (1570.0, 9600.0))]
    rb, info = run_batch(sc, [None] * 3, t_end=500.0, scenarios=scs)
    assert info["batched"]
    assert_single_runs(rb, [simulate(s, 500.0) for s in scs])
    assert [r.scenario.get("climber.1.mass") for r in rb] == [1500.0, 1450.0, 1570.0]


def test_slack_elements_under_kept_matrices_follow_each_members_single_run():
    # case D's tethers go slack and taut again: steps where a member's kept matrix serves
    # its new slack/taut pattern (lu_kept_at_switch) are taken block by block
    sc = Scenario.load("D")
    preps = nudged(3)
    rb, info = run_batch(sc, preps, t_end=1500.0)
    rs = [simulate(sc, 1500.0, prepare=p) for p in preps]
    assert info["batched"] and min(r.stats["lu_kept_at_switch"] for r in rs) > 0
    assert_single_runs(rb, rs)


def test_remeshing_members_are_regrouped_and_stay_their_single_runs():
    # J remeshes from ~2200 s; members with other element lengths of the rule remesh at
    # other times: they part, each remeshes as its single run does, and they are grouped
    # again where their meshes and clocks are alike
    sc = Scenario.load("J")
    scs = [sc, sc.with_overrides({"mesh.standard_length": [129500.0, 153500.0]}),
           sc.with_overrides({"mesh.standard_length": [128500.0, 155000.0]})]
    rb, info = run_batch(sc, [None] * 3, t_end=2600.0, scenarios=scs)
    rs = [simulate(s, 2600.0) for s in scs]
    assert info["batched"]
    assert_single_runs(rb, rs)
    times = [[e.time for e in r.events if e.kind in ("divide", "merge")] for r in rs]
    assert times[0] and times[0] != times[1]          # the members remeshed at different times
    assert rb[0].stats["regroupings"] >= len(set(times[0]) | set(times[1]) | set(times[2])) - 1


@pytest.mark.parametrize("stop, statuses", [
    (True, ["contact", "completed", "contact", "completed"]),
    (False, ["completed"] * 4)])
def test_members_that_touch_stop_or_go_on_as_their_single_runs_do(stop, statuses):
    # the members' least separation is 9681.55-9681.65 m near t = 400 s: at this contact
    # distance members 0 and 2 touch, and stop there (contact.stop) or go on, the router
    # then checking them itself and keeping the others' quiet steps for them; members 1
    # and 3 run to the end; every output window's least separation is each member's own
    sc = Scenario.load("C").with_overrides({"contact.distance": 9681.605, "contact.stop": stop})
    preps = nudged(4, eps=1.0)
    rb, info = run_batch(sc, preps, t_end=600.0)
    rs = [simulate(sc, 600.0, prepare=p) for p in preps]
    assert info["batched"]
    assert [r.status for r in rs] == statuses
    assert [len(r.events) > 0 for r in rs] == [True, False, True, False]
    assert_single_runs(rb, rs)


@pytest.mark.parametrize("case, prepares, over, reason", [
    ("C", [None, lambda s: s.set_climber_speed(0, 40.0)], None, "drives differ"),
    ("C", [None, None], [{}, {"solver.dt": 0.25}], "solver or contact settings differ"),
    ("examples/single-reel.toml", [None, None], None, "reels")])
def test_members_that_cannot_share_a_batch_run_singly(case, prepares, over, reason):
    sc = Scenario.load(case)
    scs = None if over is None else [sc.with_overrides(o) for o in over]
    rb, info = run_batch(sc, prepares, t_end=20.0, scenarios=scs)
    assert not info["batched"] and reason in info["reason"]
    assert_single_runs(rb, [simulate(s, 20.0, prepare=p) for s, p in zip(scs or [sc, sc], prepares)])


@pytest.mark.slow
@pytest.mark.parametrize("case", ["C", "examples/J-designed.toml"])
def test_members_are_their_single_runs_over_the_whole_transfer(case):
    sc = Scenario.load(case)
    preps = nudged(4, eps=1e-6)
    rb, info = run_batch(sc, preps)
    assert info["batched"]
    assert_single_runs(rb, [simulate(sc, prepare=p) for p in preps])


# The "dense" solver solves each member's block with its own dense inverse: its solves
# are a dense inverse's rounding, not SuperLU's, and the members follow their single runs
# to that rounding as the dynamics carry it (docs/validation.md, Batched members).
DENSE_ALPHA_BOUND = 1e-10      # rad, the members' libration against their single runs


def _alphas(r):
    return np.array([r.series[n] for n in r.names if ".alpha" in n])


def test_dense_solver_members_follow_their_single_runs_over_1000_s(monkeypatch):
    # J's members; C's tethers switch between slack and taut near the climber, which
    # carries a rounding of the solves far (C batches with the default solver, bit for
    # bit: docs/validation.md)
    from pse_taichi.core import blocks

    made = []
    of = blocks.DenseBlockLU.of
    monkeypatch.setattr(blocks.DenseBlockLU, "of", lambda *a, **k: made.append(1) or of(*a, **k))
    sc = Scenario.load("examples/J-designed.toml")
    preps = nudged(3)
    rb, info = run_batch(sc, preps, t_end=1000.0, solver="dense")
    assert made                                  # the dense inverses solved the batch
    rs = [simulate(sc, 1000.0, prepare=p) for p in preps]
    assert info["batched"]
    for i, (b, s) in enumerate(zip(rb, rs)):
        assert (b.status, list(b.time)) == (s.status, list(s.time)), i
        d = np.abs(_alphas(b) - _alphas(s)).max()
        assert d <= DENSE_ALPHA_BOUND, (i, d)
        assert [(e.kind, round(e.time, 6)) for e in b.events] == [(e.kind, round(e.time, 6)) for e in s.events], i


def test_dense_solver_members_do_not_depend_on_their_batch():
    """Each block's dense inverse and product are its own arithmetic whatever the other
    blocks are: members 0 and 1 of a batch of four are those of a batch of two (the same
    code on the same input)."""
    sc = Scenario.load("examples/J-designed.toml")
    preps = nudged(4)
    four, _ = run_batch(sc, preps, t_end=600.0, solver="dense")
    two, _ = run_batch(sc, preps[:2], t_end=600.0, solver="dense")
    for a, b in zip(two, four[:2]):
        np.testing.assert_array_equal(_alphas(a), _alphas(b))


@pytest.mark.parametrize("reduced", [False, True], ids=["whole", "core"])
def test_dense_solver_solves_and_refuses_a_singular_block(reduced):
    """The dense inverses solve two blocks of J's Newton matrix (at 10 s and at 20 s),
    with the whole inverse or with its core (core.blocks.Reduction)."""
    import scipy.sparse.linalg as spla

    from pse_taichi import Simulation
    from pse_taichi.core.blocks import DenseBlockLU, dense_layout

    sim = Simulation(Scenario.load("examples/J-designed.toml"))
    mats, rhss = [], []
    for t in (10.0, 20.0):
        sim.advance(t)
        mats.append(sim.stepper._k.matrix.tocsc())
        rhss.append(sim.stepper._k.nres.copy())
    A = mats[0]
    assert all((B.indices == A.indices).all() and (B.indptr == A.indptr).all() for B in mats)
    n = A.shape[0]
    cols = np.repeat(np.arange(n), np.diff(A.indptr))
    rows = A.indices.astype(np.int64)
    red, local, index = dense_layout(sim.mesh.n_nodes, n, rows, cols, reduce=reduced)
    assert (red is not None) == reduced          # J's p rows are its prescribed coordinates
    order = np.concatenate([local, n + local])
    lu = DenseBlockLU.of(np.stack([B.data for B in mats]), index, order, red)
    assert (lu.core is not None) == reduced
    x = lu.solve(np.concatenate(rhss))
    nx = 4 * sim.mesh.n_nodes
    for k, (B, rhs) in enumerate(zip(mats, rhss)):
        xk = x[k * n:(k + 1) * n]
        # the Newton matrix's entries span ~1e-8 to ~1e8: the residual is judged row by
        # row against each row's own terms, |A| |x|, which the equilibrated inverse meets
        # to rounding
        r = np.abs(B @ xk - rhs)
        size = abs(B) @ np.abs(xk) + np.abs(rhs)
        assert (r <= 1e-12 * size).all(), (k, float((r / size).max()))
        xs = spla.splu(B).solve(rhs)
        assert np.abs(xk[:nx] - xs[:nx]).max() <= 1e-9 * np.abs(xs[:nx]).max(), k
    # a block of zeros but its p-m pairs: singular whether the core is formed or not
    N = sim.mesh.n_nodes
    is_p, is_m = np.isin(np.arange(n), 4 * np.arange(N) + 3), np.arange(n) >= 4 * N
    is_m[5 * N:] = False
    pairs = (is_p[rows] & is_m[cols]) | (is_m[rows] & is_p[cols])
    with pytest.raises(RuntimeError, match="singular"):
        DenseBlockLU.of(np.stack([A.data, np.where(pairs, A.data, 0.0)]), index, order, red)
    with pytest.raises(ValueError, match="solver"):
        run_batch(Scenario.load("C"), [None], t_end=10.0, solver="banded")
