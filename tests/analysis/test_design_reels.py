"""``pse design`` with reel schedules: the family's tables, the refusals, a tiny design."""
import csv

import numpy as np
import pytest

from pse_taichi import Scenario, simulate
from pse_taichi.analysis import design as dz
from pse_taichi.cli import main
from pse_taichi.core.drives import ProfileError

pytestmark = pytest.mark.filterwarnings("ignore:.*energy balance is off:RuntimeWarning")

REEL = "examples/single-reel.toml"
FEEDBACK = "examples/single-reel-feedback.toml"     # its reel's rate fed back from the libration
# the example's climber over 50 km (arrival at 1000 s), its reel at rest as given
SHORT = ["climber.1.stop=850e3", "reel.1.profile=[[0, 0]]", "solver.output_interval=20"]


def paid_out(table):
    """The length paid out (m) at each point of a rate-time table (exact: the rate is
    linear between the points)."""
    t, v = np.array(table).T
    return np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])


@pytest.mark.parametrize("kw,levels", [
    (dict(length=50e3, out_rate=10.0, in_rate=5.0, delay=100.0, hold=500.0, ramp=200.0), [50e3]),
    (dict(length=-40e3, out_rate=10.0, in_rate=20.0, ramp=300.0, length2=30e3, hold2=700.0), [-40e3, 30e3]),
    (dict(length=1e3, out_rate=10.0, in_rate=10.0, ramp=500.0), [1e3]),      # triangles: 2 m/s peaks
    (dict(length=20e3, out_rate=10.0, in_rate=10.0), [20e3]),                 # jumps of the rate
])
def test_reel_schedules_reach_their_levels_and_return(kw, levels):
    table = dz.reel_schedule_table(**kw)
    s = paid_out(table)
    assert s[-1] == pytest.approx(0.0, abs=1e-6) and table[-1][1] == 0.0 and table[0][0] == kw.get("delay", 0.0)
    assert s.min() == pytest.approx(min(0.0, *levels)) and s.max() == pytest.approx(max(0.0, *levels))
    rates = [abs(v) for _t, v in table]
    assert max(rates) == pytest.approx(min(max(kw["out_rate"], kw["in_rate"]),
                                           abs(kw["length"]) / kw["ramp"] if kw.get("ramp") else np.inf))
    times = [t for t, _v in table]
    assert times == sorted(times)


def problem(vary, fix=(), extra=()):
    return dz.make_problem(REEL, list(vary), list(fix), overrides=[*SHORT, *extra])


def test_candidates_out_of_the_reels_limits_are_refused_and_late_reels_measured_where_they_stop():
    from pse_taichi.analysis import metrics

    prob = problem(["reel.1.length=-50e3:-1e3"], ["reel.1.out_rate=20", "reel.1.in_rate=20"])
    sc = dz.candidate_scenario(prob, [-5e3])                    # 500 s: within the 1000 s transfer
    assert sc.reel[0].profile[-1][0] == pytest.approx(500.0) and sc.climber[0].profile is None
    assert metrics.settle_time(sc) == metrics.arrival_time(sc) == 1000.0
    late = dz.candidate_scenario(prob, [-15e3])                 # the reel stops at 1500 s, after the arrival
    assert metrics.settle_time(late) == pytest.approx(1500.0) and metrics.arrival_time(late) == 1000.0
    wide = problem(["reel.1.length=1e3:5e3"], ["reel.1.out_rate=20", "reel.1.in_rate=20"],
                   ["reel.1.max_length=1.003e6"])
    with pytest.raises(ProfileError, match=r"free length of 1\.004e\+06 m \(length\) leaves the reel's limits"):
        dz.candidate_scenario(wide, [4e3])
    rows = dz.judge(prob, [[-15e3], [-5e3]])
    assert [r["feasible"] for r in rows] == [True, True]
    # the late reel's run goes on to its stop, and its residual is the one at 1500 s
    r = simulate(late.with_overrides({"solver.dt": prob.base().solver.dt}), t_end=1540.0)
    chord = metrics.residual_libration(r)
    assert chord == metrics.residual_libration(r, at=1500.0) != metrics.residual_libration(r, at=1000.0)
    assert rows[0]["measures"]["residual"] == pytest.approx(max(chord.values()), rel=1e-9)
    assert rows[0]["measures"]["transfer_time"] == 1000.0        # the climbers' transfer, not the reel's


