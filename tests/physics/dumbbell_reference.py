"""Independent reference for the rigid limit (SPEC 7): a rigid, massless two-piece dumbbell.

Three point masses in the orbit plane (inertial frame, Earth at the origin, central
gravity mu): the main satellite m_m at the top, the climber m_c and the sub-satellite m_s
at the bottom, joined by two rigid massless rods of prescribed lengths

    l1(t) = p_c(t)          (main -> climber),     l2(t) = L - p_c(t)   (climber -> sub),

with p_c(t) the climber's material coordinate: at rest at ``start`` until ``delay``, then
moving at ``speed`` (m/s, positive upward, so dp_c/dt = -speed) until ``stop``, then at
rest again.  With ``accel`` > 0 it speeds up to ``speed`` and slows down to rest at
``stop`` at that rate (a trapezoid of the speed; a triangle when the distance is short),
so p_c is piecewise quadratic and the rates are continuous.

Generalized coordinates q = (x, y, th1, th2): the main satellite's inertial position and
the two rod angles (measured from +X, counter-clockwise), so

    r_m = (x, y),  r_c = r_m + l1 (cos th1, sin th1),  r_s = r_c + l2 (cos th2, sin th2).

The Lagrangian L = T - V, T = 1/2 sum m_i |v_i|^2, V = -mu sum m_i / |r_i|, with l1, l2
known functions of time, gives M(q, l) qdd = f(q, qd, l, ld) - B(q, l) ldd, constant
ldd between the kinks of p_c.  SymPy derives M and f once (lambdified to NumPy); the integration is SciPy's
solve_ivp (DOP853), split at the kinks of p_c.  At a kink the rod-length rates jump; the
generalized momenta P = dT/dqd = M qd + B ld stay continuous (the rods' impulses do no
virtual work on q at fixed l), so the velocities jump by qd+ = qd- - M^{-1} B (ld+ - ld-).

Initial state: the dumbbell along the local vertical, its centre of mass at (R, 0),
rotating rigidly about +Z at the rate Omega of the relative equilibrium of the rigid body,
sum_i m_i (Omega^2 r_i - mu / r_i^2) = 0.

Libration angles (SPEC 3): orbital frame with origin at the centre of mass of the three
masses, Z_o = r_cm/|r_cm|, Y_o along r_cm x v_cm, X_o = Y_o x Z_o; for the line vector R
(line 1: r_c - r_m, line 2: r_s - r_c) in that frame, alpha = atan(R_X / R_Z).

This module shares nothing with ``pse_taichi``.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import sympy as smp
from scipy.integrate import solve_ivp

MU = 3.986004418e14


# --------------------------------------------------------------------------- derivation
@functools.lru_cache(maxsize=1)
def _equations():
    """Lambdified M(q, l, m), f(q, qd, l, ld, m, mu) (for ldd = 0) and B(q, l, m) = d^2T/(dqd dld).

    Lagrange's equations d/dt(dL/dqd) - dL/dq = 0 with L = T(q, qd, l, ld) - V(q, l), the
    time derivative taken by the chain rule through q, qd, l and ld (ldd = 0):
    M qdd = f, M = d^2T/dqd^2, f = dL/dq - (d^2T/dqd dq) qd - (d^2T/dqd dl) ld.
    """
    q = smp.symbols("x y th1 th2", real=True)
    qd = smp.symbols("xd yd th1d th2d", real=True)
    l = smp.symbols("l1 l2", positive=True)
    ld = smp.symbols("l1d l2d", real=True)
    mm, mc, ms, mu = smp.symbols("m_m m_c m_s mu", positive=True)
    x, y, t1, t2 = q
    e1 = smp.Matrix([smp.cos(t1), smp.sin(t1)])
    e2 = smp.Matrix([smp.cos(t2), smp.sin(t2)])
    rm = smp.Matrix([x, y])
    rc = rm + l[0] * e1
    rs = rc + l[1] * e2
    gen = list(q) + list(l)
    rate = list(qd) + list(ld)

    def vel(r):
        return sum((r.diff(g) * s for g, s in zip(gen, rate)), smp.zeros(2, 1))

    vm, vc, vs = vel(rm), vel(rc), vel(rs)
    T = (mm * vm.dot(vm) + mc * vc.dot(vc) + ms * vs.dot(vs)) / 2
    V = -mu * (mm / smp.sqrt(rm.dot(rm)) + mc / smp.sqrt(rc.dot(rc)) + ms / smp.sqrt(rs.dot(rs)))
    Lag = T - V
    P = [T.diff(s) for s in qd]                       # generalized momenta
    M = smp.Matrix([[smp.expand(p.diff(s)) for s in qd] for p in P])
    B = smp.Matrix([[smp.expand(p.diff(s)) for s in ld] for p in P])
    f = smp.Matrix([Lag.diff(g) - sum(p.diff(gj) * sj for gj, sj in zip(gen, rate))
                    for g, p in zip(q, P)])
    args_M = (*q, *l, mm, mc, ms)
    args_f = (*q, *qd, *l, *ld, mm, mc, ms, mu)
    fM = smp.lambdify(args_M, M, "numpy", cse=True)
    ff = smp.lambdify(args_f, f, "numpy", cse=True)
    fB = smp.lambdify(args_M, B, "numpy", cse=True)
    return fM, ff, fB


# --------------------------------------------------------------------------- model
@dataclass(frozen=True)
class Dumbbell:
    """Parameters (SI): lengths m, masses kg, speed m/s (positive upward), times s."""
    length: float = 1000e3
    main_mass: float = 1e7
    sub_mass: float = 1e4
    climber_mass: float = 1500.0
    start: float = 900e3
    stop: float = 100e3
    speed: float = 50.0
    delay: float = 0.0
    radius: float = 43164e3
    mu: float = MU
    accel: float = 0.0          # m/s^2; 0: instantaneous start and stop (the paper's case)

    # ----- prescribed climber coordinate
    def _phases(self) -> list[tuple[float, float, float, float]]:
        """(t0, p, dp/dt, d2p/dt2) at the start of each phase of p_c(t), in time order."""
        rest = [(0.0, self.start, 0.0, 0.0)]
        if self.speed == 0.0 or self.stop == self.start:
            return rest
        dist, v, s = abs(self.stop - self.start), abs(self.speed), -math.copysign(1.0, self.speed)
        if self.accel == 0.0:
            return rest + [(self.delay, self.start, s * v, 0.0), (self.delay + dist / v, self.stop, 0.0, 0.0)]
        a = self.accel
        v = min(v, math.sqrt(a * dist))
        t1 = self.delay + v / a
        t2 = t1 + (dist - v * v / a) / v
        out = rest + [(self.delay, self.start, 0.0, s * a), (t1, self.start + s * 0.5 * v * v / a, s * v, 0.0)]
        if t2 == t1:
            out.pop()
        return out + [(t2, self.stop - s * 0.5 * v * v / a, s * v, -s * a), (t2 + v / a, self.stop, 0.0, 0.0)]

    def kinks(self) -> list[float]:
        return [ph[0] for ph in self._phases()[1:]]

    def p_climber(self, t: float) -> tuple[float, float, float]:
        """p_c(t), dp_c/dt and d2p_c/dt2 just after t."""
        t0, p, pd, pdd = [ph for ph in self._phases() if ph[0] <= t][-1]
        tau = t - t0
        return p + pd * tau + 0.5 * pdd * tau * tau, pd + pdd * tau, pdd

    def lengths(self, t: float):
        p, pd, _ = self.p_climber(t)
        return p, self.length - p, pd, -pd

    def length_accels(self, t: float):
        pdd = self.p_climber(t)[2]
        return pdd, -pdd

    @property
    def masses(self) -> np.ndarray:
        return np.array([self.main_mass, self.climber_mass, self.sub_mass])

    # ----- initial relative equilibrium
    def equilibrium(self):
        """Radial offsets of the three masses from the CoM (top = +), and the rate Omega."""
        m = self.masses
        l1, l2, _, _ = self.lengths(0.0)
        s = np.array([0.0, l1, l1 + l2])          # distance below the main satellite
        d = (m @ s) / m.sum() - s                  # offsets, CoM at zero
        r = self.radius + d
        omega = math.sqrt(np.sum(m * self.mu / r ** 2) / np.sum(m * r))
        return r, omega

    def initial_state(self) -> np.ndarray:
        r, omega = self.equilibrium()
        # main at (r_m, 0); rods point toward -X (th = pi); rigid rotation at omega
        return np.array([r[0], 0.0, math.pi, math.pi, 0.0, omega * r[0], omega, omega])

    # ----- equations of motion
    def rhs(self, t, z, l):
        """dz/dt at t seconds into a segment whose lengths start at ``l`` = (l1, l2, l1d,
        l2d, l1dd, l2dd): M qdd = f - B ldd."""
        fM, ff, fB = _equations()
        l1, l2, l1d, l2d, l1dd, l2dd = l
        x, y, t1, t2, xd, yd, t1d, t2d = z
        mm, mc, ms = self.masses
        L1, L2 = l1 + l1d * t + 0.5 * l1dd * t * t, l2 + l2d * t + 0.5 * l2dd * t * t
        L1d, L2d = l1d + l1dd * t, l2d + l2dd * t
        M = np.asarray(fM(x, y, t1, t2, L1, L2, mm, mc, ms), float)
        f = np.asarray(ff(x, y, t1, t2, xd, yd, t1d, t2d, L1, L2, L1d, L2d,
                          mm, mc, ms, self.mu), float).ravel()
        if l1dd or l2dd:
            f = f - np.asarray(fB(x, y, t1, t2, L1, L2, mm, mc, ms), float) @ np.array([l1dd, l2dd])
        return np.concatenate([z[4:], np.linalg.solve(M, f)])

    def _jump(self, z, t, ld_old, ld_new):
        """Velocities after a kink of the length rates: generalized momenta continuous."""
        fM, _, fB = _equations()
        l1, l2, _, _ = self.lengths(t)
        mm, mc, ms = self.masses
        M = np.asarray(fM(*z[:4], l1, l2, mm, mc, ms), float)
        B = np.asarray(fB(*z[:4], l1, l2, mm, mc, ms), float)
        z = z.copy()
        z[4:] -= np.linalg.solve(M, B @ (np.asarray(ld_new) - np.asarray(ld_old)))
        return z

    def integrate(self, times, rtol: float = 1e-11, atol_pos: float = 1e-6, method: str = "DOP853"):
        """State (len(times), 8) = [x, y, th1, th2, xd, yd, th1d, th2d] at ``times`` (s, >= 0).

        At a kink time the state is the one just after it (the length rates of
        :meth:`lengths` are those just after t too).
        """
        times = np.asarray(times, float)
        t_end = float(times.max())
        kinks = [k for k in self.kinks() if 0.0 < k <= t_end]
        edges = [0.0] + kinks + ([t_end] if not kinks or kinks[-1] < t_end else [])
        atol = np.array([atol_pos, atol_pos, atol_pos / self.length, atol_pos / self.length] * 2)
        atol[4:] *= 1e-3
        out = np.full((times.size, 8), np.nan)
        z = self.initial_state()
        ld_prev = (0.0, 0.0)
        for k in range(len(edges)):
            ta = edges[k]
            l1, l2, l1d, l2d = self.lengths(ta)
            l1dd, l2dd = self.length_accels(ta)
            if max(abs(l1d - ld_prev[0]), abs(l2d - ld_prev[1])) > 1e-9:   # not a rounding of a ramp's end
                z = self._jump(z, ta, ld_prev, (l1d, l2d))
            if k == len(edges) - 1:
                out[times == ta] = z
                break
            tb = edges[k + 1]
            lin = (l1, l2, l1d, l2d, l1dd, l2dd)   # lengths quadratic in (t - ta) on this segment
            ld_prev = (l1d + l1dd * (tb - ta), l2d + l2dd * (tb - ta))
            sol = solve_ivp(lambda tt, zz: self.rhs(tt - ta, zz, lin), (ta, tb), z, method=method,
                            rtol=rtol, atol=atol, dense_output=True)
            if not sol.success:
                raise RuntimeError(f"dumbbell integration failed on [{ta}, {tb}]: {sol.message}")
            sel = (times >= ta) & (times < tb)
            if sel.any():
                out[sel] = sol.sol(times[sel]).T
            z = sol.y[:, -1]
        return out

    # ----- observables
    def positions(self, states, times) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities (n, 3, 2) of main, climber, sub."""
        states = np.atleast_2d(states)
        times = np.atleast_1d(times)
        L = np.array([self.lengths(t) for t in times])      # l1, l2, l1d, l2d
        x, y, t1, t2, xd, yd, t1d, t2d = states.T
        e1 = np.stack([np.cos(t1), np.sin(t1)], -1)
        e2 = np.stack([np.cos(t2), np.sin(t2)], -1)
        n1 = np.stack([-np.sin(t1), np.cos(t1)], -1)
        n2 = np.stack([-np.sin(t2), np.cos(t2)], -1)
        rm = np.stack([x, y], -1)
        rc = rm + L[:, :1] * e1
        rs = rc + L[:, 1:2] * e2
        vm = np.stack([xd, yd], -1)
        vc = vm + L[:, 2:3] * e1 + (L[:, 0] * t1d)[:, None] * n1
        vs = vc + L[:, 3:4] * e2 + (L[:, 1] * t2d)[:, None] * n2
        return np.stack([rm, rc, rs], 1), np.stack([vm, vc, vs], 1)

    def angular_momentum(self, states, times) -> np.ndarray:
        r, v = self.positions(states, times)
        return np.einsum("i,ni->n", self.masses, r[..., 0] * v[..., 1] - r[..., 1] * v[..., 0])

    def libration(self, states, times) -> np.ndarray:
        """alpha (n, 2) of line 1 (main -> climber) and line 2 (climber -> sub), rad."""
        r, v = self.positions(states, times)
        m = self.masses
        rcm = np.einsum("i,nik->nk", m, r) / m.sum()
        vcm = np.einsum("i,nik->nk", m, v) / m.sum()
        z = rcm / np.linalg.norm(rcm, axis=1, keepdims=True)
        # in-plane: Y_o = +Z when (r_cm x v_cm)_z > 0, X_o = Y_o x Z_o
        sgn = np.sign(rcm[:, 0] * vcm[:, 1] - rcm[:, 1] * vcm[:, 0])
        xo = sgn[:, None] * np.stack([-z[:, 1], z[:, 0]], -1)
        lines = np.stack([r[:, 1] - r[:, 0], r[:, 2] - r[:, 1]], 1)     # (n, 2, 2)
        RX = np.einsum("nlk,nk->nl", lines, xo)
        RZ = np.einsum("nlk,nk->nl", lines, z)
        return np.arctan(RX / RZ)

    def run(self, times, **kw):
        """alpha (n, 2) at ``times`` and the states."""
        s = self.integrate(times, **kw)
        return self.libration(s, times), s
