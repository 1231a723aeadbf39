"""Climber and reel schedule design (``pse design``): search the schedules within bounds
for the objectives and constraints the user names, with SciPy's differential evolution
(or Optuna's CMA-ES or TPE, :mod:`pse_taichi.analysis.design_search`).

**Schedule** of climber k (:func:`schedule_table`): leave at ``delay`` (s), speed up at
``accel`` (m/s^2; none: an instantaneous start, the paper's case) to the cruise ``speed``
(m/s, its sign from the direction start -> stop), and slow down at the same rate to rest at
``stop`` (at ``decel`` if given); optionally, after cruising ``reverse_at`` seconds, slow down to ``-reverse_speed``
(m/s, back toward the start; 0: a pause; negative: a slower stretch forward), hold it for ``reverse_for`` seconds and speed up
to the cruise speed again.  Each of these is fixed (``--fix``) or searched within bounds
(``--vary``); the schedule becomes the climber's ``profile`` table.

**Schedule** of reel r (:func:`reel_schedule_table`, parameters ``reel.R.NAME``): from
``delay`` (s) move the free length from L to L + ``length`` (m, signed) at ``out_rate``
(m/s), rest ``hold`` s, then at ``in_rate`` (m/s) to L + ``length2`` (m, 0: none), rest
``hold2`` s, and back to L; each leg ramps its rate up and down in ``ramp`` s.  A
candidate whose free length would reach the reel's ``min_length``/``max_length`` (where
the reel stops for good) cannot be built; a reel may go on after the climbers' arrival,
and the residual is then measured where it stops.  The schedule becomes the reel's
``profile``.

**Judging a candidate**: the scenario with the candidate's profiles runs to the arrival
of the last climber, or the end of a reel's motion if later
(:func:`~pse_taichi.analysis.metrics.settle_time`), plus two output rows (plus :data:`SWING_WINDOW` where ``swing`` is an
objective, so that the climbers' swing is seen over a whole period; every measure then
covers that window), over ``members`` runs whose first climber's node is nudged by
``eps`` metres (:func:`pse_taichi.analysis.ensemble.nudges`; member 0 un-nudged), at the
design step; a candidate that passes there is rechecked at half the step
(``half_step``).  With a separation margin the runs take it as their contact distance (a
run that comes closer stops there and counts as a contact).  Its measures are those of
the worst member: contacts (of N), minimum separation, peak |alpha|, the tether's
residual libration at arrival (max over the tethers' chords,
:func:`pse_taichi.analysis.metrics.residual_libration`), the same of the climbers' lines
(max over lines, :func:`~pse_taichi.analysis.metrics.climber_residual_libration`), the
climbers' swing about the chord over the rows after the arrival (m, max over climbers,
:func:`~pse_taichi.analysis.metrics.climber_swing`) and the transfer time (arrival of the
last climber - departure of the first).

**Objectives** (:data:`OBJECTIVES`): ``residual`` the tether's (chord) residual libration,
``climber_residual`` the climbers' lines' residual, ``swing`` the climbers' swing,
``peak`` the peak |alpha|, ``time`` the transfer time.

**Score**: the sum of the named objectives, each divided by its value for the scenario as
given (the baseline, evaluated first), weighted; a candidate that breaks a constraint
(contact, separation < margin, transfer time > limit, a schedule that cannot be built)
scores ``INFEASIBLE`` + the size of its violations instead, so that every feasible
candidate ranks above every infeasible one.

**Parallel evaluation**: every simulation is a task of plain data (the scenario TOML
text, the end time, a nudge): :func:`evaluate_run` of one run, or :func:`evaluate_batch`
of several members of one candidate at one step, stepped together
(:mod:`pse_taichi.analysis.batching`; each member's measures those of its own run),
through the ``workers`` map passed in (``workers(fn, items)`` returning results in order:
the built-in ``map``, a process pool's ``map`` or the Dask runner, ``Runner`` or
``Runner.map``; :func:`run_all`).  Differential
evolution runs with ``updating='deferred'`` so that a generation is one batch.

**Resume**: every candidate is appended to the CSV table as it is judged, with its
parameters in full precision (:class:`pse_taichi.io.ResultTable`); ``resume`` reads them
back (a row cut short by a killed writer left out, a table of other columns refused) and
answers those candidates from the table, so that the same seeded search replays to where
it stopped and goes on.
"""
from __future__ import annotations

import csv
import functools
import itertools
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.drives import ProfileError, trapezoid
from ..io import ResultTable, TableError, read_result_table
from ..scenario import REEL, REEL_CONTROL_KEYS, Scenario, ScenarioError
from .design_search import OPTUNA_SEARCHES, optuna_search
from .ensemble import eps_problem
from .metrics import (arrival_time, climber_line_names, departure_time, min_separation, residual_or_nan,
                      settle_time, swing_or_nan)

PARAMETERS = {   # name: (unit, lower limit allowed)
    "delay": ("s", 0.0),
    "speed": ("m/s", 0.0),
    "accel": ("m/s^2", 0.0),
    "decel": ("m/s^2", 0.0),
    "reverse_at": ("s", 0.0),
    "reverse_for": ("s", 0.0),
    "reverse_speed": ("m/s", -math.inf),
}
POSITIVE = ("speed", "accel", "decel")
# the reel schedule family (:func:`reel_schedule_table`): name: (unit, lower limit allowed)
REEL_PARAMETERS = {
    "delay": ("s", 0.0),
    "ramp": ("s", 0.0),
    "out_rate": ("m/s", 0.0),
    "length": ("m", -math.inf),
    "hold": ("s", 0.0),
    "in_rate": ("m/s", 0.0),
    "length2": ("m", -math.inf),
    "hold2": ("s", 0.0),
}
REEL_POSITIVE = ("out_rate", "in_rate")
# every parameter of a reel's schedule that is neither varied nor fixed takes this value
REEL_DEFAULTS = {"delay": 0.0, "ramp": 0.0, "hold": 0.0, "length2": 0.0, "hold2": 0.0}
# objective name: (its measure, unit)
_OBJECTIVE = {"residual": ("residual", "rad"), "climber_residual": ("climber_residual", "rad"),
              "swing": ("swing", "m"), "peak": ("peak_alpha", "rad"), "time": ("transfer_time", "s")}
OBJECTIVES = tuple(_OBJECTIVE)
INFEASIBLE = 1e3
# pse design --search: SciPy's differential evolution, or one of Optuna's samplers
SEARCHES = ("de", *OPTUNA_SEARCHES)
# s: how long a candidate runs past its arrival where the swing is an objective: a swing
# period of a climber 100 km from a satellite (~5000-6000 s, docs/design.md section 3)
SWING_WINDOW = 6000.0


class DesignError(ValueError):
    """Bad bounds, names or constraints of a design (one line for the command line)."""


# ----------------------------------------------------------------------------- schedules
def schedule_table(start: float, stop: float, speed: float, delay: float = 0.0, accel: float | None = None,
                   reverse_at: float | None = None, reverse_for: float = 0.0,
                   reverse_speed: float = 0.0, decel: float | None = None) -> list[list[float]]:
    """The speed-time table (s, m/s positive upward) of the schedule in the module doc.

    ``speed`` is the cruise speed's magnitude (m/s); ``accel`` None: instantaneous
    changes of speed; ``decel``: the final slow-down's rate (default ``accel``);
    ``reverse_at``: cruise time before the reversal (s).  Raises :class:`ProfileError`
    when the reversal leaves no room for the rest of the transfer.
    """
    dist = abs(stop - start)
    v = abs(speed)
    sense = 1.0 if stop < start else -1.0            # upward: positive speeds
    if v == 0.0 or dist == 0.0:
        raise ProfileError("a schedule needs a cruise speed > 0 and stop != start")
    if reverse_at is None:
        if accel is None:
            return [[delay, sense * v]]
        return trapezoid(start, stop, sense * v, accel, delay, decel)
    r = float(reverse_speed)
    if not -v < r:
        raise ProfileError(f"reverse_speed {r:g} m/s: a slower stretch forward must stay below the cruise speed {v:g} m/s")
    ramp = 0.0 if accel is None else v / accel        # 0 -> v
    stop_ramp = 0.0 if accel is None else v / (decel or accel)
    turn = 0.0 if accel is None else (v + r) / accel  # v -> -r and back
    ramp_d = 0.5 * v * ramp
    turn_d = 0.5 * (v - r) * turn                     # signed distance of one turn (toward stop)
    covered = ramp_d + v * reverse_at + turn_d - r * reverse_for + turn_d + 0.5 * v * stop_ramp
    rest = dist - covered
    if rest < 0.0:
        raise ProfileError(f"the reversal ends {-rest:.6g} m past the stop: nothing is left to cruise")
    t1 = delay + ramp + reverse_at                    # begins to slow down
    t2 = t1 + turn                                    # at -r
    t3 = t2 + reverse_for                             # begins to speed up again
    t4 = t3 + turn                                    # back at v
    t5 = t4 + rest / v                                # begins the final slow-down
    s = sense
    rows = [[delay, 0.0], [delay + ramp, s * v], [t1, s * v], [t2, -s * r], [t3, -s * r], [t4, s * v],
            [t5, s * v], [t5 + stop_ramp, 0.0]]
    if accel is None:
        rows = rows[1:]                                # starts at v, stops hard at `stop`
        rows = rows[:-1] if rows[-1][0] == rows[-2][0] else rows
    return _dedupe(rows)


