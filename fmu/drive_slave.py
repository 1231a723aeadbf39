"""ClimberDrive.fmu: an example climber drive for system-level co-simulation with PSE.fmu.

A trapezoidal speed profile with end limits, pure Python (PythonFMU 0.7.0):
- before ``start_time`` the speed is 0; then it ramps at ``acceleration`` to the cruise
  speed ``speed_max`` (m/s, positive upward = toward the main satellite = p decreasing);
- it brakes at ``acceleration`` so that it stops at the end of the track:
  ``position_min`` when moving up, ``position_max`` when moving down, using the measured
  climber position (input ``position``, from PSE's ``tether[j].climber[k].position``);
- output ``speed`` (m/s), to PSE's ``tether[j].climber[k].speed``; ``stopped`` is true
  once the drive has reached its limit.

The output after doStep(t, h) is the speed commanded for the next step, computed from
the position at t predicted to t + h (no direct feedthrough: the system has no
algebraic loop and a Jacobi master such as libcosim's fixed-step algorithm and a
hand-written fmpy loop give the same result).
"""
from __future__ import annotations

import json
import math

from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.fmi2slave import Fmi2Slave
from pythonfmu.variables import Boolean, Real

_PARAMS = (
    # name, default, unit, description
    ("speed_max", 50.0, "m/s", "cruise speed, positive upward (toward the main satellite)"),
    ("acceleration", 0.5, "m/s2", "ramp-up and braking acceleration (> 0)"),
    ("start_time", 0.0, "s", "time the drive starts"),
    ("position_min", 100e3, "m", "upper end of the track (smallest material coordinate p)"),
    ("position_max", 900e3, "m", "lower end of the track (largest material coordinate p)"),
)


class ClimberDrive(Fmi2Slave):
    """Climber drive: speed profile (ramp, cruise, brake) with end limits."""

    author = "pse_taichi"
    description = "Climber drive for PSE.fmu: trapezoidal speed profile that stops at the end of its track"
    version = "0.1.0"
    license = "MIT"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.modelName = "ClimberDrive"
        self.p = {name: float(v) for name, v, _u, _d in _PARAMS}
        self.position = 500e3
        self.speed = 0.0
        self.stopped = False
        self._t0 = 0.0
        self.t = 0.0
        for name, _v, _u, desc in _PARAMS:
            self.register_variable(Real(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable,
                                        initial=Fmi2Initial.exact, description=desc,
                                        getter=lambda n=name: self.p[n],
                                        setter=lambda v, n=name: self._set(n, v)), nested=False)
        self.register_variable(Real("position", causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                                    description="measured climber position: material coordinate p, m",
                                    getter=lambda: self.position,
                                    setter=lambda v: setattr(self, "position", float(v))), nested=False)
        self.register_variable(Real("speed", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                                    initial=Fmi2Initial.exact, description="commanded climber speed, positive upward",
                                    getter=lambda: self.speed), nested=False)
        self.register_variable(Boolean("stopped", causality=Fmi2Causality.output, variability=Fmi2Variability.discrete,
                                       initial=Fmi2Initial.exact, description="true once the drive reached its limit",
                                       getter=lambda: self.stopped), nested=False)

    def _set(self, name, v):
        v = float(v)
        if not math.isfinite(v) or (name == "acceleration" and not v > 0):
            self.log(f"parameter {name} = {v!r} rejected (must be finite{', > 0' if name == 'acceleration' else ''})",
                     Fmi2Status.error)
            return
        self.p[name] = v

    def variable_metadata(self):
        meta = {name: {"unit": u} for name, _v, u, _d in _PARAMS}
        meta["acceleration"]["min"] = "0.0"
        meta["position"] = {"unit": "m", "min": "0.0"}
        meta["speed"] = {"unit": "m/s"}
        return meta

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._t0 = self.t = float(start_time)

    def command(self, t: float, position: float) -> float:
        """Speed at time t for a climber at ``position`` (m/s, up > 0)."""
        p = self.p
        vmax = p["speed_max"]
        if t < p["start_time"] or vmax == 0.0 or self.stopped:
            return 0.0
        a = p["acceleration"]
        dist = position - p["position_min"] if vmax > 0 else p["position_max"] - position
        if dist <= 0.0:
            self.stopped = True
            return 0.0
        v = min(abs(vmax), a * (t - p["start_time"]), math.sqrt(2.0 * a * dist))
        return math.copysign(v, vmax)

    def do_step(self, current_time, step_size):
        try:
            if not (math.isfinite(step_size) and step_size > 0) or abs(current_time - self.t) > 1e-9 * max(1.0, abs(self.t)):
                self.log(f"doStep({current_time}, {step_size}) refused: the FMU is at t = {self.t}", Fmi2Status.error)
                return False
            if not math.isfinite(self.position):
                self.log(f"input position = {self.position!r} is not finite", Fmi2Status.error)
                return False
            t1 = current_time + step_size
            predicted = self.position - self.speed * step_size   # pdot = -speed
            self.speed = self.command(t1, predicted)
            self.t = t1
            return True
        except Exception as exc:  # never let an exception reach PythonFMU (fmi2Fatal)
            self.log(f"doStep failed: {type(exc).__name__}: {exc}", Fmi2Status.error)
            return False

    # whole state, JSON-serialisable
    def _get_fmu_state(self):
        return {"p": dict(self.p), "position": self.position, "speed": self.speed, "stopped": self.stopped,
                "t": self.t, "t0": self._t0}

    def _set_fmu_state(self, s):
        try:
            self.p = dict(s["p"])
            self.position, self.speed, self.stopped = s["position"], s["speed"], s["stopped"]
            self.t, self._t0 = s["t"], s["t0"]
        except Exception as exc:
            self.log(f"setFMUstate failed: {exc}", Fmi2Status.error)

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        return json.dumps(state).encode()

    @staticmethod
    def _fmu_state_from_bytes(data: bytes):
        return json.loads(data.decode())
