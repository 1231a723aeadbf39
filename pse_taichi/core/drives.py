"""Climber drives: the prescribed material coordinate p_c(t) of a moving node (constraint C1).

A drive is a piecewise-quadratic trajectory in time: segments of constant acceleration
pddot, each starting at a breakpoint.  Three things build one:

- the paper's schedule (rest, move at constant ``speed`` from ``start`` to ``stop`` after
  ``delay``, rest): an instantaneous start and stop, i.e. two jumps of the speed;
- a speed-time table ``profile = [(t, v), ...]`` (m/s, positive upward), linear between
  the points, held after the last, the climber at rest before the first: the climber
  stops where it first reaches ``stop``.  Two points at the same time, or a first point
  with v != 0, are jumps of the speed; elsewhere the speed is continuous and only the
  acceleration jumps (:func:`trapezoid` builds the table of an acceleration-limited
  transfer);
- a speed given step by step (the FMU input, a climber's speed or a reel's rate):
  :meth:`ScheduleDrive.set_speed` cuts the trajectory at the current time and continues
  it at the new speed, stopping at the drive's limits.

A breakpoint where the speed jumps is an impulse (the simulation's velocity jump); one
where only the acceleration jumps is integrated as a smooth motion (the step lands on it).
Units: p in m, t in s, speed in m/s positive upward (pdot = -speed), acceleration m/s^2.
"""
from __future__ import annotations

import math
from bisect import bisect_right

import numpy as np

ARRIVAL_TOL = 1e-6   # m: a table that ends at rest this close to ``stop`` has arrived there


class ProfileError(ValueError):
    """A speed-time table that is malformed or does not bring the climber to its stop."""


