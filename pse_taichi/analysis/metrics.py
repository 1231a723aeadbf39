"""Measures of a run that a climber schedule is judged by (SPEC 8).

- :func:`residual_libration`: the amplitude each libration line is left with when the
  transfer ends, ``A_i = sqrt(alpha_i^2 + (alpha_i_dot / (sqrt(3) Omega))^2)`` (small-angle
  in-plane libration of a rigid dumbbell in a circular orbit, frequency sqrt(3) Omega),
  evaluated "at arrival", the moment the last climber stops (:func:`arrival_time`);
  :func:`residual_or_nan` gives NaN where the run does not reach the arrival;
- :func:`min_separation`: the closest approach of two tethers (NaN for one tether);
- :func:`slack_fraction`: the share of output rows in which an end element of some
  tether is slack (tension 0), the trace of the slack/taut bouncing an impulsive start
  leaves in an undamped tether.

alpha_dot comes from the output rows (:func:`numpy.gradient`: centred differences,
second order on uneven rows); at 10 s rows the error of that difference is ~(Omega_l h)^2 / 6
~ 2e-7 of the slow libration (Omega_l = sqrt(3) Omega ~ 1.2e-4 rad/s), but a fast
oscillation of the climber node in alpha enters alpha_dot with its own frequency, so A_i
of a line whose climber still swings carries that swing too.  Units: rad, s.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..core.drives import ScheduleDrive
from ..scenario import Scenario

if TYPE_CHECKING:   # the measures take a Result; importing the simulator would load Taichi
    from ..simulation import Result


def arrival_time(scenario: Scenario) -> float:
    """The moment the last climber stops for good (its schedule's end), s; 0 when none moves."""
    return max((ScheduleDrive(c.start, c.stop, c.speed, c.delay, profile=c.profile).arrival()
                for c in scenario.climbers()), default=0.0)


def departure_time(scenario: Scenario) -> float:
    """The moment the first climber starts moving, s (inf when none moves)."""
    out = math.inf
    for c in scenario.climbers():
        d = ScheduleDrive(c.start, c.stop, c.speed, c.delay, profile=c.profile)
        moving = [t for k, t in enumerate(d.times) if d.rates[k] != 0.0 or d.accels[k] != 0.0]
        if moving:
            out = min(out, moving[0])
    return out


def libration_amplitude(time: np.ndarray, alpha: np.ndarray, omega: float) -> tuple[np.ndarray, np.ndarray]:
    """(A, alpha_dot) at each of ``time`` (s) for one line's ``alpha`` (rad), with the
    orbital rate ``omega`` (rad/s): A = sqrt(alpha^2 + (alpha_dot / (sqrt(3) omega))^2)."""
    time, alpha = np.asarray(time, float), np.asarray(alpha, float)
    if len(time) < 3:
        raise ValueError("the libration rate needs at least three output rows")
    rate = np.gradient(alpha, time)
    return np.hypot(alpha, rate / (math.sqrt(3.0) * omega)), rate


def residual_libration(result: Result, at: float | None = None) -> dict[str, float]:
    """A_i of every libration line at time ``at`` (default: the arrival of the last
    climber), rad, by line name; alpha and alpha_dot are interpolated linearly between
    the output rows around it.  The run must reach at least one row past ``at``."""
    t_arr = arrival_time(result.scenario) if at is None else at
    if not result.time[0] <= t_arr <= result.time[-1]:
        raise ValueError(f"the run ends at {result.time[-1]:g} s, before the arrival at {t_arr:g} s")
    omega = result.stats["omega0"]
    out = {}
    for n in result.names:
        if ".alpha[" in n:
            _a, rate = libration_amplitude(result.time, result[n], omega)
            a = float(np.interp(t_arr, result.time, result[n]))
            r = float(np.interp(t_arr, result.time, rate))
            out[n] = math.hypot(a, r / (math.sqrt(3.0) * omega))
    return out


def residual_or_nan(result: Result, at: float | None = None) -> dict[str, float]:
    """:func:`residual_libration` (rad, by line name), with NaN for every line where it
    has no value: ``at`` (default: the arrival) is not finite (a climber never stops), or
    the run's rows do not reach it (it ended, at a contact or a failure, before the
    arrival), or the run has fewer than three rows."""
    t_arr = arrival_time(result.scenario) if at is None else at
    if math.isfinite(t_arr) and len(result.time) >= 3 and result.time[0] <= t_arr <= result.time[-1]:
        return residual_libration(result, t_arr)
    return {n: math.nan for n in result.names if ".alpha[" in n}


def finite_min(values) -> float:
    """The smallest finite value of ``values``, NaN if there is none (``numpy.nanmin``
    without its warning for an all-NaN array)."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    return float(v.min()) if v.size else math.nan


def min_separation(result: Result) -> float:
    """The smallest distance between two tethers over the run's rows, m; NaN where there is
    none (a single tether)."""
    sep = result.series.get("separation_min")
    return finite_min(sep) if sep is not None else math.nan


def slack_fraction(result: Result) -> float:
    """Share of output rows (after the first) in which the top or bottom element of any
    tether carries no tension."""
    names = [n for n in result.names if n.endswith((".tension_top", ".tension_bottom"))]
    ten = np.array([result[n][1:] for n in names])
    return float(np.mean(np.any(ten <= 0.0, axis=0))) if ten.size else math.nan
