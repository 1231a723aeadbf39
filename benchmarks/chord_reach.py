"""How far a climber schedule can bring the tether's residual libration down: the rigid limit.

    python benchmarks/chord_reach.py                  # case single, one-reversal schedules
    python benchmarks/chord_reach.py --vmax 100,200 --time-limits 1.0,1.25,1.5

The tether as a rigid body (main satellite, uniform tether, climber, sub-satellite on
one line) in a circular orbit: its in-plane pitch theta obeys, to first order,

    theta'' = -(I'/I) (theta' + Omega) - 3 Omega^2 theta

(the climber moving along the tether changes the moment of inertia I about the centre
of mass; I' Omega is the Coriolis torque), from theta = theta' = 0.  The residual at
the arrival T is A = sqrt(theta^2 + (theta' / (sqrt(3) Omega))^2), the measure of
``pse_taichi.analysis.metrics.residual_libration`` on the chord.  The climber's p(t)
comes from the same schedules as ``pse design`` builds (``design.schedule_table``, a
cruise with one optional reversal) through the model's own drive
(``core.drives.ScheduleDrive``).

It prints the constant-speed residual of this model beside the flexible model's (a
check of the rigid limit), then, per speed limit and transfer-time limit (multiples of
the constant-speed transfer), the smallest residual a search (Nelder-Mead from many
starts) finds within the bounds: the cruise and reversal speeds at most the limit, the
climber on the tether (not past its ends), the accelerations of ``--accel``.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pse_taichi.analysis.design import schedule_table  # noqa: E402
from pse_taichi.core.drives import ProfileError, ScheduleDrive  # noqa: E402
from pse_taichi.core.constants import MU_EARTH  # noqa: E402
from pse_taichi.scenario import Scenario  # noqa: E402


class RigidPSE:
    """The scenario's single tether as a rigid body: masses and lengths (kg, m), Omega (rad/s)."""

    def __init__(self, sc: Scenario):
        d = sc.data
        self.L = d["tether"]["length"]
        self.M1, self.M2 = d["satellites"]["main_mass"], d["satellites"]["sub_mass"]
        self.rhoA = d["tether"]["density"] * d["tether"]["area"]
        c = sc.climbers()[0]
        self.m, self.start, self.stop = c.mass, c.start, c.stop
        self.omega = math.sqrt(MU_EARTH / d["orbit"]["radius"] ** 3)

    def inertia(self, p: np.ndarray) -> np.ndarray:
        """Moment of inertia about the centre of mass with the climber at p (m from the main satellite), kg m^2."""
        L, mt = self.L, self.rhoA * self.L
        M = self.M1 + self.M2 + mt + self.m
        first = self.M2 * L + mt * L / 2 + self.m * p
        second = self.M2 * L ** 2 + mt * L ** 2 / 3 + self.m * p ** 2
        return second - first ** 2 / M

    def residual(self, table, t_end: float, steps: int = 4000) -> float:
        """A at t_end (rad) for the speed-time table ``table`` (RK4 on ``steps`` steps)."""
        drv = ScheduleDrive(self.start, self.stop, 0.0, 0.0, profile=table)
        t = np.linspace(0.0, t_end, 2 * steps + 1)
        p = drv.positions(t)
        lo, hi = min(p), max(p)
        if lo < 0.0 or hi > self.L:
            return math.inf
        inertia = self.inertia(p)
        rate = np.gradient(inertia, t)          # I' on the half steps, second order
        k = rate / inertia
        h = t[2] - t[0]
        w2, om = 3.0 * self.omega ** 2, self.omega
        th, dth = 0.0, 0.0

        def f(th, dth, kk):
            return dth, -kk * (dth + om) - w2 * th
        for n in range(steps):
            k0, k1, k2 = k[2 * n], k[2 * n + 1], k[2 * n + 2]
            a1, b1 = f(th, dth, k0)
            a2, b2 = f(th + 0.5 * h * a1, dth + 0.5 * h * b1, k1)
            a3, b3 = f(th + 0.5 * h * a2, dth + 0.5 * h * b2, k1)
            a4, b4 = f(th + h * a3, dth + h * b3, k2)
            th += h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
            dth += h / 6 * (b1 + 2 * b2 + 2 * b3 + b4)
        return math.hypot(th, dth / (math.sqrt(3.0) * om))


