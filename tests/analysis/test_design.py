"""``pse design``: schedules, the residual libration, the search and its command line."""
import csv
import math

import numpy as np
import pytest

from pse_taichi import Scenario, simulate
from pse_taichi.analysis import design as dz
from pse_taichi.analysis.metrics import (arrival_time, departure_time, libration_amplitude, residual_libration,
                                         slack_fraction)
from pse_taichi.cli import main
from pse_taichi.core.drives import ProfileError, ScheduleDrive

pytestmark = pytest.mark.filterwarnings("ignore:.*energy balance is off:RuntimeWarning")

# case A shortened to a 50 km transfer per climber: runs of ~1000 s
SHORT_A = ["climber.1.stop=850e3", "climber.2.stop=850e3", "solver.output_interval=20.0"]


# ----------------------------------------------------------------------------- schedules
@pytest.mark.parametrize("kw", [
    dict(speed=60.0, accel=0.05),
    dict(speed=60.0, accel=0.05, decel=0.01),
    dict(speed=60.0, accel=0.02, reverse_at=2000.0, reverse_for=1000.0, reverse_speed=20.0),
    dict(speed=60.0, accel=0.02, reverse_at=2000.0, reverse_for=3000.0, reverse_speed=-20.0, decel=0.01),
    dict(speed=60.0, reverse_at=5000.0, reverse_for=1000.0, reverse_speed=0.0),
])
def test_schedules_arrive_at_the_stop(kw):
    table = dz.schedule_table(900e3, 100e3, delay=100.0, **kw)
    d = ScheduleDrive(900e3, 100e3, 0.0, profile=table)
    t = d.arrival()
    assert d.position(t) == pytest.approx(100e3, abs=1e-6) and d.position(50.0) == 900e3
    lo, hi = d.extent()
    assert lo == pytest.approx(100e3) and hi == 900e3
    if kw.get("accel"):
        assert d.speed_jumps() == []                  # smooth: no impulse anywhere
    if kw.get("reverse_speed", 0) > 0:                # the reversal went back down for a while
        t_rev = 100.0 + 60.0 / kw["accel"] + kw["reverse_at"] + 80.0 / kw["accel"]
        assert d.rate(t_rev + 0.5 * kw["reverse_for"]) == pytest.approx(kw["reverse_speed"])


def test_schedule_that_overshoots_is_refused():
    with pytest.raises(ProfileError, match="past the stop"):
        dz.schedule_table(900e3, 100e3, 60.0, accel=0.05, reverse_at=14000.0, reverse_for=10.0, reverse_speed=5.0)
    with pytest.raises(ProfileError, match="below the cruise speed"):
        dz.schedule_table(900e3, 100e3, 60.0, accel=0.05, reverse_at=100.0, reverse_for=10.0, reverse_speed=-70.0)


# ----------------------------------------------------------------------------- residual libration
def test_residual_libration_of_a_free_libration_is_its_amplitude():
    """alpha = A0 cos(sqrt(3) Omega t + phi) sampled at 10 s: A = A0 at every row (the
    centred difference is second order: error ~ (sqrt(3) Omega h)^2 / 6 ~ 2.5e-7)."""
    omega = 7.04e-5
    t = np.arange(0.0, 60000.0, 10.0)
    a0 = 0.05
    A, rate = libration_amplitude(t, a0 * np.cos(math.sqrt(3) * omega * t + 0.3), omega)
    assert np.allclose(A[1:-1], a0, rtol=1e-6)
    assert np.allclose(rate[1:-1], -a0 * math.sqrt(3) * omega * np.sin(math.sqrt(3) * omega * t[1:-1] + 0.3),
                       atol=1e-6 * a0 * omega)


