"""PSE.fmu's variables: their registration, names, metadata and accessors.

:class:`Variables` is the part of :class:`slave.PSE` that registers the FMI variables
(the parameters, ``tether.EA``, the climber speed and reel rate inputs and the outputs, whose names,
descriptions, units and ranges come from ``pse_taichi.outputs``), writes their attributes
for modelDescription.xml, answers the worker's bulk and quiet-input questions, and guards
the fmi2Get/SetXXX accessors (no exception reaches PythonFMU).
"""
from __future__ import annotations

import math
import operator

from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.variables import Boolean, Integer, Real, String


class Variables:
    """The FMI variables of one PSE instance (a mixin of :class:`slave.PSE`)."""

    def _numbering(self, climbers) -> list[tuple[int, int]]:
        return self._pse.outputs.climber_numbering([c.tether for c in climbers], [c.start for c in climbers])

    def _climber_name(self, index: int, field: str | None = None) -> str:
        """The FMU's name of climber ``index`` (0-based), or of its ``field``: the speed
        input's name from :mod:`pse_taichi.outputs`, the climber's parameters the same
        ``tether[j].climber[k]`` prefix with their own field."""
        j, k = self._ck[index]
        speed = self._pse.outputs.name("speed", j, climber=k)
        return speed if field == "speed" else speed.rsplit(".", 1)[0] + ("" if field is None else f".{field}")

    def _reel_name(self, index: int) -> str:
        """The FMU's name of the rate input of reel ``index`` (the ``[[reel]]`` tables' order, 0-based)."""
        j, end = self._reel_ends[index]
        return self._pse.outputs.name(f"reel_rate_{end}", j + 1)

    def _input_slots(self) -> dict[str, tuple[str, int]]:
        """Input name -> (the attribute holding its value, index): the climber speeds, then
        the reel rates, in the order of their registration."""
        slots = {self._climber_name(c.index, "speed"): ("_speed", c.index) for c in self._climbers}
        slots.update((self._reel_name(i), ("_reel_rate", i)) for i in range(len(self._reel_ends)))
        return slots

    def _register(self) -> None:
        R = self.register_variable
        for p in self._params_def:
            var = Fmi2Variability.tunable if p.tunable else Fmi2Variability.fixed
            getter = (lambda n=p.name: self._params[n])
            setter = (lambda v, n=p.name: self._set_param(n, v))
            R(p.kind(p.name, causality=Fmi2Causality.parameter, variability=var, initial=Fmi2Initial.exact,
                     description=p.desc, getter=getter, setter=setter), nested=False)
        R(Real("tether.EA", causality=Fmi2Causality.calculatedParameter, variability=Fmi2Variability.fixed,
               initial=Fmi2Initial.calculated, description="axial stiffness EA = youngs_modulus * area",
               getter=lambda: self._params["tether.youngs_modulus"] * self._params["tether.area"]), nested=False)
        for c in self._climbers:
            name = self._climber_name(c.index, "speed")
            R(Real(name, causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                   description="climber speed along the tether (rate of unstretched arc length), positive upward "
                               "(toward the main satellite); held over each communication step",
                   getter=lambda i=c.index: self._speed[i],
                   setter=lambda v, i=c.index: self._set_speed(i, v)), nested=False)
        for i, (_j, end) in enumerate(self._reel_ends):
            R(Real(self._reel_name(i), causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                   description=self._pse.outputs.quantity(f"reel_rate_{end}").description
                               + ("; not used: the reel's rate is fed back from the libration (control = "
                                  "'libration')" if self._reel_controlled[i] else "; held over each communication step"),
                   getter=lambda i=i: self._reel_rate[i],
                   setter=lambda v, i=i: self._set_reel_rate(i, v)), nested=False)
        for name in self.sim.output_names():
            if name == "contact":
                R(Boolean(name, causality=Fmi2Causality.output, variability=Fmi2Variability.discrete,
                          initial=Fmi2Initial.exact, description=self._pse.outputs.description(name),
                          getter=lambda: bool(self._out["contact"])), nested=False)
            else:
                R(Real(name, causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                       initial=Fmi2Initial.exact, description=self._pse.outputs.description(name),
                       getter=lambda n=name: self._out[n]), nested=False)

    def values_getter(self, names: list[str]):
        """One call returning the current values of the Real variables ``names`` in this
        order, for the out-of-process FMU's worker, which packs the inputs and outputs
        after every doStep (fmu/worker.py): None unless they are inputs (climber speeds,
        reel rates) followed by outputs, as registered."""
        slots = self._input_slots()
        k = 0
        while k < len(names) and names[k] in slots:
            k += 1
        si, outs = [slots[n] for n in names[:k]], names[k:]
        if not set(outs) <= set(self.sim.output_names()) - {"contact"}:
            return None
        get = operator.itemgetter(*outs) if outs else None
        pick = get if len(outs) > 1 else (lambda d: (get(d),)) if outs else (lambda d: ())

        def values() -> list[float]:
            # the lists are read at each call: a restored FMU state replaces them
            return [getattr(self, a)[i] for a, i in si] + list(pick(self._out))
        return values

    def quiet_inputs(self) -> dict[str, tuple[float, float]]:
        """The inputs whose fmi2SetReal only stores the value, with fmi2OK and no message,
        for values strictly inside (lo, hi): the climber speeds and reel rates below the limit.  The
        out-of-process FMU's binary keeps such sets and sends them with the next doStep
        (one round trip per communication step; fmu/worker.py)."""
        if self.follows_scenario():
            return {}            # a set warns that the input is not used (_set_speed)
        lim = self.speed_limit()
        return {name: (-lim, lim) for name in self._input_slots()}

    def variable_metadata(self) -> dict[str, dict[str, str]]:
        """Per variable name: the Real attributes (unit, displayUnit, min, max) for modelDescription.xml."""
        meta: dict[str, dict[str, str]] = {}
        for p in self._params_def:
            if p.kind is not Real:
                a = {}
                if p.kind is Integer and p.vmin is not None:
                    a["min"] = str(int(p.vmin))
                meta[p.name] = a
                continue
            a = {"start": _xml_float(self._params[p.name])}   # 17 digits (PythonFMU writes 16)
            if p.unit:
                a["unit"] = p.unit
            if p.vmin is not None:
                a["min"] = repr(float(p.vmin))
            if p.vmax is not None:
                a["max"] = repr(float(p.vmax))
            meta[p.name] = a
        meta["tether.EA"] = {"unit": "N", "min": "0.0"}
        lim = self.speed_limit()
        for c in self._climbers:
            meta[self._climber_name(c.index, "speed")] = {
                "unit": "m/s", "start": _xml_float(self._speed[c.index]), "min": repr(-lim), "max": repr(lim)}
        for i in range(len(self._reel_ends)):
            meta[self._reel_name(i)] = {"unit": "m/s", "start": _xml_float(self._reel_rate[i]), "min": repr(-lim),
                                        "max": repr(lim)}
        outputs = self._pse.outputs
        for name in self.sim.output_names():
            q = outputs.parse(name).quantity        # unit, display unit and range from pse_taichi.outputs
            meta[name] = {k: v for k, v in (("unit", q.unit), ("displayUnit", q.display_unit),
                                            ("min", None if q.vmin is None else repr(float(q.vmin))),
                                            ("max", None if q.vmax is None else repr(float(q.vmax)))) if v is not None}
            if name != "contact":
                meta[name]["start"] = _xml_float(self._out[name])
        return meta

    def initial_unknowns(self) -> dict[str, list[str]]:
        """Calculated parameters and the parameters they depend on (ModelStructure/InitialUnknowns)."""
        return {"tether.EA": ["tether.youngs_modulus", "tether.area"]}

    # PythonFMU turns any exception into fmi2Fatal and its error path releases the Python
    # objects that its destructor releases again; so the accessors log and carry on.
    def _guard(self, what, fn, vrs, *args):
        try:
            return fn(vrs, *args)
        except Exception as exc:
            self.log(f"{what}({list(vrs)}): {type(exc).__name__}: {exc}", Fmi2Status.error)
            return None

    def get_real(self, vrs):
        r = self._guard("getReal", super().get_real, vrs)
        return r if r is not None else [math.nan] * len(vrs)

    def get_integer(self, vrs):
        r = self._guard("getInteger", super().get_integer, vrs)
        return r if r is not None else [0] * len(vrs)

    def get_boolean(self, vrs):
        r = self._guard("getBoolean", super().get_boolean, vrs)
        return r if r is not None else [False] * len(vrs)

    def get_string(self, vrs):
        r = self._guard("getString", super().get_string, vrs)
        return r if r is not None else [""] * len(vrs)

    def _set_values(self, what: str, kind, vrs, values) -> Fmi2Status:
        """fmi2SetXXX: every reference is checked first (one bad reference: nothing is set,
        fmi2Error); then the values are set in order, a refused value keeps its old one and
        makes the result fmi2Error (the other values are set).  PythonFMU ignores the status."""
        try:
            vrs, values = list(vrs), list(values)
            for vr in vrs:
                var = self.vars.get(vr)
                if var is None or not isinstance(var, kind) or var.setter is None \
                        or var.causality not in (Fmi2Causality.parameter, Fmi2Causality.input):
                    why = "unknown" if var is None else f"{var.name}: not a settable {kind.__name__}"
                    self.log(f"{what}({vrs}): value reference {vr} {why}; nothing set", Fmi2Status.error)
                    return Fmi2Status.error
            ok = True
            for vr, value in zip(vrs, values):
                ok = self.vars[vr].setter(value) is not False and ok
            return Fmi2Status.ok if ok else Fmi2Status.error
        except Exception as exc:
            self.log(f"{what}({vrs}): {type(exc).__name__}: {exc}", Fmi2Status.error)
            return Fmi2Status.error

    def set_real(self, vrs, values):
        return self._set_values("setReal", Real, vrs, values)

    def set_integer(self, vrs, values):
        return self._set_values("setInteger", Integer, vrs, values)

    def set_boolean(self, vrs, values):
        return self._set_values("setBoolean", Boolean, vrs, values)

    def set_string(self, vrs, values):
        return self._set_values("setString", String, vrs, values)


def _xml_float(x) -> str:
    """A double as xs:double text, all 17 digits."""
    x = float(x)
    if math.isnan(x):
        return "NaN"
    if math.isinf(x):
        return "INF" if x > 0 else "-INF"
    return repr(x)
