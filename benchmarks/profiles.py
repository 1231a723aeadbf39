"""Climber profiles against the paper's instantaneous start: integration order and rigid limit.

1. Order: single tether, trapezoid 0 -> 50 m/s at ``--accel`` after 50 s at rest, 1500 s,
   generalized-alpha at dt = 2, 1, 0.5, 0.25 s against 0.0625 s (tolerance 1e-13): the
   max libration error per step and the slope of the log-log fit.
2. Rigid limit: EA x 1e3, rho x 1e-6, undamped or Kelvin-Voigt ``--eta``, dt = 1 s, the
   whole transfer up (900 -> 100 km) and down (100 -> 900 km), instantaneous and with
   ramps: max |alpha_FE - alpha_dumbbell| / peak per line (tests/physics/dumbbell_reference.py)
   and the slack fraction.

    python benchmarks/profiles.py --accels 0,0.05,0.5 --etas 0,10
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import numpy as np  # noqa: E402


def order(accel: float) -> None:
    from pse_taichi import Scenario, simulate

    def alpha(dt):
        sc = Scenario.load("single").with_overrides({
            "climber.1.accel": accel, "climber.1.delay": 50.0, "solver.t_end": 1500.0, "solver.dt": dt,
            "solver.output_interval": 10.0, "solver.tolerance": 1e-13})
        r = simulate(sc)
        return np.array([r[n] for n in r.names if ".alpha[" in n])

    ref = alpha(0.0625)
    dts = np.array([2.0, 1.0, 0.5, 0.25])
    err = np.array([np.abs(alpha(dt) - ref).max() for dt in dts])
    rate = np.polyfit(np.log(dts), np.log(err), 1)[0]
    print(f"order, accel {accel:g} m/s^2: " + ", ".join(f"dt {d:g} s: {e:.3e} rad" for d, e in zip(dts, err))
          + f"; log-log slope {rate:.2f}", flush=True)


def rigid(accel: float, eta: float) -> None:
    from dumbbell_reference import Dumbbell
    from pse_taichi import Scenario, simulate
    from pse_taichi.analysis.metrics import slack_fraction

    for name, (start, stop, speed) in (("up", (900e3, 100e3, 50.0)), ("down", (100e3, 900e3, -50.0))):
        db = Dumbbell(start=start, stop=stop, speed=speed, accel=accel)
        times = np.arange(0.0, db.kinks()[-1] + 5.0, 10.0)
        ref, _ = db.run(times)
        over = {"tether.youngs_modulus": 72e12, "tether.density": 1440e-6, "tether.damping": eta,
                "solver.t_end": float(times[-1]), "solver.dt": 1.0, "solver.output_interval": 10.0,
                "climber.1.start": start, "climber.1.stop": stop, "climber.1.speed": speed}
        if accel:
            over["climber.1.accel"] = accel
        t0 = time.perf_counter()
        r = simulate(Scenario.load("single").with_overrides(over))
        fe = np.stack([r["tether[1].alpha[1]"], r["tether[1].alpha[2]"]], 1)
        err = np.abs(fe - ref).max(0) / np.abs(ref).max(0)
        print(f"rigid limit {name:4s} accel {accel:g} m/s^2 ({'instantaneous' if not accel else f'{50 / accel:g} s ramp'}), "
              f"eta {eta:g} s: error / peak {err[0]:.2e} (line 1), {err[1]:.2e} (line 2); slack fraction "
              f"{slack_fraction(r):.3f}; {time.perf_counter() - t0:.0f} s wall", flush=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--accels", default="0,0.05,0.5", help="rigid-limit accelerations, m/s^2 (0: instantaneous)")
    p.add_argument("--etas", default="0,10", help="Kelvin-Voigt time constants, s")
    p.add_argument("--order-accel", type=float, default=0.05)
    a = p.parse_args()
    order(a.order_accel)
    for eta in (float(x) for x in a.etas.split(",")):
        for acc in (float(x) for x in a.accels.split(",")):
            rigid(acc, eta)


if __name__ == "__main__":
    main()