def _dedupe(rows):
    """Drop repeated points (same time and speed) that zero-length phases leave."""
    out = []
    for t, v in rows:
        if out and out[-1][0] == t and out[-1][1] == v:
            continue
        out.append([float(t), float(v)])
    # at most two points per instant: keep the first and the last
    kept = []
    for k, row in enumerate(out):
        if 0 < k < len(out) - 1 and out[k - 1][0] == row[0] == out[k + 1][0]:
            continue
        kept.append(row)
    return kept


def reel_schedule_table(length: float, out_rate: float, in_rate: float, delay: float = 0.0, hold: float = 0.0,
                        ramp: float = 0.0, length2: float = 0.0, hold2: float = 0.0) -> list[list[float]]:
    """The rate-time table (s, m/s paid out) of a reel that moves the free length from L
    to L + ``length`` (m; > 0 pays out, < 0 reels in) and back to L, optionally by way of
    a second level L + ``length2`` (m; 0: none).

    The first leg starts at ``delay`` (s) and runs at ``out_rate`` (m/s, a magnitude);
    the free length then rests ``hold`` seconds; the legs after it (to the second level,
    where it rests ``hold2`` seconds, and back to L) run at ``in_rate`` (m/s, a magnitude).
    Every leg reaches its rate in ``ramp`` seconds and comes to rest in as many (0: jumps
    of the rate); a leg too short for its ramps at its rate is a triangle of the two ramps
    (its peak rate |distance| / ``ramp``).  The table ends at rest with the free length
    back at L.  Raises :class:`ProfileError` for a zero ``length`` or a rate <= 0."""
    if length == 0.0 or not (out_rate > 0 and in_rate > 0):
        raise ProfileError("a reel schedule needs a length != 0 and rates > 0")
    # (distance, rate, rest after it); a leg of no distance (no second level, or one equal
    # to the first) is left out
    legs = [(length, out_rate, hold), (length2 - length, in_rate, hold2), (-length2, in_rate, 0.0)]
    rows, t = [], float(delay)
    for dist, rate, rest in legs:
        d = abs(dist)
        if d == 0.0:
            t += rest
            continue
        sign = 1.0 if dist > 0 else -1.0
        peak = min(rate, d / ramp) if ramp > 0 else rate
        cruise = d / peak - ramp           # s at the peak rate: the two ramps move peak * ramp
        rows += [[t, 0.0], [t + ramp, sign * peak], [t + ramp + cruise, sign * peak], [t + 2 * ramp + cruise, 0.0]]
        t += 2 * ramp + cruise + rest
    return _dedupe(rows)


# ----------------------------------------------------------------------------- the problem
@dataclass(frozen=True)
class Variable:
    climber: int        # 0-based index of the climber, or of the reel (kind "reel")
    name: str
    lo: float
    hi: float
    kind: str = "climber"

    @property
    def label(self) -> str:
        return f"{self.kind}.{self.climber + 1}.{self.name}"

    @property
    def key(self):
        """Its key in :attr:`Problem.fixed` and the candidate's values: (k, name) for a
        climber's parameter, (("reel", k), name) for a reel's."""
        return _key(self.kind, self.climber, self.name)


def _key(kind: str, k: int, name: str):
    return (k, name) if kind == "climber" else ((kind, k), name)


@dataclass
class Problem:
    """A design problem (plain data; units SI)."""
    scenario_toml: str
    variables: list[Variable]
    fixed: dict = field(default_factory=dict)          # Variable.key -> value
    objectives: dict = field(default_factory=lambda: {"residual": 1.0})  # name -> weight
    max_time: float | None = None                      # s, transfer-time limit
    min_separation: float = 0.0                        # m, margin (contact is always a violation)
    dt: float | None = None                            # s, design step (None: the scenario's)
    half_step: bool = False                            # recheck passing candidates at dt / 2
    members: int = 1
    eps: float = 1e-6                                  # m, nudge of members >= 1
    seed: int = 0
    ties: dict = field(default_factory=dict)           # climber -> the climber whose parameters it shares
    run_dt: float | None = None                        # s, the scenario's own step (best.toml's)
    uncertain: tuple = ()                              # (key, lo, hi): sampled per member >= 1
    quantile: float | None = None                      # a member measure's quantile (None: the worst)
    corners: bool = False                              # the search's members 1..2^d at the box's corners

    def base(self) -> Scenario:
        return Scenario(_loads(self.scenario_toml), "design base")


def _loads(text: str) -> dict:
    from ..scenario import tomllib

    return tomllib.loads(text)


