"""Throughput of the Dask runner (pse_taichi.analysis.runner) on this machine.

    .venv/bin/python benchmarks/sweep_throughput.py                # ~2 min on 2 idle cores
    .venv/bin/python benchmarks/sweep_throughput.py --t-end 16000 --rounds 2

1. **Scaling**: a sweep of case C over 16 start delays of tether 2's climber
   (``climber.2.delay`` from 0 to 1500 s, ``--t-end`` simulated s each, default 4000)
   on a LocalCluster of 1 worker and on one of 2 workers, the two sweeps alternated
   ``--rounds`` times (the load of a shared machine drifts: each round's ratio compares
   two sweeps run back to back); prints runs per second of each sweep, each round's
   ratio 2 workers / 1 worker and their median.  Cluster start-up and the workers'
   Taichi warm-up are not timed; the times are those of ``run_sweep``.  Also the
   workers' busy share: the runs' own wall times (``wall_s``, measured on the workers)
   over workers x sweep wall time.  It is what the runner decides (are all workers kept
   running?); the rest of the ratio is how fast one run goes while another runs beside
   it, which on a shared machine is the other users' load.
2. **Per-task overhead**: ``--tasks`` runs of case C over 10 s simulated, submitted one
   at a time to the 1-worker cluster; overhead = wall time from submit to result in this
   process minus the task's own wall time measured on the worker (``wall_s``: parse the
   scenario, simulate, make the row).  Mean, median and max over the tasks, and the same
   for the tasks run in this process (``Runner(inline=True)``) for scale.

The load average before and after is printed: on a shared machine the numbers are only
as good as the machine was idle.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")

from pse_taichi.analysis.runner import Runner  # noqa: E402
from pse_taichi.analysis.sweep import build_sweep, expand, run_sweep, run_task  # noqa: E402


def sweep_rate(runs, runner: Runner) -> tuple[float, float]:
    """(runs per second, sum of the runs' own wall times, s) of one sweep on ``runner``."""
    t0 = time.perf_counter()
    rows = run_sweep(runs, runner)
    wall = time.perf_counter() - t0
    bad = [r for r in rows.values() if r["status"] not in ("completed", "contact")]
    if bad:
        raise SystemExit(f"a run failed: {bad[0]['message']}")
    return len(runs) / wall, sum(r["wall_s"] for r in rows.values())


def task_overhead(runner: Runner, toml: str, n: int) -> list[float]:
    over = []
    for _ in range(n):
        t0 = time.perf_counter()
        (row,) = runner.map(run_task, [toml])
        over.append(time.perf_counter() - t0 - row["wall_s"])
    return over


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--t-end", type=float, default=4000.0, help="simulated s per run of the scaling sweep")
    ap.add_argument("--runs", type=int, default=16)
    ap.add_argument("--rounds", type=int, default=3, help="alternations of the 1- and 2-worker sweeps")
    ap.add_argument("--tasks", type=int, default=30, help="tasks of the overhead measurement")
    a = ap.parse_args(argv)
    print(f"{os.cpu_count()} CPUs, load average before {os.getloadavg()}")
    sw = build_sweep("C", [f"climber.2.delay=0:1500:{a.runs}"], overrides={"solver.t_end": a.t_end})
    runs = expand(sw)
    ratios = []
    with Runner(1) as one, Runner(2) as two:
        for k in range(a.rounds):
            r1, b1 = sweep_rate(runs, one)
            r2, b2 = sweep_rate(runs, two)
            ratios.append(r2 / r1)
            busy1, busy2 = b1 * r1 / len(runs), b2 * r2 / len(runs) / 2
            print(f"  round {k + 1}: {len(runs)} runs of case C ({a.t_end:g} s simulated): 1 worker {r1:.3f} runs/s "
                  f"(busy {busy1:.0%}), 2 workers {r2:.3f} runs/s (busy {busy2:.0%}): {r2 / r1:.2f}x; "
                  f"load {os.getloadavg()[0]:.1f}", flush=True)
        print(f"scaling: 2 workers / 1 worker = {statistics.median(ratios):.2f}x runs/s, median of {a.rounds} "
              f"rounds (target >= 1.7)")
        toml = build_sweep("C", overrides={"solver.t_end": 10.0}).base.to_toml()
        task_overhead(one, toml, 3)            # the worker imports the sweep module once
        dask_over = task_overhead(one, toml, a.tasks)
    inline_over = task_overhead(Runner(inline=True), toml, a.tasks)
    print(f"per-task overhead, case C over 10 s simulated, {a.tasks} tasks one at a time: Dask 1 worker mean "
          f"{statistics.mean(dask_over) * 1e3:.1f} ms, median {statistics.median(dask_over) * 1e3:.1f} ms, "
          f"max {max(dask_over) * 1e3:.1f} ms (target <= 300 ms); in this process mean "
          f"{statistics.mean(inline_over) * 1e3:.2f} ms")
    print(f"load average after {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