def test_residual_libration_of_runs():
    """At rest the PSE stays in equilibrium: nothing is left.  A transfer leaves the
    tether's chord a residual libration of the order of its libration."""
    sc = Scenario.load("single").with_overrides({"climber.1.speed": 0.0, "solver.t_end": 200.0})
    assert arrival_time(sc) == 0.0 and departure_time(sc) == math.inf
    rest = simulate(sc)
    assert max(residual_libration(rest, at=100.0).values()) < 1e-8
    moving = Scenario.load("single").with_overrides({"climber.1.stop": 850e3, "climber.1.delay": 100.0})
    assert arrival_time(moving) == 1100.0 and departure_time(moving) == 100.0
    r = simulate(moving, t_end=1200.0)
    res = residual_libration(r)
    peak = max(np.abs(r[n]).max() for n in res)
    assert 0.1 * peak < max(res.values()) < 50 * peak
    with pytest.raises(ValueError, match="before the arrival"):
        residual_libration(simulate(moving, t_end=500.0))
    assert 0.0 <= slack_fraction(r) <= 1.0


# ----------------------------------------------------------------------------- the search
class CountingMap:
    """The built-in map, counting the simulations it is given (the workers interface)."""

    def __init__(self):
        self.calls = 0
        self.items = 0

    def __call__(self, fn, items):
        items = list(items)
        self.calls += 1
        self.items += len(items)
        assert fn is dz.evaluate_run
        return map(fn, items)


def test_known_optimum_of_a_delay_search():
    """Case A shortened, climber 2 leaving at 300 s, climber 1's delay searched in
    [0, 1000] s for the shortest transfer (first departure to last arrival): the optimum
    is leaving together, delay 300 s; the search finds it within 10 s."""
    workers = CountingMap()
    prob = dz.make_problem("A", ["climber.1.delay=0:1000"], ["climber.2.delay=300", "climber.1.accel=0.05",
                                                             "climber.2.accel=0.05"],
                           ["time"], dt=4.0, overrides=SHORT_A)
    d = dz.run_design(prob, workers, popsize=5, maxiter=6, tol=0.0)
    best = d.best["x"][0]
    assert abs(best - 300.0) < 20.0, best
    # the trapezoid's D / v + v / a, and the departures |best - 300| s apart
    assert d.best["measures"]["transfer_time"] == pytest.approx(50e3 / 50.0 + 1000.0 + abs(best - 300.0), rel=1e-9)
    assert d.best["feasible"] and d.best["measures"]["contacts"] == 0
    assert workers.items == d.simulations + 1                      # + the baseline run
    sc = dz.best_scenario(d)
    assert sc.climbers()[0].profile[0] == (pytest.approx(best), 0.0)
    assert sc.data["solver"]["dt"] == 0.5              # the scenario's step, not the design's


def test_design_finds_at_least_the_best_of_a_scan():
    """A 1-D residual-libration search (the final slow-down rate of a 50 km single-tether
    transfer) ends at least as low as the best of an independent scan of 9 rates."""
    prob = dz.make_problem("single", ["climber.1.decel=0.002:0.05"], ["climber.1.accel=0.05"], ["residual"],
                           dt=4.0, overrides=["climber.1.stop=850e3", "solver.output_interval=20.0"])
    scan = []
    for dec in np.linspace(0.002, 0.05, 9):
        sc = dz.candidate_scenario(prob, [dec])
        runs = [dz.evaluate_run(t) for t in dz._tasks(prob, sc, 4.0)]
        scan.append(runs[0]["residual"])
    d = dz.run_design(prob, popsize=4, maxiter=6, tol=0.0)
    assert d.best["measures"]["residual"] <= min(scan) * 1.0001
    assert d.best["measures"]["residual"] < d.baseline["measures"]["residual"]


def test_resume_replays_from_the_table(tmp_path):
    out = tmp_path / "c.csv"
    prob = dz.make_problem("single", ["climber.1.decel=0.002:0.05"], ["climber.1.accel=0.05"], ["residual"],
                           dt=4.0, overrides=["climber.1.stop=850e3", "solver.output_interval=20.0"])
    first = dz.run_design(prob, popsize=3, maxiter=2, out_csv=out)
    with out.open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == first.evaluations and first.simulations > 0
    again = CountingMap()
    second = dz.run_design(prob, again, popsize=3, maxiter=2, out_csv=out, resume=True)
    assert again.items == 1                            # the baseline only: every candidate from the table
    assert second.best["x"] == first.best["x"] and second.best["score"] == first.best["score"]


