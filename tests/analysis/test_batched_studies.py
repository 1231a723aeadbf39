"""Studies' members sent to the runner as batches (pse_taichi.analysis.batching): the
ensemble, the sweep's rows and the design's candidates and held-out rows are those of one
task per run (--batch 1), number for number: a batched member is its single run bit for
bit, so ``==`` on the floats is right (under Taichi's fast math, make test-portable, a
member's block rounds otherwise than its own run's arrays: there they agree to rounding,
tests/arith.py).  Also a group that cannot batch (reels) and one that remeshes (case J
past its first remeshing at ~2250 s)."""
import csv
import math

import numpy as np
import pytest

from pse_taichi.analysis import design as dz
from pse_taichi.analysis.batching import MAX_BATCH, plan
from pse_taichi.analysis.ensemble import run_ensemble
from pse_taichi.analysis.runner import Runner
from pse_taichi.cli import main
from arith import fast_math
from suites import matrix

# under fast math: the share of each number by which a batched member may differ (J's
# chaos carries the rounding of ~1e-16 to ~1e-11 rad by 2400 s)
RTOL = 1e-7 if fast_math() else 0.0

QUIET = dict(echo=lambda *a: None)


def same(a, b) -> bool:
    """a == b, NaN equal to NaN (nested dicts and lists)."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return isinstance(b, (list, tuple)) and len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or a == b or math.isclose(a, b, rel_tol=RTOL, abs_tol=RTOL * 1e-3)
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.shape == b.shape and bool(
            np.all((a == b) | np.isclose(a, b, rtol=RTOL, atol=RTOL * np.abs(a).max() if a.size else 0.0)))
    return a == b


def without(rows, *names):
    return [{k: v for k, v in r.items() if k not in names} for r in rows]


def rows_of(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_the_batch_size_rule():
    # every slot gets work, at most MAX_BATCH a batch, batches in group order and member order
    assert plan([list(range(8))], 2) == [[0, 1, 2, 3], [4, 5, 6, 7]]
    assert plan([list(range(4))], 3) == [[0, 1], [2], [3]]
    assert plan([[1, 2, 3], [4, 5, 6]], 2) == [[1, 2, 3], [4, 5, 6]]
    assert plan([list(range(40))], 1) == [list(range(14)), list(range(14, 27)), list(range(27, 40))]
    assert max(len(b) for b in plan([list(range(100))], 2)) <= MAX_BATCH
    assert plan([list(range(7))], 8, batch=3) == [[0, 1, 2], [3, 4], [5, 6]]
    assert plan([list(range(3))], 2, batch=1) == [[0], [1], [2]]
    with pytest.raises(ValueError, match="--batch 0"):
        plan([[1]], 1, batch=0)


# J past its first remeshing in the slow suite (test_batch.py regroups remeshing members in the default one)
@pytest.mark.parametrize("case, t_end", matrix([("C", 300.0), ("J", 2400.0)], default=[("C", 300.0)]))
def test_an_ensemble_in_batches_is_the_ensemble_of_single_runs(dask_cluster, case, t_end):
    over = {"solver.t_end": t_end}
    landed = []
    one = run_ensemble(case, 4, 1e-3, overrides=over, scheduler=dask_cluster[0], batch=1, **QUIET)
    two = run_ensemble(case, 4, 1e-3, overrides=over, scheduler=dask_cluster[0], batch=2,
                       on_member=lambda e, dt, k: landed.append(k), **QUIET)
    auto = run_ensemble(case, 4, 1e-3, overrides=over, scheduler=dask_cluster[0], **QUIET)   # 2 workers: 2 x 2
    assert sorted(landed) == [0, 1, 2, 3]                     # on_member once per member
    (dt, runs), = one.runs.items()
    for other in (two, auto):
        assert same(without(other.member_rows(), "wall_s"), without(one.member_rows(), "wall_s"))
        for a, b in zip(runs, other.runs[dt]):
            assert same(a["alpha"], b["alpha"])
            np.testing.assert_array_equal(a["time"], b["time"])
    # a batch's members share its wall time; the single runs each have their own
    walls = [m["wall"] for m in two.runs[dt]]
    assert walls[0] == walls[1] and walls[2] == walls[3] and walls[0] != walls[2]
    if case == "J":
        assert one.runs[dt][0]["steps"] > 4800                  # past the first remeshing


SWEEP = ["sweep", "C", "--t-end", "300", "--grid", "climber.2.delay=0,5", "--members", "3", "--eps", "1e-3"]


def test_sweep_rows_in_batches_are_those_of_single_runs_and_resume(dask_cluster, tmp_path, capsys):
    address = dask_cluster[0]
    one, three = tmp_path / "one.csv", tmp_path / "three.csv"
    assert main([*SWEEP, "--scheduler", address, "--out", str(one), "--batch", "1"]) == 0
    assert main([*SWEEP, "--scheduler", address, "--out", str(three), "--batch", "3"]) == 0
    a, b = rows_of(one), rows_of(three)
    assert len(a) == 6 and all(r["status"] == "completed" for r in a)
    # every number of a batched member is its single run's, its energy balance too
    assert all(r["energy_imbalance"] != "nan" for r in a)
    assert without(a, "wall_s", "worker") == without(b, "wall_s", "worker")
    assert len({r["worker"] for r in b[:3]}) == 1 and len({r["worker"] for r in b[3:]}) == 1   # one task each
    # resumed with the last two members missing: they run as one batch, the rest is kept
    with three.open() as f:
        lines = f.readlines()
    three.write_text("".join(lines[:-2]))
    capsys.readouterr()
    assert main([*SWEEP, "--scheduler", address, "--out", str(three), "--batch", "3", "--resume"]) == 0
    assert "2 completed; 4 kept" in capsys.readouterr().out
    c = rows_of(three)
    assert c[:4] == b[:4] and without(c, "wall_s", "worker") == without(b, "wall_s", "worker")


def test_a_group_that_cannot_batch_runs_singly_in_its_task(dask_cluster, tmp_path):
    """Reels (run_batch runs such members one after another): the rows are the single runs'
    own, energy balance included."""
    args = ["sweep", "examples/single-reel.toml", "--t-end", "200", "--members", "3", "--eps", "1e-3",
            "--scheduler", dask_cluster[0]]
    one, three = tmp_path / "one.csv", tmp_path / "three.csv"
    assert main([*args, "--out", str(one), "--batch", "1"]) == 0
    assert main([*args, "--out", str(three), "--batch", "3"]) == 0
    a, b = rows_of(one), rows_of(three)
    assert len(a) == 3 and all(r["status"] == "completed" for r in a)
    assert without(a, "wall_s", "worker") == without(b, "wall_s", "worker")
    assert len({r["worker"] for r in b}) == 1


def test_design_candidates_and_held_out_rows_in_batches_are_those_of_single_runs(dask_cluster):
    prob = dz.make_problem("single", ["climber.1.decel=0.002:0.05"], ["climber.1.accel=0.05"], ["residual"],
                           dt=4.0, overrides=["climber.1.stop=850e3", "solver.output_interval=20.0"], members=3,
                           uncertain=["climber.1.mass=1425:1575"])     # the members' own masses: own scenarios
    xs = [[0.01], [0.03]]

    def judged(rows):
        return [{k: (without([v], "wall")[0] if k == "measures" else v) for k, v in r.items() if k != "scenario"}
                for r in rows]

    with Runner(scheduler=dask_cluster[0]) as runner:
        single = dz.judge(prob, xs, runner.map, batch=1)
        batched = dz.judge(prob, xs, runner)                 # one batch per candidate
        sc = dz.candidate_scenario(prob, [0.02])
        held1, held3 = [], []
        h1 = dz.holdout(prob, sc, 3, 7, runner.map, member_rows=held1, batch=1)
        h3 = dz.holdout(prob, sc, 3, 7, runner, member_rows=held3, batch=3)
    assert all(r["feasible"] and r["measures"]["members"] == 3 for r in single)
    assert same(judged(batched), judged(single))
    assert same(h3, h1) and same(held3, held1) and len(held1) == 6


@pytest.mark.parametrize("option, message", [
    (["--batch", "0"], "--batch 0: the members per task must be >= 1"),
    (["--batch-solver", "banded"], "--batch-solver banded: one of dense, superlu")])
@pytest.mark.parametrize("command", [["study", "ensemble", "C", "--members", "2", "--set", "solver.t_end=10"],
                                     SWEEP, ["design", "single", "--vary", "climber.1.speed=40:60"]])
def test_batch_options_are_checked_before_anything_runs(command, option, message, tmp_path, capsys):
    out = ["--out", str(tmp_path / ("o.csv" if command[0] != "design" else "d"))]
    assert main([*command, *out, *option]) == 2
    assert message in capsys.readouterr().err


# the dense solver's members follow their single runs to rounding (docs/validation.md,
# Batched members): their libration within 1e-10 rad, the same statuses and contacts
DENSE_BOUND = 1e-10       # rad


def assert_follow(rows, singles, degrees: bool = False) -> None:
    """Each row's libration columns (``alpha`` in the name; deg where ``degrees``) within
    DENSE_BOUND of its single run's, its status and contact columns equal."""
    bound = math.degrees(DENSE_BOUND) if degrees else DENSE_BOUND
    assert len(rows) == len(singles)
    compared = 0
    for r, s in zip(rows, singles):
        for k, want in s.items():
            got = r[k]
            if "alpha" in k and not k.endswith("_time"):
                g, w = float(got), float(want)
                assert (math.isnan(g) and math.isnan(w)) or abs(g - w) <= bound, (k, got, want)
                compared += not math.isnan(w)
            elif k == "status" or k.startswith("contact"):
                assert str(got) == str(want), (k, got, want)
    assert compared >= 2 * len(rows)         # each row's peak and final libration at least


