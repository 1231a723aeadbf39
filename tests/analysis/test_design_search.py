"""``pse design --search cmaes|tpe``: Optuna's searches through the design's batch."""
import csv
import subprocess
import sys

import numpy as np
import pytest

from pse_taichi.analysis import design as dz
from pse_taichi.cli import main
from suites import matrix

pytestmark = pytest.mark.filterwarnings("ignore:.*energy balance is off:RuntimeWarning")

# a 50 km single-tether transfer at dt 4 s: runs of ~0.03 s
SHORT = dict(dt=4.0, overrides=["climber.1.stop=850e3", "solver.output_interval=20.0"])
DECEL = (["climber.1.decel=0.002:0.05"], ["climber.1.accel=0.05"])
SEARCHES = ["cmaes", "tpe"]


class CountingMap:
    def __init__(self):
        self.items = 0

    def __call__(self, fn, items):
        items = list(items)
        self.items += len(items)
        return map(fn, items)


def _problem(**kw):
    return dz.make_problem("single", *DECEL, ["residual"], **SHORT, **kw)


@pytest.mark.parametrize("search", SEARCHES)
def test_search_finds_at_least_the_best_of_a_scan(search):
    """The final slow-down rate for the least residual libration: at least as low as the
    best of a scan of 9 rates, in 5 candidates a generation, 7 generations."""
    prob = _problem()
    scan = []
    for dec in np.linspace(0.002, 0.05, 9):
        runs = [dz.evaluate_run(t) for t in dz._tasks(prob, dz.candidate_scenario(prob, [dec]), 4.0)]
        scan.append(runs[0]["residual"])
    workers = CountingMap()
    d = dz.run_design(prob, workers, popsize=4, maxiter=6, search=search)
    assert d.evaluations == 35 and {"cmaes": "CMA-ES", "tpe": "TPE"}[search] in d.message
    assert d.best["measures"]["residual"] <= min(scan) * 1.0001
    assert workers.items == d.simulations + 1                 # + the baseline run


# the same loop for both samplers: the default suite runs it with one of them
@pytest.mark.parametrize("search", matrix(SEARCHES, default=["cmaes"]))
def test_the_same_seed_gives_the_same_candidates(search):
    """Same seed: the same candidates in the same order; another seed: others."""
    def xs(seed):
        return [r["x"] for r in dz.run_design(_problem(seed=seed), popsize=3, maxiter=2, search=search).candidates]
    first = xs(0)
    assert len(first) == 15 and len(set(map(tuple, first))) > 10
    assert xs(0) == first
    assert xs(1) != first


def _table(path):
    with open(path) as f:
        return [(r["evaluation"], r["generation"], r["climber.1.decel"]) for r in csv.DictReader(f)]


# the same loop for both samplers: the default suite runs it with one of them
@pytest.mark.parametrize("search", matrix(SEARCHES, default=["cmaes"]))
def test_an_interrupted_search_resumed_goes_on_as_one_run(tmp_path, capsys, search):
    """pse design --search S --maxiter 1, then --maxiter 3 --resume: the first run's
    candidates come from the table (not simulated again) and the table is that of one
    run of --maxiter 3."""
    args = ["design", "single", "--vary", DECEL[0][0], "--fix", DECEL[1][0], "--dt", "4", "--set", SHORT["overrides"][0],
            "--set", SHORT["overrides"][1], "--popsize", "3", "--search", search]
    assert main([*args, "--maxiter", "1", "--out", str(tmp_path / "cut")]) == 0
    assert len(_table(tmp_path / "cut" / "candidates.csv")) == 10      # 5 a generation: popsize 3 x 1, at least 5
    assert main([*args, "--maxiter", "3", "--resume", "--out", str(tmp_path / "cut")]) == 0
    text = capsys.readouterr().out
    assert "generation 1: 5 candidates (0 simulated, 5 from the table or repeated)" in text
    assert "generation 2: 5 candidates (5 simulated" in text
    assert main([*args, "--maxiter", "3", "--out", str(tmp_path / "whole")]) == 0
    whole = _table(tmp_path / "whole" / "candidates.csv")
    assert len(whole) == 20
    assert _table(tmp_path / "cut" / "candidates.csv") == whole


# the same loop for both samplers: the default suite runs it with one of them
@pytest.mark.parametrize("search", matrix(SEARCHES, default=["cmaes"]))
def test_the_start_is_the_first_candidate_and_a_local_search_follows(search):
    d = dz.run_design(_problem(), popsize=4, maxiter=1, search=search, x0=[0.03], local=4)
    assert d.candidates[0]["x"] == [0.03]
    assert 10 < d.evaluations <= 14 and "Nelder-Mead" in d.message
    assert d.best["score"] == min(r["score"] for r in d.candidates)


def test_an_unknown_search_is_one_error_line(tmp_path, capsys):
    assert main(["design", "single", "--vary", "climber.1.speed=40:60", "--search", "nm",
                 "--out", str(tmp_path / "d")]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert err == ["pse design: error: --search nm: one of de, cmaes, tpe"]
    assert captured.out == "" and not (tmp_path / "d").exists()
    with pytest.raises(dz.DesignError, match="one of de, cmaes, tpe"):
        dz.run_design(_problem(), search="nm")


def test_optuna_is_imported_only_by_a_search_that_uses_it():
    code = ("import sys, pse_taichi, pse_taichi.cli, pse_taichi.analysis.design, pse_taichi.analysis.design_search; "
            "print('optuna' in sys.modules, 'cmaes' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={"TI_SKIP_VERSION_CHECK": "ON", "PATH": ""}).stdout
    assert out.split()[-2:] == ["False", "False"]
