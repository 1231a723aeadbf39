"""Scenarios: the TOML schema, validation, overrides and the shipped presets.

A scenario holds every parameter of a run in SI units.  Unknown keys, wrong types and
values out of range raise :class:`ScenarioError` with the offending key named; nothing
is changed by a rejected override.

The code reads a scenario through its typed sections, frozen dataclasses made from the
key tables below (one field per key, its unit in the class's docstring):
``sc.tether.length``, ``sc.solver.dt``, ``sc.climber[0].mass``, ``sc.reel[0].end``.  Dotted
keys (``tether.length``, ``climber.1.mass``, ``reel.1.profile``) are the edges' names: the TOML files,
:meth:`Scenario.get` / :meth:`Scenario.set` (the one resolver of them), the command
line's ``--set``, sweeps and designs, and the FMU's parameters.
"""
from __future__ import annotations

import copy
import math
import os
import reprlib
import sys
from dataclasses import dataclass, field, make_dataclass
from pathlib import Path
from typing import Any

from .cases import list_cases, preset_text
from .core.integrators import DESCRIPTION as INTEGRATOR_DESCRIPTION, INTEGRATORS
from .core.mesh import TetherParams

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


# Plausibility limits (docs/scenarios.md; docs/errors.md): values outside them are out of
# any physical range for this model, or beyond what the numerics can resolve.
DT_MIN = 1e-6                 # s: shorter steps drown in the rounding of t (1.5e-11 s at 1e5 s)
MIN_STEPS_PER_ORBIT = 100     # dt <= the orbital period / 100
R_EARTH = 6.371e6             # m: the whole PSE (radius - length) must lie above the surface
R_MAX = 9.2e8                 # m: beyond Earth's sphere of influence the Sun dominates
MASS_SHARE_MAX = 1e-9         # the PSE's total mass <= 1e-9 Earth masses (Earth stays a fixed centre)
MASS_MIN = 1e-3               # kg: the smallest satellite or climber
CLIMBER_SPEED_SHARE = 1.0     # |speed| < this share of the axial wave speed sqrt(E/rho)
STRAIN_MAX = 0.5              # estimated static strain under the gravity-gradient load
MAX_OUTPUT_ROWS = 10_000_000  # t_end / output_interval
M_EARTH = 5.972e24            # kg
# solver.tolerance (relative to L): the material coordinates p in [0, L] are stored to one
# ulp, 1.1e-16 to 2.2e-16 of L, so 1e-15 L (4.5 to 9 ulps of the largest p) is the smallest
# update a stored state can show; an update of 1e-6 L moves the libration angles by about
# 1e-6 rad, a tenth of the presets' time-step error (1e-5 rad), and a looser tolerance
# accepts steps that do not solve the equations (1e30 stopped every step after one iteration)
TOL_MIN, TOL_MAX = 1e-15, 1e-6
# solver.max_iterations: an iteration that contracts (the Newton matrix is refreshed unless
# each update is 4x smaller than the last) gets from an update of L to TOL_MIN in
# log4(1e15) = 25 iterations; the paper uses 100; more only spend time on a step that diverges
MAX_ITERATIONS = 1000
# solver.max_retries: halving is exact in binary, but t + h keeps nothing of a step below
# one ulp of t: after 52 halvings of dt that is so at every t >= dt (the run would stand
# still); a retried step must keep HALVED_STEP_BITS bits at t_end (see _check_plausible)
MAX_RETRIES = 52
HALVED_STEP_BITS = 10
# a value's lists (or inline tables) nest at most this deep: a profile needs 2; deeper
# ones are refused before Python's stack is spent on them (parse, copy, validation)
MAX_VALUE_NESTING = 4


class ScenarioError(ValueError):
    """A scenario key is unknown, missing, of the wrong type or out of range."""


@dataclass(frozen=True)
class Range:
    """The values a number may take: [lo, hi], either end open or absent.  Called with a
    value it returns the error text, or None; the FMU's min/max come from it too."""
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False

    def __call__(self, v, _s=None) -> str | None:
        below = self.lo is not None and (v < self.lo or (self.lo_open and v == self.lo))
        above = self.hi is not None and (v > self.hi or (self.hi_open and v == self.hi))
        return self.text() if below or above else None

    def text(self) -> str:
        lo = None if self.lo is None else f"{self.lo:g}"
        hi = None if self.hi is None else f"{self.hi:g}"
        if lo is not None and hi is not None:
            return f"must be in {'(' if self.lo_open else '['}{lo}, {hi}{')' if self.hi_open else ']'}"
        if lo is not None:
            return f"must be {'>' if self.lo_open else '>='} {lo}"
        return f"must be {'<' if self.hi_open else '<='} {hi}"


@dataclass(frozen=True)
class Key:
    """One scenario key: its type, default, meaning, SI unit and the values it may take."""
    kind: type | tuple
    default: Any
    doc: str
    check: Any = None        # a Range, or callable(value, scenario) -> error text or None
    unit: str | None = None  # SI unit as the FMU's unit definitions name it (m, kg/m3, m2, Pa, ...)

    @property
    def range(self) -> Range | None:
        return self.check if isinstance(self.check, Range) else None


_pos = Range(0.0, lo_open=True)
_nonneg = Range(0.0)
_ecc = Range(0.0, 1.0, hi_open=True)
_int_pos = Range(1)
_tolerance = Range(TOL_MIN, TOL_MAX)
_iterations = Range(1, MAX_ITERATIONS)
_retries = Range(0, MAX_RETRIES)

_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxstring, _REPR.maxother = 3, 8, 60, 40


def _shown(value) -> str:
    """``repr(value)`` shortened for a one-line message (a deep or long list is elided)."""
    return _REPR.repr(value)


def _elements(v, _s=None):
    vals = v if isinstance(v, list) else [v]
    if not vals or any(not isinstance(x, int) or isinstance(x, bool) or x < 1 for x in vals):
        return "must be an integer >= 1 or a list of them (one per tether)"
    return None


def _lengths(v, _s=None):
    vals = v if isinstance(v, list) else [v]
    if not vals or any(not isinstance(x, (int, float)) or isinstance(x, bool) or not x > 0
                       or not math.isfinite(x) for x in vals):
        return "must be a length > 0 or a list of them (one per tether)"
    return None


def _profile(v, _s=None):
    from .core.drives import ProfileError, _check_table

    if any(isinstance(x, bool) for row in v if isinstance(row, list) for x in row):
        return "must be a list of [t, v] pairs of numbers (s, m/s)"
    if not all(isinstance(row, list) and len(row) == 2 for row in v):
        return "must be a list of [t, v] pairs (s, m/s)"
    try:
        _check_table(v)
    except ProfileError as exc:
        return str(exc)
    return None


