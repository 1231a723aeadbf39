"""Energy balance of a remeshed run at several integrator settings: E - E0 against the
climber work (int -lambda_c pdot_c dt) and the energy the remeshing events changed.

    python benchmarks/energy_balance.py                          # J at 128 elements per tether, ~1.5 min
    python benchmarks/energy_balance.py --elements 8 --t-end 4000 # the preset mesh

The case's mesh is refined to ``--elements`` per tether with its standard lengths L_s
scaled by the same factor (J: 128.5 / 153.5 km at 8 elements).  Prints, per setting, the
largest |E - E0|, E - E0, the climber work and the remeshing energy at the end, and the imbalance
(E - E0) - W - E_remesh (its largest value, and the run's ``stats["energy_imbalance"]``:
that as a share of the larger of max |E - E0| and max |W|).  An
imbalance that shrinks with the step is the step's, not the model's.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pse_taichi import Scenario, simulate  # noqa: E402
from pse_taichi.simulation import energy_residual  # noqa: E402

DEFAULT_SETTINGS = ("generalized_alpha:0.5", "generalized_alpha:0.25", "generalized_alpha:0.125", "bdf2:0.25")


def refined(case: str, elements: int) -> Scenario:
    """The case with ``elements`` per tether and its standard lengths scaled to match."""
    sc = Scenario.load(case)
    n0 = sc.per_tether("tether", "elements")
    ls = sc.per_tether("mesh", "standard_length")
    over = {"tether.elements": elements}
    if all(x is not None for x in ls):
        over["mesh.standard_length"] = [x * n / elements for x, n in zip(ls, n0)]
    return sc.with_overrides(over)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--case", default="J")
    ap.add_argument("--elements", type=int, default=128, help="elements per tether (default 128)")
    ap.add_argument("--t-end", type=float, default=1300.0)
    ap.add_argument("--settings", nargs="+", default=list(DEFAULT_SETTINGS), metavar="INTEGRATOR:DT")
    args = ap.parse_args(argv)
    # the imbalance is a column here; the runs' own warning about it would only repeat it
    warnings.filterwarnings("ignore", message=".*energy balance is off", category=RuntimeWarning)
    base = refined(args.case, args.elements)
    print(f"{args.case}, {args.elements} elements per tether, {args.t_end:g} s")
    print(f"{'settings':24s} {'max|E-E0| J':>12s} {'E-E0 end J':>11s} {'W end J':>11s} {'remesh J':>10s} {'max imbalance J':>15s} "
          f"{'share':>7s} {'merges':>6s} {'wall s':>6s}")
    for setting in args.settings:
        integ, _, dt = setting.partition(":")
        t0 = time.perf_counter()
        r = simulate(base.with_overrides({"solver.integrator": integ, "solver.dt": float(dt),
                                          "solver.t_end": args.t_end, "solver.output_interval": 10.0}))
        e, w, rem = r["energy"], r["climber_work"], r["remesh_energy"]
        de = np.max(np.abs(e - e[0]))
        bal = np.max(np.abs(energy_residual(r.diagnostics)))
        merges = sum(ev.kind == "merge" for ev in r.events)
        print(f"{integ + ' dt=' + dt:24s} {de:12.4e} {e[-1] - e[0]:11.4e} {w[-1]:11.4e} {rem[-1]:10.3e} {bal:15.4e} "
              f"{100 * r.stats['energy_imbalance']:6.1f}% {merges:6d} {time.perf_counter() - t0:6.0f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