def make_problem(scenario: str, vary: list[str], fix: list[str] | None = None, objectives=None,
                 max_time: float | None = None, min_separation: float = 0.0, dt: float | None = None,
                 half_step: bool = False, members: int = 1, eps: float = 1e-6, seed: int = 0,
                 overrides=None, max_speed: float | None = None, max_accel: float | None = None,
                 tie: list[str] | None = None, uncertain: list[str] | None = None,
                 quantile: float | None = None, corners: bool = False) -> Problem:
    """A checked :class:`Problem` from command-line style text: ``vary`` items
    ``climber.K.NAME=LO:HI``, ``fix`` items ``climber.K.NAME=VALUE``, ``objectives``
    ``NAME`` or ``NAME:WEIGHT``, ``tie`` items ``climber.K=climber.J`` (climber K's schedule
    takes climber J's parameters, on its own start and stop), ``uncertain`` items
    ``KEY=LO:HI`` (a scenario key, or ``schedule.time_scale``: every member >= 1 draws its
    value uniformly from LO..HI, :func:`uncertain_samples`), ``quantile`` in (0, 1) (a
    candidate's measure is that quantile over its members; None: the worst member),
    ``corners`` (the search's members 1..2^d take the 2^d corners of the box of the d
    uncertain values, the members after them draws).
    Raises :class:`DesignError` (bad bounds, names, limits, or constraints no schedule
    within the bounds can meet) or ScenarioError."""
    sc = Scenario.load(scenario).with_overrides(overrides)
    run_dt = sc.solver.dt
    if dt is not None:
        sc = sc.with_overrides({"solver.dt": dt})
    climbers = sc.climbers()
    if not climbers:
        raise DesignError(f"{scenario}: there is no climber to schedule")

    reels = sc.reel

    def target(text, what):
        """(kind, k, name, value text) of a --vary/--fix item."""
        shape = f"climber.K.NAME={'LO:HI' if what == 'vary' else 'VALUE'} or reel.K.NAME=..."
        if "=" not in text:
            raise DesignError(f"--{what} {text!r}: expected {shape}")
        key, val = (s.strip() for s in text.split("=", 1))
        parts = key.split(".")
        if len(parts) != 3 or parts[0] not in ("climber", "reel") or not parts[1].isdigit():
            raise DesignError(f"--{what} {key}: expected {shape}")
        kind, k = parts[0], int(parts[1]) - 1
        count = len(climbers) if kind == "climber" else len(reels)
        if not 0 <= k < count:
            raise DesignError(f"--{what} {key}: there are {count} {kind}s in {scenario}")
        known = (PARAMETERS if kind == "climber" else
                 REEL_CONTROL_KEYS if reels[k].control == "libration" else REEL_PARAMETERS)
        if kind == "reel" and parts[2] in (REEL_PARAMETERS if known is REEL_CONTROL_KEYS
                                            else REEL_CONTROL_KEYS):
            raise DesignError(f"--{what} {key}: reel {k + 1} has control = {reels[k].control!r}; its parameters are "
                              f"{', '.join(known)}")
        if parts[2] not in known:
            raise DesignError(f"--{what} {key}: unknown {'reel ' if kind == 'reel' else ''}schedule parameter {parts[2]!r} "
                              f"(known: {', '.join(known)})")
        return kind, k, parts[2], val

    number = _number

    def limits(kind, name):
        """(unit, floor, strictly positive) of a schedule parameter."""
        if kind == "climber":
            return (*PARAMETERS[name], name in POSITIVE)
        if name in REEL_CONTROL_KEYS:         # a controlled reel's keys: their unit and range the scenario's
            key = REEL[name]
            rng = key.range
            return (key.unit or "", -math.inf if rng is None else rng.lo, rng is not None and rng.lo_open)
        return (*REEL_PARAMETERS[name], name in REEL_POSITIVE)

    variables, seen = [], set()
    for item in vary or []:
        kind, k, name, val = target(item, "vary")
        label = f"{kind}.{k + 1}.{name}"
        if ":" not in val:
            raise DesignError(f"--vary {item}: bounds are LO:HI")
        lo, hi = (number(x, f"--vary {label}") for x in val.split(":", 1))
        unit, floor, positive = limits(kind, name)
        if not lo < hi:
            raise DesignError(f"--vary {label}: lower bound {lo:g} must be below the upper {hi:g} {unit}")
        if lo < floor or (positive and lo <= 0.0):
            raise DesignError(f"--vary {label}: bounds must be {'> 0' if positive else '>= 0'} {unit}, got {lo:g}")
        if name == "length" and lo <= 0.0 <= hi:
            raise DesignError(f"--vary {label}: the bounds {lo:g}:{hi:g} m hold 0 (no reeling); "
                              "give a range of one sign (> 0 pays out first, < 0 reels in first)")
        var = Variable(k, name, lo, hi, kind)
        if var.key in seen:
            raise DesignError(f"--vary {label} given twice")
        seen.add(var.key)
        variables.append(var)
    if not variables:
        raise DesignError("nothing to search: give at least one --vary climber.K.NAME=LO:HI or reel.K.NAME=LO:HI")
    fixed = {}
    for item in fix or []:
        kind, k, name, val = target(item, "fix")
        label = f"{kind}.{k + 1}.{name}"
        if _key(kind, k, name) in seen:
            raise DesignError(f"--fix {label} is also varied")
        x = number(val, f"--fix {label}")
        unit, floor, positive = limits(kind, name)
        if x < floor or (positive and x <= 0) or (name == "length" and x == 0):
            raise DesignError(f"--fix {label}: must be {'> 0' if positive else '!= 0' if name == 'length' else '>= 0'}"
                              f" {unit}, got {x:g}")
        fixed[_key(kind, k, name)] = x
    for r in range(len(reels)):
        mine = {n for kk, n in seen | set(fixed) if kk == ("reel", r) and n in REEL_PARAMETERS}
        missing = [n for n in REEL_PARAMETERS if n not in mine and n not in REEL_DEFAULTS]
        if mine and missing:
            raise DesignError(f"--vary/--fix reel.{r + 1}: its schedule needs {', '.join(missing)} too "
                              f"(vary or fix {', '.join(f'reel.{r + 1}.{n}' for n in missing)})")
    ties = {}
    for item in tie or []:
        ends = [s.strip().split(".") for s in item.split("=", 1)] if "=" in item else []
        if len(ends) != 2 or any(len(e) != 2 or e[0] != "climber" or not e[1].isdigit() for e in ends):
            raise DesignError(f"--tie {item!r}: expected climber.K=climber.J")
        k, j = (int(e[1]) - 1 for e in ends)
        if not (0 <= k < len(climbers) and 0 <= j < len(climbers)) or k == j:
            raise DesignError(f"--tie {item}: two different climbers of the {len(climbers)} are needed")
        ties[k] = j
    for k, j in ties.items():
        if j in ties:
            raise DesignError(f"--tie climber.{k + 1}=climber.{j + 1}: climber {j + 1} is itself tied")
        if any(v.key[0] == k for v in variables) or any(kk == k for kk, _n in fixed):
            raise DesignError(f"--tie climber.{k + 1}: its parameters come from climber {j + 1}; do not vary or fix them")
    given = {v.key for v in variables} | set(fixed)
    for c in climbers:
        src = ties.get(c.index, c.index)
        mine = {n for k, n in given if k == src}
        label = f"climber.{src + 1}"
        if "decel" in mine and "accel" not in mine and _given_accel(sc, c) is None:
            raise DesignError(f"--vary/--fix {label}.decel: the slow-down rate needs a speed-up rate: "
                              f"vary or fix {label}.accel too (the scenario's climber {c.index + 1} has none)")
        for name in ("reverse_for", "reverse_speed"):
            if name in mine and "reverse_at" not in mine:
                raise DesignError(f"--vary/--fix {label}.{name}: a reversal needs its start: "
                                  f"vary or fix {label}.reverse_at too")
    objs = {}
    for item in objectives or ["residual"]:
        name, _, w = item.partition(":")
        if name not in OBJECTIVES:
            raise DesignError(f"--objective {name!r}: known objectives are {', '.join(OBJECTIVES)}")
        weight = number(w, f"--objective {name}") if w else 1.0
        if not weight > 0:
            raise DesignError(f"--objective {name}: the weight must be > 0")
        objs[name] = weight
    if members < 1:
        raise DesignError(f"--members must be >= 1, got {members}")
    unc = _uncertain(sc, uncertain or [], {v.key for v in variables} | set(fixed), number)
    if unc and members < 2:
        raise DesignError("--uncertain: the samples are drawn for members >= 1 (member 1 is the scenario as given): "
                          "give --members 2 or more")
    if corners and not unc:
        raise DesignError("--corners: the corners are those of the --uncertain box: give --uncertain")
    if corners and members < 1 + 2 ** len(unc):
        raise DesignError(f"--corners: the {2 ** len(unc)} corners of {len(unc)} uncertain values and the run as "
                          f"given need --members {1 + 2 ** len(unc)} or more, got {members}")
    if quantile is not None and not 0.0 < quantile < 1.0:
        raise DesignError(f"--robust {quantile:g}: a quantile lies strictly between 0 and 1 (or 'worst')")
    if members > 1 and (problem := eps_problem(eps)):
        raise DesignError(f"--eps {problem}")
    if min_separation < 0:
        raise DesignError(f"--min-separation must be >= 0 m, got {min_separation}")
    t = sc.tether
    if t.count < 2 and min_separation > 0:
        raise DesignError("--min-separation: a single tether has no separation")
    if t.count >= 2 and min_separation >= min(t.spacing_top, t.spacing_bottom):
        raise DesignError(f"--min-separation {min_separation:g} m is infeasible: the tethers start "
                          f"{min(t.spacing_top, t.spacing_bottom):g} m apart")
    # limits: the box must lie inside them
    for v in variables:
        if v.name == "speed" and max_speed is not None and v.hi > max_speed:
            raise DesignError(f"--vary {v.label}: upper bound {v.hi:g} m/s exceeds --max-speed {max_speed:g}")
        if v.name in ("accel", "decel") and max_accel is not None and v.hi > max_accel:
            raise DesignError(f"--vary {v.label}: upper bound {v.hi:g} m/s^2 exceeds --max-accel {max_accel:g}")
    prob = Problem(sc.to_toml(), variables, fixed, objs, max_time, min_separation, dt, half_step, members, eps, seed,
                   ties, run_dt, unc, quantile, corners)
    if max_time is not None:
        fastest = _fastest_transfer(prob, max_speed, max_accel)
        if max_time < fastest:
            raise DesignError(f"--max-time {max_time:g} s is infeasible: within the bounds the shortest transfer "
                              f"takes {fastest:.6g} s")
    return prob


def _number(text, key):
    """``text`` as a finite float; DesignError naming ``key`` otherwise."""
    try:
        x = float(text)
    except ValueError:
        raise DesignError(f"{key}: {text!r} is not a number") from None
    if not math.isfinite(x):
        raise DesignError(f"{key}: must be finite, got {text}")
    return x


def holdout_problem(scenario: str, uncertain: list[str] | None = None, min_separation: float = 0.0,
                    dt: float | None = None, eps: float = 1e-6, seed: int = 0, overrides=None) -> Problem:
    """A :class:`Problem` with nothing to search, for :func:`holdout` of a schedule as it is
    written (a scenario file or preset): the ``uncertain`` items (``KEY=LO:HI``, as for
    :func:`make_problem`), the separation margin (m), the design step (s; None: the
    scenario's), the nudge (m) and the seed whose members count as the search's (the
    held-out ones are another seed's).  Raises DesignError or ScenarioError."""
    sc = Scenario.load(scenario).with_overrides(overrides)
    run_dt = sc.solver.dt
    if dt is not None:
        sc = sc.with_overrides({"solver.dt": dt})
    if not sc.climbers():
        raise DesignError(f"{scenario}: there is no climber to nudge")
    if (problem := eps_problem(eps)):
        raise DesignError(f"--eps {problem}")
    if min_separation < 0:
        raise DesignError(f"--min-separation must be >= 0 m, got {min_separation}")
    unc = _uncertain(sc, uncertain or [], set(), _number)
    return Problem(sc.to_toml(), [], {}, {"residual": 1.0}, None, min_separation, dt, False, 2, eps, seed, {},
                   run_dt, unc, None)


TIME_SCALE = "schedule.time_scale"


