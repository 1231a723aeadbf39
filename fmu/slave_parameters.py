"""PSE.fmu's parameters: the table (scenario keys, climbers, ``schedule``), defaults, validation.

:class:`Parameters` is the part of :class:`slave.PSE` that makes the parameter table from
the scenario schema (``pse_taichi.scenario.SCHEMA``), sets a parameter after checking it
against its range and the scenario it would make, and makes the model's scenario from a
parameter set.  The values (``self._params``) are part of the FMU state.
"""
from __future__ import annotations

import math

from pythonfmu.enums import Fmi2Status
from pythonfmu.variables import Boolean, Integer, Real, String

# the parameter ``schedule``: what drives the climbers
SCHEDULE_INPUTS, SCHEDULE_SCENARIO = "inputs", "scenario"


class Param:
    """One FMU parameter: FMI name, scenario key (or None for FMU-level), type, unit, range."""

    def __init__(self, name, key, kind, unit=None, vmin=None, vmax=None, tunable=False, desc="",
                 positive=False, climber=None):
        self.name, self.key, self.kind, self.unit = name, key, kind, unit
        self.vmin, self.vmax, self.tunable, self.desc = vmin, vmax, tunable, desc
        self.positive = positive
        self.climber = climber   # scenario climber index for per-climber parameters

    def typed(self, value):
        """``value`` as this parameter's FMI type (float, int, bool or str)."""
        if self.kind is Real:
            return float(value)
        if self.kind is Integer:
            return int(value)
        return bool(value) if self.kind is Boolean else str(value)


