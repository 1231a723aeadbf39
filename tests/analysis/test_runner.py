"""The Dask runner (pse_taichi.analysis.runner) on the run's real Dask cluster of two
worker processes (tests/conftest.py): results in order, one Taichi runtime per worker warmed at start, failures
reported per task, usable as differential_evolution's ``workers``, and the ensemble's
members on it equal, bit for bit, to serial runs in this process."""
import math
import os

import numpy as np
import pytest
from scipy.optimize import differential_evolution, rosen

from pse_taichi.analysis.runner import Runner
from pse_taichi.analysis.ensemble import nudges, run_ensemble
from pse_taichi.scenario import Scenario
from pse_taichi.simulation import simulate


@pytest.fixture
def runner(dask_cluster):
    with Runner(scheduler=dask_cluster[0]) as r:
        yield r


def test_two_worker_processes_each_warmed_once(runner):
    pids = runner.worker_pids()
    assert len(pids) == 2 and len(set(pids.values())) == 2 and os.getpid() not in pids.values()
    assert runner.nthreads() == 2
    warm = runner.client.run(lambda dask_worker: dask_worker.pse_warm_s)
    assert set(warm) == set(pids) and all(w > 0 for w in warm.values())
    # the warm-up compiled the kernels in each worker: a short run there costs far less than the warm-up
    walls = runner.map(_short_run_wall, [10.0, 10.0])
    assert max(walls) < min(warm.values()), (walls, warm)


def _short_run_wall(t_end):
    return simulate(Scenario.load("C").with_overrides({"solver.t_end": t_end})).stats["wall_time"]


def test_map_is_ordered_and_as_completed_reports_each_key_once(runner):
    xs = list(range(-5, 6))
    assert runner.map(abs, xs) == [abs(x) for x in xs]
    assert runner(math.sqrt, [4.0, 9.0]) == [2.0, 3.0]          # the runner is the map itself
    got = {k: (v, e) for k, v, e in runner.as_completed(divmod, {"a": (7, 2), "b": (1, 0), "c": (9, 4)})}
    assert got["a"] == ((3, 1), None) and got["c"] == ((2, 1), None)
    assert got["b"][0] is None and isinstance(got["b"][1], ZeroDivisionError)
    with pytest.raises(ValueError):     # map raises the first failing task's exception: log(0)
        runner.map(math.log, [1.0, 0.0])


def test_runner_serves_differential_evolution_as_workers(runner):
    kw = dict(bounds=[(-2, 2)] * 3, maxiter=5, popsize=6, seed=3, polish=False, updating="deferred")
    serial = differential_evolution(rosen, **kw)
    parallel = differential_evolution(rosen, workers=runner, **kw)
    np.testing.assert_array_equal(serial.x, parallel.x)
    assert serial.fun == parallel.fun and serial.nfev == parallel.nfev


def test_ensemble_members_on_workers_equal_serial_runs_bit_for_bit(runner):
    """pse study ensemble on the runner: every member (time series of every output, not
    only alpha) equals the run of its nudged scenario by simulate() in this process."""
    over = {"solver.t_end": 60.0, "solver.output_interval": 10.0}
    ens = run_ensemble("C", 3, 1e-3, seed=5, overrides=over, scheduler=runner.client.scheduler.address,
                       echo=lambda *a: None)
    (dt, members), = ens.runs.items()
    disp = nudges(3, 1e-3, seed=5)
    np.testing.assert_array_equal(ens.displacements, disp)
    sc = Scenario.load("C").with_overrides({**over, "solver.dt": dt})
    for k, m in enumerate(members):
        ref = simulate(sc, prepare=lambda sim: sim.nudge_climber(0, disp[k]))
        np.testing.assert_array_equal(m["time"], ref.time)
        np.testing.assert_array_equal(m["alpha"], np.array([ref[n] for n in m["alpha_names"]]))
        assert m["peak_alpha"] == max(float(np.max(np.abs(ref[n]))) for n in m["alpha_names"])
        assert m["steps"] == ref.stats["steps"]
    assert not np.array_equal(members[1]["alpha"], members[2]["alpha"])   # the nudges differ and show