def arrival(table) -> float:
    """The time the last point of a speed-time table brings the climber to rest (s):
    its last breakpoint (the tables end at speed 0)."""
    return float(table[-1][0])


def search(model: RigidPSE, vmax: float, t_max: float, accel: float, starts: int, seed: int):
    """The smallest residual (rad) over one-reversal schedules with speeds <= vmax,
    transfer <= t_max; returns (A, (speed, reverse_at, reverse_for, reverse_speed), T)."""
    from scipy.optimize import minimize

    def build(x):
        speed, at, dur, back = x
        if not (1.0 <= speed <= vmax and at >= 0.0 and dur >= 0.0 and -speed < back <= vmax):
            return None
        try:
            table = schedule_table(model.start, model.stop, speed, 0.0, accel, at, dur, back)
        except ProfileError:
            return None
        return table if arrival(table) <= t_max else None

    def cost(x):
        table = build(x)
        return math.inf if table is None else model.residual(table, arrival(table), steps=800)

    rng = np.random.default_rng(seed)
    best = (math.inf, None)
    for _ in range(starts):
        for _draw in range(500):     # a start within the bounds (most random schedules overrun the limit)
            x0 = [rng.uniform(0.2, 1.0) * vmax, rng.uniform(0.0, 0.7) * t_max, rng.uniform(0.0, 0.4) * t_max,
                  rng.uniform(0.0, 1.0) * vmax]
            x0[2] *= rng.uniform(0.0, 1.0) ** 2
            if math.isfinite(cost(x0)):
                break
        else:
            continue
        r = minimize(cost, x0, method="Nelder-Mead", options={"maxiter": 400, "xatol": 1.0, "fatol": 1e-7})
        if r.fun < best[0]:
            best = (r.fun, r.x)
    if best[1] is None:
        return math.nan, None, math.nan
    table = build(best[1])
    return model.residual(table, arrival(table)), tuple(float(v) for v in best[1]), arrival(table)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="single")
    ap.add_argument("--vmax", default="100,200", help="speed limits, m/s (default 100,200)")
    ap.add_argument("--time-limits", default="1.0,1.25,1.5",
                    help="transfer-time limits, multiples of the constant-speed transfer (default 1.0,1.25,1.5)")
    ap.add_argument("--accel", type=float, default=0.05, help="speed-up and slow-down rate, m/s^2 (default 0.05)")
    ap.add_argument("--starts", type=int, default=40, help="Nelder-Mead starts per limit (default 40)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--flexible", action="store_true", help="also run the flexible model at constant speed")
    a = ap.parse_args(argv)
    sc = Scenario.load(a.scenario)
    model = RigidPSE(sc)
    c = sc.climbers()[0]
    const = [[0.0, math.copysign(abs(c.speed), c.start - c.stop)]]
    t_const = abs(c.stop - c.start) / abs(c.speed)
    a0 = model.residual(const, t_const)
    print(f"{a.scenario}: constant {abs(c.speed):g} m/s, transfer {t_const:.0f} s; rigid model's residual "
          f"{math.degrees(a0):.3f} deg")
    if a.flexible:
        from pse_taichi.analysis.metrics import residual_libration
        from pse_taichi.simulation import simulate

        r = simulate(sc, t_end=t_const + 20.0)
        print(f"  flexible model (pse_taichi): {', '.join(f'{n} {math.degrees(v):.3f} deg' for n, v in residual_libration(r).items())}")
    print(f"{'vmax m/s':>8s} {'T limit':>8s} {'A / A_const':>11s} {'T s':>7s}  speed, reverse_at, reverse_for, reverse_speed")
    for vmax in (float(v) for v in a.vmax.split(",")):
        for share in (float(v) for v in a.time_limits.split(",")):
            A, x, T = search(model, vmax, share * t_const, a.accel, a.starts, a.seed)
            xs = "-" if x is None else ", ".join(f"{v:.0f}" for v in x)
            print(f"{vmax:8g} {share:7.2f}x {A / a0:11.3f} {T:7.0f}  {xs}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
