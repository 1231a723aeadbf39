"""The before/after table of a climber schedule: each scenario (preset or TOML file, e.g.
a ``pse design`` best.toml) run to the arrival of its last climber at each time step.

Per run: contacts (of the members), minimum separation, peak |alpha| of the lines, the
tether's residual libration at arrival (its chord, max over the tethers), the climbers'
lines' residual (max over lines) and swing about the chord after the arrival (m, over
the two output rows after it), the transfer time (last arrival - first departure), the
wall time.  ``--members N`` runs N nudged members
(``pse_taichi.analysis.ensemble.nudges``, member 0 unnudged) and reports the worst.

    python benchmarks/design_check.py single results/design-single/best.toml --dts 0.5,0.25
"""
from __future__ import annotations

import argparse
import math
import os
import time

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("scenarios", nargs="+")
    p.add_argument("--dts", default=None, help="comma-separated time steps, s (default the scenario's)")
    p.add_argument("--members", type=int, default=1)
    p.add_argument("--eps", type=float, default=1e-6)
    a = p.parse_args()
    from pse_taichi.analysis.design import evaluate_run
    from pse_taichi.analysis.ensemble import nudges
    from pse_taichi.analysis.metrics import arrival_time, departure_time, settle_time
    from pse_taichi.scenario import Scenario

    print(f"{'scenario':40s} {'dt s':>6s} {'contacts':>8s} {'min sep km':>10s} {'peak deg':>9s} "
          f"{'residual deg':>12s} {'lines deg':>9s} {'swing m':>8s} {'transfer s':>10s} {'wall s':>7s}")
    for name in a.scenarios:
        base = Scenario.load(name)
        for dt in ([None] if not a.dts else [float(x) for x in a.dts.split(",")]):
            sc = base if dt is None else base.with_overrides({"solver.dt": dt})
            dto = sc.data["solver"]["output_interval"]
            t_end = max(settle_time(sc), dto) + 2 * dto
            t0 = time.perf_counter()
            runs = [evaluate_run({"toml": sc.to_toml(), "t_end": t_end, "nudge": None if k == 0 else list(d)})
                    for k, d in enumerate(nudges(a.members, a.eps))]
            touched = sum(math.isfinite(r["contact_time"]) for r in runs)
            first = min((r["contact_time"] for r in runs), default=math.nan)
            sep = min(r["min_separation"] for r in runs)
            print(f"{name:40s} {sc.data['solver']['dt']:6g} {touched:4d}/{len(runs):<3d} "
                  f"{sep / 1e3 if math.isfinite(sep) else math.nan:10.3f} "
                  f"{math.degrees(max(r['peak_alpha'] for r in runs)):9.4f} "
                  f"{math.degrees(max(r['residual'] for r in runs)):12.4f} "
                  f"{math.degrees(max(r['climber_residual'] for r in runs)):9.2f} "
                  f"{max(r['swing'] for r in runs):8.0f} "
                  f"{arrival_time(sc) - departure_time(sc):10.0f} {time.perf_counter() - t0:7.0f}"
                  + (f"  first contact {first:.0f} s" if touched else ""), flush=True)


if __name__ == "__main__":
    main()