def _uncertain(sc: Scenario, items: list[str], designed: set, number) -> tuple:
    """The checked (key, lo, hi) of each ``--uncertain KEY=LO:HI``: both ends must make a
    valid scenario; a schedule parameter that is designed cannot also be uncertain."""
    out, seen = [], set()
    for item in items:
        key, sep, val = (x.strip() for x in item.partition("="))
        if not sep or ":" not in val:
            raise DesignError(f"--uncertain {item!r}: expected KEY=LO:HI (for instance climber.1.mass=1425:1575)")
        lo, hi = (number(x, f"--uncertain {key}") for x in val.split(":", 1))
        if not lo < hi:
            raise DesignError(f"--uncertain {key}: lower bound {lo:g} must be below the upper {hi:g}")
        if key in seen:
            raise DesignError(f"--uncertain {key} given twice")
        seen.add(key)
        parts = key.split(".")
        if key == TIME_SCALE:
            if lo <= 0:
                raise DesignError(f"--uncertain {key}: a time scale must be > 0, got {lo:g}")
        elif len(parts) == 3 and parts[0] == "climber" and parts[1].isdigit() and \
                ((int(parts[1]) - 1, parts[2]) in designed or parts[2] in ("speed", "delay", "accel", "decel",
                                                                             "profile")):
            raise DesignError(f"--uncertain {key}: the climbers' schedule is what is designed; its execution "
                              f"is uncertain through {TIME_SCALE}")
        else:
            for v in (lo, hi):
                try:
                    sc.with_overrides({key: v})
                except ScenarioError as exc:
                    raise DesignError(f"--uncertain {key}={lo:g}:{hi:g}: {exc}") from None
        out.append((key, lo, hi))
    return tuple(out)


def uncertain_samples(prob: Problem, members: int, seed: int, corners: bool = False) -> np.ndarray:
    """(members, len(prob.uncertain)) values, uniform in each (lo, hi), from a stream of
    its own for ``seed`` (not the nudges'): the same for every candidate of a search
    (common random numbers), row 0 unused (member 0 is the scenario as given).
    ``corners``: rows 1..2^d are the corners of the box instead (the first value's bound
    changing slowest), the rows after them the stream's draws."""
    rng = np.random.default_rng([seed, 0x5EED])
    lo = np.array([u[1] for u in prob.uncertain], float)
    hi = np.array([u[2] for u in prob.uncertain], float)
    out = lo + (hi - lo) * rng.random((members, len(prob.uncertain)))
    if corners:
        box = np.array(list(itertools.product(*zip(lo, hi))))[:max(members - 1, 0)]
        out[1:1 + len(box)] = box
    return out


def time_scaled(sc: Scenario, scale: float) -> Scenario:
    """``sc`` with every climber's motion ``scale`` times slower (> 1) or faster: its
    position at time t is the original's at t / scale (a profile's times times scale and
    its speeds over it; a trapezoid's speed, delay and rates likewise)."""
    over = {}
    for n, c in enumerate(sc.climber, start=1):
        if c.profile is not None:
            over[f"climber.{n}.profile"] = [[t * scale, v / scale] for t, v in c.profile]
            continue
        over[f"climber.{n}.speed"] = c.speed / scale
        over[f"climber.{n}.delay"] = c.delay * scale
        for k, rate in (("accel", c.accel), ("decel", c.decel)):
            if rate is not None:
                over[f"climber.{n}.{k}"] = rate / scale ** 2
    return sc.with_overrides(over)


def with_uncertain(sc: Scenario, values: dict) -> Scenario:
    """``sc`` with uncertain values (key -> value): scenario keys set, and
    ``schedule.time_scale`` the climbers' schedule that much slower or faster
    (:func:`time_scaled`)."""
    over = {key: float(v) for key, v in values.items() if key != TIME_SCALE}
    out = sc.with_overrides(over) if over else sc
    return time_scaled(out, float(values[TIME_SCALE])) if TIME_SCALE in values else out


def _member_scenario(prob: Problem, sc: Scenario, sample) -> Scenario:
    """The candidate ``sc`` as one member runs it: with its sampled uncertain values."""
    if sample is None or not prob.uncertain:
        return sc
    return with_uncertain(sc, {key: v for (key, _lo, _hi), v in zip(prob.uncertain, sample)})


def search_members(prob: Problem) -> list[tuple]:
    """The (nudge, sample) of each member of the search: member 0 as given, the others
    nudged (:func:`~pse_taichi.analysis.ensemble.nudges` of ``prob.seed``) and, with
    uncertain parameters, sampled (:func:`uncertain_samples` of ``prob.seed``)."""
    return _members(prob, prob.members, prob.seed, held_out=False)


def _members(prob: Problem, n: int, seed: int, held_out: bool) -> list[tuple]:
    from .ensemble import nudges

    k0 = 1 if held_out else 0          # held out: no member as given (the search ran it)
    disp = nudges(n + k0, prob.eps if prob.eps > 0 else 1e-6, seed)
    samples = (uncertain_samples(prob, n + k0, seed, corners=prob.corners and not held_out)
               if prob.uncertain else None)
    return [(None, None) if k == 0 else ([float(v) for v in disp[k]], None if samples is None else samples[k])
            for k in range(k0, n + k0)]


def _fastest_transfer(prob: Problem, max_speed, max_accel) -> float:
    """A lower bound of the transfer time within the bounds (each climber alone at its
    highest speed and acceleration, no reversal), s."""
    base = prob.base()
    hi = {v.key: v.hi for v in prob.variables}
    out = 0.0
    for c in base.climbers():
        if c.start == c.stop:
            continue
        v = hi.get((c.index, "speed"), prob.fixed.get((c.index, "speed"), abs(c.speed)))
        if max_speed is not None:
            v = min(v, max_speed)
        a = hi.get((c.index, "accel"), prob.fixed.get((c.index, "accel"), c.profile and _table_accel(c.profile)))
        d = hi.get((c.index, "decel"), prob.fixed.get((c.index, "decel"), a))
        if v <= 0:
            continue
        dist = abs(c.stop - c.start)
        t = dist / v + (0.5 * v / a if a else 0.0) + (0.5 * v / d if d else 0.0)
        out = max(out, t)
    return out


def _table_accel(table) -> float | None:
    rates = [abs(v1 - v0) / (t1 - t0) for (t0, v0), (t1, v1) in zip(table, table[1:]) if t1 > t0]
    return max(rates) if rates else None


def candidate_scenario(prob: Problem, x) -> Scenario:
    """The base scenario with the candidate ``x`` (one value per variable) as profiles.
    Raises ProfileError / ScenarioError for a schedule that cannot be built."""
    base = prob.base()
    vals = dict(prob.fixed)
    vals.update({v.key: float(xi) for v, xi in zip(prob.variables, x)})
    over = {}
    for c in base.climbers():
        src = prob.ties.get(c.index, c.index)
        mine = {n: vals[(src, n)] for n in PARAMETERS if (src, n) in vals}
        if not mine:
            continue
        accel = mine.get("accel", _given_accel(base, c))
        if accel is None and "decel" in mine:   # make_problem refuses it; a hand-made Problem may not
            raise ProfileError(f"climber {c.index + 1}: decel needs accel (vary or fix it too)")
        table = schedule_table(c.start, c.stop, mine.get("speed", abs(c.speed) or _cruise(c)),
                               mine.get("delay", c.delay), accel,
                               mine.get("reverse_at"), mine.get("reverse_for", 0.0), mine.get("reverse_speed", 0.0),
                               mine.get("decel", base.climber[c.index].decel))
        n = c.index + 1
        over.update({f"climber.{n}.speed": 0.0, f"climber.{n}.delay": 0.0, f"climber.{n}.profile": table,
                     f"climber.{n}.accel": None, f"climber.{n}.decel": None})
    out = base.with_overrides(over) if over else base
    over = {}
    for r, reel in enumerate(base.reel):
        mine = {n: vals[(("reel", r), n)] for n in REEL_PARAMETERS if (("reel", r), n) in vals}
        if mine:
            over[f"reel.{r + 1}.profile"] = _reel_table(out, r, {**REEL_DEFAULTS, **mine})
        over.update({f"reel.{r + 1}.{n}": vals[(("reel", r), n)] for n in REEL_CONTROL_KEYS
                     if (("reel", r), n) in vals})
    return out.with_overrides(over) if over else out


def _reel_table(sc: Scenario, r: int, p: dict) -> list[list[float]]:
    """Reel ``r``'s table (:func:`reel_schedule_table`) of the parameters ``p`` in
    ``sc``; raises :class:`ProfileError` where the free length would reach the reel's
    ``min_length``/``max_length`` (where the reel stops for good, short of L).  A reel
    that is still moving at the climbers' arrival is measured where it stops, the free
    length back at L (:func:`~pse_taichi.analysis.metrics.settle_time`)."""
    reel = sc.reel[r]
    table = reel_schedule_table(p["length"], p["out_rate"], p["in_rate"], p["delay"], p["hold"], p["ramp"],
                                p["length2"], p["hold2"])
    L = sc.tether.length
    for name in ("length", "length2"):
        if not reel.min_length < L + p[name] < reel.max_length:
            raise ProfileError(f"reel {r + 1}: a free length of {L + p[name]:.6g} m ({name}) leaves the reel's "
                               f"limits {reel.min_length:.6g}..{reel.max_length:.6g} m (exclusive)")
    return table


def _given_accel(sc: Scenario, c) -> float | None:
    """Climber ``c``'s own speed-up rate in ``sc`` (m/s^2: its ``accel``, or the steepest
    ramp of its profile), None for an instantaneous start."""
    return sc.climber[c.index].accel or (_table_accel(c.profile) if c.profile is not None else None)


def _cruise(c) -> float:
    return max(abs(v) for _t, v in c.profile) if c.profile else 0.0