@pytest.mark.parametrize("scenario,args,match", [
    (REEL, ["--vary", "reel.2.length=1e3:5e3"], "--vary reel.2.length: there are 1 reels in"),
    ("single", ["--vary", "reel.1.length=1e3:5e3"], "--vary reel.1.length: there are 0 reels in single"),
    (REEL, ["--vary", "reel.1.speed=1:5"], "unknown reel schedule parameter 'speed' (known: delay, ramp, out_rate"),
    (REEL, ["--vary", "reel.1.length=-5e3:5e3"], "the bounds -5000:5000 m hold 0 (no reeling)"),
    (REEL, ["--vary", "reel.1.length=1e3:5e3"], "--vary/--fix reel.1: its schedule needs out_rate, in_rate too"),
    (REEL, ["--vary", "reel.1.out_rate=0:5"], "--vary reel.1.out_rate: bounds must be > 0 m/s, got 0"),
    (REEL, ["--vary", "reel.1.length=1e3:5e3", "--fix", "reel.1.out_rate=-1", "--fix", "reel.1.in_rate=1"],
     "--fix reel.1.out_rate: must be > 0 m/s, got -1"),
    (REEL, ["--vary", "reel.1.out_rate=1:5", "--fix", "reel.1.length=0", "--fix", "reel.1.in_rate=1"],
     "--fix reel.1.length: must be != 0 m, got 0"),
    (REEL, ["--vary", "reel.1.hold=0:5", "--vary", "reel.1.hold=1:5"], "--vary reel.1.hold given twice"),
    (REEL, ["--vary", "reel.one.hold=0:5"], "expected climber.K.NAME=LO:HI or reel.K.NAME=..."),
    (REEL, ["--vary", "reel.1.rate_gain=0:5"], "reel 1 has control = 'none'; its parameters are delay, ramp"),
    (FEEDBACK, ["--vary", "reel.1.length=1e3:5e3"], "reel 1 has control = 'libration'; its parameters are rate_gain"),
    (FEEDBACK, ["--vary", "reel.1.filter_time=0:5"], "--vary reel.1.filter_time: bounds must be > 0 s, got 0"),
])
def test_bad_reel_variables_are_one_error_line(tmp_path, capsys, scenario, args, match):
    assert main(["design", scenario, "--out", str(tmp_path / "d"), *args]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pse design: error:") and match in err[0], err
    assert captured.out == "" and not (tmp_path / "d").exists()


def test_a_tiny_reel_design_runs_and_its_best_returns_the_free_length(tmp_path, capsys):
    out = tmp_path / "d"
    rc = main(["design", REEL, *[x for s in SHORT for x in ("--set", s)], "--dt", "4",
               "--vary", "reel.1.length=2e3:8e3", "--fix", "reel.1.out_rate=20", "--fix", "reel.1.in_rate=20",
               "--fix", "reel.1.ramp=50", "--popsize", "2", "--maxiter", "1", "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0, text
    with open(out / "candidates.csv") as f:
        rows = list(csv.DictReader(f))
    assert rows and all(2e3 <= float(r["reel.1.length"]) <= 8e3 for r in rows)
    assert any(r["feasible"] == "True" for r in rows)
    best = Scenario.load(out / "best.toml")
    assert best.reel[0].profile[-1][1] == 0.0 and best.climber[0].profile is None
    r = simulate(best)
    length = r["tether[1].length"]
    assert length.max() > 1e6 + 2e3 - 1e-6 and length[-1] == pytest.approx(1e6, abs=1e-6)


def test_a_libration_control_is_searched_through_its_scenario_keys():
    prob = dz.make_problem(FEEDBACK, ["reel.1.rate_gain=0.5:4", "reel.1.control_until=20000:40000"],
                           ["reel.1.filter_time=800"])
    sc = dz.candidate_scenario(prob, [3.0, 25000.0])
    r = sc.reel[0]
    assert (r.control, r.rate_gain, r.control_until, r.filter_time) == ("libration", 3.0, 25000.0, 800.0)
    base = Scenario.load(FEEDBACK)
    assert r.angle_gain == base.reel[0].angle_gain and sc.reel[0].profile == base.reel[0].profile
