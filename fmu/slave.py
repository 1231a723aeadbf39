"""PSE.fmu: the FMI 2.0 co-simulation slave (a PythonFMU 0.7.0 ``Fmi2Slave``) around :class:`pse_taichi.Simulation`.

This file is the slave *template*.  The out-of-process FMU (the default build) copies it
into ``resources/worker/slave.py``, where the worker process (``fmu/worker.py``) runs it
and adds the FMI state machine and error statuses; the ``--in-process`` build copies it
as ``resources/<module>.py`` with a module name unique to the build (PythonFMU imports
the slave by file name into ``sys.modules``: two different PSE FMUs in one process must
not share a module).  The model itself is not copied here: the slave drives the same
``pse_taichi`` package as the Python API (bundled in ``resources/python``; see
:func:`_import_model`).

FMI behaviour (no method lets an exception escape: PythonFMU 0.7.0 maps one to fmi2Fatal
and frees the Python object; ``do_step`` returning False is fmi2Discard; the setters
return an ``Fmi2Status``, which the worker passes on and PythonFMU ignores):

- inputs ``tether[j].climber[k].speed`` (m/s, up > 0) are applied at the start of each
  communication step and held over it; the model sub-steps with its internal step
  ``solver.dt`` and lands exactly on the communication point;
- the parameter ``schedule`` = "scenario" (the start value where a climber of the
  scenario has a profile or an accel trapezoid) makes the climbers follow the scenario's
  own schedules instead, and the speed inputs are not used (a set warns once);
- NaN/inf speed, a speed at or beyond the axial wave speed sqrt(E / density), a step size
  <= 0 or not finite, a communication point that is not the FMU's current time, a
  parameter value that was rejected: fmi2Discard, nothing changes;
- a climber driven past the end of its track (``position_min`` / ``position_max``) stops
  there and a warning is logged once;
- a Newton failure (after the step halvings of ``solver.max_retries``) or two climbers of
  one tether meeting: fmi2Discard, the
  state is that of the last good internal step;
- tether contact with ``contact.stop`` true: fmi2Discard at the contact time, ``contact``
  is true; with ``contact.stop`` false: a warning and the run goes on;
- the FMU state (get/set/serialize) is the whole internal state: model state, drive
  schedules, inputs as applied, parameters, output cache.
"""
from __future__ import annotations

import copy
import io
import math
import operator
import os
import pickle
import sys
import traceback
from pathlib import Path

from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.fmi2slave import Fmi2Slave
from pythonfmu.variables import Boolean, Integer, Real, String

STATE_FORMAT = "pse-fmu-state/1"
# the parameter ``schedule``: what drives the climbers
SCHEDULE_INPUTS, SCHEDULE_SCENARIO = "inputs", "scenario"
SCENARIO_FILE = "scenario.toml"
MODEL_NAME_FILE = "model_name.txt"
BUNDLE_DIR = "python"
BUNDLE_HASH_FILE = "bundle_hash.txt"


def _import_model(resources: str | None, persistent: bool = True):
    """Import pse_taichi: the copy already in this process, else the one bundled in the FMU.

    A process holds one ``pse_taichi`` (it owns the process's single ``ti.init``), so an
    FMU loaded by a Python host that already imported the package uses that copy.
    Otherwise the sources bundled in ``resources/python`` are imported, so that the FMU
    runs the model it was built with and needs only the dependencies (taichi, numpy,
    scipy) installed.  The bundle is imported from a copy in a cache directory keyed by
    its content hash (``$PSE_FMU_CACHE``, default ``$XDG_CACHE_HOME/pse_fmu`` or
    ``~/.cache/pse_fmu``), because hosts such as ``fmpy.simulate_fmu`` delete the
    extracted FMU while the imported modules live on in the process.
    ``PSE_FMU_USE_INSTALLED=1`` imports an installed ``pse_taichi`` instead.  A worker
    process of the out-of-process FMU (``persistent=False``) imports ``resources/python``
    itself: it ends in fmi2FreeInstance, before any host deletes the extracted FMU.
    """
    if "pse_taichi" not in sys.modules:
        # check the dependencies before importing any (a half-imported SciPy in an
        # interpreter that PythonFMU started makes the process abort at exit)
        import importlib.util

        missing = [m for m in ("numpy", "scipy", "taichi") if importlib.util.find_spec(m) is None]
        if missing:
            raise ModuleNotFoundError(
                f"PSE.fmu needs the Python packages {', '.join(missing)} (missing) in the interpreter "
                f"{sys.executable or '(embedded)'} {sys.version.split()[0]}; sys.path = {sys.path}; "
                f"set PYTHONPATH to a site-packages that has taichi, numpy and scipy")
    if "pse_taichi" not in sys.modules and resources and os.environ.get("PSE_FMU_USE_INSTALLED", "") != "1":
        bundle = Path(resources) / BUNDLE_DIR
        if (bundle / "pse_taichi" / "__init__.py").is_file():
            where = str(_persistent_bundle(bundle, Path(resources)) if persistent else bundle)
            if where not in sys.path:
                sys.path.insert(0, where)
    import pse_taichi
    import pse_taichi.outputs  # noqa: F401 - the output table and the scenario schema, as pse.outputs/.scenario
    import pse_taichi.scenario  # noqa: F401
    from pse_taichi.core import runtime

    return pse_taichi, runtime


