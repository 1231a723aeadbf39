"""Transfer time against minimum separation for case D's climbers: both climbers at the
same cruise speed (trapezoids at one acceleration, climber 1 down, climber 2 up), run to
their arrival at each step.  The points of the simplest schedule family, beside which the
designed schedules of docs/design.md sit.

    python benchmarks/separation_front.py --speeds 8,11,14,17,20,25 --accel 0.003 --dts 10,5
    python benchmarks/separation_front.py --speeds 14,20,28,40,56 --stagger 0.5,1 --dts 10,5

``--stagger F,...``: the untied family beside it: climber 2 starts F times one climber's
own travel time after climber 1 (0: together, as above; 1: one after the other, so that
only one climber moves at a time).  The transfer time is then the second arrival.
"""
from __future__ import annotations

import argparse
import math
import os

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--case", default="D")
    p.add_argument("--speeds", default="8,11,14,17,20,25", help="comma-separated cruise speeds, m/s")
    p.add_argument("--accel", type=float, default=0.003, help="m/s^2")
    p.add_argument("--dts", default="10,5", help="comma-separated time steps, s")
    p.add_argument("--stagger", default="0", help="comma-separated starts of climber 2 after climber 1, "
                   "in units of one climber's travel time (default 0: together)")
    a = p.parse_args()
    from pse_taichi.analysis.design import evaluate_run, schedule_table
    from pse_taichi.analysis.metrics import arrival_time
    from pse_taichi.scenario import Scenario

    base = Scenario.load(a.case)
    c1, c2 = base.climbers()[:2]
    staggers = [float(x) for x in a.stagger.split(",")]
    if any(not (math.isfinite(f) and f >= 0.0) for f in staggers):
        p.error(f"--stagger {a.stagger}: fractions >= 0")
    print(f"{'speed m/s':>9s} {'stagger':>7s} {'dt s':>5s} {'transfer s':>10s} {'x preset':>8s} {'status':>9s} "
          f"{'contact s':>9s} {'min sep km':>10s} {'peak deg':>8s}")
    for v, f in ((float(x), f) for x in a.speeds.split(",") for f in staggers):
        over = {}
        for i, c in enumerate((c1, c2), start=1):
            travel = schedule_table(c.start, c.stop, v, 0.0, a.accel)[-1][0]   # the trapezoid's end, s
            delay = f * travel if i == 2 else 0.0
            over[f"climber.{i}.profile"] = schedule_table(c.start, c.stop, v, delay, a.accel)
            over[f"climber.{i}.speed"] = 0.0
        for dt in (float(x) for x in a.dts.split(",")):
            sc = base.with_overrides({**over, "solver.dt": dt})
            ta = arrival_time(sc)
            dto = sc.solver.output_interval
            r = evaluate_run({"toml": sc.to_toml(), "t_end": ta + 2 * dto, "nudge": None})
            ct = r["contact_time"]
            print(f"{v:9g} {f:7g} {dt:5g} {ta:10.0f} {ta / arrival_time(base):8.2f} {r['status']:>9s} "
                  f"{'-' if math.isnan(ct) else format(ct, '.0f'):>9s} {r['min_separation'] / 1e3:10.3f} "
                  f"{math.degrees(r['peak_alpha']):8.3f}", flush=True)


if __name__ == "__main__":
    main()