# ----------------------------------------------------------------------------- one run
def _nudger(nudge):
    return None if nudge is None else (lambda sim: sim.nudge_climber(0, nudge))


def run_measures(r) -> dict:
    """The measures of one run's Result (:func:`evaluate_run`'s, without the wall time)."""
    ev = r.first_contact()
    sep = min_separation(r)
    names = [n for n in r.names if ".alpha[" in n]
    peak = max(float(np.max(np.abs(r[n]))) for n in names)
    # a run stopped at a contact has no residual, even one stopped after the arrival
    done = r.status == "completed"
    resid = max(residual_or_nan(r).values()) if done else math.nan
    lines = max(residual_or_nan(r, names=climber_line_names(r)).values()) if done else math.nan
    swing = swing_or_nan(r) if done else math.nan
    return {"status": r.status, "contact_time": ev.time if ev is not None else math.nan,
            "min_separation": sep if math.isfinite(sep) else math.inf, "peak_alpha": peak, "residual": resid,
            "climber_residual": lines, "swing": swing, "steps": r.stats["steps"]}


def evaluate_run(task: dict) -> dict:
    """One simulation of a candidate (a worker's job; plain data in and out).

    ``task``: ``toml`` (scenario text), ``t_end`` (s), ``nudge`` (3 floats, m, or None:
    the first climber's node is moved by it before the first step).  Returns the run's
    measures (:func:`run_measures`): status, contact time (NaN: none), minimum separation
    (m; inf for one tether), peak |alpha|, the residual libration at arrival of the
    tethers' chords (``residual``, max over tethers, rad) and of the climbers' lines
    (``climber_residual``, max over lines, rad), the climbers' swing about the chord over
    the rows after the arrival (``swing``, max over climbers, m; these three NaN when the
    run stopped before the arrival or at a contact), steps, and wall time (s); status
    ``invalid`` and the reason (``error``) where the model refuses the schedule (a reversal
    that runs past the end of the climber's track)."""
    from ..simulation import simulate

    t0 = time.perf_counter()
    sc = Scenario(_loads(task["toml"]), "design candidate")
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # a coarse design step's energy balance
        try:
            r = simulate(sc, t_end=task["t_end"], prepare=_nudger(task.get("nudge")))
        except ScenarioError as exc:     # a schedule the model refuses (a reversal past the track's end)
            return {"status": "invalid", "error": str(exc), "contact_time": math.nan, "min_separation": math.nan,
                    "peak_alpha": math.nan, "residual": math.nan, "climber_residual": math.nan, "swing": math.nan,
                    "steps": 0, "wall": time.perf_counter() - t0}
    return {**run_measures(r), "wall": time.perf_counter() - t0}


def evaluate_batch(tasks: list[dict], solver: str = "superlu") -> list[dict]:
    """:func:`evaluate_run` of each of ``tasks`` (members of one candidate at one step and
    end time), in order, as one batch (:func:`pse_taichi.analysis.batch.run_batch`; members
    that cannot batch run one after another), each ``wall`` its share of the batch's.  One
    task is :func:`evaluate_run`'s own; a batch that the model refuses runs its members so.
    ``solver``: the batch's (:func:`~pse_taichi.analysis.batch.run_batch`)."""
    if len(tasks) == 1:
        return [evaluate_run(tasks[0])]
    import warnings

    from .batch import run_batch

    t0 = time.perf_counter()
    scs = [Scenario(_loads(t["toml"]), "design candidate") for t in tasks]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        try:
            results, _info = run_batch(scs[0], [_nudger(t.get("nudge")) for t in tasks], t_end=tasks[0]["t_end"],
                                       scenarios=scs, solver=solver)
        except ScenarioError:      # one member's schedule refused: each its own row
            return [evaluate_run(t) for t in tasks]
    wall = (time.perf_counter() - t0) / len(results)
    return [{**run_measures(r), "wall": wall} for r in results]


def run_all(workers, groups: list[list[dict]], batch: int | None = None,
            batch_solver: str = "superlu") -> list[list[dict]]:
    """:func:`evaluate_run` of every task of ``groups`` (each: the members of one candidate
    at one step), through ``workers`` as batches of members that share an end time
    (:mod:`pse_taichi.analysis.batching`; ``batch`` None: chosen for ``workers``' slots,
    1: one task per run; ``batch_solver`` their linear solver, :func:`evaluate_batch`); the
    results grouped as ``groups``."""
    from .batching import plan, slots

    shared = []        # (group, [task index]) of the members of a group that end alike
    for g, tasks in enumerate(groups):
        ends: dict[float, list[int]] = {}
        for i, t in enumerate(tasks):
            ends.setdefault(t["t_end"], []).append(i)
        shared += [[(g, i) for i in idx] for idx in ends.values()]
    batches = plan(shared, slots(workers), batch)
    out = [[None] * len(tasks) for tasks in groups]
    if all(len(b) == 1 for b in batches):     # one task per run: evaluate_run's own
        done = [[r] for r in workers(evaluate_run, [groups[g][i] for (g, i), in batches])]
    else:
        done = workers(functools.partial(evaluate_batch, solver=batch_solver),
                       [[groups[g][i] for g, i in b] for b in batches])
    for b, results in zip(batches, done):
        for (g, i), r in zip(b, results):
            out[g][i] = r
    return out


# ----------------------------------------------------------------------------- judging
def _tasks(prob: Problem, sc: Scenario, dt: float, members=None) -> list[dict]:
    """The runs of candidate ``sc`` at step ``dt``: one per ``members`` item (nudge: a
    3-vector, m, or None; sample: the uncertain values, or None), default the search's
    (:func:`search_members`)."""
    over = {"solver.dt": dt}
    if prob.min_separation > 0:
        # a run that comes closer than the margin is rejected there: it stops as at a contact
        over.update({"contact.distance": prob.min_separation, "contact.stop": True})
    sc = sc.with_overrides(over)
    t_arr = settle_time(sc)
    if not math.isfinite(t_arr):
        raise ProfileError("a climber or a reel never stops")
    dto = sc.solver.output_interval
    t_end = max(t_arr, dto) + 2.0 * dto + (SWING_WINDOW if "swing" in prob.objectives else 0.0)
    if members is None:
        members = search_members(prob)
    text = sc.to_toml()
    out = []
    for nudge, sample in members:
        # a time scale moves the arrival: the run's end follows it
        msc = _member_scenario(prob, sc, sample)
        t_m = t_end if msc is sc else max(settle_time(msc), dto) + (t_end - max(t_arr, dto))
        out.append({"toml": text if msc is sc else msc.to_toml(), "t_end": t_m, "nudge": nudge})
    return out


# the measures taken at or after the arrival: NaN for a run that did not reach it
_AT_ARRIVAL = ("residual", "climber_residual", "swing")


def _worst(values, quantile: float | None = None) -> float:
    """The largest of ``values`` (or their ``quantile``), NaN if any is NaN (a member
    without the measure)."""
    v = list(values)
    if not all(math.isfinite(x) for x in v):
        return math.nan
    return max(v) if quantile is None else float(np.quantile(v, quantile))


def _aggregate(prob: Problem, sc: Scenario, runs: list[dict]) -> dict:
    touched = [r for r in runs if math.isfinite(r["contact_time"])]
    t0, t1 = departure_time(sc), arrival_time(sc)
    # how early in the transfer the runs touch (0: none or at the end, 1: at departure), so
    # that a contact later in the transfer ranks better
    span = t1 - t0 if math.isfinite(t0) and t1 > t0 else 0.0
    early = (sum(1.0 - min(max(r["contact_time"] - t0, 0.0) / span, 1.0) for r in touched) / len(runs)
             if span > 0 else float(bool(touched)))
    return {"contacts": len(touched), "members": len(runs), "contact_earliness": early,
            "contact_time": min((r["contact_time"] for r in touched), default=math.nan),
            "min_separation": min(r["min_separation"] for r in runs),
            "peak_alpha": _worst((r["peak_alpha"] for r in runs), prob.quantile),
            **{k: _worst((r[k] for r in runs), prob.quantile) for k in _AT_ARRIVAL},
            "failed": sum(r["status"] == "failed" for r in runs),
            "transfer_time": arrival_time(sc) - departure_time(sc),
            "wall": sum(r["wall"] for r in runs), "steps": sum(r["steps"] for r in runs)}


def _violation(prob: Problem, m: dict) -> float:
    v = 0.0
    if m["contacts"] or m["failed"]:
        v += 1.0 + m.get("contact_earliness", 0.0) + m["failed"] / m["members"]
    if prob.min_separation > 0 and m["min_separation"] < prob.min_separation:
        v += (prob.min_separation - m["min_separation"]) / prob.min_separation
    if prob.max_time is not None and m["transfer_time"] > prob.max_time:
        v += (m["transfer_time"] - prob.max_time) / prob.max_time
    # an objective without a value (a residual of a run that stopped before its arrival)
    v += sum(1.0 for name in prob.objectives if not math.isfinite(m[_OBJECTIVE[name][0]]))
    return v


