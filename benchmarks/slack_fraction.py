"""Slack fraction of the presets with the paper's instantaneous starts and with ramps.

The share of output rows in which the top or bottom element of some tether carries no
tension (:func:`pse_taichi.analysis.metrics.slack_fraction`), for each preset as shipped
and with every climber given ``accel`` (a trapezoid to the same cruise speed, stopping at
rest), over the whole run (a run that stops at a contact: up to it).

    python benchmarks/slack_fraction.py --cases A,B,C,D,E,F,G,single --accel 0.05,0.5
"""
from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cases", default="A,B,C,D,E,F,G,single")
    p.add_argument("--accel", default="0.05", help="comma-separated accelerations, m/s^2")
    p.add_argument("--t-end", type=float, default=None, help="end time, s (default the preset's)")
    a = p.parse_args()
    from pse_taichi.analysis.metrics import slack_fraction
    from pse_taichi.scenario import Scenario
    from pse_taichi.simulation import simulate

    accels = [float(x) for x in a.accel.split(",")]
    print(f"{'case':8s} {'instant':>8s} " + " ".join(f"{'a=' + format(x, 'g'):>8s}" for x in accels)
          + "  (slack fraction of output rows; end of run)")
    for case in a.cases.split(","):
        base = Scenario.load(case)
        cells, ends = [], []
        for acc in [None] + accels:
            over = {} if acc is None else {f"climber.{i + 1}.accel": acc for i in range(len(base.climbers()))}
            t0 = time.perf_counter()
            r = simulate(base.with_overrides(over), t_end=a.t_end)
            cells.append(f"{slack_fraction(r):8.3f}")
            ends.append(f"{r.status} {r.time[-1]:.0f} s {time.perf_counter() - t0:.0f} s wall")
        print(f"{case:8s} " + " ".join(cells) + "  (" + "; ".join(ends) + ")", flush=True)


if __name__ == "__main__":
    main()