class ScheduleDrive:
    """p(t) through breakpoints (t_k, p_k) with rate ``rates[k]`` and acceleration
    ``accels[k]`` after t_k; ``jumps[k]``: the rate jumps at t_k."""

    def __init__(self, start: float, stop: float, speed: float, delay: float = 0.0,
                 limits: tuple[float, float] = (-math.inf, math.inf), profile=None):
        self.limits = limits
        self.times = [0.0]
        self.points = [float(start)]
        self.rates = [0.0]
        self.accels = [0.0]
        self.jumps = [False]
        if profile is not None:
            self._follow(float(start), float(stop), profile)
        elif speed != 0.0 and stop != start:
            duration = abs(stop - start) / abs(speed)
            self._append(delay, start, -speed)
            self._append(delay + duration, stop, 0.0)

    def _append(self, t, p, rate, accel=0.0, jump=True):
        if t <= self.times[-1]:
            self.times[-1], self.points[-1], self.rates[-1], self.accels[-1] = t, p, rate, accel
            self.jumps[-1] = jump or self.jumps[-1]
        else:
            self.times.append(t)
            self.points.append(p)
            self.rates.append(rate)
            self.accels.append(accel)
            self.jumps.append(jump)

    @classmethod
    def within(cls, start: float, lo: float, hi: float, profile) -> "ScheduleDrive":
        """The drive of a speed-time table ``profile`` (as for a climber: m/s positive
        upward, pdot = -v) from ``start`` that stops for good where p first reaches ``lo``
        or ``hi`` (m, lo <= start <= hi) and otherwise follows the table for ever (a reel:
        :mod:`.reel`).  Its limits are (lo, hi)."""
        drv = cls(start, start, 0.0, limits=(lo, hi))
        drv._within(float(start), _pieces(_check_table(profile)), lo, hi)
        return drv

    def _within(self, p: float, pieces, lo: float, hi: float) -> None:
        """Append ``pieces`` (t0, v0, dv/dt, jump: :func:`_pieces`; the first at p, m) and stop
        for good where p first reaches ``lo`` or ``hi`` (m)."""
        for n, (t0, v0, slope, jump) in enumerate(pieces):
            rate, accel = (-v0 if v0 else 0.0), (-slope if slope else 0.0)
            self._append(t0, p, rate, accel, jump=jump and t0 > 0.0)
            span = pieces[n + 1][0] - t0 if n + 1 < len(pieces) else math.inf
            hits = [(h, bound) for bound, sense in ((hi, -1.0), (lo, 1.0))
                    if (h := _first_arrival(sense * (p - bound), sense * rate, sense * accel, span)) is not None
                    and (h[0] > 0.0 or sense * rate < 0.0 or (rate == 0.0 and sense * accel < 0.0))]
            if hits:
                (tau, r_hit), bound = min(hits, key=lambda x: x[0][0])
                smooth = abs(r_hit) <= math.sqrt(2.0 * abs(accel) * ARRIVAL_TOL) + 1e-12
                self._append(t0 + tau, bound, 0.0, 0.0, jump=not smooth)
                return
            if math.isinf(span):
                return
            p = p + rate * span + 0.5 * accel * span * span

    def _follow(self, start: float, stop: float, profile) -> None:
        """Segments of the speed-time table, cut where the climber first reaches ``stop``."""
        table = _check_table(profile)
        if stop == start:
            raise ProfileError("a profile needs stop != start")
        pieces = _pieces(table)
        sense = 1.0 if start > stop else -1.0     # +1: upward (p decreasing toward stop)
        p = start
        for n, (t0, v0, slope, jump) in enumerate(pieces):
            rate, accel = (-v0 if v0 else 0.0), (-slope if slope else 0.0)
            self._append(t0, p, rate, accel, jump=jump and t0 > 0.0)
            span = pieces[n + 1][0] - t0 if n + 1 < len(pieces) else math.inf
            hit = _first_arrival(sense * (p - stop), sense * rate, sense * accel, span)
            if hit is not None:
                tau, r_hit = hit
                # a speed that is zero up to the rounding of the table is a smooth arrival
                smooth = abs(r_hit) <= math.sqrt(2.0 * abs(accel) * ARRIVAL_TOL) + 1e-12
                self._append(t0 + tau, stop, 0.0, 0.0, jump=not smooth)
                return
            if math.isinf(span):
                if rate == 0.0 and abs(p - stop) <= ARRIVAL_TOL:
                    return                        # at rest on the stop, to rounding
                where = f"p = {p:.6g} m from t = {t0:.6g} s"
                raise ProfileError(f"the profile never reaches stop = {stop:.6g} m (it rests at {where})"
                                   if rate == 0.0 else
                                   f"the profile moves away from stop = {stop:.6g} m for ever ({where})")
            p = p + rate * span + 0.5 * accel * span * span

    def _seg(self, t: float) -> int:
        return max(bisect_right(self.times, t) - 1, 0)

    def position(self, t: float) -> float:
        k = self._seg(t)
        s = t - self.times[k]
        a = self.accels[k]
        if a == 0.0:                  # the paper's schedules: the linear formula, bit for bit
            return self.points[k] + self.rates[k] * s
        return self.points[k] + self.rates[k] * s + 0.5 * a * s * s

    def positions(self, ts: np.ndarray) -> np.ndarray:
        """position(t) at each of the times ``ts`` (s, ascending float array), m: the same
        arithmetic elementwise, so each equals position(t) bit for bit."""
        k = self._seg(ts[0])
        if k == self._seg(ts[-1]):        # one segment (a run of steps between breakpoints)
            p, r, a, s = self.points[k], self.rates[k], self.accels[k], ts - self.times[k]
            return p + r * s if a == 0.0 else p + r * s + 0.5 * a * s * s
        k = np.maximum(np.searchsorted(self.times, ts, side="right") - 1, 0)
        s = ts - np.take(self.times, k)
        p, r, a = np.take(self.points, k), np.take(self.rates, k), np.take(self.accels, k)
        return np.where(a == 0.0, p + r * s, p + r * s + 0.5 * a * s * s)

    def rate(self, t: float) -> float:
        """dp/dt just after t, m/s."""
        k = self._seg(t)
        a = self.accels[k]
        return self.rates[k] if a == 0.0 else self.rates[k] + a * (t - self.times[k])

    def max_speed(self, t0: float, t1: float) -> float:
        """The largest |dp/dt| over [t0, t1], m/s (the rate is linear between breakpoints)."""
        best = 0.0
        for k in range(self._seg(t0), self._seg(t1) + 1):
            a = max(t0, self.times[k])
            b = min(t1, self.times[k + 1]) if k + 1 < len(self.times) else t1
            for t in (a, b):
                best = max(best, abs(self.rates[k] + self.accels[k] * (t - self.times[k])))
        return best

    def breakpoints(self) -> list[float]:
        """Times where p(t) is not smooth (the step lands on each)."""
        return self.times[1:]

    def speed_jumps(self) -> list[float]:
        """Breakpoints where the speed jumps (an impulse: the integrator restarts there)."""
        return [t for t, j in zip(self.times[1:], self.jumps[1:]) if j]

    def arrival(self) -> float:
        """Time from which the climber rests for ever, s (0 for one that never moves)."""
        k = len(self.times) - 1
        while k > 0 and self.rates[k] == 0.0 and self.accels[k] == 0.0:
            k -= 1
        if self.rates[k] == 0.0 and self.accels[k] == 0.0:
            return 0.0
        return self.times[k + 1] if k + 1 < len(self.times) else math.inf

    def extent(self) -> tuple[float, float]:
        """Smallest and largest p of the whole trajectory, m."""
        ps = list(self.points)
        for k in range(len(self.times)):
            a, r = self.accels[k], self.rates[k]
            end = self.times[k + 1] - self.times[k] if k + 1 < len(self.times) else math.inf
            if a != 0.0 and 0.0 < -r / a < end:       # a turning point inside the segment
                s = -r / a
                ps.append(self.points[k] + r * s + 0.5 * a * s * s)
            elif not math.isfinite(end) and (r != 0.0 or a != 0.0):
                ps.append(math.copysign(math.inf, r if r != 0.0 else a))
        return min(ps), max(ps)

    def set_speed(self, t: float, speed: float, limits: tuple[float, float] | None = None) -> float | None:
        """From time t on, move at ``speed`` (m/s, positive upward) until a limit: of the
        drive's ``limits``, or of ``limits`` (lo, hi in m) where given (a reel's end, which
        also keeps off its tether's climbers: :meth:`pse_taichi.Simulation.reel_limits`).

        Returns the time at which the limit is reached, or None.
        """
        if not math.isfinite(speed):
            raise ValueError(f"climber speed must be finite, got {speed!r}")
        p0 = self.position(t)
        r0 = self.rate(t)
        k = self._seg(t)
        for a in (self.times, self.points, self.rates, self.accels, self.jumps):
            del a[k + 1:]
        rate = -float(speed)
        lo, hi = self.limits if limits is None else limits
        if (rate < 0 and p0 <= lo) or (rate > 0 and p0 >= hi):
            rate = 0.0
        if rate == r0 and self.accels[-1] == 0.0:
            return None
        self._append(t, p0, rate, 0.0, jump=rate != r0)
        if rate == 0.0:
            return None
        target = lo if rate < 0 else hi
        t_hit = t + (target - p0) / rate
        if math.isfinite(t_hit):
            self._append(t_hit, target, 0.0)
            return t_hit
        return None

    def ramp_to(self, t: float, duration: float, speed: float, limits: tuple[float, float] | None = None) -> None:
        """From time t on, change the speed linearly to ``speed`` (m/s, positive upward) over
        ``duration`` s and hold it, stopping for good at a limit: of the drive's ``limits``,
        or of ``limits`` (lo, hi in m) where given.  The speed stays continuous at t (only
        the acceleration jumps there and at t + duration: no impulse), unless the drive
        stands at a limit and the new speed leads past it (then it stays at rest)."""
        if not (math.isfinite(speed) and duration > 0.0 and math.isfinite(duration)):
            raise ValueError(f"ramp_to: speed {speed!r} m/s and duration {duration!r} s must be finite, "
                             "the duration > 0")
        p0, v0 = self.position(t), -self.rate(t)
        k = self._seg(t)
        for a in (self.times, self.points, self.rates, self.accels, self.jumps):
            del a[k + 1:]
        lo, hi = self.limits if limits is None else limits
        self._within(p0, [(t, v0, (float(speed) - v0) / duration, False), (t + duration, float(speed), 0.0, False)],
                     lo, hi)

    def state(self) -> tuple:
        return (list(self.times), list(self.points), list(self.rates), self.limits, list(self.accels),
                list(self.jumps))

    def restore(self, s: tuple) -> None:
        self.times, self.points, self.rates = list(s[0]), list(s[1]), list(s[2])
        self.limits = s[3]
        self.accels = list(s[4]) if len(s) > 4 else [0.0] * len(self.times)
        self.jumps = list(s[5]) if len(s) > 5 else [k > 0 for k in range(len(self.times))]