def judge(prob: Problem, xs: list, workers=map, baseline: dict | None = None, batch: int | None = None,
          batch_solver: str = "superlu") -> list[dict]:
    """Measures and score of each candidate in ``xs`` (all simulations of the batch
    through one ``workers`` map, each candidate's members at a step as batches of
    ``batch`` with ``batch_solver`` (:func:`run_all`), then the half-step recheck of those
    that pass)."""
    base_dt = prob.base().solver.dt
    rows, jobs = [], []
    for x in xs:
        row = {"x": [float(v) for v in x], "error": ""}
        try:
            sc = candidate_scenario(prob, x)
            tasks = _tasks(prob, sc, base_dt)
        except (ProfileError, ScenarioError) as exc:
            row.update(error=str(exc), score=INFEASIBLE + 10.0, feasible=False)
            rows.append(row)
            continue
        row["scenario"] = sc
        rows.append(row)
        jobs.append((row, tasks))
    built = []
    for (row, tasks), runs in zip(jobs, run_all(workers, [tasks for _row, tasks in jobs], batch, batch_solver)):
        refused = next((r["error"] for r in runs if r["status"] == "invalid"), None)
        if refused is not None:      # as a schedule that cannot be built
            row.update(error=refused, score=INFEASIBLE + 10.0, feasible=False)
            continue
        row["measures"] = _aggregate(prob, row["scenario"], runs)
        row["violation"] = _violation(prob, row["measures"])
        built.append((row, tasks))
    jobs = built
    if prob.half_step:
        again = [(row, _tasks(prob, row["scenario"], 0.5 * base_dt)) for row, _t in jobs if row["violation"] == 0.0]
        for (row, _t), runs in zip(again, run_all(workers, [tasks for _row, tasks in again], batch, batch_solver)):
            half = _aggregate(prob, row["scenario"], runs)
            row["half_step"] = half
            m = row["measures"]
            for k in ("contacts", "failed", "contact_earliness"):
                m[k] = max(m[k], half[k])
            m["members"] += half["members"]
            m["min_separation"] = min(m["min_separation"], half["min_separation"])
            for k in ("peak_alpha", *_AT_ARRIVAL):
                m[k] = max(m[k], half[k]) if math.isfinite(half[k]) else math.nan
            m["wall"] += half["wall"]
            m["steps"] += half["steps"]
            row["violation"] = _violation(prob, m)
    for row, _t in jobs:
        row["feasible"] = row["violation"] == 0.0
        row["score"] = _score(prob, row["measures"], baseline) if row["feasible"] else INFEASIBLE + row["violation"]
    return rows


def _scale(baseline: dict | None, name: str) -> float | None:
    """The value of objective ``name`` for the scenario as given, if it has one."""
    ref = baseline.get(_OBJECTIVE[name][0]) if baseline else None
    return ref if ref and math.isfinite(ref) and ref > 0 else None


def _score(prob: Problem, m: dict, baseline: dict | None) -> float:
    s = 0.0
    for name, w in prob.objectives.items():
        s += w * m[_OBJECTIVE[name][0]] / (_scale(baseline, name) or 1.0)
    return s


def _unscaled_objectives(design: Design) -> list[str]:
    """The objectives the scenario as given has no value for (a run that touched has no
    residual), which the score takes unscaled, with their units."""
    b = design.baseline.get("measures")
    return [f"{n} in {_OBJECTIVE[n][1]}" for n in design.problem.objectives if _scale(b, n) is None]


# ----------------------------------------------------------------------------- the table
def _csv_row(prob: Problem, n: int, gen: int, row: dict) -> dict:
    out = {"evaluation": n, "generation": gen}
    out.update({v.label: repr(float(x)) for v, x in zip(prob.variables, row["x"])})
    m = row.get("measures", {})
    out.update({"score": row["score"], "feasible": row["feasible"], "contacts": m.get("contacts", ""),
                "members": m.get("members", ""), "min_separation_km": m.get("min_separation", math.nan) / 1e3,
                **_measure_columns(m),
                "contact_time_s": m.get("contact_time", math.nan),
                "wall_s": m.get("wall", 0.0), "error": row.get("error", "")})
    return out


def _measure_columns(m: dict) -> dict:
    """The measures of a candidate as the table's and the summary's columns (deg, m, s)."""
    return {"peak_alpha_deg": math.degrees(m.get("peak_alpha", math.nan)),
            "residual_deg": math.degrees(m.get("residual", math.nan)),
            "climber_residual_deg": math.degrees(m.get("climber_residual", math.nan)),
            "swing_m": m.get("swing", math.nan), "transfer_time_s": m.get("transfer_time", math.nan)}


def table_columns(prob: Problem) -> list[str]:
    """The columns of the candidates' table (those of :func:`_csv_row`)."""
    return list(_csv_row(prob, 0, 0, {"x": [0.0] * len(prob.variables), "score": 0.0, "feasible": False}))


def _candidate_key(prob: Problem):
    """A candidate's key in the table: its parameters, read back in full precision."""
    return lambda row: tuple(float(row[v.label]) for v in prob.variables)


# columns every table of this design has; a table without them is of an older pse design,
# whose residual_deg is the climbers' lines' residual, not the chord's (CHANGELOG.md)
_NEW_MEASURES = ("climber_residual_deg", "swing_m")


def _table_error(exc: TableError) -> DesignError:
    if set(_NEW_MEASURES) & set(exc.missing):
        return DesignError(f"--resume: {exc}: it is the table of an older pse design, whose residual was "
                           "another measure; start a new --out")
    return DesignError(f"--resume: {exc}")


def open_table(prob: Problem, path: str | Path, resume: bool) -> ResultTable:
    """The candidates' table at ``path`` (:class:`pse_taichi.io.ResultTable`, strings
    quoted, parameters in full precision): emptied, or with ``resume`` the candidates it
    holds kept, keyed by their parameters.  Raises :class:`DesignError` for a table of
    other columns (another design's variables, an older pse design)."""
    try:
        return ResultTable(path, table_columns(prob), _candidate_key(prob), resume=resume,
                           what="table of this design", quoting=csv.QUOTE_NONNUMERIC)
    except TableError as exc:
        raise _table_error(exc) from None


def read_table(prob: Problem, path: str | Path) -> dict[tuple, dict]:
    """The candidates of an earlier design's CSV, by their parameters (for ``resume``)."""
    try:
        return read_result_table(path, table_columns(prob), _candidate_key(prob), what="table of this design")
    except TableError as exc:
        raise _table_error(exc) from None


# ----------------------------------------------------------------------------- the search
@dataclass
class Design:
    """What a design run found: every candidate (in order), the baseline and the best."""
    problem: Problem
    candidates: list[dict]
    baseline: dict
    best: dict | None
    evaluations: int
    simulations: int
    wall: float
    message: str


def check_search(search: str) -> None:
    """Raise :class:`DesignError` unless ``search`` is one of :data:`SEARCHES`."""
    if search not in SEARCHES:
        raise DesignError(f"--search {search}: one of {', '.join(SEARCHES)}")


