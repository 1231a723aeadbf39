"""Cost of streaming a run's files while it goes (``simulate(sink=ResultWriter(...))``):
wall time of case J over 6000 s without a sink, with the default flush interval (5 s) and
with 0.5 s, twice each in turn, on this machine.

    python benchmarks/stream_overhead.py [--t-end 6000]
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time
import warnings

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-end", type=float, default=6000.0)
    ap.add_argument("--case", default="J")
    a = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    from pse_taichi.io import ResultWriter
    from pse_taichi.scenario import Scenario
    from pse_taichi.simulation import simulate

    sc = Scenario.load(a.case).with_overrides({"solver.t_end": a.t_end})
    simulate(Scenario.load(a.case).with_overrides({"solver.t_end": 20.0}))  # kernels compiled
    with tempfile.TemporaryDirectory() as d:
        for _rep in range(2):
            for label, interval in (("no sink", None), ("flush every 5 s", 5.0), ("flush every 0.5 s", 0.5)):
                w = ResultWriter([os.path.join(d, "r.csv"), os.path.join(d, "r.npz")]) if interval else None
                t0 = time.perf_counter()
                simulate(sc, sink=w, sink_interval=interval or 5.0)
                print(f"{label:18s} {time.perf_counter() - t0:6.2f} s wall, {w.writes if w else 0} writes", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