def test_studies_with_the_dense_solver_follow_their_single_runs(dask_cluster, tmp_path):
    from pathlib import Path

    over = {"solver.t_end": 600.0}
    case = str(Path(__file__).resolve().parents[2] / "examples" / "J-designed.toml")
    one = run_ensemble(case, 4, 1e-3, overrides=over, scheduler=dask_cluster[0], batch=1, **QUIET)
    dense = run_ensemble(case, 4, 1e-3, overrides=over, scheduler=dask_cluster[0], batch=4,
                         batch_solver="dense", **QUIET)
    assert_follow(dense.member_rows(), one.member_rows())
    rows = {}
    for name, extra in (("one", ["--batch", "1"]), ("dense", ["--batch", "3", "--batch-solver", "dense"])):
        assert main([*SWEEP, "--scheduler", dask_cluster[0], "--out", str(tmp_path / f"{name}.csv"), *extra]) == 0
        rows[name] = rows_of(tmp_path / f"{name}.csv")
    assert len(rows["one"]) == 6
    assert_follow(rows["dense"], rows["one"], degrees=True)


def test_design_candidates_with_the_dense_solver_follow_their_single_runs(dask_cluster):
    prob = dz.make_problem("single", ["climber.1.decel=0.002:0.05"], ["climber.1.accel=0.05"], ["residual"],
                           dt=4.0, overrides=["climber.1.stop=850e3", "solver.output_interval=20.0"], members=3)
    xs = [[0.01], [0.03]]
    with Runner(scheduler=dask_cluster[0]) as runner:
        single = dz.judge(prob, xs, runner.map, batch=1)
        dense = dz.judge(prob, xs, runner, batch_solver="dense")      # one batch per candidate
    for a, b in zip(dense, single):
        ma, mb = a["measures"], b["measures"]
        assert (ma["contacts"], ma["failed"], ma["members"]) == (mb["contacts"], mb["failed"], mb["members"]) == (0, 0, 3)
        assert abs(ma["peak_alpha"] - mb["peak_alpha"]) <= DENSE_BOUND
        assert abs(ma["residual"] - mb["residual"]) <= DENSE_BOUND