def run_design(prob: Problem, workers=map, popsize: int = 8, maxiter: int = 10, out_csv: str | Path | None = None,
               resume: bool = False, echo=None, tol: float = 0.01, x0=None, local: int = 0,
               search: str = "de", batch: int | None = None, batch_solver: str = "superlu") -> Design:
    """Differential evolution over ``prob``'s variables (SciPy, seeded, deferred updating,
    no polishing: the objective is a simulation); see the module doc.  ``search``: one of
    :data:`SEARCHES`: ``de`` that, ``cmaes`` or ``tpe`` an Optuna search of as many
    candidates (:mod:`pse_taichi.analysis.design_search`; ``tol`` is differential
    evolution's only).

    ``workers(fn, items)``: the map that runs the simulations, a candidate's members at a
    step as batches of ``batch`` (:func:`run_all`; None: chosen for the slots of
    ``workers``, a Runner's worker threads; 1: one task per run) with ``batch_solver``.
    ``out_csv``: the table of
    every candidate, appended as each generation is judged.  ``resume``: answer the
    candidates already in ``out_csv`` from it.  ``x0``: a first candidate to include.
    ``local``: after the evolution, at most that many candidates of a Nelder-Mead search
    (:func:`scipy.optimize.minimize`, within the bounds) from the best one, one at a time."""
    check_search(search)
    t_start = time.perf_counter()
    table = open_table(prob, out_csv, resume) if out_csv else None
    done = dict(table.rows) if table is not None else {}
    base_sc = prob.base()
    base_rows = _baseline(prob, base_sc, workers, batch, batch_solver)
    baseline = base_rows["measures"]
    if echo:
        echo(f"baseline (the scenario as given): {_describe(base_rows)}")
    state = {"n": 0, "gen": 0, "sims": 0, "all": [], "scores": {}}

    def judged(_func, xs):
        xs = [tuple(float(v) for v in x) for x in xs]
        todo = [x for x in xs if x not in state["scores"] and x not in done]
        fresh = judge(prob, todo, workers, baseline, batch, batch_solver) if todo else []
        by_x = {tuple(r["x"]): r for r in fresh}
        rows_out = []
        for x in xs:
            if x in state["scores"]:
                continue
            if x in by_x:
                r = by_x[x]
                state["sims"] += r.get("measures", {}).get("members", 0)
                state["n"] += 1
                rows_out.append(_csv_row(prob, state["n"], state["gen"], r))
                state["all"].append(r)
                state["scores"][x] = r["score"]
            else:
                r = _resumed(prob, x, done[x], baseline)
                state["n"] += 1
                state["scores"][x] = r["score"]
                state["all"].append(r)
        if table is not None and rows_out:
            table.extend(rows_out)
        state["gen"] += 1
        if echo:
            best = min(state["scores"].values())
            echo(f"{'local step' if state.get('local') else 'generation'} {state['gen'] - 1}: {len(xs)} candidates ({len(rows_out)} simulated, "
                 f"{len(xs) - len(rows_out)} from the table or repeated), best score {best:.4g}, "
                 f"{time.perf_counter() - t_start:.0f} s")
        return [state["scores"][x] for x in xs]

    def objective(x):   # only looked up: judged() has judged every x it is asked for
        return state["scores"][tuple(float(v) for v in x)]

    bounds = [(v.lo, v.hi) for v in prob.variables]
    if search == "de":
        from scipy.optimize import differential_evolution

        init = "latinhypercube"
        if x0 is not None:
            rng = np.random.default_rng(prob.seed)
            n = max(popsize * len(bounds), 5)
            lo, hi = np.array(bounds).T
            pop = lo + rng.random((n, len(bounds))) * (hi - lo)
            pop[0] = np.clip(np.asarray(x0, float), lo, hi)
            init = pop
        res = differential_evolution(objective, bounds, seed=prob.seed, popsize=popsize, maxiter=maxiter, tol=tol,
                                     polish=False, updating="deferred", workers=judged, init=init)
        message = str(res.message)
    else:
        try:
            message = optuna_search(prob, search, judged, popsize, maxiter, x0)
        except ImportError as exc:     # a dependency of the package, but an install may lack it
            raise DesignError(f"--search {search} needs optuna and cmaes (pip install optuna cmaes): {exc}") from None
    if local > 0:
        from scipy.optimize import minimize

        state["local"] = True
        start = min(state["all"], key=lambda r: r["score"])["x"]
        span = np.array([v.hi - v.lo for v in prob.variables])
        # the first simplex: 5 % of each range around the best (the default 5 % of x
        # would be a zero step for a bound at 0)
        simplex = np.vstack([start] + [np.clip(np.array(start) + 0.05 * span * np.eye(len(span))[i] *
                                               (1 if start[i] + 0.05 * span[i] <= prob.variables[i].hi else -1),
                                               [v.lo for v in prob.variables], [v.hi for v in prob.variables])
                                       for i in range(len(span))])
        loc = minimize(lambda x: judged(None, [x])[0], start, method="Nelder-Mead", bounds=bounds,
                       options={"maxfev": local, "initial_simplex": simplex, "xatol": 1e-6, "fatol": 1e-6})
        message += f"; Nelder-Mead: {loc.message}"
    best = min((r for r in state["all"]), key=lambda r: r["score"])
    return Design(prob, state["all"], base_rows, best, state["n"], state["sims"],
                  time.perf_counter() - t_start, message)


def _baseline(prob: Problem, sc: Scenario, workers, batch: int | None = None, batch_solver: str = "superlu") -> dict:
    """The scenario as given, judged like a candidate (its measures scale the objectives)."""
    runs, = run_all(workers, [_tasks(prob, sc, sc.solver.dt)], batch, batch_solver)
    m = _aggregate(prob, sc, runs)
    v = _violation(prob, m)
    return {"x": None, "measures": m, "violation": v, "feasible": v == 0.0, "scenario": sc,
            "score": _score(prob, m, m) if v == 0.0 else INFEASIBLE + v}


def _resumed(prob: Problem, x: tuple, old: dict, baseline: dict | None) -> dict:
    """A candidate answered from the table of an earlier design.  One that was feasible
    has every measure in the table: it is judged again under this design's objectives
    and constraints (a resumed design may weigh other objectives or ask a margin).  The
    others keep their score: a contact or a failed run is infeasible under any
    constraints, and the table does not keep what ranks them among themselves."""
    m = _measures_from_csv(old)
    feasible, score = old["feasible"] == "True", float(old["score"])
    if feasible:
        m.update(failed=0, contact_earliness=0.0)
        violation = _violation(prob, m)
        feasible = violation == 0.0
        score = _score(prob, m, baseline) if feasible else INFEASIBLE + violation
    return {"x": list(x), "score": score, "feasible": feasible, "measures": m, "resumed": True}


def _measures_from_csv(r: dict) -> dict:
    def f(k):
        try:
            return float(r[k])
        except (KeyError, ValueError):
            return math.nan
    def count(k):
        v = f(k)
        return int(v) if math.isfinite(v) else v
    return {"contacts": count("contacts"), "members": count("members"), "min_separation": 1e3 * f("min_separation_km"),
            "peak_alpha": math.radians(f("peak_alpha_deg")), "residual": math.radians(f("residual_deg")),
            "climber_residual": math.radians(f("climber_residual_deg")), "swing": f("swing_m"),
            "transfer_time": f("transfer_time_s"), "contact_time": f("contact_time_s"), "wall": f("wall_s")}


def _describe(row: dict) -> str:
    m = row.get("measures")
    if not m:
        return f"not built: {row.get('error', '')}"
    return (f"contacts {m['contacts']:.0f}/{m['members']:.0f}, min separation {separation_text(m['min_separation'])}, "
            f"peak |alpha| {math.degrees(m['peak_alpha']):.4f} deg, residual {math.degrees(m['residual']):.4f} deg "
            f"(climbers' lines {math.degrees(m['climber_residual']):.4f} deg), swing {m['swing']:.1f} m, "
            f"transfer {m['transfer_time']:.0f} s")


def separation_text(metres: float) -> str:
    """A minimum separation for a line of text: ``12.345 km``, or ``-`` where there is none
    (one tether, or a candidate that was not run)."""
    return f"{metres / 1e3:.3f} km" if math.isfinite(metres) else "-"


def best_scenario(design: Design) -> Scenario:
    """The best candidate as a scenario (profiles in its climbers and reels; the scenario's own
    solver settings, not the design step; t_end at the arrival plus two output rows)."""
    prob = design.problem
    sc = candidate_scenario(prob, design.best["x"])
    dto = sc.solver.output_interval
    over = {} if prob.run_dt is None else {"solver.dt": prob.run_dt}
    return sc.with_overrides({**over, "solver.t_end": float(math.ceil((settle_time(sc) + 2 * dto) / dto) * dto),
                              "name": (sc.get("name") or "design") + "-designed",
                              "description": f"{' and '.join(_designed(prob))} from pse design "
                                             f"({', '.join(prob.objectives)})"})


def _designed(prob: Problem) -> list[str]:
    """What a design schedules: ["climber schedule"], ["reel schedule"] or both."""
    kinds = {v.kind for v in prob.variables}
    return [f"{k} schedule" for k in ("climber", "reel") if k in kinds]


def holdout(prob: Problem, scenario: Scenario, members: int, seed: int, workers=map,
            member_rows: list | None = None, batch: int | None = None, batch_solver: str = "superlu") -> list[dict]:
    """The held-out check of a schedule: ``members`` runs whose first climber is nudged by
    the search's ``eps`` in directions of another ``seed``, and whose uncertain values are
    that seed's samples (the search's own members, the run as given among them, are never
    reused), at the design step and at half of it.

    One row per step and one over both (``dt`` "all"): contacts k of n, the 95 %
    one-sided Clopper-Pearson upper bound of the contact probability
    (:func:`~pse_taichi.analysis.metrics.contact_probability_bound`), the minimum
    separation (km), the tether's residual libration at arrival (deg: min, median, 90 %
    quantile, max over the members that reach it; ``residual_reached`` of them), the
    climbers' lines' largest residual (deg) and swing (m), and the transfer time (s).
    ``member_rows``: a list that receives one row per run (its step, member number, nudge
    (m), uncertain values, status and measures), the numbers behind the summary.  The
    members of a step run as batches of ``batch`` with ``batch_solver`` (:func:`run_all`)."""
    from .metrics import contact_probability_bound

    if members < 1:
        raise DesignError(f"--holdout must be >= 1 members, got {members}")
    if seed == prob.seed:
        raise DesignError(f"--holdout-seed {seed} is the search's --seed: its members would not be held out")
    held = _members(prob, members, seed, held_out=True)
    base_dt = prob.base().solver.dt
    steps = [base_dt, 0.5 * base_dt]
    by_step = list(zip(steps, run_all(workers, [_tasks(prob, scenario, dt, held) for dt in steps], batch,
                                      batch_solver)))
    if member_rows is not None:
        for dt, runs in by_step:
            for k, ((nudge, sample), r) in enumerate(zip(held, runs), start=1):
                row = {"dt": dt, "member": k, "seed": seed,
                       **{f"nudge_{ax}_m": (math.nan if nudge is None else nudge[i]) for i, ax in enumerate("xyz")}}
                values = [math.nan] * len(prob.uncertain) if sample is None else [float(v) for v in sample]
                row.update({key: v for (key, _lo, _hi), v in zip(prob.uncertain, values)})
                row.update({"status": r["status"], "contact_time_s": r["contact_time"],
                            "min_separation_km": r["min_separation"] / 1e3, "residual_deg": math.degrees(r["residual"]),
                            "climber_residual_deg": math.degrees(r["climber_residual"]), "swing_m": r["swing"]})
                member_rows.append(row)
    rows = []
    for dt, runs in [*by_step, ("all", [r for _dt, rs in by_step for r in rs])]:
        m = _aggregate(prob, scenario, runs)
        res = [math.degrees(r["residual"]) for r in runs if math.isfinite(r["residual"])]
        rows.append({"dt": dt, "members": len(runs), "contacts": m["contacts"],
                     "contact_p_upper": contact_probability_bound(m["contacts"], len(runs)),
                     "min_separation_km": m["min_separation"] / 1e3, "residual_reached": len(res),
                     "residual_min_deg": min(res, default=math.nan),
                     "residual_median_deg": float(np.median(res)) if res else math.nan,
                     "residual_q90_deg": float(np.quantile(res, 0.9)) if res else math.nan,
                     "residual_max_deg": max(res, default=math.nan),
                     "climber_residual_max_deg": math.degrees(m["climber_residual"]),
                     "swing_max_m": m["swing"], "transfer_time_s": m["transfer_time"], "seed": seed})
    return rows


