"""Measures of a run that a climber schedule is judged by (SPEC 8).

- :func:`residual_libration`: the amplitude of the tether's rigid-body in-plane
  libration when the transfer ends, per tether from its chord pitch (the angle of the
  line main satellite - sub-satellite, output ``tether[j].pitch``):
  ``A = sqrt(theta^2 + (theta_dot / (sqrt(3) Omega))^2)`` (small-angle in-plane
  libration of a rigid dumbbell in a circular orbit, frequency sqrt(3) Omega), evaluated
  "at arrival", the moment the last climber stops (:func:`arrival_time`), or a reel after it
  (:func:`settle_time`: every drive at rest);
  :func:`climber_residual_libration` is the same formula on the climbers' libration lines
  (``tether[j].alpha[i]``), which also carry the climbers' faster swing between the
  satellites; :func:`residual_or_nan` gives NaN where the run does not reach the arrival;
- :func:`climber_swing`: how far each climber swings off its tether's chord after the
  arrival, m (:func:`swing_or_nan`: NaN where the run does not reach it);
- :func:`min_separation`: the closest approach of two tethers (NaN for one tether);
- :func:`slack_fraction`: the share of output rows in which an end element of some
  tether is slack (tension 0), the trace of the slack/taut bouncing an impulsive start
  leaves in an undamped tether;
- :func:`contact_probability_interval` and :func:`contact_probability_bound`: what k
  contacts in n runs of a chaotic case say of the probability of a contact (Clopper and
  Pearson's exact binomial bounds: a chaotic run is a sample).

theta_dot comes from the output rows (:func:`numpy.gradient`: centred differences,
second order on uneven rows); at 10 s rows the error of that difference is ~(Omega_l h)^2 / 6
~ 2e-7 of the slow libration (Omega_l = sqrt(3) Omega ~ 1.2e-4 rad/s).  A climber's swing
about the chord (period ~6000 s with the climber 100 km from a satellite) moves the
chord little (the climber's mass against the satellites'), but moves the climber's own
lines by its offset over their length, and enters their alpha_dot with its own frequency:
A of a line whose climber still swings carries that swing too, weighted by the frequency
ratio (~8).  Units: rad, s, m.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..core.drives import ScheduleDrive
from ..core.observables import chord_offsets
from ..outputs import of_kind
from ..scenario import Scenario

if TYPE_CHECKING:   # the measures take a Result; importing the simulator would load Taichi
    from ..simulation import Result


def arrival_time(scenario: Scenario) -> float:
    """The moment the last climber stops for good (its schedule's end), s; 0 when none moves."""
    return max((ScheduleDrive(c.start, c.stop, c.speed, c.delay, profile=c.profile).arrival()
                for c in scenario.climbers()), default=0.0)


def settle_time(scenario: Scenario) -> float:
    """The moment every drive is at rest for good, s: the last climber's arrival, or the
    last point of a reel's profile where that is later (inf for a reel whose profile ends
    at a rate other than 0: it moves until a limit stops it), or the end of a libration
    control's ramp down (``control_until + ramp_down``).  The residual libration is
    measured there."""
    out = arrival_time(scenario)
    for r in scenario.reel:
        if r.control != "none":
            out = max(out, r.control_until + r.ramp_down)
            continue
        (t, rate) = r.profile[-1]
        out = max(out, t if rate == 0.0 else math.inf)
    return out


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


def chord_names(result: Result) -> list[str]:
    """The chord pitch outputs of a result (``tether[j].pitch``, one per tether)."""
    return of_kind(result.names, "pitch")


def climber_line_names(result: Result) -> list[str]:
    """The in-plane angles of the libration lines of a result (``tether[j].alpha[i]``)."""
    return of_kind(result.names, "alpha")


def _arrival(result: Result, at: float | None) -> float:
    """``at``, or where it is None the arrival of the last climber, or the end of a
    reel's motion if later (:func:`settle_time`), s."""
    return settle_time(result.scenario) if at is None else at


def _reaches(result: Result, t: float) -> bool:
    """Whether ``t`` is finite and within the run's rows, and the run has three of them."""
    return math.isfinite(t) and len(result.time) >= 3 and result.time[0] <= t <= result.time[-1]


def residual_libration(result: Result, at: float | None = None, names: list[str] | None = None) -> dict[str, float]:
    """The residual libration A (rad) of each tether's chord at time ``at`` (default:
    :func:`settle_time`: the arrival of the last climber, or the end of a reel's motion
    if later), by the name of its pitch output; ``names`` other
    in-plane angle outputs instead (:func:`climber_residual_libration`).  The angle and
    its rate are interpolated linearly between the output rows around ``at``.  The run
    must reach at least one row past ``at``."""
    t_arr = _arrival(result, at)
    if not result.time[0] <= t_arr <= result.time[-1]:
        raise ValueError(f"the run ends at {result.time[-1]:g} s, before the arrival at {t_arr:g} s")
    omega = result.stats["omega0"]
    out = {}
    for n in chord_names(result) if names is None else names:
        _a, rate = libration_amplitude(result.time, result[n], omega)
        a = float(np.interp(t_arr, result.time, result[n]))
        r = float(np.interp(t_arr, result.time, rate))
        out[n] = math.hypot(a, r / (math.sqrt(3.0) * omega))
    return out


def climber_residual_libration(result: Result, at: float | None = None) -> dict[str, float]:
    """:func:`residual_libration` of every libration line (the climbers' lines, alpha),
    rad, by line name: the rigid-body libration plus the climbers' swing about the chord
    weighted by its frequency ratio (module doc)."""
    return residual_libration(result, at, climber_line_names(result))


def residual_or_nan(result: Result, at: float | None = None, names: list[str] | None = None) -> dict[str, float]:
    """:func:`residual_libration` (rad, by name: the chords, or ``names``), with NaN for
    each where it has no value: ``at`` (default: the arrival) is not finite (a climber
    never stops), or the run's rows do not reach it (it ended, at a contact or a failure,
    before the arrival), or the run has fewer than three rows."""
    t_arr = _arrival(result, at)
    if _reaches(result, t_arr):
        return residual_libration(result, t_arr, names)
    return {n: math.nan for n in (chord_names(result) if names is None else names)}


def climber_swing(result: Result, at: float | None = None) -> dict[str, float]:
    """How far each climber swings off its tether's chord after time ``at`` (default: the
    arrival of the last climber), m, by ``tether[j].climber[k]``.

    The swing of a climber is the largest distance of the climber from the straight
    line through its tether's main satellite and sub-satellite (the chord) over the
    output rows at or after ``at`` (the result's state snapshots; distances in 3-D, so
    an out-of-plane swing counts too).  A climber at rest on a straight tether sits on
    the chord: 0.  For a climber swinging about the chord with amplitude a, this is a
    when the rows after ``at`` span at least half a swing period (~3000 s for a preset's
    climber 100 km from a satellite) and at most a over a shorter span: run that long
    past the arrival to measure the amplitude.  Raises ValueError when no row is at or
    after ``at``."""
    t0 = _arrival(result, at)
    snap = result.snapshots
    times = np.asarray(snap["snap_time"], float)
    rows = np.flatnonzero(times >= t0)
    if not math.isfinite(t0) or not len(rows):
        last = float(times[-1]) if len(times) else math.nan
        raise ValueError(f"the run's rows end at {last:g} s, before {t0:g} s")
    o = snap["snap_offsets"]
    peak: list[np.ndarray] | None = None
    for k in rows:
        sl = slice(int(o[k]), int(o[k + 1]))
        offs = chord_offsets(snap["node_tether"][sl], snap["node_r"][sl], snap["node_mass"][sl])
        peak = offs if peak is None else [np.maximum(a, b) for a, b in zip(peak, offs)]
    return {f"tether[{j}].climber[{k}]": float(d) for j, per in enumerate(peak, start=1)
            for k, d in enumerate(per, start=1)}


def swing_or_nan(result: Result, at: float | None = None) -> float:
    """The largest :func:`climber_swing` of any climber, m; NaN where the run has no row at
    or after ``at`` (default: the arrival; not finite where a climber never stops) or
    no climber."""
    t0 = _arrival(result, at)
    times = result.snapshots["snap_time"]
    if not (math.isfinite(t0) and len(times) and times[-1] >= t0):
        return math.nan
    return max(climber_swing(result, t0).values(), default=math.nan)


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


def contact_probability_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """The two-sided Clopper-Pearson interval (lo, hi) of the probability of a contact
    after k contacts in n independent runs: each bound excludes (1 - confidence) / 2."""
    _check_counts(k, n, confidence)
    from scipy.stats import beta

    a = (1.0 - confidence) / 2.0
    lo = 0.0 if k == 0 else float(beta.ppf(a, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1.0 - a, k + 1, n - k))
    return lo, hi


def contact_probability_bound(k: int, n: int, confidence: float = 0.95) -> float:
    """The one-sided Clopper-Pearson upper bound of the probability of a contact after k
    contacts in n independent runs: a probability above it would have given k or fewer
    contacts with a chance below 1 - confidence (k = 0: 1 - (1 - confidence)^(1/n), about
    3/n at 95 %)."""
    _check_counts(k, n, confidence)
    from scipy.stats import beta

    return 1.0 if k == n else float(beta.ppf(confidence, k + 1, n - k))


def _check_counts(k: int, n: int, confidence: float) -> None:
    if not (isinstance(k, (int, np.integer)) and isinstance(n, (int, np.integer)) and 0 <= k <= n and n >= 1):
        raise ValueError(f"contacts k = {k!r} of n = {n!r} runs: need whole numbers 0 <= k <= n, n >= 1")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence {confidence!r}: must lie strictly between 0 and 1")