def _integrator(v, _s=None):
    return None if v in INTEGRATORS else "must be one of " + ", ".join(f"'{x}'" for x in INTEGRATORS)


FLOAT = (int, float)
SCHEMA: dict[str, dict[str, Key]] = {
    "orbit": {
        "radius": Key(FLOAT, 43164e3, "orbital radius of the centre of mass", _pos, "m"),
        "eccentricity": Key(FLOAT, 0.0, "eccentricity; the run starts at perigee", _ecc),
    },
    "tether": {
        "count": Key(int, 2, "number of parallel tethers m", _int_pos),
        "length": Key(FLOAT, 1000e3, "unstretched length L", _pos, "m"),
        "density": Key(FLOAT, 1440.0, "material density", _pos, "kg/m3"),
        "youngs_modulus": Key(FLOAT, 72e9, "Young's modulus E", _pos, "Pa"),
        "area": Key(FLOAT, 2e-6, "cross-section area A", _pos, "m2"),
        "damping": Key(FLOAT, 0.0, "Kelvin-Voigt time constant eta (N = EA(eps + eta deps/dt))", _nonneg, "s"),
        "elements": Key((int, list), 2, "elements per tether (one value or one per tether)", _elements),
        "spacing_top": Key(FLOAT, 10e3, "D1: distance between adjacent main satellites", _pos, "m"),
        "spacing_bottom": Key(FLOAT, 10e3, "D2: distance between adjacent sub-satellites", _pos, "m"),
    },
    "satellites": {
        "main_mass": Key(FLOAT, 1e7, "main satellite mass per tether", _pos, "kg"),
        "sub_mass": Key(FLOAT, 1e4, "sub-satellite mass per tether", _pos, "kg"),
    },
    "solver": {
        "integrator": Key(str, "generalized_alpha", INTEGRATOR_DESCRIPTION, _integrator),
        "dt": Key(FLOAT, 0.5, "internal time step h (the presets: generalized-alpha at 0.5 s is within 1e-5 rad of libration over a case C transfer)", _pos, "s"),
        "tolerance": Key(FLOAT, 1e-11, "Newton tolerance: max update of X and p, relative to the tether length", _tolerance),
        "max_iterations": Key(int, 100, "Newton iterations per step", _iterations),
        "max_retries": Key(int, 6, "step halvings after a Newton failure before the run stops", _retries),
        "t_end": Key(FLOAT, 16000.0, "end time", _pos, "s"),
        "output_interval": Key(FLOAT, 10.0, "time between output rows", _pos, "s"),
    },
    "mesh": {
        "remesh": Key(bool, False, "divide/merge the variable-length elements (moving mesh)"),
        "standard_length": Key((int, float, list), None, "L_s (one value or one per tether); default L/elements", _lengths, "m"),
        "max_ratio": Key(FLOAT, 1.65, "L_max / L_s", _pos),
        "min_ratio": Key(FLOAT, 0.49, "L_min / L_s", _pos),
        "delta": Key(FLOAT, 1e-2, "acceptance criterion delta_e", _pos, "m"),
    },
    "contact": {
        "distance": Key(FLOAT, None, "contact when the tethers come closer; default the sum of the radii", _nonneg, "m"),
        "stop": Key(bool, True, "stop the run at the first contact"),
    },
}
CLIMBER: dict[str, Key] = {
    "tether": Key(int, 1, "tether number, 1-based", _int_pos),
    "mass": Key(FLOAT, 1500.0, "climber mass", _pos, "kg"),
    "start": Key(FLOAT, None, "initial material coordinate p (from the main satellite)", None, "m"),
    "stop": Key(FLOAT, None, "final material coordinate p", None, "m"),
    "speed": Key(FLOAT, 0.0, "speed along the tether, positive upward (toward the main satellite)", None, "m/s"),
    "delay": Key(FLOAT, 0.0, "start delay", _nonneg, "s"),
    "accel": Key(FLOAT, None, "acceleration limit: with it the climber leaves at `delay`, speeds up to the "
                 "cruise `speed` and slows down to rest at `stop` (a trapezoid); without it and `profile` it starts and "
                 "stops instantly (the paper's case)", _pos, "m/s2"),
    "decel": Key(FLOAT, None, "deceleration before the stop (with `accel`; default `accel`)", _pos, "m/s2"),
    "profile": Key(list, None, "speed-time table [[t, v], ...] (s, m/s positive upward), linear between the points, "
                   "held after the last, at rest before the first; the climber stops where it first reaches `stop`. "
                   "Two points at one time are a jump of the speed. Replaces `speed`, `delay` and `accel`", _profile),
}
OPTIONAL_CLIMBER = ("accel", "decel", "profile")


def _reel_end(v, _s=None):
    return None if v in ("top", "bottom") else "must be 'top' (the main satellite) or 'bottom' (the sub-satellite)"


def _reel_control(v, _s=None):
    return None if v in ("none", "libration") else "must be 'none' (the profile) or 'libration' (chord pitch feedback)"


def _reel_profile(v, _s=None):
    msg = _profile(v)
    return msg.replace("m/s)", "m/s paid out)") if msg else None


REEL: dict[str, Key] = {
    "tether": Key(int, 1, "tether number, 1-based (one reel per tether)", _int_pos),
    "end": Key(str, None, "the reeling end: 'top' (the main satellite) or 'bottom' (the sub-satellite)", _reel_end),
    "profile": Key(list, None, "rate-time table [[t, rate], ...] (s, m/s of unstretched length paid out, positive; "
                   "negative reels in), linear between the points, held after the last, at rest before the first; "
                   "the reel stops for good where the free length reaches `min_length` or `max_length`. Two points "
                   "at one time are a jump of the rate", _reel_profile),
    "min_length": Key(FLOAT, None, "the shortest free (unstretched) length, <= tether.length", _pos, "m"),
    "max_length": Key(FLOAT, None, "the longest free (unstretched) length, >= tether.length; the satellite's mass "
                      "(satellites.main_mass or sub_mass, with the material stored on its reel) pays it out", _pos, "m"),
    "control": Key(str, "none", "'none' (the reel follows `profile`) or 'libration': the rate is fed back from the "
                   "tether's chord pitch every `control_interval` s until `control_until` (docs/reels.md, "
                   "pse_taichi/reel_control.py); `profile` is then left out", _reel_control),
    "rate_gain": Key(FLOAT, 0.0, "libration control: rate paid out per free length per chord pitch rate "
                     "(dimensionless; > 0 damps the libration)"),
    "angle_gain": Key(FLOAT, 0.0, "libration control: rate paid out per free length per chord pitch times the "
                      "orbital rate (dimensionless)"),
    "control_interval": Key(FLOAT, 50.0, "libration control: the sampling period; the rate goes linearly to each "
                            "new command over one period", _pos, "s"),
    "control_until": Key(FLOAT, None, "libration control: the time the feedback ends; the rate then goes linearly "
                         "to rest over `ramp_down` s (required with control)", _nonneg, "s"),
    "ramp_down": Key(FLOAT, 1000.0, "libration control: the time the rate takes to come to rest after "
                     "`control_until`", _pos, "s"),
    "max_rate": Key(FLOAT, 10.0, "libration control: the largest rate commanded, in magnitude", _pos, "m/s"),
    "filter_time": Key(FLOAT, 1500.0, "libration control: the time constant of each of the two low-pass stages the "
                       "chord pitch goes through before the law takes it and its rate (they keep out the climbers' "
                       "swing and the end masses' bounce, periods of 500-3000 s)", _pos, "s"),
}
REEL_CONTROL_KEYS = ("rate_gain", "angle_gain", "control_interval", "control_until", "ramp_down", "max_rate",
                     "filter_time")