def _persistent_bundle(bundle: Path, resources: Path) -> Path:
    """A copy of resources/python that outlives the extracted FMU (falls back to the bundle)."""
    import shutil
    import tempfile

    try:
        digest = (resources / BUNDLE_HASH_FILE).read_text().strip()
        base = os.environ.get("PSE_FMU_CACHE") or os.path.join(
            os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "pse_fmu")
        target = Path(base) / f"bundle-{digest}"
        if not (target / "pse_taichi" / "__init__.py").is_file():
            Path(base).mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(prefix=".incoming-", dir=base))
            shutil.copytree(bundle / "pse_taichi", tmp / "pse_taichi")
            try:
                tmp.rename(target)
            except OSError:  # another process was faster
                shutil.rmtree(tmp, ignore_errors=True)
        return target
    except Exception:
        return bundle


def _init_taichi_if_imported() -> None:
    """After a failed set-up: initialise Taichi if it was imported (see PSE._setup)."""
    try:
        rt = sys.modules.get("pse_taichi.core.runtime")
        if rt is not None:
            rt.init_taichi()
    except Exception:
        pass


class _StateUnpickler(pickle.Unpickler):
    """Unpickle an FMU state: plain data, NumPy arrays/scalars and pse_taichi classes only.

    Classes (not functions) of ``pse_taichi`` and ``numpy`` are allowed, as the state
    holds model objects (events, the mesh of a moving-mesh run); among other globals
    only NumPy's array/scalar reconstructors and a few builtin containers.
    """

    _FUNCTIONS = {
        ("numpy.core.multiarray", "_reconstruct"), ("numpy.core.multiarray", "scalar"),
        ("numpy._core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "scalar"),
        ("numpy.core.numeric", "_frombuffer"), ("numpy._core.numeric", "_frombuffer"),
        ("copyreg", "_reconstructor"),
    }
    _BUILTINS = {("builtins", n) for n in ("set", "frozenset", "complex", "slice", "range", "object",
                                           "bytearray", "float", "int", "bool", "str", "list", "tuple",
                                           "dict")} | {("collections", "OrderedDict"), ("collections", "deque"),
                                                       ("collections", "defaultdict")}

    def find_class(self, module, name):
        if (module, name) in self._FUNCTIONS or (module, name) in self._BUILTINS:
            return super().find_class(module, name)
        top = module.split(".")[0]
        if top in ("numpy", "pse_taichi"):
            obj = super().find_class(module, name)
            if isinstance(obj, type):
                return obj
        raise pickle.UnpicklingError(f"FMU state: refusing to load {module}.{name}")


class _Param:
    """One FMU parameter: FMI name, scenario key (or None for FMU-level), type, unit, range."""

    def __init__(self, name, key, kind, unit=None, vmin=None, vmax=None, tunable=False, desc="",
                 positive=False, climber=None):
        self.name, self.key, self.kind, self.unit = name, key, kind, unit
        self.vmin, self.vmax, self.tunable, self.desc = vmin, vmax, tunable, desc
        self.positive = positive
        self.climber = climber   # scenario climber index for per-climber parameters


class PSE(Fmi2Slave):
    """Partial space elevator (parallel tethers, moving climbers): NPFEM-ALE model of pse_taichi."""

    author = "pse_taichi"
    description = ("Partial space elevator with parallel tethers and moving climbers (NPFEM-ALE, "
                   "Taichi kernels, SciPy sparse Newton); climber speeds in, libration, tensions, "
                   "separation out")
    version = "0.1.0"
    license = "MIT"
    escapes_printf = True    # log() doubles '%' (the host's logger takes a printf format)

    # ------------------------------------------------------------------ set-up
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._out_of_process = bool(kwargs.get("out_of_process", False))   # run by fmu/worker.py
        self.modelName = "PSE"
        self._failed: str | None = None      # a reason why do_step refuses (set-up, model build)
        self._rejected: dict[str, str] = {}  # parameter -> why its last value was rejected
        self._dirty = False
        self._initialized = False
        self._user_set: set[str] = set()     # parameters set by the master (contact.distance follows the area otherwise)
        self._t0 = 0.0
        self._out: dict = {}
        self._unused_warned: set[str] = set()   # inputs set although schedule = "scenario" (warned once)
        try:
            self._setup()
        except Exception as exc:
            # An exception here would make fmi2Instantiate fail, but PythonFMU 0.7.0's error
            # path releases its Python objects and its destructor releases them again.
            # The instance is created instead, without variables, and every doStep is
            # discarded with this reason.
            self._failed = f"PSE.fmu could not be set up: {type(exc).__name__}: {exc}"
            self.setup_error = traceback.format_exc()
            self.log(self._failed, Fmi2Status.error)
            _init_taichi_if_imported()

    def _setup(self) -> None:
        res = Path(self.resources) if self.resources else Path(__file__).resolve().parent
        name_file = res / MODEL_NAME_FILE
        if name_file.is_file():
            self.modelName = name_file.read_text().strip() or "PSE"
        self._pse, self._runtime = _import_model(str(res), persistent=not self._out_of_process)
        # ti.init right after the import, on the instantiating thread: it compiles the
        # kernels there (below), and an interpreter that PythonFMU started and finalizes
        # aborts at exit if taichi was imported but never initialised
        self._runtime.init_taichi()
        self._base = self._pse.Scenario.load(res / SCENARIO_FILE)
        solver = self._base.solver
        self._climbers = self._base.climbers()
        # (j, k) of each climber: tether j, k-th from the main satellite down (the outputs' numbering)
        self._ck: list[tuple[int, int]] = self._numbering(self._climbers)
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=solver.t_end,
                                                    step_size=solver.output_interval)
        self._params_def = self._parameter_table()
        self._params = {p.name: self._default(p) for p in self._params_def}
        self._pdef = {p.name: p for p in self._params_def}
        self._speed = [float(c.speed) for c in self._climbers]  # inputs, m/s
        # the model: built now, on the instantiating thread, which also compiles the Taichi
        # kernels there (a master may call doStep from worker threads)
        self._build_model()
        self._register()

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

    def _schema_param(self, name: str, key: str, spec, kind, desc=None, **kw) -> _Param:
        """A parameter whose unit, range and description are those of the scenario key ``spec``."""
        rng = spec.range
        text = desc or spec.doc
        if rng is not None:
            text += f" ({rng.text()})"
        return _Param(name, key, kind, spec.unit, rng.lo if rng else None, rng.hi if rng else None,
                      tunable=key == "solver.dt", desc=text,
                      positive=bool(rng and rng.lo == 0 and rng.lo_open), **kw)

    def _parameter_table(self) -> list[_Param]:
        schema, climber_schema = self._pse.scenario.SCHEMA, self._pse.scenario.CLIMBER
        P = []
        for key, kind, desc in self._SCENARIO_PARAMETERS:
            if key == "tether.elements" and not isinstance(self._base.tether.elements, int):
                continue      # one count per tether: not a single parameter
            sec, k = key.split(".")
            P.append(self._schema_param(key, key, schema[sec][k], kind, desc))
            if key == "satellites.sub_mass":     # the climbers' parameters follow the satellites'
                P += self._climber_parameters(climber_schema)
        P.append(_Param("schedule", None, String,
                        desc=f'what drives the climbers: "{SCHEDULE_INPUTS}" (the speed inputs) or '
                             f'"{SCHEDULE_SCENARIO}" (the scenario\'s own schedules: profile, accel/decel '
                             f'trapezoid, speed and delay; the speed inputs are not used)'))
        return P

    def _numbering(self, climbers) -> list[tuple[int, int]]:
        return self._pse.outputs.climber_numbering([c.tether for c in climbers], [c.start for c in climbers])

    def _climber_name(self, index: int, field: str | None = None) -> str:
        """The FMU's name of climber ``index`` (0-based), or of its ``field``: the speed
        input's name from :mod:`pse_taichi.outputs`, the climber's parameters the same
        ``tether[j].climber[k]`` prefix with their own field."""
        j, k = self._ck[index]
        speed = self._pse.outputs.name("speed", j, climber=k)
        return speed if field == "speed" else speed.rsplit(".", 1)[0] + ("" if field is None else f".{field}")

    def _climber_parameters(self, climber_schema) -> list[_Param]:
        P = []
        for c in self._climbers:
            j, k = self._ck[c.index]
            pre = self._climber_name(c.index)
            P.append(self._schema_param(f"{pre}.mass", f"climber.{c.index + 1}.mass", climber_schema["mass"], Real,
                                        f"mass of climber {k} of tether {j}", climber=c.index))
            P.append(_Param(f"{pre}.start", f"climber.{c.index + 1}.start", Real, climber_schema["start"].unit, 0.0, None,
                            desc=f"initial position (material coordinate p from the main satellite) of climber {k} of "
                                 f"tether {j}, 0 < p < L", positive=True, climber=c.index))
            P.append(_Param(f"{pre}.position_min", None, Real, "m", 0.0, None, desc=f"upper end of the track of climber {k} of tether {j} (smallest p; clipped to the mesh)", climber=c.index))
            P.append(_Param(f"{pre}.position_max", None, Real, "m", 0.0, None, desc=f"lower end of the track of climber {k} of tether {j} (largest p; clipped to the mesh)", climber=c.index))
        return P

    def _default(self, p: _Param):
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
        at rest, the inputs drive them; with "scenario" the climbers keep the scenario's
        schedules."""
        if params["schedule"] not in (SCHEDULE_INPUTS, SCHEDULE_SCENARIO):
            raise self._pse.ScenarioError(f'schedule must be "{SCHEDULE_INPUTS}" or "{SCHEDULE_SCENARIO}", '
                                          f'not {params["schedule"]!r}')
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
        sc = self._base.with_overrides(over)
        # the numbering tether[j].climber[k] must not change
        moved = [ck[0] for ck, now in zip(self._ck, self._numbering(sc.climbers())) if ck != now]
        if moved:
            raise self._pse.ScenarioError(f"the climbers of tether {moved[0]} would change their order (top to bottom)")
        for c in self._climbers:
            pre = self._climber_name(c.index)
            lo, hi = params[pre + ".position_min"], params[pre + ".position_max"]
            st = params[pre + ".start"]
            if not lo < hi:
                raise self._pse.ScenarioError(f"{pre}.position_min ({lo}) must be < {pre}.position_max ({hi})")
            if not lo <= st <= hi:
                raise self._pse.ScenarioError(f"{pre}.start ({st}) must lie on its track [{lo}, {hi}]")
        return sc

    def _build_model(self) -> None:
        """Build the Simulation for the current parameters (raises ScenarioError)."""
        sc = self._scenario(self._params)
        sim = self._pse.Simulation(sc)
        for c in self._climbers:
            pre = self._climber_name(c.index)
            want = self._params[pre + ".position_min"], self._params[pre + ".position_max"]
            lo, hi = sim.set_climber_limits(c.index, *want)
            if (lo, hi) != want and self._initialized is not None:
                self.log(f"the track of {pre} is clipped to [{lo:.6g}, {hi:.6g}] m by its neighbouring mesh nodes "
                         f"(asked [{want[0]:.6g}, {want[1]:.6g}] m): on a fixed mesh a climber stays between them "
                         f"(fewer elements or mesh.remesh = true)",
                         Fmi2Status.warning)
        self.sim = sim
        if "contact.distance" not in self._user_set:
            self._params["contact.distance"] = float(sc.contact_distance())
        self._scenario_toml = sc.to_toml()
        self._applied: list[float | None] = [None] * len(self._climbers)
        self._end_warned = [False] * len(self._climbers)
        self._contact_warned = False
        self._out = sim.outputs(reset_window=True)
        self._built_params = dict(self._params)

    # ------------------------------------------------------------- variables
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
        for name in self.sim.output_names():
            if name == "contact":
                R(Boolean(name, causality=Fmi2Causality.output, variability=Fmi2Variability.discrete,
                          initial=Fmi2Initial.exact, description=self._pse.outputs.description(name),
                          getter=lambda: bool(self._out["contact"])), nested=False)
            else:
                R(Real(name, causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                       initial=Fmi2Initial.exact, description=self._pse.outputs.description(name),
                       getter=lambda n=name: self._out[n]), nested=False)

    def _set_param(self, name: str, value) -> bool:
        """Set a parameter; False (logged) when the value is refused and the old one kept."""
        try:
            p = self._pdef[name]
            if self._initialized and not p.tunable:
                self._reject(name, value, "a fixed parameter can only be set before exitInitializationMode",
                             fail=False)
                return False
            if p.kind is Real:
                value = float(value)
                if not math.isfinite(value):
                    self._reject(name, value, "must be finite")
                    return False
            elif p.kind is Integer:
                value = int(value)
            elif p.kind is Boolean:
                value = bool(value)
            else:
                value = str(value)
            if p.positive and not value > 0:
                self._reject(name, value, "must be > 0")
                return False
            if p.vmin is not None and value < p.vmin:
                self._reject(name, value, f"must be >= {p.vmin}")
                return False
            trial = dict(self._params, **{name: value})
            try:
                self._scenario(trial)
            except self._pse.ScenarioError as exc:
                self._reject(name, value, str(exc))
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

    def _set_speed(self, i: int, value) -> bool:
        # stored as given; doStep refuses a non-finite speed or one beyond the limit (fmi2Discard),
        # so that a master sees the refusal where it can retry the step
        try:
            self._speed[i] = float(value)
        except Exception:
            self._speed[i] = math.nan
        name = self._climber_name(i, "speed")
        if self.follows_scenario():
            if name not in self._unused_warned:
                self._unused_warned.add(name)
                self.log(f'input {name} = {value!r} is not used: the climbers follow the scenario\'s schedules '
                         f'(schedule = "{SCHEDULE_SCENARIO}"; set schedule = "{SCHEDULE_INPUTS}" before '
                         f'exitInitializationMode for the inputs to drive them)', Fmi2Status.warning)
        elif not math.isfinite(self._speed[i]):
            self.log(f"input {name} = {value!r} is not finite: the next doStep will be discarded", Fmi2Status.warning)
        elif not abs(self._speed[i]) < self.speed_limit():
            self.log(f"input {name} = {value!r} m/s is beyond the climbers' limit {self.speed_limit():.6g} m/s: "
                     f"the next doStep will be discarded", Fmi2Status.warning)
        return True

    def values_getter(self, names: list[str]):
        """One call returning the current values of the Real variables ``names`` in this
        order, for the out-of-process FMU's worker, which packs the inputs and outputs
        after every doStep (fmu/worker.py): None unless they are climber speeds followed
        by outputs, as registered."""
        speed = {self._climber_name(c.index, "speed"): c.index for c in self._climbers}
        k = 0
        while k < len(names) and names[k] in speed:
            k += 1
        si, outs = [speed[n] for n in names[:k]], names[k:]
        if not set(outs) <= set(self.sim.output_names()) - {"contact"}:
            return None
        get = operator.itemgetter(*outs) if outs else None
        pick = get if len(outs) > 1 else (lambda d: (get(d),)) if outs else (lambda d: ())

        def values() -> list[float]:
            sp = self._speed
            return [sp[i] for i in si] + list(pick(self._out))
        return values

    def quiet_inputs(self) -> dict[str, tuple[float, float]]:
        """The inputs whose fmi2SetReal only stores the value, with fmi2OK and no message,
        for values strictly inside (lo, hi): the climber speeds below the limit.  The
        out-of-process FMU's binary keeps such sets and sends them with the next doStep
        (one round trip per communication step; fmu/worker.py)."""
        if self.follows_scenario():
            return {}            # a set warns that the input is not used (_set_speed)
        lim = self.speed_limit()
        return {self._climber_name(c.index, "speed"): (-lim, lim) for c in self._climbers}

    def speed_limit(self) -> float:
        """Largest climber speed, m/s: the tether's axial wave speed sqrt(E / density).

        A climber at or above it would outrun the elastic waves that carry its load along
        the tether; the model (and any real tether) has no meaning there.
        """
        return math.sqrt(self._params["tether.youngs_modulus"] / self._params["tether.density"])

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

    # ------------------------------------------------------------- FMI calls
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        try:
            self._t0 = float(start_time)
        except Exception as exc:  # pragma: no cover
            self.log(f"setupExperiment: {exc}", Fmi2Status.error)

    def exit_initialization_mode(self):
        try:
            if self._dirty and not self._rejected and not self._failed:
                try:
                    self._build_model()
                except Exception as exc:
                    self._failed = f"the model cannot be built with these parameters: {exc}"
                    self.log(self._failed + "; doStep will return fmi2Discard", Fmi2Status.error)
            self._dirty = False
            self._initialized = True
        except Exception as exc:  # pragma: no cover
            self._failed = f"exitInitializationMode: {type(exc).__name__}: {exc}"
            self.log(self._failed, Fmi2Status.error)

    def now(self) -> float:
        """The FMU's current communication time, s."""
        return self._t0 + self.sim.t

    def do_step(self, current_time: float, step_size: float) -> bool:
        try:
            return self._do_step(float(current_time), float(step_size))
        except Exception as exc:  # never let an exception reach PythonFMU (fmi2Fatal, instance freed)
            self.log(f"doStep({current_time}, {step_size}) failed: {type(exc).__name__}: {exc}\n"
                     + traceback.format_exc(), Fmi2Status.error)
            return False

    def _discard(self, why: str) -> bool:
        self.log(why + " (fmi2Discard; state unchanged)", Fmi2Status.error)
        return False

    def _do_step(self, current_time: float, step_size: float) -> bool:
        if not self._initialized:
            self.exit_initialization_mode()
        if self._failed and not hasattr(self, "sim"):
            return self._discard(self._failed)
        if self._rejected:
            return self._discard("doStep: rejected parameter values: " + "; ".join(
                f"{k} = {v}" for k, v in self._rejected.items()))
        if self._failed:
            return self._discard(self._failed)
        sim = self.sim
        if sim.contact_event is not None and sim.stop_at_contact:
            return self._discard(f"doStep: the run stopped at the first tether contact ({sim.contact_event}); "
                                 f"set contact.stop = false to go on through contacts")
        if not (math.isfinite(step_size) and step_size > 0):
            return self._discard(f"doStep: communication step size {step_size!r} must be > 0 and finite")
        now = self.now()
        if not (math.isfinite(current_time) and abs(current_time - now) <= 1e-9 * max(1.0, abs(now))):
            return self._discard(f"doStep: communication point {current_time!r} s is not the current time "
                                 f"{now!r} s of the FMU (roll back with fmi2SetFMUstate to step from another time)")
        lim = self.speed_limit()
        for i, v in enumerate(() if self.follows_scenario() else self._speed):   # unused inputs are not checked
            if not math.isfinite(v):
                return self._discard("doStep: input {} = {!r} is not finite".format(
                    self._climber_name(i, "speed"), v))
            if not abs(v) < lim:
                return self._discard("doStep: input {} = {!r} m/s is beyond the climbers' limit: |speed| must be "
                                     "below the axial wave speed sqrt(E / density) = {:.6g} m/s".format(
                                         self._climber_name(i, "speed"), v, lim))
        sim.set_time_step(self._params["solver.dt"])   # tunable; BDF2 takes the step ratio in its stride (generalized-alpha is one-step)
        for i, v in enumerate(() if self.follows_scenario() else self._speed):
            if self._applied[i] is None or v != self._applied[i]:
                sim.set_climber_speed(i, v)
                self._applied[i] = v
                self._end_warned[i] = False
        t_target = (current_time - self._t0) + step_size
        ok = True
        try:
            # the next doStep most likely has this one's size: its first step is then started
            # by this one's last (no change of numbers either way)
            going = sim.advance(t_target, t_target + step_size)
        except self._pse.SimulationStopped as exc:
            self._out = sim.outputs(reset_window=True)
            self.log(f"doStep: the model stopped at t = {self.now():.9g} s (the state is that of the last good "
                     f"step): {exc}", Fmi2Status.error)
            return False
        self._check_ends()
        ev = sim.contact_event
        if not going:
            self.log(f"tether contact: {ev}; stopped there (contact.stop = true)", Fmi2Status.warning)
            ok = False
        elif ev is not None and not self._contact_warned:
            self.log(f"tether contact: {ev}; going on (contact.stop = false, there is no contact force)",
                     Fmi2Status.warning)
            self._contact_warned = True
        self._out = sim.outputs(reset_window=True)
        return ok

    def _check_ends(self) -> None:
        sim = self.sim
        for i, v in enumerate(self._applied):
            if v is None or v == 0.0 or self._end_warned[i]:
                continue
            drv = sim.drives[i]
            if drv.rate(sim.t) == 0.0:
                lo, hi = sim.climber_limits(i)
                p = drv.position(sim.t)
                self.log("climber {} of tether {} is at the end of its track (p = {:.6g} m, track [{:.6g}, {:.6g}] m): "
                         "it stopped there although its speed input is {:g} m/s".format(
                             self._ck[i][1], self._ck[i][0], p, lo, hi, v), Fmi2Status.warning)
                self._end_warned[i] = True

    def terminate(self):
        pass

    def log(self, msg, status=Fmi2Status.ok, category=None, debug=None):
        # the host's logger takes the message as a printf format
        super().log(str(msg).replace("%", "%%"), status, category)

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

    # ------------------------------------------------------------- FMU state
    _FMU_FIELDS = ("_speed", "_t0", "_failed", "_rejected", "_dirty", "_initialized", "_applied",
                   "_end_warned", "_contact_warned", "_out", "_params", "_user_set")

    def _get_fmu_state(self):
        try:
            s = {"format": STATE_FORMAT, "scenario_toml": self._scenario_toml,
                 "built_params": dict(self._built_params), "sim": self.sim.get_state(),
                 "sim_dt": self.sim.dt}
            for k in self._FMU_FIELDS:
                s[k] = copy.deepcopy(getattr(self, k))
            return s
        except Exception as exc:
            self.log(f"getFMUstate failed: {type(exc).__name__}: {exc}", Fmi2Status.error)
            return {"format": "invalid", "error": str(exc)}

    @staticmethod
    def check_fmu_state(state) -> str | None:
        """Why ``state`` is not an FMU state of PSE.fmu (None if it is one)."""
        if isinstance(state, dict) and state.get("format") == STATE_FORMAT:
            missing = [k for k in ("scenario_toml", "built_params", "sim", "sim_dt", *PSE._FMU_FIELDS) if k not in state]
            return f"not a complete PSE FMU state (missing {', '.join(missing)})" if missing else None
        why = state.get("error", state.get("format")) if isinstance(state, dict) else type(state).__name__
        return f"not a PSE FMU state ({why})"

    def _set_fmu_state(self, state) -> bool:
        """Restore a state; False (logged, nothing changed) if it is refused.

        A state that fails half way (a model that cannot be rebuilt with its parameters, a
        truncated or edited model state) is undone: the instance's attributes, its model
        and the model's state and time step are put back as they were."""
        saved = {k: v for k, v in self.__dict__.items() if k not in ("vars", "log_queue")}
        saved_sim = (self.sim.get_state(), self.sim.dt) if hasattr(self, "sim") else None
        try:
            why = self.check_fmu_state(state)
            if why:
                raise ValueError(why)
            if state["scenario_toml"] != self._scenario_toml:
                # a state of an instance with other parameters: rebuild the model first
                # (a failed build is undone with the rest below: ``saved`` holds every attribute)
                self._params, self._user_set = dict(state["built_params"]), set(state["_user_set"])
                self._build_model()
            self.sim.set_state(state["sim"])
            self.sim.set_time_step(state["sim_dt"])
            for k in self._FMU_FIELDS:
                setattr(self, k, copy.deepcopy(state[k]))
            return True
        except Exception as exc:
            for k in [k for k in self.__dict__ if k not in saved and k not in ("vars", "log_queue")]:
                del self.__dict__[k]
            self.__dict__.update(saved)
            if saved_sim is not None:
                self.sim.set_state(saved_sim[0])
                self.sim.set_time_step(saved_sim[1])
            self.log(f"setFMUstate failed, state unchanged: {type(exc).__name__}: {exc}", Fmi2Status.error)
            return False

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        try:
            return pickle.dumps(state, protocol=4)
        except Exception:   # never raise into PythonFMU; an empty state is refused when set
            return b""

    @staticmethod
    def _fmu_state_from_bytes(data: bytes):
        try:
            return _StateUnpickler(io.BytesIO(data)).load()
        except Exception as exc:
            return {"format": "invalid", "error": f"cannot deserialize: {exc}"}


def _xml_float(x) -> str:
    """A double as xs:double text, all 17 digits."""
    x = float(x)
    if math.isnan(x):
        return "NaN"
    if math.isinf(x):
        return "INF" if x > 0 else "-INF"
    return repr(x)
