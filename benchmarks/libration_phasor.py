"""Where the single-tether residual libration sits: per-line A_i, the chord's share, and a
linear model of the rigid-body part.

1. For each scenario (run at ``--dt`` to its arrival + 8000 s): A_i of each line at
   arrival and the amplitude of the chord main -> sub satellite (whose angle the climber's
   own swing between the two lines leaves alone: the rigid-body libration).
2. Linear model of that libration: the response to the climber's Coriolis torque is the
   phasor Z = int e^{i sqrt(3) Omega t} d(p^2); |Z| / |Z_constant speed| minimized over the
   ``pse design`` schedule family (speed 40-100 m/s, accel and decel 0.005-0.08 m/s^2, after
   up to 20 000 s of cruise a reversal back at up to 100 m/s, a pause or a slower stretch
   forward, held up to 20 000 s) for transfer-time limits (SciPy differential evolution);
   each optimum is printed as a ``pse design --start`` for ``--vary`` speed, accel, decel,
   reverse_at, reverse_for, reverse_speed, in that order.

    python benchmarks/libration_phasor.py single examples/single-smooth-stop.toml --limits 20000,28000
"""
from __future__ import annotations

import argparse
import math
import os

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")

import numpy as np  # noqa: E402

OMEGA_L = math.sqrt(3) * 7.04e-5   # rad/s, the rigid-body libration rate at the presets' orbit


def chord(name: str, dt: float) -> None:
    from pse_taichi.analysis.metrics import arrival_time, climber_residual_libration, libration_amplitude
    from pse_taichi.scenario import Scenario
    from pse_taichi.simulation import simulate

    sc = Scenario.load(name).with_overrides({"solver.dt": dt})
    ta = arrival_time(sc)
    r = simulate(sc, t_end=ta + 8000.0)
    L = sc.data["tether"]["length"]
    p, a1, a2 = r["tether[1].climber[1].position"], r["tether[1].alpha[1]"], r["tether[1].alpha[2]"]
    ang = np.arctan((p * np.sin(a1) + (L - p) * np.sin(a2)) / (p * np.cos(a1) + (L - p) * np.cos(a2)))
    A, _ = libration_amplitude(r.time, ang, r.stats["omega0"])
    after = A[r.time >= ta]
    lines = ", ".join(f"{n}: {math.degrees(v):.3f}" for n, v in climber_residual_libration(r).items())
    print(f"{name}: arrival {ta:.0f} s; A_i at arrival (deg) {lines}; chord {math.degrees(np.interp(ta, r.time, A)):.3f} "
          f"deg at arrival, {math.degrees(after.min()):.3f}-{math.degrees(after.max()):.3f} deg after", flush=True)


def phasor(limits) -> None:
    from scipy.optimize import differential_evolution

    from pse_taichi.analysis.design import schedule_table
    from pse_taichi.core.drives import ProfileError, ScheduleDrive

    def z(table):
        d = ScheduleDrive(900e3, 100e3, 0.0, profile=table)
        # the speed is piecewise linear in t between the table's points: its integral on a
        # grid that holds them is exact
        tt, vv = np.array(table, float).T
        t = np.union1d(np.linspace(0.0, d.arrival(), 2000), tt[tt < d.arrival()])
        v = np.interp(t, tt, vv)
        p = 900e3 - np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
        u = (p / 1e6) ** 2
        return abs(np.sum(np.exp(1j * OMEGA_L * 0.5 * (t[1:] + t[:-1])) * np.diff(u))), d.arrival()

    z0, _ = z([[0.0, 50.0]])

    def f(x, tmax):
        try:
            zz, T = z(schedule_table(900e3, 100e3, x[0], 0.0, x[1], x[2], x[3], x[4], x[5]))
        except ProfileError:
            return 10.0
        return zz / z0 + (10.0 + (T - tmax) / 1000.0 if T > tmax else 0.0)   # graded: the search sees the way back

    # speed, accel, reverse_at, reverse_for, reverse_speed, decel (schedule_table's order)
    bounds = [(40, 100), (0.005, 0.08), (0, 20000), (0, 20000), (-40, 100), (0.005, 0.08)]
    for tmax in limits:
        r = differential_evolution(f, bounds, args=(tmax,), seed=0, maxiter=80, popsize=12, polish=False, tol=1e-8)
        speed, accel, at, hold, back, decel = r.x
        print(f"linear model, transfer <= {tmax:.0f} s: |Z| / |Z_constant speed| = {r.fun:.3f} "
              f"(speed {speed:.1f} m/s, reverse_speed {back:.1f} m/s for {hold:.0f} s); "
              f"--start {speed:.6g},{accel:.6g},{decel:.6g},{at:.6g},{hold:.6g},{back:.6g}", flush=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("scenarios", nargs="*")
    p.add_argument("--dt", type=float, default=4.0)
    p.add_argument("--limits", default="20000,28000", help="transfer-time limits, s")
    a = p.parse_args()
    for s in a.scenarios:
        chord(s, a.dt)
    phasor([float(x) for x in a.limits.split(",")])


if __name__ == "__main__":
    main()
