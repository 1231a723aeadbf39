"""Throughput of the Dask runner (pse_taichi.analysis.runner) on this machine.

    .venv/bin/python benchmarks/sweep_throughput.py                # ~3 min on 2 idle cores
    .venv/bin/python benchmarks/sweep_throughput.py --t-end 4000   # shorter runs

1. **Scaling**: a sweep of case C over 16 start delays of tether 2's climber
   (``climber.2.delay`` from 0 to 1500 s; ``--t-end`` simulated s each, default the full
   16 000 s transfer) on a LocalCluster of 1 worker, then of 2, then of 1 again (the
   load of a shared machine drifts: the 1-worker rate is the mean of the two); prints
   runs per second and the ratio 2 workers / 1 worker.  Cluster start-up and the
   workers' Taichi warm-up are not timed; the rows are the sweep's own (``run_sweep``).
2. **Per-task overhead**: ``--tasks`` runs of case C over 10 s simulated, submitted one
   at a time to a 1-worker cluster; overhead = wall time from submit to result in this
   process minus the task's own wall time measured on the worker (``wall_s``: parse the
   scenario, simulate, make the row).  Mean and median over the tasks, and the same for
   the same tasks run in this process (``Runner(inline=True)``) for scale.

The load average at start and end is printed: on a shared machine the numbers are only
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


def sweep_rate(runs, workers: int) -> tuple[float, float]:
    """(runs per second, sum of the runs' own wall times, s) of one sweep on a fresh
    LocalCluster of ``workers`` processes."""
    with Runner(workers) as runner:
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
    ap.add_argument("--t-end", type=float, default=16000.0, help="simulated s per run of the scaling sweep")
    ap.add_argument("--runs", type=int, default=16)
    ap.add_argument("--tasks", type=int, default=30, help="tasks of the overhead measurement")
    a = ap.parse_args(argv)
    print(f"{os.cpu_count()} CPUs, load average at start {os.getloadavg()}")
    sw = build_sweep("C", [f"climber.2.delay=0:1500:{a.runs}"], overrides={"solver.t_end": a.t_end})
    runs = expand(sw)
    rates = {}
    for k, n in enumerate((1, 2, 1)):
        rate, busy = sweep_rate(runs, n)
        rates.setdefault(n, []).append(rate)
        print(f"  {len(runs)} runs of case C ({a.t_end:g} s simulated) on {n} worker(s): {rate:.3f} runs/s "
              f"(runs' own wall {busy:.1f} s)", flush=True)
    one, two = statistics.mean(rates[1]), rates[2][0]
    print(f"scaling: 2 workers / 1 worker = {two / one:.2f}x runs/s (target >= 1.7)")

    toml = build_sweep("C", overrides={"solver.t_end": 10.0}).base.to_toml()
    with Runner(1) as runner:
        task_overhead(runner, toml, 3)            # the worker imports the sweep module once
        dask_over = task_overhead(runner, toml, a.tasks)
    inline_over = task_overhead(Runner(inline=True), toml, a.tasks)
    print(f"per-task overhead, case C over 10 s simulated, {a.tasks} tasks one at a time: Dask 1 worker mean "
          f"{statistics.mean(dask_over) * 1e3:.1f} ms, median {statistics.median(dask_over) * 1e3:.1f} ms, "
          f"max {max(dask_over) * 1e3:.1f} ms (target <= 300 ms); in this process mean "
          f"{statistics.mean(inline_over) * 1e3:.2f} ms")
    print(f"load average at end {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