def holdout_line(r: dict) -> str:
    """One row of :func:`holdout` as a line of text."""
    step = "both steps" if r["dt"] == "all" else f"dt {r['dt']:g} s"
    return (f"{step}: contacts {r['contacts']}/{r['members']} (P(contact) <= {r['contact_p_upper']:.3f}, 95 %), "
            f"min separation {separation_text(1e3 * r['min_separation_km'])}, "
            f"residual {r['residual_min_deg']:.4f}-{r['residual_max_deg']:.4f} deg (median "
            f"{r['residual_median_deg']:.4f}, 90 % {r['residual_q90_deg']:.4f}, {r['residual_reached']} reach the "
            f"arrival), transfer {r['transfer_time_s']:.0f} s")


def summary_rows(design: Design) -> list[dict]:
    """The before/after table: the scenario as given and the best candidate."""
    out = []
    for label, row in (("as given", design.baseline), ("designed", design.best)):
        m = row.get("measures", {})
        out.append({"schedule": label, "feasible": row.get("feasible"), "contacts": m.get("contacts"),
                    "members": m.get("members"), "min_separation_km": m.get("min_separation", math.nan) / 1e3,
                    **_measure_columns(m)})
    return out


# ----------------------------------------------------------------------------- figures
def _figure(axes_h: float):
    """One panel with the plotting module's fixed margins (no pyplot, no global backend)."""
    from ..plotting import new_figure

    fig, axes = new_figure(1, 1, width=7.0, axes_h=axes_h, sharex=False)
    return fig, axes[0, 0]


def _write(fig, path: str | Path) -> Path:
    from ..plotting import save_figure

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return save_figure(fig, path)


def plot_pareto(design: Design, path: str | Path) -> Path:
    """Transfer time against the tether's (chord) residual libration of every judged candidate: contact-free
    (feasible) points filled, the others hollow, the feasible Pareto front joined, the
    scenario as given and the best marked.  Runs that stopped at a contact before their
    arrival have no residual: they are marked along the top edge at their planned
    transfer time."""
    pts = [(r["measures"]["transfer_time"], math.degrees(r["measures"]["residual"]), r["feasible"],
            r["measures"].get("contacts", 0)) for r in design.candidates if r.get("measures")]
    fig, ax = _figure(axes_h=3.6)
    ok = np.array([(t, a) for t, a, f, _c in pts if f and math.isfinite(a)]).reshape(-1, 2)
    clear = np.array([(t, a) for t, a, f, c in pts if not f and not c and math.isfinite(a)]).reshape(-1, 2)
    touch = np.array([(t, a) for t, a, f, c in pts if c and math.isfinite(a)]).reshape(-1, 2)
    if len(ok):
        ax.scatter(ok[:, 0], ok[:, 1], s=14, c="tab:blue", label="feasible (no contact, constraints met)")
        front = _pareto_front(ok)
        ax.plot(front[:, 0], front[:, 1], "-", c="tab:blue", lw=1)
    if len(clear):
        ax.scatter(clear[:, 0], clear[:, 1], s=14, facecolors="none", edgecolors="tab:orange",
                   label="no contact, another constraint broken")
    if len(touch):
        ax.scatter(touch[:, 0], touch[:, 1], s=14, marker="x", c="tab:red", label="contact")
    top = ax.get_xaxis_transform()          # x in data, y in axes units
    early = [t for t, a, _f, c in pts if c and not math.isfinite(a)]
    if early:
        ax.scatter(early, [0.97] * len(early), s=14, marker="x", c="tab:red", transform=top,
                   label="contact before arrival (no residual)")
    b = design.baseline["measures"]
    if math.isfinite(b["residual"]):
        ax.scatter([b["transfer_time"]], [math.degrees(b["residual"])], marker="s", s=50, c="k", label="as given")
    elif math.isfinite(b.get("transfer_time", math.nan)):
        ax.scatter([b["transfer_time"]], [0.97], marker="s", s=50, c="k", transform=top,
                   label="as given (contact before arrival)")
    m = design.best.get("measures") if design.best else None
    if m and math.isfinite(m["residual"]):
        ax.scatter([m["transfer_time"]], [math.degrees(m["residual"])], marker="*", s=120, c="gold",
                   edgecolors="k", label="best", zorder=5)
    # the points on the top edge do not take part in autoscaling: the time axis spans them all
    xs = [t for t, *_ in pts if math.isfinite(t)] + [b.get("transfer_time", math.nan)]
    xs = [t for t in xs if math.isfinite(t)]
    if xs:
        pad = 0.03 * (max(xs) - min(xs)) or 0.01 * abs(xs[0]) or 1.0
        lo, hi = ax.get_xlim() if len(ok) or len(clear) or len(touch) else (math.inf, -math.inf)
        ax.set_xlim(min(lo, min(xs) - pad), max(hi, max(xs) + pad))
    ax.set_xlabel("transfer time, s")
    ax.set_ylabel("chord residual libration at arrival (max over tethers), deg")
    drawn = [*ok[:, 1], *clear[:, 1], *touch[:, 1], math.degrees(b["residual"])]
    _log_y(ax, drawn, "no candidate has a residual (none reached its arrival)")
    ax.set_title(f"{len(pts)} candidates")
    return _write(fig, path)


def _log_y(ax, values, empty: str) -> None:
    """A log y axis where some value drawn is positive; else a linear one saying ``empty``
    (a log axis with no positive data cannot be drawn)."""
    v = np.asarray(values, float)
    if np.any(np.isfinite(v) & (v > 0)):
        ax.set_yscale("log")
    else:
        ax.text(0.5, 0.5, empty, transform=ax.transAxes, ha="center", va="center")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)


def _pareto_front(pts: np.ndarray) -> np.ndarray:
    """The points not dominated in (time, residual), both minimized, sorted by time."""
    order = pts[np.lexsort((pts[:, 1], pts[:, 0]))]
    front, best = [], math.inf
    for t, a in order:
        if a < best:
            front.append((t, a))
            best = a
    return np.array(front)


def plot_convergence(design: Design, path: str | Path) -> Path:
    """Score of each candidate and the best so far against the evaluation number."""
    s = np.array([r["score"] for r in design.candidates])
    fig, ax = _figure(axes_h=2.8)
    feas = s < INFEASIBLE
    n = np.arange(1, len(s) + 1)
    ax.scatter(n[feas], s[feas], s=8, c="tab:blue", label="feasible candidate")
    best = np.minimum.accumulate(np.where(feas, s, np.inf))
    shown = np.isfinite(best)
    if np.any(shown):
        ax.step(n[shown], best[shown], where="post", c="k", label="best so far")
    drawn = list(s[feas])
    if design.baseline.get("feasible"):
        ax.axhline(design.baseline["score"], ls="--", c="gray", label="as given")
        drawn.append(design.baseline["score"])
    ax.set_xlabel("evaluation")
    ax.set_ylabel("score (objectives / their values as given)")
    unscaled = _unscaled_objectives(design)
    if unscaled:   # (_score's fallback: the scenario as given has no value to scale by)
        ax.set_ylabel("score (" + ", ".join(unscaled) + ": unscaled)")
    _log_y(ax, drawn, "no candidate was feasible")
    ax.set_title(f"{(~feas).sum()} of {len(s)} candidates infeasible (not drawn)")
    return _write(fig, path)
