"""Climber drives: the prescribed material coordinate p_c(t) of a moving node (constraint C1).

A drive is a piecewise-linear trajectory in time.  The scenario schedule (rest, move at
constant speed from ``start`` to ``stop`` after ``delay``, rest) and a speed given step by
step (the FMU input) are the same object: :meth:`ScheduleDrive.set_speed` cuts the
trajectory at the current time and continues it at the new speed, stopping at the
drive's limits.  Units: p in m, t in s, speed in m/s positive upward (pdot = -speed).
"""
from __future__ import annotations

import math
from bisect import bisect_right


class ScheduleDrive:
    """p(t) through breakpoints (t_k, p_k) with slope ``rates[k]`` after t_k."""

    def __init__(self, start: float, stop: float, speed: float, delay: float = 0.0,
                 limits: tuple[float, float] = (-math.inf, math.inf)):
        self.limits = limits
        self.times = [0.0]
        self.points = [float(start)]
        self.rates = [0.0]
        if speed != 0.0 and stop != start:
            duration = abs(stop - start) / abs(speed)
            self._append(delay, start, -speed)
            self._append(delay + duration, stop, 0.0)

    def _append(self, t, p, rate):
        if t <= self.times[-1]:
            self.times[-1], self.points[-1], self.rates[-1] = t, p, rate
        else:
            self.times.append(t)
            self.points.append(p)
            self.rates.append(rate)

    def _seg(self, t: float) -> int:
        return max(bisect_right(self.times, t) - 1, 0)

    def position(self, t: float) -> float:
        k = self._seg(t)
        return self.points[k] + self.rates[k] * (t - self.times[k])

    def rate(self, t: float) -> float:
        """dp/dt just after t, m/s."""
        return self.rates[self._seg(t)]

    def breakpoints(self) -> list[float]:
        """Times where p(t) has a kink (the integrator restarts its history there)."""
        return self.times[1:]

    def set_speed(self, t: float, speed: float) -> float | None:
        """From time t on, move at ``speed`` (m/s, positive upward) until a limit.

        Returns the time at which the limit is reached, or None.
        """
        if not math.isfinite(speed):
            raise ValueError(f"climber speed must be finite, got {speed!r}")
        p0 = self.position(t)
        k = self._seg(t)
        del self.times[k + 1:], self.points[k + 1:], self.rates[k + 1:]
        rate = -float(speed)
        lo, hi = self.limits
        if (rate < 0 and p0 <= lo) or (rate > 0 and p0 >= hi):
            rate = 0.0
        if rate == self.rates[-1]:
            return None
        self._append(t, p0, rate)
        if rate == 0.0:
            return None
        target = lo if rate < 0 else hi
        t_hit = t + (target - p0) / rate
        if math.isfinite(t_hit):
            self._append(t_hit, target, 0.0)
            return t_hit
        return None

    def state(self) -> tuple:
        return (list(self.times), list(self.points), list(self.rates), self.limits)

    def restore(self, s: tuple) -> None:
        self.times, self.points, self.rates = list(s[0]), list(s[1]), list(s[2])
        self.limits = s[3]