def test_resume_judges_the_table_under_the_new_objective(tmp_path):
    """A design resumed with another objective ranks the table's feasible candidates by
    it (here the transfer time), without simulating them again."""
    out = tmp_path / "c.csv"
    kw = dict(dt=4.0, overrides=["climber.1.stop=850e3", "solver.output_interval=20.0"])
    vary, fix = ["climber.1.decel=0.002:0.05"], ["climber.1.accel=0.05"]
    dz.run_design(dz.make_problem("single", vary, fix, ["residual"], **kw), popsize=3, maxiter=1, out_csv=out)
    with out.open() as f:
        rows = [r for r in csv.DictReader(f) if r["feasible"] == "True" and r["generation"] == "0"]
    again = CountingMap()            # (maxiter 0: the first population again)
    second = dz.run_design(dz.make_problem("single", vary, fix, ["time"], **kw), again, popsize=3, maxiter=0,
                           out_csv=out, resume=True)
    assert again.items == 1                            # the baseline only
    fastest = min(rows, key=lambda r: float(r["transfer_time_s"]))
    assert second.best["x"] == [float(fastest["climber.1.decel"])]
    assert second.best["score"] == pytest.approx(float(fastest["transfer_time_s"])
                                                 / second.baseline["measures"]["transfer_time"], rel=1e-12)


