"""How far a run's libration moves when its initial state is nudged: the accuracy a
reference can have at all.

    python benchmarks/sensitivity.py J --eps 1e-6 1e-7     # ~1 min per run
    python benchmarks/sensitivity.py C --eps 1e-6 1e-3
    python benchmarks/sensitivity.py J --dt-ladder 0.0625 0.125 0.25 0.5 1 --t-end 2200

Runs the preset (contact.stop = false, so J goes on through contact) and copies whose
climber node of tether 1 starts ``eps`` metres off along X; prints, for each eps, the
max |alpha difference| over all libration angles up to a few times, and each run's first
contact.  A difference that grows with time in proportion to eps is a sensitivity of the
model itself (of its slack/taut switches), which no time step removes; one that stays
at the same size for every eps is the Newton-tolerance noise of the runs.  eps must be
above the spacing of doubles at the node's inertial position (~7e-9 m at 4.3e7 m).

``--dt-ladder``: instead of nudges, unperturbed runs at each step size (generalized-alpha
unless --integrator), each compared with the first (the finest) up to the checkpoints:
how far the time-step error has grown by then.  The last row gives the most elements
slack at one output time within each span.  ``--set section.key=value`` changes a key in
every run (e.g. ``--set solver.tolerance=1e-14``: the nudge results do not depend on the
Newton tolerance).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pse_taichi import Scenario, simulate  # noqa: E402
from pse_taichi.core.observables import tensions  # noqa: E402
from pse_taichi.analysis.studies import alpha_names  # noqa: E402

CHECKPOINTS = (500, 750, 1000, 1500, 2000, 3000, 4000, 8000, 12000, 16000)


def run(case: str, eps: float, t_end: float, dt: float | None, interval: float = 10.0,
        integrator: str | None = None, settings: list[str] | None = None):
    """alpha outputs (rows at each interval after t = 0), the number of slack elements at
    each row and the first contact time of one run; ``settings`` are ``section.key=value``
    overrides applied first."""
    over = {"contact.stop": False}
    if dt is not None:
        over["solver.dt"] = dt
    if integrator is not None:
        over["solver.integrator"] = integrator
    sc = Scenario.load(case).with_overrides(settings).with_overrides(over)
    slack = []
    r = simulate(sc, t_end, interval, prepare=lambda sim: sim.nudge_climber(0, (eps, 0.0, 0.0)),
                 callback=lambda sim: slack.append(int(np.count_nonzero(tensions(sim.mesh, sim.q) <= 0.0))))
    rows = np.array([r[n] for n in alpha_names(r)]).T
    contact = r.first_contact()
    return rows[1:], np.array(slack[1:]), contact.time if contact is not None else None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("case")
    ap.add_argument("--eps", type=float, nargs="+", default=[1e-6], help="nudges, m (> 1e-8)")
    ap.add_argument("--t-end", type=float, default=16000.0)
    ap.add_argument("--dt", type=float, default=None, help="time step, s (default: the preset's)")
    ap.add_argument("--dt-ladder", type=float, nargs="+", default=None,
                    help="compare unperturbed runs at these steps (s, finest first) instead of nudges")
    ap.add_argument("--integrator", default=None, help="with --dt-ladder (default: the preset's)")
    ap.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE", default=None,
                    help="override a scenario key in every run (e.g. solver.tolerance=1e-13)")
    args = ap.parse_args(argv)
    marks = [c for c in CHECKPOINTS if c <= args.t_end] or [args.t_end]
    if args.dt_ladder:
        runs = [(dt, *run(args.case, 0.0, args.t_end, dt, integrator=args.integrator, settings=args.set)) for dt in args.dt_ladder]
        _dt0, base, slack0, _c0 = runs[0]
        times = (np.arange(len(base)) + 1) * 10.0
        print(f"{args.case}: max |alpha - alpha(dt = {args.dt_ladder[0]:g} s)| rad up to")
        print(f"{'dt s':>8} " + " ".join(f"{'<=' + str(c) + ' s':>10}" for c in marks) + "   first contact")
        for dt, rows, _slack, c in runs[1:]:
            d = np.max(np.abs(rows - base), axis=1)
            cells = " ".join(f"{np.max(d[times <= m + 1e-9]):10.2e}" for m in marks)
            print(f"{dt:8g} {cells}   {'none' if c is None else f'{c:.1f} s'}", flush=True)
        _print_slack(times, slack0, marks, f"dt = {args.dt_ladder[0]:g} s")
        return 0
    if any(not e > 1e-8 for e in args.eps):
        ap.error("--eps must be > 1e-8 m (below it the nudge is lost in the position's round-off)")
    t0 = time.perf_counter()
    base, slack0, c0 = run(args.case, 0.0, args.t_end, args.dt, settings=args.set)
    print(f"{args.case}: unperturbed run {time.perf_counter() - t0:.1f} s wall, first contact "
          f"{'none' if c0 is None else f'{c0:.1f} s'}")
    times = (np.arange(len(base)) + 1) * 10.0
    print(f"{'eps m':>8} " + " ".join(f"{'<=' + str(c) + ' s':>10}" for c in marks) + "   first contact")
    for eps in args.eps:
        rows, _slack, c = run(args.case, eps, args.t_end, args.dt, settings=args.set)
        d = np.max(np.abs(rows - base), axis=1)
        cells = " ".join(f"{np.max(d[times <= m + 1e-9]):10.2e}" for m in marks)
        print(f"{eps:8.0e} {cells}   {'none' if c is None else f'{c:.1f} s'}", flush=True)
    _print_slack(times, slack0, marks, "unperturbed")
    return 0


def _print_slack(times, slack, marks, which: str) -> None:
    """The most elements slack at one output time, within each checkpoint's span."""
    cells = " ".join(f"{int(np.max(slack[times <= m + 1e-9])):10d}" for m in marks)
    print(f"{'slack':>8} {cells}   most elements slack at an output time ({which} run)")


if __name__ == "__main__":
    sys.exit(main())
