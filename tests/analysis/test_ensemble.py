"""Ensembles from nudged initial states (pse_taichi.analysis.ensemble): the nudge, determinism
across worker processes, and the finding they exist for: case J's libration is chaotic
(its spread grows by orders of magnitude in 1000 s), case C's is not."""
import csv
import math

import numpy as np
import pytest

from pse_taichi import Scenario, ScenarioError, Simulation, simulate
from pse_taichi.cli import main
from pse_taichi.analysis.ensemble import Ensemble, nudges, run_ensemble

QUIET = dict(echo=lambda *a: None)


def test_nudges_are_seeded_and_of_length_eps():
    d = nudges(5, 1e-6, seed=3)
    assert d.shape == (5, 3)
    np.testing.assert_array_equal(d[0], 0.0)
    np.testing.assert_allclose(np.linalg.norm(d[1:], axis=1), 1e-6, rtol=1e-12)
    np.testing.assert_array_equal(d, nudges(5, 1e-6, seed=3))
    assert not np.array_equal(d, nudges(5, 1e-6, seed=4))
    for bad in ((0, 1e-6), (3, 0.0), (3, -1.0), (3, math.nan)):
        with pytest.raises(ValueError):
            nudges(*bad)


def test_nudge_climber_moves_the_node_and_only_before_the_first_step():
    sim = Simulation(Scenario.load("C").with_overrides({"solver.t_end": 10.0}))
    n = sim.mesh.climber_node[1]
    before = sim.q[n, :3].copy()
    sim.nudge_climber(1, (0.0, 2e-3, 0.0))
    np.testing.assert_allclose(sim.q[n, :3] - before, [0.0, 2e-3, 0.0], rtol=0, atol=1e-8)
    with pytest.raises(ValueError):
        sim.nudge_climber(5, (0.0, 0.0, 0.0))
    with pytest.raises(ValueError):
        sim.nudge_climber(0, (1.0, 2.0))
    sim.advance(1.0)
    with pytest.raises(RuntimeError):
        sim.nudge_climber(0, (1e-6, 0.0, 0.0))


def test_member_zero_is_the_plain_run_and_workers_repeat_it_bit_for_bit(dask_cluster):
    over = {"solver.t_end": 60.0, "solver.output_interval": 10.0}
    finished = []
    serial = run_ensemble("C", 2, 1e-3, overrides=over, on_member=lambda e, dt, k: finished.append(e.member_row(dt, k)),
                          **QUIET)
    assert [r["member"] for r in finished] == [0, 1] and finished == serial.member_rows()
    parallel = run_ensemble("C", 2, 1e-3, overrides=over, scheduler=dask_cluster[0], **QUIET)
    plain = simulate(Scenario.load("C").with_overrides(over))
    (dt, runs), = serial.runs.items()
    np.testing.assert_array_equal(runs[0]["alpha"], np.array([plain[n] for n in runs[0]["alpha_names"]]))
    for a, b in zip(runs, parallel.runs[dt]):
        np.testing.assert_array_equal(a["alpha"], b["alpha"])
    # the nudged member differs (a 1 mm nudge moves alpha by ~1e-8 rad, far above round-off)
    assert np.max(np.abs(runs[1]["alpha"] - runs[0]["alpha"])) > 1e-10


def test_j_is_chaotic_and_c_is_not():
    """Spread of alpha over 3 members nudged by 1 mm: case J's grows by orders of magnitude
    from 1000 to 2000 s (its lower elements go slack and taut), case C's does not grow
    (a factor ~470 for J, ~0.45 for C: each an order of magnitude from its bound)."""
    growth = {}
    for case in ("C", "J"):
        ens = run_ensemble(case, 3, 1e-3, overrides={"solver.t_end": 2000.0, "contact.stop": False}, **QUIET)
        t, s = ens.spread(next(iter(ens.runs)))
        growth[case] = s[np.searchsorted(t, 2000.0)] / s[np.searchsorted(t, 1000.0)]
    assert growth["J"] > 50.0, growth
    assert growth["C"] < 5.0, growth


def test_ensemble_command_writes_rows_and_rejects_bad_input(tmp_path, capsys):
    out = tmp_path / "e.csv"
    rc = main(["study", "ensemble", "C", "--members", "2", "--dts", "1,2", "--set", "solver.t_end=40",
               "--out", str(out), "--plot", str(tmp_path / "e.png")])
    assert rc == 0
    rows = list(csv.DictReader(out.open()))
    assert [(float(r["dt"]), int(r["member"])) for r in rows] == [(1.0, 0), (1.0, 1), (2.0, 0), (2.0, 1)]
    assert float(rows[0]["nudge_x_m"]) == 0.0 and rows[0]["status"] == "completed"
    assert (tmp_path / "e.png").stat().st_size > 10_000
    text = capsys.readouterr().out
    assert "horizon" in text and "p: contacts" in text and "KS peak" in text
    # the command line: one line on stderr and exit code 2, no traceback
    assert main(["study", "ensemble", "no-such-case"]) == 2
    assert main(["study", "ensemble", "C", "--members", "0"]) == 2
    err = capsys.readouterr().err
    assert "pse study ensemble: error: no preset or file named 'no-such-case'" in err
    assert "at least one member" in err and "Traceback" not in err
    with pytest.raises(SystemExit) as exc:
        main(["study", "ensemble", "C", "--dts", "0.5,x"])
    assert exc.value.code == 2 and "comma-separated floats" in capsys.readouterr().err
    with pytest.raises(ScenarioError):
        run_ensemble("no-such-case", 2, **QUIET)
    with pytest.raises(ScenarioError):
        run_ensemble("C", 2, dts=[0.0], **QUIET)
    with pytest.raises(ScenarioError):
        run_ensemble("C", 2, dts=[0.5, 0.5], **QUIET)
    with pytest.raises(ValueError):
        run_ensemble("C", 2, jobs=0, **QUIET)


