"""Libration control by reeling: a reel's rate fed back from its tether's chord pitch.

A reel with ``control = "libration"`` (``[[reel]]``, docs/reels.md) pays out at the rate

    u = l (k_r theta_dot + k_a Omega theta),   |u| <= max_rate,

(m/s of unstretched length, positive out) with l the free length (m), theta and
theta_dot the chord's pitch (``tether[j].pitch``, rad, positive in the sense of the
orbital motion) and its rate (rad/s) after two low-pass stages of time constant
``filter_time`` each, Omega the orbital rate (rad/s) and the gains k_r (``rate_gain``)
and k_a (``angle_gain``) dimensionless.  The command is sampled every
``control_interval`` s from t = 0 and the rate goes linearly to it over one interval (a
first-order hold: the rate stays continuous, so the control adds no impulse and the steps
land on its instants as on any breakpoint of the drives).  From ``control_until`` on the
rate goes linearly to rest over ``ramp_down`` s, and the reel stays there; the residual
libration is measured after that (``metrics.settle_time``).

Why it damps: for a rigid rod of varying length the libration obeys (SPEC 10)

    theta_ddot + 2 (l_dot / l) (theta_dot + Omega) + 3 Omega^2 sin theta cos theta = 0,

so with l_dot / l = k_r theta_dot the energy theta_dot^2 / 2 + 3/2 Omega^2 sin^2 theta
falls at 2 k_r theta_dot^2 (theta_dot + Omega), a damping ratio of about k_r / sqrt(3) of
the sqrt(3) Omega mode; the angle term stiffens the mode (3 + 2 k_a) Omega^2 and so
shrinks the offset a climber's Coriolis force holds the tether at.  Because the law
feeds back what the tether does, its effect does not hang on the climber's mass, the
sub-satellite's or the schedule's timing, as an open-loop reel schedule's does.

The filter is what makes the law work on a flexible tether.  Its chord also carries the
climber's swing and the end masses bouncing on the elastic, undamped tether (periods of
500 to 3 000 s, against the libration's 51 500 s); the angular momentum about the centre
of mass carries the swing too.  Fed back raw, those make the reel pump the tether's axial
mode, and rate gains of 2 and more drive the free length to its limits.  Two stages of
1 000 s pass the libration with ~14 deg of lag and the 3 000 s swing at a fifth.

The free length at the end is wherever the feedback left it (within the reel's limits).
Units SI (m, s, rad).
"""
from __future__ import annotations

import math

from .core.observables import centre_of_mass, libration_angles, orbital_frame


class ReelController:
    """The libration feedback of one controlled reel: ``reel`` (its
    :class:`~pse_taichi.core.reel.Reel`), ``table`` (its validated ``[[reel]]`` keys) and
    ``omega`` (the orbital rate, rad/s).  :meth:`update` at each instant :attr:`t_next`."""

    def __init__(self, reel, table: dict, omega: float):
        self.reel = reel
        self.omega = float(omega)
        self.k_rate = float(table["rate_gain"])
        self.k_angle = float(table["angle_gain"])
        self.interval = float(table["control_interval"])
        self.until = float(table["control_until"])
        self.ramp_down = float(table["ramp_down"])
        self.max_rate = float(table["max_rate"])
        self.tau = float(table["filter_time"])
        self.k = 0                       # the instant due: k * interval (or until, then none)
        self.filtered: list[float] | None = None   # the pitch through one and two low-pass stages, rad
        self.done = False

    @property
    def t_next(self) -> float:
        """The next control instant, s (inf once the reel is let come to rest)."""
        if self.done:
            return math.inf
        return min(self.k * self.interval, self.until)

    def pitch(self, sim) -> float:
        """The chord pitch of the reel's tether in the state of ``sim``, rad (the
        ``tether[j].pitch`` output: paper eq. 7, positive in the orbital motion's sense)."""
        sim.sync_reel_masses()           # the centre of mass with the satellites' masses of this state
        mesh, q = sim.mesh, sim.q
        r_cm, v_cm, _m = centre_of_mass(mesh, q, sim.v)
        off = mesh.tether_offsets
        j = self.reel.tether
        R = orbital_frame(r_cm, v_cm) @ (q[off[j + 1] - 1, :3] - q[off[j], :3])
        alpha, _beta = libration_angles(R)
        return float(alpha)

    def command(self, theta: float, theta_dot: float, length: float) -> float:
        """The rate the law asks for, m/s paid out (clipped to +-max_rate)."""
        u = length * (self.k_rate * theta_dot + self.k_angle * self.omega * theta)
        return max(-self.max_rate, min(self.max_rate, u))

    def update(self, sim) -> None:
        """At the instant :attr:`t_next` (= sim.t): sample the pitch, and ramp the reel's
        rate to the new command over one interval (to rest over ``ramp_down`` from
        ``control_until`` on)."""
        t = sim.t
        if t >= self.until:
            sim.ramp_reel(self.reel, 0.0, self.ramp_down)
            self.done = True
            return
        theta = self.pitch(sim)
        if self.filtered is None:
            self.filtered = [theta, theta]
        else:                            # the two stages, exact for a pitch held over the interval
            g = -math.expm1(-self.interval / self.tau)
            y1, y2 = self.filtered
            y1 += g * (theta - y1)
            y2 += g * (y1 - y2)
            self.filtered = [y1, y2]
        y1, y2 = self.filtered
        rate = (y1 - y2) / self.tau      # the derivative of the filtered pitch y2
        theta = y2
        self.k += 1
        length = sim.reel_lengths()[sim.reels.index(self.reel)]
        sim.ramp_reel(self.reel, self.command(theta, rate, length), min(self.interval, self.until - t))

    def state(self) -> tuple:
        return (self.k, self.done, None if self.filtered is None else list(self.filtered))

    def restore(self, s: tuple) -> None:
        self.k, self.done = s[0], s[1]
        self.filtered = None if s[2] is None else list(s[2])


def controllers(scenario, reels, omega: float) -> list[ReelController]:
    """A :class:`ReelController` for each ``[[reel]]`` with ``control = "libration"``
    (``reels``: the simulation's, in the order of the tables)."""
    return [ReelController(reel, r, omega) for reel, r in zip(reels, scenario.data["reel"])
            if r["control"] == "libration"]


def due(ctrls, t: float, eps: float) -> list[ReelController]:
    """The controllers whose instant is at t (within eps s)."""
    return [c for c in ctrls if c.t_next <= t + eps]