OPTIONAL_REEL = ("profile", "control_until")


def _initial(v, _s=None):
    from .core.equilibrium import INITIAL_STATES   # here: it imports SciPy's sparse solvers

    return None if v in INITIAL_STATES else "must be one of " + ", ".join(f"'{x}'" for x in INITIAL_STATES)


TOP: dict[str, Key] = {
    "name": Key(str, "", "scenario name"),
    "description": Key(str, "", "free text"),
    "initial": Key(str, "equilibrium", "initial state: 'equilibrium' (the mesh's own relative equilibrium; climbers "
                   "at rest stay put), 'straight-unstretched', 'straight-stretched' or 'interpolated' (the coarsest "
                   "mesh's equilibrium on this mesh): starts out of equilibrium, as in the paper's mesh study "
                   "(Table 5; docs/validation.md)", _initial),
}


# ----- typed sections: one frozen dataclass per table, made from its keys --------------
_ANNOTATIONS = {FLOAT: "float", int: "int", bool: "bool", str: "str", (int, list): "int | tuple[int, ...]",
                (int, float, list): "float | tuple[float, ...]", list: "tuple[tuple[float, float], ...]"}


def _section_class(name: str, table: str, keys: dict[str, Key], required=()) -> type:
    """A frozen dataclass with one field per key of ``keys`` (the scenario's ``table``), in
    the table's order; each field's metadata holds its Key, the docstring its unit and
    meaning.  A key whose default is None is None where unset, unless it is ``required``.
    Lists of the TOML text are tuples there (:func:`_section`)."""
    def unset(k: str, key: Key) -> bool:
        return key.default is None and k not in required

    def line(k: str, key: Key) -> str:
        unit = f" [{key.unit}]" if key.unit else ""
        return f"    {k}{unit}: {key.doc}" + (" (None: unset)" if unset(k, key) else "")

    doc = "\n".join([f"The scenario's {table}, validated, SI units (the keys: pse_taichi.scenario's tables).", "",
                     *(line(k, key) for k, key in keys.items())])
    spec = [(k, _ANNOTATIONS[key.kind] + (" | None" if unset(k, key) else ""), field(metadata={"key": key}))
            for k, key in keys.items()]
    cls = make_dataclass(name, spec, frozen=True, namespace={"__doc__": doc})
    cls.__module__ = __name__
    return cls


def _frozen(value):
    """A validated value as a section holds it: lists (per-tether values, a profile) as tuples."""
    return tuple(_frozen(x) for x in value) if isinstance(value, list) else value


def _section(cls: type, table: dict):
    """The section ``cls`` of a validated table (every key present, defaults filled in)."""
    return cls(**{k: _frozen(v) for k, v in table.items()})


SECTIONS: dict[str, type] = {sec: _section_class(sec.capitalize() + "Section", f"[{sec}]", keys)
                             for sec, keys in SCHEMA.items()}
OrbitSection = SECTIONS["orbit"]
TetherSection = SECTIONS["tether"]
SatellitesSection = SECTIONS["satellites"]
SolverSection = SECTIONS["solver"]
MeshSection = SECTIONS["mesh"]
ContactSection = SECTIONS["contact"]
ClimberSection = _section_class("ClimberSection", "[[climber]] table", CLIMBER,
                                required=[k for k in CLIMBER if k not in OPTIONAL_CLIMBER])
ReelSection = _section_class("ReelSection", "[[reel]] table", REEL, required=[k for k in REEL if k != "control_until"])