def _check_table(profile) -> list[tuple[float, float]]:
    """The table as (t, v) floats; times >= 0, non-decreasing, at most two per instant."""
    try:
        table = [(float(t), float(v)) for t, v in profile]
    except (TypeError, ValueError):
        raise ProfileError("profile must be a list of [t, v] pairs (s, m/s)") from None
    if not table:
        raise ProfileError("profile must have at least one [t, v] point")
    for k, (t, v) in enumerate(table):
        if not (math.isfinite(t) and math.isfinite(v)):
            raise ProfileError(f"profile point {k + 1} = [{t}, {v}]: must be finite")
        if t < 0:
            raise ProfileError(f"profile point {k + 1}: time {t} s must be >= 0")
        if k and t < table[k - 1][0]:
            raise ProfileError(f"profile point {k + 1}: times must not decrease ({table[k - 1][0]} then {t} s)")
        if k >= 2 and t == table[k - 2][0]:
            raise ProfileError(f"profile: more than two points at t = {t} s")
    return table


def _pieces(table: list[tuple[float, float]]) -> list[tuple[float, float, float, bool]]:
    """The segments (t0, v0, dv/dt, the speed jumps at t0) of a checked speed-time table:
    at rest before its first point, linear between the points, held after the last."""
    pieces = []
    if table[0][0] > 0.0:
        pieces.append((0.0, 0.0, 0.0, False))  # at rest before the table
    for k, (t, v) in enumerate(table):
        before = table[k - 1][1] if k and table[k - 1][0] == t else (0.0 if k == 0 else None)
        jump = before is not None and before != v
        if k + 1 == len(table):
            pieces.append((t, v, 0.0, jump))
        elif table[k + 1][0] > t:
            pieces.append((t, v, (table[k + 1][1] - v) / (table[k + 1][0] - t), jump))
    return pieces


