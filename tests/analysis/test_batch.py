"""Members of one scenario stepped as one stacked batch (pse_taichi.analysis.batch) against
their single runs: a batch of one is its single run bit for bit; members of a batch take
the same steps and keep their libration to the Newton tolerance's amount, their statuses
and events; scenarios that cannot batch run singly."""
import numpy as np

from pse_taichi import Scenario, simulate
from pse_taichi.analysis.batch import run_batch
from pse_taichi.analysis.ensemble import nudges

# rad over 1000 s of C: what the stacked solve's rounding and the Newton decisions shared
# across the members cost (a few 1e-10 for these 4 members nudged by 1 m, far below the
# 3e-8 that halving one single run's Newton tolerance moves it by).  Closer agreement needs
# the step kernel's convergence test and matrix refresh per member.
BATCH_ALPHA_TOL = 1e-9


def alphas(r):
    return np.array([r.series[n] for n in r.names if ".alpha" in n])


def nudged(members: int, eps: float = 1e-3):
    return [lambda s, d=d: s.nudge_climber(0, d) for d in nudges(members, eps, seed=0)]


def test_a_batch_of_one_is_its_single_run_bit_for_bit():
    sc = Scenario.load("C")
    prep = nudged(2)[1:]
    (rb,), info = run_batch(sc, prep, t_end=200.0)
    rs = simulate(sc, 200.0, prepare=prep[0])
    assert info["batched"]
    np.testing.assert_array_equal(rb.time, rs.time)
    for name in rs.series:
        np.testing.assert_array_equal(rb.series[name], rs.series[name], err_msg=name)
    assert (rb.stats["steps"], rb.stats["newton_iterations"], rb.stats["factorizations"]) == \
        (rs.stats["steps"], rs.stats["newton_iterations"], rs.stats["factorizations"])


def test_members_keep_their_single_runs_libration_and_status_over_1000_s():
    sc = Scenario.load("C")
    preps = nudged(4, eps=1.0)
    rb, info = run_batch(sc, preps, t_end=1000.0)
    rs = [simulate(sc, 1000.0, prepare=p) for p in preps]
    assert info["batched"]
    for i, (b, s) in enumerate(zip(rb, rs)):
        np.testing.assert_array_equal(b.time, s.time)
        assert np.abs(alphas(b) - alphas(s)).max() <= BATCH_ALPHA_TOL, i
        assert (b.status, [(e.time, e.kind) for e in b.events]) == (s.status, [(e.time, e.kind) for e in s.events])
        assert b.stats["steps"] == s.stats["steps"]
    # each member is its own run: the nudges show (far above the batch's tolerance)
    assert np.abs(alphas(rb[1]) - alphas(rb[0])).max() > 100 * BATCH_ALPHA_TOL


def test_a_remeshing_scenario_runs_its_members_singly():
    sc = Scenario.load("J")
    preps = nudged(2)
    rb, info = run_batch(sc, preps, t_end=20.0)
    assert not info["batched"] and "remesh" in info["reason"]
    for b, p in zip(rb, preps):
        np.testing.assert_array_equal(alphas(b), alphas(simulate(sc, 20.0, prepare=p)))


def test_a_member_that_touches_leaves_the_batch_and_the_others_go_on():
    # the members' least separation is 9681.55-9681.65 m near t = 400 s: at this contact
    # distance members 0 and 2 touch and stop there, members 1 and 3 run to the end
    sc = Scenario.load("C").with_overrides({"contact.distance": 9681.605, "contact.stop": True})
    preps = nudged(4, eps=1.0)
    rb, info = run_batch(sc, preps, t_end=600.0)
    rs = [simulate(sc, 600.0, prepare=p) for p in preps]
    assert info["batched"]
    assert [r.status for r in rs] == ["contact", "completed", "contact", "completed"]
    for b, s in zip(rb, rs):
        assert b.status == s.status
        assert [(e.time, e.kind) for e in b.events] == [(e.time, e.kind) for e in s.events]
        np.testing.assert_array_equal(b.time, s.time)      # a stopped member's rows end where its run's do
        assert np.abs(alphas(b) - alphas(s)).max() <= BATCH_ALPHA_TOL


def test_members_whose_prepare_changes_a_drive_run_singly():
    sc = Scenario.load("C")
    preps = [None, lambda s: s.set_climber_speed(0, 40.0)]
    rb, info = run_batch(sc, preps, t_end=20.0)
    assert not info["batched"] and "drives differ" in info["reason"]
    for b, p in zip(rb, preps):
        np.testing.assert_array_equal(alphas(b), alphas(simulate(sc, 20.0, prepare=p)))