def _typed(value, key: Key, where: str):
    kinds = key.kind if isinstance(key.kind, tuple) else (key.kind,)
    if isinstance(value, bool) and bool not in kinds:
        raise ScenarioError(f"{where}: expected {'/'.join(k.__name__ for k in kinds)}, got a Boolean")
    if not isinstance(value, kinds):
        raise ScenarioError(f"{where}: expected {'/'.join(k.__name__ for k in kinds)}, got {_shown(value)}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ScenarioError(f"{where}: must be finite, got {value!r}")
    if key.check is not None:
        msg = key.check(value)
        if msg:
            raise ScenarioError(f"{where} = {_shown(value)}: {msg}")
    return float(value) if isinstance(value, int) and not isinstance(value, bool) and key.kind == FLOAT else value


@dataclass(frozen=True)
class Climber:
    """One climber: tether index (0-based), mass kg, schedule (p in m, speed m/s up, delay s)."""
    tether: int
    mass: float
    start: float
    stop: float
    speed: float
    delay: float
    index: int  # position in the scenario's [[climber]] list
    # speed-time table ((t s, v m/s), ...) of a profile or trapezoid; None: the paper's
    # instantaneous start at ``delay`` and stop
    profile: tuple | None = None


class Scenario:
    """A validated scenario, read through its typed sections (frozen, SI units):
    ``orbit``, ``tether``, ``satellites``, ``solver``, ``mesh``, ``contact`` (one
    :data:`SECTIONS` class each), ``climber`` (a tuple of :class:`ClimberSection`, in
    the order of the ``[[climber]]`` tables), ``reel`` (a tuple of :class:`ReelSection`,
    in the order of the ``[[reel]]`` tables) and the top-level ``initial`` and
    ``description`` (``name``: the scenario's name, else its source).

    ``data`` is the same scenario as the nested dict the sections are made from (defaults
    filled in): the TOML side's form, for :meth:`to_toml` and :meth:`get`; leave it
    unchanged (:meth:`set` makes a changed scenario)."""

    def __init__(self, data: dict, source: str = "<dict>"):
        self.source = source
        _check_nesting(data)
        self.data = self._validate(copy.deepcopy(data))
        d = self.data
        self.orbit: OrbitSection = _section(OrbitSection, d["orbit"])
        self.tether: TetherSection = _section(TetherSection, d["tether"])
        self.satellites: SatellitesSection = _section(SatellitesSection, d["satellites"])
        self.solver: SolverSection = _section(SolverSection, d["solver"])
        self.mesh: MeshSection = _section(MeshSection, d["mesh"])
        self.contact: ContactSection = _section(ContactSection, d["contact"])
        self.climber: tuple[ClimberSection, ...] = tuple(_section(ClimberSection, c) for c in d["climber"])
        self.reel: tuple[ReelSection, ...] = tuple(_section(ReelSection, r) for r in d["reel"])
        self.initial: str = d["initial"]
        self.description: str = d["description"]

    # ----- construction ---------------------------------------------------
    @classmethod
    def load(cls, name_or_path: str | Path) -> "Scenario":
        """Load a preset by name (see :func:`list_cases`) or a TOML file.

        A name that ends in ``.toml`` or has a folder part (``./C``, ``runs/C``) is a file;
        otherwise a preset's name loads the preset, even where the working folder holds a
        file or folder of that name (write ``./C`` for that file); any other name is a file.
        """
        name = str(name_or_path)
        p = Path(name_or_path)
        seps = [os.sep] + ([os.altsep] if os.altsep else [])
        if p.suffix == ".toml" or any(sep in name for sep in seps):
            return cls(_read_toml(p), name)
        text = preset_text(name)
        if text is not None:
            return cls(tomllib.loads(text), f"preset {name}")
        if p.exists():
            return cls(_read_toml(p), name)
        raise ScenarioError(f"no preset or file named {name!r} (presets: {', '.join(list_cases())})")

    def with_overrides(self, overrides: dict[str, Any] | list[str] | None) -> "Scenario":
        """A new scenario with ``section.key`` (or ``climber.N.key``) values replaced.

        ``overrides`` is a dict of dotted keys to values, or a list of ``key=value``
        strings whose values are parsed as TOML literals (bare words as strings).
        """
        if not overrides:
            return self
        items = overrides.items() if isinstance(overrides, dict) else [_split_assignment(s) for s in overrides]
        data = copy.deepcopy(self.data)
        for dotted, value in items:
            table, name = _locate(data, dotted)
            table[name] = value
        return Scenario(data, self.source + " (overridden)")

    def get(self, key: str) -> Any:
        """The value of the dotted ``key`` (``section.key``, ``climber.N.key`` or a top-level
        key), defaults filled in; ScenarioError for a key the scenario does not have."""
        table, name = _locate(self.data, key)
        return table[name]

    def set(self, key: str, value: Any) -> "Scenario":
        """A new scenario with the dotted ``key`` set to ``value`` (:meth:`with_overrides`)."""
        return self.with_overrides({key: value})

    # ----- validation -----------------------------------------------------
    @staticmethod
    def _validate(data: dict) -> dict:
        if not isinstance(data, dict):
            raise ScenarioError("a scenario is a table")
        out: dict[str, Any] = {}
        for k in data:
            if k not in SCHEMA and k not in TOP and k not in ("climber", "reel"):
                raise ScenarioError(f"unknown section or key {k!r} (known: "
                                    f"{', '.join([*TOP, *SCHEMA, 'climber', 'reel'])})")
        for k, key in TOP.items():
            out[k] = _typed(data[k], key, k) if k in data else key.default
        for sec, keys in SCHEMA.items():
            given = data.get(sec, {})
            if not isinstance(given, dict):
                raise ScenarioError(f"[{sec}] must be a table")
            for k in given:
                if k not in keys:
                    raise ScenarioError(f"unknown key {k!r} in [{sec}] (known: {', '.join(keys)})")
            out[sec] = {}
            for k, key in keys.items():
                v = given.get(k, key.default)
                out[sec][k] = None if v is None else _typed(v, key, f"{sec}.{k}")
        out["climber"] = _typed_tables(data.get("climber", []), CLIMBER, "climber", OPTIONAL_CLIMBER)
        out["reel"] = _typed_tables(data.get("reel", []), REEL, "reel", OPTIONAL_REEL)
        Scenario._check_consistency(out)
        return out

    @staticmethod
    def _check_consistency(d: dict) -> None:
        m = d["tether"]["count"]
        L = d["tether"]["length"]
        for name in ("elements", "standard_length"):
            v = d[name == "elements" and "tether" or "mesh"][name]
            if isinstance(v, list) and len(v) != m:
                raise ScenarioError(f"{name}: {len(v)} values given for {m} tethers")
        per_tether: dict[int, list] = {}
        for i, c in enumerate(d["climber"], start=1):
            if c["tether"] > m:
                raise ScenarioError(f"climber.{i}.tether = {c['tether']}: there are {m} tethers")
            for k in ("start", "stop"):
                if not 0 < c[k] < L:
                    raise ScenarioError(f"climber.{i}.{k} = {c[k]}: must lie strictly inside (0, L = {L})")
            if c["speed"] != 0 and c["start"] != c["stop"]:
                upward = c["stop"] < c["start"]
                if upward != (c["speed"] > 0):
                    raise ScenarioError(
                        f"climber.{i}: speed {c['speed']} m/s (positive = upward, p decreasing) "
                        f"does not lead from start {c['start']} to stop {c['stop']}")
            if c["profile"] is not None:
                _check_profile_alone(i, c)
            if c["decel"] is not None and c["accel"] is None:
                raise ScenarioError(f"climber.{i}.decel: needs accel (the trapezoid's acceleration)")
            if c["accel"] is not None and (c["speed"] == 0 or c["start"] == c["stop"]):
                raise ScenarioError(f"climber.{i}.accel: needs a cruise speed != 0 and stop != start")
            try:
                _drive(c)
            except ValueError as exc:
                raise ScenarioError(f"climber.{i}: {exc}") from None
            per_tether.setdefault(c["tether"], []).append((i, c))
        for j, cl in per_tether.items():
            _check_no_overtaking(j, cl)
        _check_reels(d)
        if d["mesh"]["min_ratio"] >= d["mesh"]["max_ratio"]:
            raise ScenarioError("mesh.min_ratio must be smaller than mesh.max_ratio")
        if d["solver"]["output_interval"] < d["solver"]["dt"] * (1 - 1e-12):
            raise ScenarioError("solver.output_interval must be >= solver.dt")
        _check_plausible(d)

    # ----- derived --------------------------------------------------------
    @property
    def name(self) -> str:
        return self.data["name"] or self.source

    def climbers(self) -> list[Climber]:
        """The climbers as a run drives them (:class:`Climber`: 0-based tether, the speed
        table of a profile or trapezoid); their keys as given are :attr:`climber`."""
        return [Climber(c["tether"] - 1, c["mass"], c["start"], c["stop"], c["speed"], c["delay"], i,
                        _speed_table(c)) for i, c in enumerate(self.data["climber"])]

    def per_tether(self, section: str, key: str) -> list:
        """The value of a key given once or per tether (``tether.elements``,
        ``mesh.standard_length``) as one value per tether."""
        return _per_tether(getattr(getattr(self, section), key), self.tether.count)

    def tether_params(self) -> list[TetherParams]:
        """Material and end masses of each tether (SI)."""
        t, s = self.tether, self.satellites
        return [TetherParams(t.length, t.density * t.area, t.youngs_modulus * t.area, t.damping,
                             s.main_mass, s.sub_mass) for _ in range(t.count)]

    def contact_distance(self) -> float:
        """The distance, m, at which adjacent tethers touch: ``contact.distance``, default
        the sum of the tether radii."""
        d = self.contact.distance
        return 2.0 * math.sqrt(self.tether.area / math.pi) if d is None else d

    def to_toml(self) -> str:
        """The scenario as TOML text (defaults filled in)."""
        lines = []
        for k in TOP:
            if self.data[k]:
                lines.append(f"{k} = {_toml_value(self.data[k])}")
        for sec in SCHEMA:
            lines.append(f"\n[{sec}]")
            for k, v in self.data[sec].items():
                if v is not None:
                    lines.append(f"{k} = {_toml_value(v)}")
        for c in self.data["climber"]:
            lines.append("\n[[climber]]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in c.items() if v is not None]
        for r in self.data["reel"]:
            lines.append("\n[[reel]]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in r.items()
                      if v is not None and not (k in (*REEL_CONTROL_KEYS, "control") and r["control"] == "none")
                      and not (k == "profile" and r["control"] != "none")]
        return "\n".join(lines) + "\n"


def _read_toml(p: Path) -> dict:
    """The table of a scenario file; ScenarioError for a file that is missing, not a file,
    unreadable, not UTF-8 text (binary) or not TOML."""
    if not p.exists():
        raise ScenarioError(f"scenario file not found: {p}")
    if not p.is_file():
        raise ScenarioError(f"{p}: not a file")
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ScenarioError(f"{p}: cannot read ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{p}: not a UTF-8 text file (byte {exc.start}: {raw[exc.start:exc.start + 1]!r}); "
                            "a scenario is TOML text") from None
    if "\x00" in text:
        raise ScenarioError(f"{p}: contains NUL bytes (a binary file?); a scenario is TOML text")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{p}: not valid TOML: {exc}") from None
    except RecursionError:  # the parser recurses once per level of a list or inline table
        deep = [n for n, line in enumerate(text.splitlines(), start=1)
                if line.count("[") + line.count("{") > MAX_VALUE_NESTING + 2]
        raise ScenarioError(f"{p}: {_too_deep(f'line {deep[0]}' if deep else 'a value')}") from None


def _check_profile_alone(i: int, c: dict) -> None:
    """A profile is the whole schedule: the climber's speed, delay, accel and decel must be
    unset (speed and delay 0); the error says how to unset each one that is set."""
    fixes = [f"--set climber.{i}.{k}=0" for k in ("speed", "delay") if c[k] != 0]
    fixes += [f"remove {k} from its [[climber]] table" for k in ("accel", "decel") if c[k] is not None]
    if fixes:
        given = ", ".join(f"{k} = {c[k]:g}" for k in ("speed", "delay", "accel", "decel")
                          if c[k] is not None and c[k] != 0)
        raise ScenarioError(f"climber.{i}.profile: a profile replaces speed, delay, accel and decel, and this "
                            f"climber has {given} too; add " + " and ".join(fixes))


def _check_nesting(data) -> None:
    """Refuse a value whose lists or inline tables nest deeper than MAX_VALUE_NESTING,
    naming its key; the walk is iterative, so a 30 000-deep list is refused here, not by a
    RecursionError in the copy and validation that follow."""
    stack = [(data, ())]
    while stack:
        v, path = stack.pop()
        if isinstance(v, dict):
            items = v.items()
        elif isinstance(v, list):
            items = enumerate(v, start=1)
        else:
            continue
        # where the key ends: climber.N.key, reel.N.key, a top-level key, section.key
        head = 3 if path[:1] in (("climber",), ("reel",)) else 1 if path[:1] and path[0] in TOP else 2
        if len(path) - head >= MAX_VALUE_NESTING:
            raise ScenarioError(_too_deep(".".join(path[:head])))
        stack.extend((x, path + (str(k),)) for k, x in items)


def _too_deep(key: str) -> str:
    return (f"{key}: lists or tables nested more than {MAX_VALUE_NESTING} deep; a value is a number, a string, "
            "a Boolean or a list of them (a profile: a list of [t, v] pairs)")


def orbital_period(radius: float) -> float:
    """Period of a circular orbit of ``radius`` m about the Earth, s."""
    from .core.constants import MU_EARTH

    return 2.0 * math.pi * math.sqrt(radius ** 3 / MU_EARTH)


def smallest_halved_step(t_end: float) -> float:
    """The shortest step, s, that a Newton failure may halve dt to: t + h keeps
    HALVED_STEP_BITS bits of it up to ``t_end`` s (one ulp of t_end is t_end 2^-52 at most)."""
    return t_end * 2.0 ** (HALVED_STEP_BITS - 52)


def _per_tether(value, count: int) -> list:
    """A value given once or per tether (a list or tuple) as a list of ``count`` values."""
    return list(value) if isinstance(value, (list, tuple)) else [value] * count


def axial_wave_speed(d: dict) -> float:
    """sqrt(E / rho) of the tether material, m/s."""
    return math.sqrt(d["tether"]["youngs_modulus"] / d["tether"]["density"])


def _check_plausible(d: dict) -> None:
    """Values that pass each key's own check but lie outside any physical range of this
    model, or beyond what its numerics resolve (the limits: module constants, docs/scenarios.md)."""
    from .core.constants import MU_EARTH

    t, s, so = d["tether"], d["satellites"], d["solver"]
    R, L = d["orbit"]["radius"], t["length"]
    if R - L <= R_EARTH:
        raise ScenarioError(f"orbit.radius = {R:g} m: the PSE reaches up to tether.length = {L:g} m below its "
                            f"centre of mass and would lie inside the Earth (radius {R_EARTH:g} m); "
                            f"orbit.radius must exceed {R_EARTH + L:g} m")
    if R > R_MAX:
        raise ScenarioError(f"orbit.radius = {R:g} m: beyond Earth's sphere of influence ({R_MAX:g} m) the "
                            "Sun's gravity dominates, which this model leaves out")
    e = d["orbit"]["eccentricity"]
    if R * (1 + e) / (1 - e) > R_MAX:   # the run starts at perigee: orbit.radius is the perigee's
        raise ScenarioError(f"orbit.eccentricity = {e:g}: the orbit from its perigee at orbit.radius = {R:g} m "
                            f"would reach {R * (1 + e) / (1 - e):.3g} m at apogee, beyond Earth's sphere of "
                            f"influence ({R_MAX:g} m, as orbit.radius); with this radius the eccentricity must be "
                            f"at most {(R_MAX - R) / (R_MAX + R):.4g}")
    masses = [("satellites.main_mass", s["main_mass"]), ("satellites.sub_mass", s["sub_mass"])]
    masses += [(f"climber.{i}.mass", c["mass"]) for i, c in enumerate(d["climber"], start=1)]
    for key, m in masses:
        if m < MASS_MIN:
            raise ScenarioError(f"{key} = {m:g} kg: below {MASS_MIN:g} kg, not a satellite or climber")
    rhoA = t["density"] * t["area"]
    total = t["count"] * (s["main_mass"] + s["sub_mass"] + rhoA * L) + sum(c["mass"] for c in d["climber"])
    if total > MASS_SHARE_MAX * M_EARTH:
        heaviest = max(masses, key=lambda km: km[1])
        raise ScenarioError(f"{heaviest[0]} = {heaviest[1]:g} kg: the PSE would weigh {total:.3g} kg, more than "
                            f"{MASS_SHARE_MAX:g} Earth masses ({MASS_SHARE_MAX * M_EARTH:.3g} kg); the model "
                            "takes the Earth as a fixed centre")
    # the gravity-gradient load at most: 3 Omega^2 L times all that hangs on one tether
    w2 = MU_EARTH / R ** 3
    hang = max([s["sub_mass"] + rhoA * L + sum(c["mass"] for c in d["climber"] if c["tether"] == j + 1)
                for j in range(t["count"])])
    strain = 3.0 * w2 * L * hang / (t["youngs_modulus"] * t["area"])
    if strain > STRAIN_MAX:
        raise ScenarioError(f"tether.youngs_modulus = {t['youngs_modulus']:g} Pa, tether.area = {t['area']:g} m^2: "
                            f"EA = {t['youngs_modulus'] * t['area']:.3g} N would stretch the tether by about "
                            f"{strain:.3g} (strain) under the gravity-gradient load of {3 * w2 * L * hang:.3g} N; "
                            f"at most {STRAIN_MAX:g} is physical")
    c_ax = axial_wave_speed(d)
    for i, c in enumerate(d["climber"], start=1):
        speeds = [(f"climber.{i}.speed = {c['speed']:g} m/s", c["speed"])]
        speeds += [(f"climber.{i}.profile, point {n} (t = {t:g} s): {v:g} m/s", v)
                   for n, (t, v) in enumerate(c["profile"] or [], start=1)]
        for what, v in speeds:
            if abs(v) >= CLIMBER_SPEED_SHARE * c_ax:
                raise ScenarioError(f"{what}: must stay below the tether's axial wave speed sqrt(E/rho) = "
                                    f"{c_ax:.4g} m/s")
    period = orbital_period(R)
    if not DT_MIN <= so["dt"] <= period / MIN_STEPS_PER_ORBIT:
        raise ScenarioError(f"solver.dt = {so['dt']:g} s: must lie in [{DT_MIN:g}, {period / MIN_STEPS_PER_ORBIT:.4g}] s "
                            f"(at least {MIN_STEPS_PER_ORBIT} steps per orbit of {period:.6g} s)")
    rows = so["t_end"] / so["output_interval"]
    if rows > MAX_OUTPUT_ROWS:
        raise ScenarioError(f"solver.t_end / solver.output_interval = {rows:.3g} output rows: at most "
                            f"{MAX_OUTPUT_ROWS:g}")
    h_min = smallest_halved_step(so["t_end"])
    if so["dt"] * 0.5 ** so["max_retries"] < h_min:
        most = max(0, math.floor(math.log2(so["dt"] / h_min)))
        raise ScenarioError(f"solver.max_retries = {so['max_retries']}: solver.dt = {so['dt']:g} s halved that often "
                            f"is a step of {so['dt'] * 0.5 ** so['max_retries']:.3g} s, of which t + h keeps fewer "
                            f"than {HALVED_STEP_BITS} bits at solver.t_end = {so['t_end']:g} s (the smallest step "
                            f"there is {h_min:.3g} s); at most {most} for this dt and t_end")
    if t["count"] > 1:
        cd = d["contact"]["distance"]
        cd = 2.0 * math.sqrt(t["area"] / math.pi) if cd is None else cd
        for k in ("spacing_top", "spacing_bottom"):
            if t[k] <= cd:
                raise ScenarioError(f"tether.{k} = {t[k]:g} m: adjacent tethers would touch at t = 0 (the contact "
                                    f"distance, {'contact.distance' if d['contact']['distance'] is not None else 'the sum of the tether radii'}, is {cd:.3g} m)")
    from .core.equilibrium import check_size, mesh_nodes

    msg = check_size(mesh_nodes(_per_tether(t["elements"], t["count"]), len(d["climber"])))
    if msg:
        raise ScenarioError(f"tether.elements = {t['elements']}: {msg}")


def _speed_table(c: dict) -> tuple | None:
    """The climber's speed-time table (from ``profile`` or the ``accel`` trapezoid), or None."""
    from .core.drives import trapezoid

    if c["profile"] is not None:
        return tuple(tuple(row) for row in c["profile"])
    if c["accel"] is not None:
        return tuple(tuple(row) for row in trapezoid(c["start"], c["stop"], c["speed"], c["accel"], c["delay"],
                                                     c["decel"]))
    return None


def _drive(c: dict):
    from .core.drives import ScheduleDrive

    return ScheduleDrive(c["start"], c["stop"], c["speed"], c["delay"], profile=_speed_table(c))


def _typed_tables(tables, keys: dict, what: str, optional=frozenset()) -> list[dict]:
    """The ``[[what]]`` tables, typed: each key of ``keys`` given or defaulted (None only
    for those in ``optional``), a ``profile`` table as floats."""
    if not isinstance(tables, list):
        raise ScenarioError(f"{what}s are given as [[{what}]] tables")
    out = []
    for i, table in enumerate(tables, start=1):
        if not isinstance(table, dict):
            raise ScenarioError(f"{what} {i}: must be a table")
        for k in table:
            if k not in keys:
                raise ScenarioError(f"{what} {i}: unknown key {k!r} (known: {', '.join(keys)})")
        row = {}
        for k, key in keys.items():
            v = table.get(k, key.default)
            if v is None and k not in optional:
                raise ScenarioError(f"{what} {i}: missing key {k!r}")
            row[k] = None if v is None else _typed(v, key, f"{what}.{i}.{k}")
        if row.get("profile") is not None:
            row["profile"] = [[float(t), float(x)] for t, x in row["profile"]]
        out.append(row)
    return out


def reel_drive(r: dict, length: float):
    """The drive of the end node's material coordinate p(t) (m) of the reel table ``r``
    (validated keys) on a tether of ``length`` m: p = L + s(t) at the bottom, -s(t) at the
    top (s the length paid out), stopping for good at the free-length limits."""
    from .core.drives import ScheduleDrive

    bottom = r["end"] == "bottom"
    # the drive's speeds are positive upward (pdot = -v): paying out moves the bottom
    # end down (pdot = +rate) and the top end up (pdot = -rate)
    table = [[t, -x if bottom else x] for t, x in r["profile"]]
    if bottom:
        return ScheduleDrive.within(length, r["min_length"], r["max_length"], table)
    return ScheduleDrive.within(0.0, length - r["max_length"], length - r["min_length"], table)


def reel_gap(r: dict, length: float, climber) -> tuple[float, float]:
    """(t, gap): the least distance in p (m) between the end of the reel table ``r`` and a
    ``climber``'s drive on its tether (positive: the climber on the free tether), and when."""
    from .core.drives import gap_extrema

    end = reel_drive(r, length)
    pairs = gap_extrema(climber, end) if r["end"] == "bottom" else gap_extrema(end, climber)
    return min(pairs, key=lambda x: x[1])


def _check_reels(d: dict) -> None:
    """Each reel on an existing tether, one per tether, its limits around L, its
    satellite able to pay out up to max_length, its rates below the axial wave speed and
    the climbers on the free material all the time."""
    t, s = d["tether"], d["satellites"]
    L, rhoA = t["length"], t["density"] * t["area"]
    seen = {}
    for i, r in enumerate(d["reel"], start=1):
        _check_reel_control(i, r)
        if r["tether"] > t["count"]:
            raise ScenarioError(f"reel.{i}.tether = {r['tether']}: there are {t['count']} tethers")
        if r["tether"] in seen:
            raise ScenarioError(f"reel.{i}: tether {r['tether']} has a reel already (reel.{seen[r['tether']]}); "
                                "one reel per tether")
        seen[r["tether"]] = i
        if not r["min_length"] <= L <= r["max_length"] or r["min_length"] == r["max_length"]:
            raise ScenarioError(f"reel.{i}: min_length = {r['min_length']:g} m and max_length = "
                                f"{r['max_length']:g} m must enclose tether.length = {L:g} m "
                                "(min_length <= L <= max_length, min_length < max_length)")
        which = "main_mass" if r["end"] == "top" else "sub_mass"
        left = s[which] - rhoA * (r["max_length"] - L)
        if left < MASS_MIN:
            raise ScenarioError(f"reel.{i}.max_length = {r['max_length']:g} m: satellites.{which} = {s[which]:g} kg "
                                f"holds {s[which] / rhoA + L:.6g} m of free length at most (rho A = {rhoA:.4g} kg/m; "
                                f"the satellite's mass includes the material stored on its reel)")
        c_ax = axial_wave_speed(d)
        if r["control"] != "none" and r["max_rate"] >= CLIMBER_SPEED_SHARE * c_ax:
            raise ScenarioError(f"reel.{i}.max_rate = {r['max_rate']:g} m/s: must stay below the tether's axial wave "
                                f"speed sqrt(E/rho) = {c_ax:.4g} m/s")
        for n, (tt, v) in enumerate(r["profile"], start=1):
            if abs(v) >= CLIMBER_SPEED_SHARE * c_ax:
                raise ScenarioError(f"reel.{i}.profile, point {n} (t = {tt:g} s): {v:g} m/s: must stay below the "
                                    f"tether's axial wave speed sqrt(E/rho) = {c_ax:.4g} m/s")
        for c_i, c in enumerate(d["climber"], start=1):
            if c["tether"] == r["tether"]:
                t_gap, gap = reel_gap(r, L, _drive(c))
                if gap <= 0.0:
                    raise ScenarioError(f"reel.{i}: the {r['end']} end passes climber.{c_i} (by {-gap:.6g} m at "
                                        f"t = {t_gap:g} s); the climbers must stay on the free tether")


def _check_reel_control(i: int, r: dict) -> None:
    """A reel follows its profile or its controller: with ``control = "libration"`` no
    profile (the reel starts at rest) and a ``control_until``; without, a profile and no
    control key.  A controlled reel's profile is the rest table [[0, 0]] (given or not)."""
    if r["control"] == "none":
        if r["profile"] is None:
            raise ScenarioError(f"reel {i}: missing key 'profile' (or control = 'libration')")
        given = [k for k in REEL_CONTROL_KEYS if r[k] is not None and r[k] != REEL[k].default]
        if given:
            raise ScenarioError(f"reel.{i}.{given[0]} is a key of the libration control: set reel.{i}.control = "
                                "'libration' or leave it out")
        return
    if r["profile"] is not None and any(v != 0.0 for _t, v in r["profile"]):
        raise ScenarioError(f"reel.{i}: control = 'libration' sets the rate; leave out `profile`")
    if r["control_until"] is None:
        raise ScenarioError(f"reel.{i}: control = 'libration' needs `control_until` (s): when the feedback ends")
    r["profile"] = [[0.0, 0.0]]      # at rest until the first command


def _check_no_overtaking(j: int, cl: list) -> None:
    """Climbers on one tether move piecewise quadratically: their gaps are extremal at
    breakpoints and turning points (:func:`pse_taichi.core.drives.gap_extrema`)."""
    from .core.drives import gap_extrema

    drives = [(i, _drive(c)) for i, c in cl]
    for (i1, d1), (i2, d2) in [(a, b) for n, a in enumerate(drives) for b in drives[n + 1:]]:
        order = None
        for t, gap in gap_extrema(d1, d2):
            if gap == 0:
                raise ScenarioError(f"climbers {i1} and {i2} on tether {j} meet (t = {t} s)")
            s = gap > 0
            if order is None:
                order = s
            elif s != order:
                raise ScenarioError(f"climbers {i1} and {i2} on tether {j} would pass each other")


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def _locate(data: dict, dotted: str) -> tuple[dict, str]:
    """(table, name) of a dotted key in a scenario's data: the one resolver of dotted keys
    (the command line's --set, sweeps, designs, the FMU's parameters)."""
    parts = dotted.split(".")
    if parts[0] in ("climber", "reel"):
        what, keys = parts[0], CLIMBER if parts[0] == "climber" else REEL
        if len(parts) != 3 or not parts[1].isdigit():
            raise ScenarioError(f"--set {dotted}: {what} keys are {what}.N.key (N 1-based)")
        n = int(parts[1])
        if not 1 <= n <= len(data[what]):
            raise ScenarioError(f"--set {dotted}: there are {len(data[what])} {what}s")
        if parts[2] not in keys:
            raise ScenarioError(f"--set {dotted}: unknown {what} key {parts[2]!r}")
        return data[what][n - 1], parts[2]
    if len(parts) == 2 and parts[0] in SCHEMA:
        if parts[1] not in SCHEMA[parts[0]]:
            raise ScenarioError(f"--set {dotted}: unknown key {parts[1]!r} in [{parts[0]}]")
        return data[parts[0]], parts[1]
    if len(parts) == 1 and parts[0] in TOP:
        return data, parts[0]
    raise ScenarioError(f"--set {dotted}: unknown key")


def _split_assignment(s: str):
    if "=" not in s:
        raise ScenarioError(f"--set {s!r}: expected section.key=value")
    k, v = s.split("=", 1)
    k, v = k.strip(), v.strip()
    try:
        value = tomllib.loads(f"v = {v}")["v"]
    except RecursionError:  # the parser recurses once per level of a list or inline table
        raise ScenarioError(f"--set {_too_deep(k)}") from None
    except tomllib.TOMLDecodeError:
        if v.lower() in ("nan", "+nan", "-nan", "inf", "+inf", "-inf"):
            value = float(v)
        else:
            value = v
    return k, value


def limits_markdown() -> str:
    """The plausibility limits (:func:`_check_plausible`) as a Markdown table (docs/scenarios.md)."""
    from .core import equilibrium as eq

    dt, t_end = SCHEMA["solver"]["dt"].default, SCHEMA["solver"]["t_end"].default
    retries = math.floor(math.log2(dt / smallest_halved_step(t_end)))
    rows = ["| quantity | limit | why |", "|---|---|---|",
            f"| `orbit.radius` | > {R_EARTH:g} m + `tether.length`, <= {R_MAX:g} m | the whole PSE above the "
            "Earth's surface; inside Earth's sphere of influence (no Sun in the model) |",
            f"| `orbit.eccentricity` | apogee radius (1 + e) / (1 - e) <= {R_MAX:g} m | `orbit.radius` is the "
            "perigee (the run starts there); the whole orbit inside Earth's sphere of influence |",
            f"| `satellites.main_mass`, `sub_mass`, `[[climber]] mass` | >= {MASS_MIN:g} kg each; the PSE's total "
            f"<= {MASS_SHARE_MAX:g} Earth masses | point masses that are bodies; the Earth stays a fixed centre |",
            "| main satellites | heavy enough that the equilibrium has the tethers side by side | otherwise Newton "
            "ends with the support turned radial (for the preset C: 1e6 kg works, 1e5 kg does not) |",
            f"| `tether.youngs_modulus` x `area` | static strain 3 Omega^2 L (m_sub + rho A L + climbers) / EA "
            f"<= {STRAIN_MAX:g} | no material stretches by half under the gravity-gradient load |",
            f"| `[[climber]] speed` and every speed of its `profile` | abs(speed) < {CLIMBER_SPEED_SHARE:g} x "
            "sqrt(E/rho) | a drive cannot outrun the tether's axial wave speed (7071 m/s for the presets) |",
            f"| `[[reel]] max_length` | the satellite's mass - rho A (max_length - L) >= {MASS_MIN:g} kg | the "
            "satellite's mass includes the material stored on its reel, which it pays out |",
            f"| `[[reel]] profile` rates | abs(rate) < {CLIMBER_SPEED_SHARE:g} x sqrt(E/rho) | as a climber's |",
            f"| `solver.dt` | [{DT_MIN:g} s, orbital period / {MIN_STEPS_PER_ORBIT}] | shorter steps drown in "
            "the rounding of t; longer ones do not resolve the orbit (892 s for the presets); also enforced by "
            "`Simulation.advance` for a dt set at run time |",
            f"| `solver.max_retries` | `solver.dt` / 2^max_retries >= `solver.t_end` x 2^-{52 - HALVED_STEP_BITS} "
            f"| a halved step keeps {HALVED_STEP_BITS} bits in t + h at the end time ({retries} retries for the "
            f"defaults' {dt:g} s and {t_end:g} s); the key's own range, at most {MAX_RETRIES}, stops a run that would "
            "stand still |",
            f"| `solver.t_end / output_interval` | <= {MAX_OUTPUT_ROWS:g} rows | output rows are held in memory |",
            "| `tether.spacing_top`, `spacing_bottom` | > the contact distance (`contact.distance`, default the "
            "sum of the tether radii) | tethers that touch at t = 0 |",
            f"| `tether.elements` | the initial equilibrium's estimated memory <= {eq.MEMORY_LIMIT / 2 ** 30:g} GiB "
            f"and 80 % of the memory available | its sparse LU fills in: ~{eq.MEMORY_COEF:.3g} N^{eq.MEMORY_EXP:g} "
            f"bytes for N nodes (about 8100 elements per tether for two tethers); above {eq.PROGRESS_NODES} nodes "
            "`pse run` prints the estimate and each Newton iteration |"]
    return "\n".join(rows)


def schema_markdown() -> str:
    """The scenario keys as a Markdown table (docs/scenarios.md)."""
    def row(name, key):
        rng = key.range.text().removeprefix("must be ") if key.range else ""
        return f"| `{name}` | {key.unit or ''} | `{key.default!r}` | {rng} | {key.doc} |"
    rows = ["| key | unit | default | range | meaning |", "|---|---|---|---|---|"]
    rows += [row(k, key) for k, key in TOP.items()]
    rows += [row(f"{sec}.{k}", key) for sec, keys in SCHEMA.items() for k, key in keys.items()]
    rows += [row(f"[[climber]] {k}", key) for k, key in CLIMBER.items()]
    rows += [row(f"[[reel]] {k}", key) for k, key in REEL.items()]
    return "\n".join(rows)