# ----------------------------------------------------------------------------- command line
@pytest.mark.parametrize("args,match", [
    (["--vary", "climber.1.speed=60:40"], "lower bound 60 must be below"),
    (["--vary", "climber.1.speed=0:40"], "must be > 0"),
    (["--vary", "climber.3.speed=1:40"], "there are 1 climbers"),
    (["--vary", "climber.1.colour=1:2"], "unknown schedule parameter"),
    (["--vary", "climber.1.speed=a:2"], "not a number"),
    ([], "nothing to search"),
    (["--vary", "climber.1.speed=40:60", "--max-time", "1000"], "infeasible: within the bounds"),
    (["--vary", "climber.1.speed=40:60", "--max-speed", "50"], "exceeds --max-speed"),
    (["--vary", "climber.1.speed=40:60", "--min-separation", "100"], "single tether has no separation"),
    (["--vary", "climber.1.speed=40:60", "--objective", "fun"], "known objectives"),
    (["--vary", "climber.1.speed=40:60", "--start", "45,1"], "2 values for 1 varied"),
    (["--vary", "climber.1.decel=0.01:0.05"], "vary or fix climber.1.accel too"),
    (["--vary", "climber.1.decel=0.01:0.05", "--fix", "climber.1.speed=50"], "vary or fix climber.1.accel too"),
    (["--vary", "climber.1.reverse_for=0:100"], "vary or fix climber.1.reverse_at too"),
    (["--vary", "climber.1.speed=40:60", "--fix", "climber.1.reverse_speed=5"], "climber.1.reverse_at too"),
    (["--vary", "climber.1.speed=40:60", "--tol", "nan"], "--tol nan: must be a finite number >= 0"),
    (["--vary", "climber.1.speed=40:60", "--local", "-1"], "--local -1: must be >= 0"),
    (["--vary", "climber.1.speed=40:60", "--max-time", "nan"], "--max-time nan: must be a finite number > 0"),
    (["--vary", "climber.1.speed=40:60", "--members", "2", "--eps", "1e30"], "0 < eps <= 1 m"),
    (["--vary", "climber.1.speed=40:60", "--workers", "0"], "--workers 0: the number of worker processes"),
    (["--vary", "climber.1.speed=40:60", "--out", "/proc/d"], "--out /proc/d: cannot write in /proc"),
    (["--vary", "climber.1.speed=40:60", "--scheduler", "http://127.0.0.1:8786"], "expected tcp|tls|ws|wss://HOST:PORT"),
    (["--vary", "climber.1.speed=40:60", "--connect-timeout", "0"], "--connect-timeout 0: must be"),
])
def test_bad_designs_are_one_error_line(tmp_path, capsys, args, match):
    """Refused before any run, and before the output folder is made."""
    assert main(["design", "single", "--out", str(tmp_path / "d"), *args]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pse design: error:") and match in err[0], err
    assert captured.out == "" and not (tmp_path / "d").exists()


def test_an_existing_file_as_the_output_folder_is_refused(tmp_path, capsys):
    (tmp_path / "d").write_text("mine")
    assert main(["design", "single", "--vary", "climber.1.speed=40:60", "--out", str(tmp_path / "d")]) == 2
    assert capsys.readouterr().err.strip() == f"pse design: error: --out {tmp_path / 'd'}: exists and is not a folder"
    assert (tmp_path / "d").read_text() == "mine"


def test_an_unreachable_scheduler_answers_within_the_connect_timeout(tmp_path, capsys):
    """Port 1 of this machine: nothing listens there."""
    import time

    t0 = time.monotonic()
    assert main(["design", "single", "--vary", "climber.1.speed=40:60", "--workers", "2", "--scheduler",
                 "tcp://127.0.0.1:1", "--connect-timeout", "1", "--out", str(tmp_path / "d")]) == 2
    assert time.monotonic() - t0 < 10
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["pse design: error: cannot reach the Dask scheduler tcp://127.0.0.1:1 within 1 s "
                   "(Timed out trying to connect to tcp://127.0.0.1:1 after 1 s)"], err
    assert not (tmp_path / "d").exists()


def test_help_lists_every_schedule_parameter(capsys):
    with pytest.raises(SystemExit):
        main(["design", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for name in dz.PARAMETERS:
        assert f"{name} " in text, name
    assert "--workers N, --jobs N" in text


def test_a_design_without_a_feasible_candidate_writes_its_table_and_figures(tmp_path, capsys):
    """Case D shortened to 50 km with its tethers 300 m apart: the scenario as given touches
    before it arrives (no residual), and every candidate's reversal overshoots the stop
    (not built): nothing is feasible and nothing on the figures' log axes; the table and the
    figures are written all the same, with one line that says so, exit 0."""
    out = tmp_path / "d"
    rc = main(["design", "D", "--set", "climber.1.stop=150e3", "--set", "climber.2.stop=850e3",
               "--set", "solver.output_interval=20", "--set", "tether.spacing_top=300",
               "--set", "tether.spacing_bottom=300", "--dt", "4", "--vary", "climber.1.reverse_at=100000:200000",
               "--fix", "climber.1.accel=0.05", "--popsize", "2", "--maxiter", "1", "--out", str(out)])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    for f in ("candidates.csv", "summary.csv", "pareto.png", "convergence.png"):
        assert (out / f).is_file(), f
    assert not (out / "best.toml").exists()
    assert captured.err.strip().splitlines() == ["pse design: no candidate was feasible (of 10); no best.toml written"]
    assert "as given: feasible False, contacts 1/1" in captured.out


def test_margin_beyond_the_spacing_is_infeasible(tmp_path, capsys):
    assert main(["design", "D", "--vary", "climber.1.speed=10:50", "--min-separation", "12e3",
                 "--out", str(tmp_path)]) == 2
    assert "infeasible: the tethers start 10000 m apart" in capsys.readouterr().err


def test_design_command_writes_its_outputs(tmp_path, capsys):
    out = tmp_path / "d"
    rc = main(["design", "single", "--dt", "4", "--set", "climber.1.stop=850e3", "--vary",
               "climber.1.decel=0.005:0.05", "--fix", "climber.1.accel=0.05", "--popsize", "2", "--maxiter", "1",
               "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0, text
    # a single tether has no separation: one form, "-", in every line that names it
    assert "min separation -," in text and "inf km" not in text and "nan km" not in text
    for f in ("candidates.csv", "summary.csv", "best.toml", "pareto.png", "convergence.png"):
        assert (out / f).is_file(), f
    best = Scenario.load(out / "best.toml")
    assert best.climbers()[0].profile is not None
    assert main(["run", str(out / "best.toml"), "--out", str(out / "run.csv")]) == 0


def test_design_on_the_dask_runner_equals_the_serial_design(tmp_path, dask_cluster):
    """The candidates of a design evaluated by two Dask worker processes (the runner of
    pse sweep and pse study ensemble) are those of the serial design, bit for bit."""
    from pse_taichi.analysis.runner import Runner

    prob = dz.make_problem("single", ["climber.1.decel=0.002:0.05"], ["climber.1.accel=0.05"], ["residual"],
                           dt=4.0, overrides=["climber.1.stop=850e3", "solver.output_interval=20.0"])
    serial = dz.run_design(prob, popsize=3, maxiter=1, out_csv=tmp_path / "serial.csv")
    with Runner(scheduler=dask_cluster[0]) as runner:
        assert runner.nthreads() == 2
        parallel = dz.run_design(prob, runner.map, popsize=3, maxiter=1, out_csv=tmp_path / "dask.csv")
    assert parallel.best["x"] == serial.best["x"] and parallel.best["score"] == serial.best["score"]
    def table(name):                                # every column but the wall times
        with (tmp_path / name).open() as f:
            return [{k: v for k, v in r.items() if "wall" not in k} for r in csv.DictReader(f)]
    assert table("serial.csv") == table("dask.csv") and len(table("serial.csv")) == serial.evaluations


def test_tied_climbers_share_their_schedule_on_their_own_tracks():
    prob = dz.make_problem("D", ["climber.1.speed=10:40"], ["climber.1.accel=0.01"], ["time"],
                           tie=["climber.2=climber.1"])
    sc = dz.candidate_scenario(prob, [20.0])
    c1, c2 = sc.climbers()
    assert [t for t, _v in c1.profile] == [t for t, _v in c2.profile]
    assert [v for _t, v in c1.profile] == [-v for _t, v in c2.profile]     # down and up
    with pytest.raises(dz.DesignError, match="do not vary or fix"):
        dz.make_problem("D", ["climber.2.speed=10:40"], tie=["climber.2=climber.1"])
    with pytest.raises(dz.DesignError, match="expected climber.K=climber.J"):
        dz.make_problem("D", ["climber.1.speed=10:40"], tie=["2=1"])


def test_the_best_schedule_is_checked_on_held_out_members(tmp_path, capsys):
    """--holdout N: the best schedule runs again on N members nudged in directions of
    another seed, at the design step and at half of it; holdout.csv has a row per step and
    one over both, with the Clopper-Pearson bound of their contact count, and its
    residuals are those of runs of the designed scenario with those nudges."""
    from pse_taichi.analysis import design as dz
    from pse_taichi.analysis.ensemble import nudges
    from pse_taichi.analysis.metrics import contact_probability_bound

    out = tmp_path / "d"
    args = ["design", "single", "--dt", "4", "--set", "climber.1.stop=850e3", "--vary", "climber.1.decel=0.005:0.05",
            "--fix", "climber.1.accel=0.05", "--popsize", "2", "--maxiter", "1", "--out", str(out)]
    assert main([*args, "--holdout", "2"]) == 0
    text = capsys.readouterr().out
    rows = list(csv.DictReader(open(out / "holdout.csv")))
    assert [(r["dt"], r["members"], r["contacts"]) for r in rows] == [("4.0", "2", "0"), ("2.0", "2", "0"),
                                                                      ("all", "4", "0")]
    assert [float(r["contact_p_upper"]) for r in rows] == [contact_probability_bound(0, n) for n in (2, 2, 4)]
    assert all(r["seed"] == "1" and r["residual_reached"] == r["members"] for r in rows)
    assert "held out, dt 4 s: contacts 0/2 (P(contact) <= 0.776, 95 %)" in text
    # the held-out runs are the designed scenario with the other seed's nudges, not the search's
    prob = dz.make_problem("single", ["climber.1.decel=0.005:0.05"], ["climber.1.accel=0.05"], dt=4.0,
                           overrides=["climber.1.stop=850e3"])
    best = [r for r in csv.DictReader(open(out / "candidates.csv")) if r["feasible"] == "True"]
    x = min(best, key=lambda r: float(r["score"]))
    sc = dz.candidate_scenario(prob, [float(x["climber.1.decel"])])
    d = nudges(3, 1e-6, 1)[1:]
    runs = [dz.evaluate_run(t) for t in dz._tasks(prob, sc, 4.0, [([float(v) for v in w], None) for w in d])]
    got = sorted(math.degrees(r["residual"]) for r in runs)
    assert (float(rows[0]["residual_min_deg"]), float(rows[0]["residual_max_deg"])) == (got[0], got[1])
    # holdout_members.csv: the runs behind the summary, one row each, with their nudges
    per = list(csv.DictReader(open(out / "holdout_members.csv")))
    assert [(r["dt"], r["member"]) for r in per] == [("4.0", "1"), ("4.0", "2"), ("2.0", "1"), ("2.0", "2")]
    assert [float(r["residual_deg"]) for r in per[:2]] == [math.degrees(r["residual"]) for r in runs]
    assert [[float(r[f"nudge_{ax}_m"]) for ax in "xyz"] for r in per[:2]] == [[float(v) for v in w] for w in d]
    assert float(rows[0]["residual_min_deg"]) <= float(rows[0]["residual_q90_deg"]) <= float(rows[0]["residual_max_deg"])
    assert not any(np.array_equal(v, w) for v in d for w in nudges(3, 1e-6, 0))
    # the search's seed cannot be the held-out one
    assert main([*args, "--holdout", "2", "--holdout-seed", "0"]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1].endswith(
        "--holdout-seed 0 is the search's --seed: its members would not be held out")


def test_uncertain_parameters_are_sampled_per_member_the_same_for_every_candidate(tmp_path):
    """--uncertain: members >= 1 run with values drawn from LO..HI (member 0 as given),
    the same draws for every candidate and another set for another seed; a time scale runs
    the schedule slower or faster (position at t = the original's at t / scale) and moves
    the run's end with the arrival; a quantile replaces the worst member."""
    prob = dz.make_problem("single", ["climber.1.speed=40:60"], members=4, seed=3,
                           uncertain=["climber.1.mass=1425:1575", "schedule.time_scale=0.99:1.01"], quantile=0.5)
    s = dz.uncertain_samples(prob, 4, 3)
    assert s.shape == (4, 2) and np.all((s[1:, 0] >= 1425) & (s[1:, 0] <= 1575))
    assert np.all((s[1:, 1] >= 0.99) & (s[1:, 1] <= 1.01))
    np.testing.assert_array_equal(s, dz.uncertain_samples(prob, 4, 3))
    assert not np.any(s[1:] == dz.uncertain_samples(prob, 4, 4)[1:])
    tasks = {}
    for x in (45.0, 55.0):
        sc = dz.candidate_scenario(prob, [x])
        tasks[x] = dz._tasks(prob, sc, 0.5)
        assert tasks[x][0]["toml"] == sc.with_overrides({"solver.dt": 0.5}).to_toml() and tasks[x][0]["nudge"] is None
        for k in (1, 2, 3):
            m = Scenario(dz._loads(tasks[x][k]["toml"]))
            assert m.climbers()[0].mass == s[k, 0]
            ta = arrival_time(m)
            assert ta == pytest.approx(s[k, 1] * arrival_time(sc), rel=1e-12)
            assert tasks[x][k]["t_end"] - ta == pytest.approx(tasks[x][0]["t_end"] - arrival_time(sc), abs=1e-9)
    assert [t["nudge"] for t in tasks[45.0]] == [t["nudge"] for t in tasks[55.0]]
    # a time scale: the same path, scale times slower
    sc = dz.candidate_scenario(prob, [50.0])
    slow = dz.time_scaled(sc, 1.25)
    a, b = sc.climbers()[0], slow.climbers()[0]
    da = ScheduleDrive(a.start, a.stop, a.speed, a.delay, profile=a.profile)
    db = ScheduleDrive(b.start, b.stop, b.speed, b.delay, profile=b.profile)
    for t in np.linspace(0.0, 1.3 * arrival_time(sc), 23):
        assert db.position(1.25 * t) == pytest.approx(da.position(t), rel=1e-12, abs=1e-6)
    assert dz._worst([1.0, 2.0, 3.0, 10.0], 0.5) == 2.5 and dz._worst([1.0, 2.0, 3.0, 10.0]) == 10.0
    assert math.isnan(dz._worst([1.0, math.nan], 0.5))


def test_corners_put_the_searchs_members_on_the_corners_of_the_uncertain_box():
    """--corners: the search's members 1..2^d run at the 2^d corners of the box (each
    once), the members after them the seed's draws, member 0 as given; the held-out
    members stay draws of their own seed."""
    unc = ["climber.1.mass=1425:1575", "satellites.sub_mass=9500:10500", "schedule.time_scale=0.99:1.01"]
    prob = dz.make_problem("single", ["climber.1.speed=40:60"], members=11, seed=3, uncertain=unc, corners=True)
    drawn = dz.make_problem("single", ["climber.1.speed=40:60"], members=11, seed=3, uncertain=unc)
    members = dz.search_members(prob)
    assert members[0] == (None, None)
    corners = {tuple(m[1]) for m in members[1:9]}
    assert corners == {(a, b, c) for a in (1425, 1575) for b in (9500, 10500) for c in (0.99, 1.01)}
    plain = dz.search_members(drawn)
    np.testing.assert_array_equal([m[1] for m in members[9:]], [m[1] for m in plain[9:]])
    assert [m[0] for m in members] == [m[0] for m in plain]      # the nudges are the seed's either way
    held = dz._members(prob, 8, 4, held_out=True)
    np.testing.assert_array_equal([m[1] for m in held], [m[1] for m in dz._members(drawn, 8, 4, held_out=True)])
    with pytest.raises(dz.DesignError, match="need --members 9 or more, got 8"):
        dz.make_problem("single", ["climber.1.speed=40:60"], members=8, uncertain=unc, corners=True)
    with pytest.raises(dz.DesignError, match="give --uncertain"):
        dz.make_problem("single", ["climber.1.speed=40:60"], members=3, corners=True)


@pytest.mark.parametrize("args, message", [
    (["--uncertain", "climber.1.mass"], "expected KEY=LO:HI"),
    (["--uncertain", "climber.1.mass=1600:1500"], "lower bound 1600 must be below the upper 1500"),
    (["--uncertain", "climber.1.speed=40:50"], "the climbers' schedule is what is designed"),
    (["--uncertain", "schedule.time_scale=0:1.01"], "a time scale must be > 0"),
    (["--uncertain", "tether.youngs_modulus=-1:7e10"], "--uncertain tether.youngs_modulus=-1:7e+10:"),
    (["--uncertain", "tether.nosuch=1:2"], "--uncertain tether.nosuch=1:2:"),
    (["--members", "1", "--uncertain", "climber.1.mass=1425:1575"], "give --members 2 or more"),
    (["--corners", "--uncertain", "climber.1.mass=1425:1575"], "--corners: the 2 corners of 1 uncertain values"),
    (["--robust", "1.5"], "a quantile lies strictly between 0 and 1"),
    (["--robust", "most"], "--robust 'most': 'worst' or a quantile"),
])
def test_bad_uncertain_or_robust_options_are_one_line_and_exit_2(tmp_path, capsys, args, message):
    base = ["design", "single", "--vary", "climber.1.speed=40:60", "--members", "2", "--out", str(tmp_path / "d")]
    assert main([*base, *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not (tmp_path / "d").exists()


def test_a_robust_design_runs_its_members_with_their_samples(tmp_path, capsys):
    out = tmp_path / "d"
    rc = main(["design", "single", "--dt", "4", "--set", "climber.1.stop=850e3", "--vary", "climber.1.decel=0.005:0.05",
               "--fix", "climber.1.accel=0.05", "--members", "3", "--uncertain", "climber.1.mass=1425:1575",
               "--uncertain", "schedule.time_scale=0.99:1.01", "--robust", "0.5", "--popsize", "2", "--maxiter", "1",
               "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    rows = list(csv.DictReader(open(out / "candidates.csv")))
    assert rows and all(r["members"] == "3" for r in rows if r["error"] == "")


def test_a_schedule_the_model_refuses_is_an_infeasible_candidate(tmp_path, capsys):
    """A reversal that carries the climber back past the tether's end is refused by the
    model (ScenarioError in the run): the candidate is infeasible with that reason, the
    design goes on and ends as any design without a feasible candidate."""
    out = tmp_path / "d"
    rc = main(["design", "single", "--dt", "4", "--fix", "climber.1.accel=0.05", "--fix", "climber.1.reverse_at=2000",
               "--fix", "climber.1.reverse_for=8000", "--vary", "climber.1.reverse_speed=90:100",
               "--popsize", "2", "--maxiter", "1", "--out", str(out)])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    rows = list(csv.DictReader(open(out / "candidates.csv")))
    assert rows and all("past its neighbouring mesh node" in r["error"] and r["feasible"] == "False" for r in rows)
    assert "no candidate was feasible" in captured.err and "Traceback" not in captured.err