def _member(t, alpha, contact=math.nan):
    a = np.atleast_2d(alpha)
    return {"time": t, "alpha": a, "alpha_names": [f"tether[1].alpha[{i + 1}]" for i in range(len(a))],
            "contact_time": contact, "peak_alpha": float(np.max(np.abs(a))), "final_alpha": float(np.max(np.abs(a[:, -1]))),
            "min_separation": 1e4, "status": "contact" if math.isfinite(contact) else "completed", "steps": 1, "wall": 0.0}


def test_spread_horizon_and_statistics_of_a_made_up_ensemble():
    """Known answers: members that part as 1e-7 * 10**(t/100) cross 1e-5 rad at t = 185 s;
    the spread only covers the times every member reaches; the contact counts and times."""
    t = np.arange(0.0, 401.0, 10.0)
    part = 1e-7 * 10.0 ** (t / 100.0)
    runs = [_member(t, 0.1 + part), _member(t, 0.1 - part), _member(t[:31], 0.1 + 0 * t[:31], contact=300.0)]
    ens = Ensemble("made-up", 1e-6, 0, np.zeros((3, 3)), {0.5: runs, 0.25: runs[:2]})
    times, s = ens.spread(0.25)
    np.testing.assert_allclose(s, np.sqrt(2.0) * part, rtol=1e-8)   # std (ddof=1) of 0.1 +- part
    assert ens.horizon(0.25) == 190.0                      # sqrt(2) 1e-7 10^(t/100) > 1e-5 from t = 185 s
    times, s = ens.spread(0.5)
    assert times[-1] == 300.0 and len(s) == 31                            # the third member stops at 300 s
    rows = {r["dt"]: r for r in ens.summary()}
    assert rows[0.5]["contacts"] == 1 and rows[0.5]["contact_mean_s"] == 300.0
    assert rows[0.25]["contacts"] == 0 and math.isnan(rows[0.25]["contact_mean_s"])
    assert math.isnan(rows[0.5]["fisher_p_contacts"]) and rows[0.25]["fisher_p_contacts"] == pytest.approx(1.0)
    assert rows[0.5]["peak_alpha_mean_deg"] == pytest.approx(np.degrees(np.mean([0.1 + part[-1], 0.1, 0.1])), rel=1e-5)


@pytest.mark.slow   # the default suite's J chaos: test_j_is_chaotic_and_c_is_not
def test_j_cannot_be_known_to_1e5_rad_past_3500_s_at_any_step(dask_cluster):
    """The basis of docs/validation.md §4: nudges of 1 um, far below any physical
    uncertainty, spread case J's libration past 1e-5 rad between 1500 and 3500 s at the
    preset step and at half of it (16 members: 2710 s and 2610 s)."""
    ens = run_ensemble("J", 4, 1e-6, dts=[0.5, 0.25], scheduler=dask_cluster[0],
                       overrides={"solver.t_end": 3500.0, "contact.stop": False}, **QUIET)
    for dt in (0.5, 0.25):
        assert 1500.0 < ens.horizon(dt) < 3500.0, (dt, ens.horizon(dt))


def test_contact_probability_bounds_are_clopper_pearsons():
    """The bounds against closed forms and the documented J intervals: k = 0 gives
    1 - 0.05^(1/n) one-sided; the two-sided interval of k of n and the one-sided bound
    satisfy the binomial tail conditions that define them."""
    from scipy.stats import binom

    from pse_taichi.analysis.metrics import contact_probability_bound, contact_probability_interval

    assert contact_probability_bound(0, 64) == pytest.approx(1 - 0.05 ** (1 / 64), rel=1e-12)   # 0.0457
    assert contact_probability_bound(0, 64) < 0.05 < contact_probability_bound(1, 64)
    assert contact_probability_interval(0, 16)[0] == 0.0 and contact_probability_interval(16, 16)[1] == 1.0
    assert contact_probability_bound(16, 16) == 1.0
    for k, n, doc in ((14, 16, (0.62, 0.98)), (6, 16, (0.15, 0.65)), (15, 16, (0.70, 1.00))):
        lo, hi = contact_probability_interval(k, n)
        assert (round(lo, 2), round(hi, 2)) == doc                     # docs/validation.md's J table
        assert binom.sf(k - 1, n, lo) == pytest.approx(0.025, rel=1e-9)  # P(X >= k | lo) = 2.5 %
        if k < n:
            assert binom.cdf(k, n, hi) == pytest.approx(0.025, rel=1e-9)  # P(X <= k | hi) = 2.5 %
        up = contact_probability_bound(k, n)
        assert lo < up < hi and binom.cdf(k, n, up) == pytest.approx(0.05, rel=1e-9)
    for bad in ((3, 2), (-1, 4), (1, 0), (1.5, 4)):
        with pytest.raises(ValueError, match="whole numbers"):
            contact_probability_bound(*bad)
    with pytest.raises(ValueError, match="confidence"):
        contact_probability_interval(1, 4, confidence=1.0)