def _first_arrival(d0: float, r: float, a: float, span: float):
    """First tau in [0, span] where d(tau) = d0 + r tau + a tau^2 / 2 reaches 0 (d0 > 0:
    the distance still to go), with d's rate there; None if it does not."""
    if d0 <= 0.0:
        return 0.0, r
    if a == 0.0:
        if r < 0.0:
            tau = -d0 / r
            return (tau, r) if tau <= span else None
        return None
    disc = r * r - 2.0 * a * d0
    if disc < 0.0:
        return None
    sq = math.sqrt(disc)
    # the two roots without cancellation; the smaller non-negative one
    qq = -(r + math.copysign(sq, r)) if r != 0.0 else sq
    roots = sorted(x for x in ((qq / a) if qq != 0.0 else math.inf, (2.0 * d0 / qq) if qq != 0.0 else math.inf)
                   if x >= 0.0)
    for tau in roots:
        if tau <= span:
            return tau, r + a * tau
    return None


def trapezoid(start: float, stop: float, speed: float, accel: float, delay: float = 0.0,
              decel: float | None = None) -> list[list[float]]:
    """The speed-time table of a transfer from ``start`` to ``stop`` (m) that leaves at
    ``delay`` (s), accelerates at ``accel`` (m/s^2) to the cruise ``speed`` (m/s, positive
    upward) and decelerates at ``decel`` (default ``accel``) to rest at ``stop``; where the
    distance is too short to reach the cruise speed, a triangle with the highest speed
    that stops there."""
    decel = accel if decel is None else decel
    if not (accel > 0 and decel > 0):
        raise ProfileError(f"accelerations must be > 0, got {accel} and {decel} m/s^2")
    dist = abs(stop - start)
    if speed == 0.0 or dist == 0.0:
        return [[0.0, 0.0]]
    v = abs(speed)
    need = 0.5 * v * v * (1.0 / accel + 1.0 / decel)
    if need > dist:
        v = math.sqrt(2.0 * dist * accel * decel / (accel + decel))
    s = math.copysign(1.0, speed)
    t1 = delay + v / accel
    t2 = t1 + (dist - 0.5 * v * v * (1.0 / accel + 1.0 / decel)) / v
    rows = [[delay, 0.0], [t1, s * v]]
    if t2 > t1:
        rows.append([t2, s * v])
    rows.append([t2 + v / decel, 0.0])
    return rows


def gap_extrema(lower: "ScheduleDrive", upper: "ScheduleDrive") -> list[tuple[float, float]]:
    """(t, p_upper - p_lower) at every time the gap between two drives can be extremal
    (their breakpoints and the turning points of the piecewise-quadratic gap), m."""
    times = sorted({0.0, *lower.times, *upper.times})
    cand = set(times)
    ends = times[1:] + [times[-1] + 1.0]
    for ta, tb in zip(times, ends):
        r0 = upper.rate(ta) - lower.rate(ta)
        k1, k2 = upper._seg(ta), lower._seg(ta)
        a = upper.accels[k1] - lower.accels[k2]
        if a != 0.0 and ta < ta - r0 / a < tb:
            cand.add(ta - r0 / a)
    cand.add(times[-1] + 1.0)
    return [(t, upper.position(t) - lower.position(t)) for t in sorted(cand)]
