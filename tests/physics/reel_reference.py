"""An independent reference for reeling: the variable-length rigid dumbbell (SPEC 10).

Two point masses joined by a massless rigid rod of length l(t), their centre of mass on a
circular orbit of rate Omega; theta the in-plane pitch from the local vertical, positive
in the sense of the orbital motion.  Angular momentum about the centre of mass obeys

    d/dt (I (theta_dot + Omega)) = -3 Omega^2 I sin(theta) cos(theta),   I = m_r l(t)^2,

m_r = m_1 m_2 / (m_1 + m_2) the reduced mass (the masses may change as the rod's
material is stored in one of them).  Integrated with SciPy's solve_ivp (DOP853, tight
tolerances); nothing of pse_taichi is used.  Units SI (m, s, kg, rad).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp


def table_rate(profile, t: float) -> float:
    """The rate (m/s) of a rate-time table [[t, rate], ...] at t: zero before the first
    point, linear between points, held after the last (two points at one time: a jump,
    the later one holds from then on)."""
    if t < profile[0][0]:
        return 0.0
    for (t0, r0), (t1, r1) in zip(profile, profile[1:]):
        if t0 <= t < t1:
            return r0 + (r1 - r0) * (t - t0) / (t1 - t0)
    return profile[-1][1]


def dumbbell_pitch(m1: float, m2: float, length: float, profile, omega: float, t_end: float,
                   times: np.ndarray, stored_slope: float = 0.0, bounds=(0.0, math.inf)):
    """theta(t) (rad) at ``times`` (s) of a dumbbell that starts at rest in the rotating
    frame on the local vertical, with masses m1, m2 (kg), rod length ``length`` (m) at
    t = 0 growing at the rate of ``profile`` ([[t, rate], ...], m/s) while inside
    ``bounds`` (m; the reel stops for good at a bound), the orbital rate ``omega`` (rad/s).
    ``stored_slope`` (kg/m): d m2 / d l (the reeling mass pays out its stored material).
    Returns (theta, l) at ``times``."""
    breaks = sorted({float(t) for t, _r in profile if 0.0 < t < t_end})

    def inertia(l):
        b = m2 + stored_slope * (l - length)
        return m1 * b / (m1 + b) * l * l

    def rhs(t, y, stopped):
        theta, h, l = y
        rate = 0.0 if stopped else table_rate(profile, t)
        inn = inertia(l)
        return [h / inn - omega, -3.0 * omega ** 2 * inn * math.sin(theta) * math.cos(theta), rate]

    # piecewise between the table's points (its rate is smooth inside each), and past a bound at rest
    y = [0.0, inertia(length) * omega, length]
    t0, stopped = 0.0, False
    out_t, out_y = [], []
    for t1 in breaks + [t_end]:
        def hit_lo(t, y, _s=None):
            return y[2] - bounds[0]

        def hit_hi(t, y, _s=None):
            return y[2] - bounds[1]
        hit_lo.terminal = hit_hi.terminal = True
        while t0 < t1:
            sol = solve_ivp(rhs, (t0, t1), y, method="DOP853", rtol=1e-11, atol=[1e-13, 1e-3, 1e-9],
                            args=(stopped,), events=None if stopped else [hit_lo, hit_hi], dense_output=True)
            out_t.append(sol.t)
            out_y.append(sol.sol)
            y, t_last = sol.y[:, -1], sol.t[-1]
            if sol.status == 1:               # a bound reached: at rest there from now on
                stopped = True
            t0 = t_last if sol.status == 1 else t1
    theta = np.empty(len(times))
    ell = np.empty(len(times))
    spans = [(ts[0], ts[-1], f) for ts, f in zip(out_t, out_y)]
    for n, t in enumerate(times):
        for a, b, f in spans:
            if a <= t <= b:
                th, _h, l = f(t)
                theta[n], ell[n] = th, l
                break
    return theta, ell
