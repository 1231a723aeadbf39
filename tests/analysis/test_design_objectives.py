"""``pse design --objective``: the tether's (chord) residual, the climbers' lines' residual,
the climbers' swing, the peak and the transfer time, each the measure its name says."""
import csv
import math

import pytest

from pse_taichi import Scenario, simulate
from pse_taichi.analysis import design as dz
from pse_taichi.analysis import metrics
from pse_taichi.cli import main

pytestmark = pytest.mark.filterwarnings("ignore:.*energy balance is off:RuntimeWarning")

# a 50 km single-tether transfer with 1000 s ramps: ~2000 s, a fraction of a second at 4 s
SHORT = ["climber.1.stop=850e3", "solver.output_interval=20.0"]
VARY, FIX = ["climber.1.decel=0.01:0.05"], ["climber.1.accel=0.05"]


def test_every_objective_name_is_accepted():
    assert dz.OBJECTIVES == ("residual", "climber_residual", "swing", "peak", "time")
    for name in dz.OBJECTIVES:
        prob = dz.make_problem("single", VARY, FIX, [f"{name}:2"], dt=4.0, overrides=SHORT)
        assert prob.objectives == {name: 2.0}
    assert dz.make_problem("single", VARY, FIX, dt=4.0, overrides=SHORT).objectives == {"residual": 1.0}


@pytest.mark.parametrize("bad", ["resid", "chord", "swing:0", "Residual"])
def test_a_bad_objective_is_one_error_line_and_exit_2(tmp_path, capsys, bad):
    out = tmp_path / "d"
    assert main(["design", "single", "--vary", "climber.1.speed=40:60", "--objective", bad, "--out", str(out)]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pse design: error: --objective"), err
    if ":" not in bad:
        assert "known objectives are residual, climber_residual, swing, peak, time" in err[0], err
    else:
        assert "the weight must be > 0" in err[0], err
    assert captured.out == "" and not out.exists()


def test_the_swing_objective_runs_a_swing_period_past_the_arrival():
    ends = {}
    for name in ("residual", "swing"):
        prob = dz.make_problem("single", VARY, FIX, [name], dt=4.0, overrides=SHORT)
        sc = dz.candidate_scenario(prob, [0.02])
        ends[name] = dz._tasks(prob, sc, 4.0)[0]["t_end"]
    t_arr = metrics.arrival_time(sc)
    assert ends["residual"] == pytest.approx(t_arr + 40.0)
    assert ends["swing"] == pytest.approx(t_arr + 40.0 + dz.SWING_WINDOW)


def test_a_candidate_is_measured_by_the_metrics_of_its_run():
    """evaluate_run's residual is the chords' (metrics.residual_libration), its
    climber_residual the lines' and its swing the climbers' after the arrival, of the
    same run; the score weighs the measure each objective names."""
    prob = dz.make_problem("single", VARY, FIX, ["swing"], dt=4.0, overrides=SHORT)
    sc = dz.candidate_scenario(prob, [0.02])
    task = dz._tasks(prob, sc, 4.0)[0]
    m = dz.evaluate_run(task)
    r = simulate(Scenario(dz._loads(task["toml"])), t_end=task["t_end"])
    assert m["status"] == "completed"
    assert m["residual"] == max(metrics.residual_libration(r).values())
    assert m["climber_residual"] == max(metrics.climber_residual_libration(r).values())
    assert m["swing"] == metrics.swing_or_nan(r) > 0.0
    assert m["climber_residual"] > m["residual"]        # the lines carry the climber's swing too
    agg = dz._aggregate(prob, sc, [m])
    base = dict(agg, swing=2.0 * agg["swing"], residual=4.0 * agg["residual"])
    for name, ratio in (("swing", 0.5), ("residual", 0.25), ("climber_residual", 1.0)):
        p = dz.make_problem("single", VARY, FIX, [name], dt=4.0, overrides=SHORT)
        assert dz._score(p, agg, base) == pytest.approx(ratio)
    # a candidate without the measure its objective needs is infeasible
    assert dz._violation(prob, dict(agg, swing=math.nan)) == 1.0
    assert dz._violation(prob, dict(agg, residual=math.nan)) == 0.0


def test_the_table_has_every_measure_and_an_older_table_is_refused(tmp_path):
    out = tmp_path / "c.csv"
    prob = dz.make_problem("single", VARY, FIX, ["residual"], dt=4.0, overrides=SHORT)
    d = dz.run_design(prob, popsize=2, maxiter=0, out_csv=out)
    with out.open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == d.evaluations
    best = next(r for r in rows if float(r["score"]) == d.best["score"])
    m = d.best["measures"]
    assert float(best["residual_deg"]) == pytest.approx(math.degrees(m["residual"]), rel=1e-12)
    assert float(best["climber_residual_deg"]) == pytest.approx(math.degrees(m["climber_residual"]), rel=1e-12)
    assert float(best["swing_m"]) == pytest.approx(m["swing"], rel=1e-12)
    summary = dz.summary_rows(d)
    assert {"residual_deg", "climber_residual_deg", "swing_m"} <= set(summary[1])
    # a table whose residual_deg meant the lines' residual
    old = tmp_path / "old.csv"
    with out.open() as f, old.open("w", newline="") as g:
        rd = csv.DictReader(f)
        keep = [k for k in rd.fieldnames if k not in ("climber_residual_deg", "swing_m")]
        w = csv.DictWriter(g, fieldnames=keep, quoting=csv.QUOTE_NONNUMERIC)
        w.writeheader()
        w.writerows({k: r[k] for k in keep} for r in rd)
    with pytest.raises(dz.DesignError, match="older pse design"):
        dz.read_table(prob, old)
    assert len(dz.read_table(prob, out)) == len(rows)