class Parameters:
    """The parameters of one PSE instance (a mixin of :class:`slave.PSE`: it reads the
    scenario ``self._base``, its climbers and their numbering, and logs through ``self.log``)."""

    # the scenario keys the FMU exposes as parameters, with the FMI type and, where the FMU
    # says more than the scenario table, its own description; units, ranges and the other
    # descriptions come from the scenario schema (pse_taichi.scenario.SCHEMA)
    _SCENARIO_PARAMETERS = (
        ("orbit.radius", Real, None), ("orbit.eccentricity", Real, None),
        ("tether.length", Real, None), ("tether.density", Real, None),
        ("tether.youngs_modulus", Real, "Young's modulus E; EA = E * area"), ("tether.area", Real, None),
        ("tether.damping", Real, None), ("tether.elements", Integer, None),
        ("tether.spacing_top", Real, None), ("tether.spacing_bottom", Real, None),
        ("satellites.main_mass", Real, None), ("satellites.sub_mass", Real, None),
        ("mesh.remesh", Boolean, "divide/merge elements next to the climbers (moving mesh); without it a climber "
                                 "stays between its neighbouring mesh nodes"),
        ("solver.integrator", String, None),
        ("solver.dt", Real, "internal time step; the communication step is divided into steps of at most dt"),
        ("solver.tolerance", Real, None), ("solver.max_iterations", Integer, None),
        ("solver.max_retries", Integer, "step halvings after a Newton failure before the step is discarded"),
        ("contact.distance", Real, "contact when adjacent tethers come closer than this"),
        ("contact.stop", Boolean, "stop at the first tether contact (doStep returns fmi2Discard there)"),
    )

    def _schema_param(self, name: str, key: str, spec, kind, desc=None, **kw) -> Param:
        """A parameter whose unit, range and description are those of the scenario key ``spec``."""
        rng = spec.range
        text = desc or spec.doc
        if rng is not None:
            text += f" ({rng.text()})"
        return Param(name, key, kind, spec.unit, rng.lo if rng else None, rng.hi if rng else None,
                      tunable=key == "solver.dt", desc=text,
                      positive=bool(rng and rng.lo == 0 and rng.lo_open), **kw)

    def _parameter_table(self) -> list[Param]:
        schema, climber_schema = self._pse.scenario.SCHEMA, self._pse.scenario.CLIMBER
        P = []
        for key, kind, desc in self._SCENARIO_PARAMETERS:
            if key == "tether.elements" and not isinstance(self._base.tether.elements, int):
                continue      # one count per tether: not a single parameter
            sec, k = key.split(".")
            P.append(self._schema_param(key, key, schema[sec][k], kind, desc))
            if key == "satellites.sub_mass":     # the climbers' parameters follow the satellites'
                P += self._climber_parameters(climber_schema)
        P.append(Param("schedule", None, String,
                        desc=f'what drives the climbers: "{SCHEDULE_INPUTS}" (the speed inputs) or '
                             f'"{SCHEDULE_SCENARIO}" (the scenario\'s own schedules: profile, accel/decel '
                             f'trapezoid, speed and delay; the speed inputs are not used)'
                             + ('; the same for the reels (their rate inputs or their profiles)'
                                if self._base.data["reel"] else '')))
        return P

    def _climber_parameters(self, climber_schema) -> list[Param]:
        P = []
        for c in self._climbers:
            j, k = self._ck[c.index]
            pre = self._climber_name(c.index)
            P.append(self._schema_param(f"{pre}.mass", f"climber.{c.index + 1}.mass", climber_schema["mass"], Real,
                                        f"mass of climber {k} of tether {j}", climber=c.index))
            P.append(Param(f"{pre}.start", f"climber.{c.index + 1}.start", Real, climber_schema["start"].unit, 0.0, None,
                            desc=f"initial position (material coordinate p from the main satellite) of climber {k} of "
                                 f"tether {j}, 0 < p < L", positive=True, climber=c.index))
            P.append(Param(f"{pre}.position_min", None, Real, "m", 0.0, None, desc=f"upper end of the track of climber {k} of tether {j} (smallest p; clipped to the mesh)", climber=c.index))
            P.append(Param(f"{pre}.position_max", None, Real, "m", 0.0, None, desc=f"lower end of the track of climber {k} of tether {j} (largest p; clipped to the mesh)", climber=c.index))
        return P

    def _default(self, p: Param):
        if p.key == "contact.distance":
            return float(self._base.contact_distance())
        if p.key is not None:
            return self._base.get(p.key)
        if p.name == "schedule":
            return self.default_schedule()
        c = self._climbers[p.climber]
        if c.start != c.stop:
            lo, hi = min(c.start, c.stop), max(c.start, c.stop)
        else:
            lo, hi = 0.0, self._base.tether.length   # clipped to the mesh when the model is built
        return float(lo if p.name.endswith("position_min") else hi)

    def default_schedule(self) -> str:
        """The start value of ``schedule``: "scenario" where a climber of the scenario has a
        profile or an accel trapezoid (the scenario is about its schedules), else "inputs"."""
        return SCHEDULE_SCENARIO if any(c.profile is not None for c in self._climbers) else SCHEDULE_INPUTS

    def follows_scenario(self) -> bool:
        """Whether the climbers follow the scenario's schedules (``schedule`` = "scenario")."""
        return self._params["schedule"] == SCHEDULE_SCENARIO

    def _scenario(self, params: dict):
        """The model scenario for a parameter set: with ``schedule`` = "inputs" the climbers
        and reels at rest, the inputs drive them; with "scenario" the climbers keep the
        scenario's schedules and the reels their profiles."""
        if params["schedule"] not in (SCHEDULE_INPUTS, SCHEDULE_SCENARIO):
            raise self._pse.ScenarioError(f'schedule must be "{SCHEDULE_INPUTS}" or "{SCHEDULE_SCENARIO}", '
                                          f'not {params["schedule"]!r}')
        sc = self._base.with_overrides(self._overrides(params))
        # the numbering tether[j].climber[k] must not change
        moved = [ck[0] for ck, now in zip(self._ck, self._numbering(sc.climbers())) if ck != now]
        if moved:
            raise self._pse.ScenarioError(f"the climbers of tether {moved[0]} would change their order (top to bottom)")
        self._check_tracks(params)
        return sc

    def _overrides(self, params: dict) -> dict:
        """The scenario's dotted keys and values that a parameter set changes."""
        over = {}
        for p in self._params_def:
            if p.key is not None:
                if p.key == "contact.distance" and "contact.distance" not in self._user_set:
                    continue  # default: the sum of the tether radii (follows tether.area)
                over[p.key] = params[p.name]
        dt = params["solver.dt"]
        over["solver.output_interval"] = max(self._base.solver.output_interval, dt)
        for c in self._climbers if params["schedule"] == SCHEDULE_INPUTS else ():
            n = c.index + 1
            over[f"climber.{n}.speed"] = 0.0
            over[f"climber.{n}.delay"] = 0.0
            for key in ("profile", "accel", "decel"):   # the speed inputs drive the climbers
                over[f"climber.{n}.{key}"] = None
            over[f"climber.{n}.stop"] = params[self._climber_name(c.index, "start")]
        for n in range(1, len(self._base.data["reel"]) + 1) if params["schedule"] == SCHEDULE_INPUTS else ():
            over[f"reel.{n}.profile"] = [[0.0, 0.0]]     # at rest: the rate inputs drive the reel
        return over

    def _check_tracks(self, params: dict) -> None:
        """ScenarioError unless each climber's track is an interval that holds its start."""
        for c in self._climbers:
            pre = self._climber_name(c.index)
            lo, hi = params[pre + ".position_min"], params[pre + ".position_max"]
            st = params[pre + ".start"]
            if not lo < hi:
                raise self._pse.ScenarioError(f"{pre}.position_min ({lo}) must be < {pre}.position_max ({hi})")
            if not lo <= st <= hi:
                raise self._pse.ScenarioError(f"{pre}.start ({st}) must lie on its track [{lo}, {hi}]")

    def _set_param(self, name: str, value) -> bool:
        """Set a parameter; False (logged) when the value is refused and the old one kept."""
        try:
            p = self._pdef[name]
            if self._initialized and not p.tunable:
                self._reject(name, value, "a fixed parameter can only be set before exitInitializationMode",
                             fail=False)
                return False
            value = p.typed(value)
            why = self._refusal_of(p, value)
            if why:
                self._reject(name, value, why)
                return False
            self._params[name] = value
            self._user_set.add(name)
            self._rejected.pop(name, None)
            if not self._initialized:
                self._dirty = True
            self.log(f"parameter {name} = {value!r}", Fmi2Status.ok, "logAll")
            return True
        except Exception as exc:  # never let an exception reach PythonFMU (fmi2Fatal)
            self._reject(name, value, f"{type(exc).__name__}: {exc}")
            return False

    def _refusal_of(self, p: Param, value) -> str | None:
        """Why parameter ``p`` cannot take ``value`` (of its type): its range, or the
        scenario it would make; None where it can."""
        if p.kind is Real and not math.isfinite(value):
            return "must be finite"
        if p.positive and not value > 0:
            return "must be > 0"
        if p.vmin is not None and value < p.vmin:
            return f"must be >= {p.vmin}"
        try:
            self._scenario(dict(self._params, **{p.name: value}))
        except self._pse.ScenarioError as exc:
            return str(exc)
        return None

    def _reject(self, name, value, why, fail: bool = True) -> None:
        """Refuse a parameter value (fmi2SetXXX cannot return an error status through PythonFMU).

        The old value is kept.  With ``fail`` (a value the model was asked to run with),
        every doStep returns fmi2Discard until a valid value is set, so that the refusal
        cannot go unnoticed; a fixed parameter set after initialization changes nothing.
        """
        msg = f"parameter {name} = {value!r} rejected: {why}; keeping {self._params.get(name)!r}"
        if fail:
            self._rejected[name] = f"{value!r} rejected: {why}"
            msg += "; doStep returns fmi2Discard until a valid value is set"
        self.log(msg, Fmi2Status.error)

    def speed_limit(self) -> float:
        """Largest climber speed, m/s: the tether's axial wave speed sqrt(E / density).

        A climber at or above it would outrun the elastic waves that carry its load along
        the tether; the model (and any real tether) has no meaning there.
        """
        return math.sqrt(self._params["tether.youngs_modulus"] / self._params["tether.density"])

