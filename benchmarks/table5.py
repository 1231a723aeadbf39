"""The paper's Table 5 side by side with ours, for each initial state.

Case C with the climbers kept still, 2, 4, 6, 8 and 12 elements per tether (the paper's
labels count the elements of both tethers: R_{4,8} compares 2 and 4 per tether), the
paper's Backward Euler at h = 0.001 s, 100 s; R_{j,k} = |X_k - X_j| / |X_j| * 100 % of
each climber at 10, 20, ..., 100 s.  For each initial state
(:data:`pse_taichi.core.equilibrium.INITIAL_STATES`) it prints our R next to the
paper's, the ratio ours / paper's, and whether every tabulated value is within 2x.

    python benchmarks/table5.py                                   # all initial states, ~2.5 min on 2 cores
    python benchmarks/table5.py --initial straight-unstretched --dt 0.002
"""
from __future__ import annotations

import argparse
import math
import os
import time
import warnings

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")

ELEMENTS = (2, 4, 6, 8, 12)                 # per tether
TIMES = tuple(range(10, 101, 10))           # s
PAIRS = ("4,8", "8,12", "12,16", "16,24")
# Paper, Table 5: R (%) per climber, a row per time, a column per pair (in PAIRS order)
PAPER = {
    1: [[4.38e-06, 4.58e-07, 1.21e-06, 5.71e-08], [1.69e-05, 1.78e-06, 8.22e-07, 2.18e-07],
        [3.69e-05, 3.83e-06, 2.43e-07, 4.57e-07], [6.33e-05, 6.37e-06, 4.57e-07, 7.43e-07],
        [9.44e-05, 9.14e-06, 1.20e-06, 1.05e-06], [1.28e-04, 1.19e-05, 1.92e-06, 1.34e-06],
        [1.63e-04, 1.43e-05, 2.57e-06, 1.61e-06], [1.96e-04, 1.63e-05, 3.09e-06, 1.82e-06],
        [2.26e-04, 1.77e-05, 3.48e-06, 1.98e-06], [2.51e-04, 1.86e-05, 3.73e-06, 2.08e-06]],
    2: [[3.71e-05, 3.89e-06, 1.32e-05, 4.85e-07], [1.50e-04, 1.52e-05, 1.65e-05, 1.85e-06],
        [3.31e-04, 3.26e-05, 2.14e-05, 3.89e-06], [5.70e-04, 5.44e-05, 2.74e-05, 6.35e-06],
        [8.55e-04, 7.80e-05, 3.38e-05, 8.97e-06], [1.17e-03, 1.01e-04, 4.01e-05, 1.15e-05],
        [1.50e-03, 1.22e-04, 4.56e-05, 1.38e-05], [1.81e-03, 1.39e-04, 5.01e-05, 1.56e-05],
        [2.10e-03, 1.51e-04, 5.32e-05, 1.69e-05], [2.34e-03, 1.58e-04, 5.48e-05, 1.76e-05]],
}
FACTOR = 2.0                                # "close": every value within this factor of the paper's


def ours(initial: str, dt: float, elements=ELEMENTS) -> dict:
    """Our R (%): {climber: rows (one per TIMES) of the pair columns}, and the wall time (s)."""
    from pse_taichi.analysis.studies import mesh_study

    t0 = time.perf_counter()
    with warnings.catch_warnings():
        # Backward Euler damps the relaxation's axial waves; the energy-balance warning says so for every run
        warnings.simplefilter("ignore", RuntimeWarning)
        rows = mesh_study(elements, t_end=float(TIMES[-1]),
                          overrides={"initial": initial, "solver.integrator": "euler", "solver.dt": dt})
    by_time = {round(r["time"]): r for r in rows}
    labels = [f"{2 * a},{2 * b}" for a, b in zip(elements[:-1], elements[1:])]
    table = {c: [[by_time[t][f"R{lab} climber {c} %"] for lab in labels] for t in TIMES] for c in (1, 2)}
    return table, time.perf_counter() - t0


def worst_ratio(table: dict) -> float:
    """The largest factor (>= 1) between one of our values and the paper's, either way."""
    return max(max(x / y, y / x) if x > 0 else math.inf
               for c in (1, 2) for row, prow in zip(table[c], PAPER[c]) for x, y in zip(row, prow))


def print_table(initial: str, table: dict, wall: float, dt: float) -> None:
    print(f"\n## initial = {initial}  (Backward Euler, h = {dt:g} s; {wall:.0f} s wall)")
    for c in (1, 2):
        head = "  ".join(f"{'R' + p + ' paper':>14s} {'ours':>9s} {'x':>6s}" for p in PAIRS)
        print(f"climber {c}\n{'t s':>5s}  {head}")
        for t, row, prow in zip(TIMES, table[c], PAPER[c]):
            cells = "  ".join(f"{y:14.2e} {x:9.2e} {x / y:6.2g}" for x, y in zip(row, prow))
            print(f"{t:5d}  {cells}")
    w = worst_ratio(table)
    print(f"worst factor from the paper: {w:.3g} ({'within' if w <= FACTOR else 'not within'} {FACTOR:g}x everywhere)")


def main() -> None:
    from pse_taichi.core.equilibrium import INITIAL_STATES

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--initial", default=",".join(INITIAL_STATES),
                   help=f"comma-separated initial states (default all: {', '.join(INITIAL_STATES)})")
    p.add_argument("--dt", type=float, default=0.001, help="Backward Euler step, s (the paper's 0.001)")
    a = p.parse_args()
    kinds = a.initial.split(",")
    bad = [k for k in kinds if k not in INITIAL_STATES]
    if bad:
        p.error(f"--initial {','.join(bad)}: must be among {', '.join(INITIAL_STATES)}")
    if not (a.dt > 0 and math.isfinite(a.dt)):
        p.error(f"--dt {a.dt}: must be a finite step > 0 s")
    results = {}
    for k in kinds:
        table, wall = ours(k, a.dt)
        results[k] = worst_ratio(table)
        print_table(k, table, wall, a.dt)
    best = min(results, key=results.get)
    print(f"\nclosest to the paper: {best} (worst factor {results[best]:.3g}); "
          + ", ".join(f"{k} {w:.3g}" for k, w in results.items()))


if __name__ == "__main__":
    main()
