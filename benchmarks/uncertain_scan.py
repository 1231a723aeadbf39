"""The tether's residual libration of one schedule along a line through the box of its
uncertain values: where in the box a robust design's worst member lies.

    python benchmarks/uncertain_scan.py examples/single-reel-robust.toml \
        --at climber.1.mass=1425 --at schedule.time_scale=0.99 --scan satellites.sub_mass=9500:10500:11

Each run is the scenario with the ``--at`` values and one value of the ``--scan`` key
(``KEY=LO:HI:N``, N evenly spaced values), as ``pse design`` runs a member with those
uncertain values (``schedule.time_scale``: the climbers' schedule that much slower or
faster), un-nudged, at the scenario's step (``--dt``), to where every drive is at rest.
Prints each value's chord residual (deg), its share of ``--reference`` (default: case
single's constant-speed transfer, 3.2886 deg at 0.5 s) and the climbers' swing (km).
A residual that peaks inside the box is one that the box's corners (``pse design
--corners``) do not bound.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def _pair(text: str, what: str) -> tuple[str, str]:
    if "=" not in text:
        raise SystemExit(f"uncertain_scan.py: {what} {text!r}: expected KEY=VALUE")
    key, val = (s.strip() for s in text.split("=", 1))
    return key, val


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenario", help="preset or scenario TOML (the schedule)")
    ap.add_argument("--at", action="append", default=[], metavar="KEY=VALUE",
                    help="an uncertain value held at VALUE (a scenario key or schedule.time_scale); repeatable")
    ap.add_argument("--scan", required=True, metavar="KEY=LO:HI:N", help="the key scanned, N values from LO to HI")
    ap.add_argument("--dt", type=float, default=None, help="time step, s (default the scenario's)")
    ap.add_argument("--reference", type=float, default=3.2886, help="residual the shares are of, deg")
    a = ap.parse_args(argv)
    from pse_taichi.analysis import design as dz
    from pse_taichi.analysis.metrics import settle_time
    from pse_taichi.scenario import Scenario, ScenarioError

    key, spec = _pair(a.scan, "--scan")
    try:
        lo, hi, n = spec.split(":")
        lo, hi, n = float(lo), float(hi), int(n)
    except ValueError:
        raise SystemExit(f"uncertain_scan.py: --scan {a.scan!r}: expected KEY=LO:HI:N") from None
    if n < 1 or not lo <= hi:
        raise SystemExit(f"uncertain_scan.py: --scan {a.scan!r}: N >= 1 values from LO <= HI")
    held = {k: float(v) for k, v in (_pair(x, "--at") for x in a.at)}
    values = [lo + (hi - lo) * i / (n - 1) for i in range(n)] if n > 1 else [lo]
    try:
        base = Scenario.load(a.scenario)
        if a.dt is not None:
            base = base.with_overrides({"solver.dt": a.dt})
        dz.with_uncertain(base, {**held, key: lo})
    except (ScenarioError, ValueError, KeyError) as exc:
        print(f"uncertain_scan.py: {exc}", file=sys.stderr)
        return 2
    print(f"{a.scenario}: {', '.join(f'{k} = {v:g}' for k, v in held.items()) or 'as given'}; "
          f"dt {base.solver.dt:g} s")
    print(f"{key:>24s} {'residual deg':>12s} {'of reference':>12s} {'swing km':>9s}")
    for v in values:
        sc = dz.with_uncertain(base, {**held, key: v})
        dto = sc.solver.output_interval
        r = dz.evaluate_run({"toml": sc.to_toml(), "t_end": settle_time(sc) + 2 * dto, "nudge": None})
        res = math.degrees(r["residual"])
        print(f"{v:24.6g} {res:12.4f} {100 * res / a.reference:11.1f}% {r['swing'] / 1e3:9.2f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
