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

- inputs ``tether[j].climber[k].speed`` (m/s, up > 0) and, for the ends with a
  ``[[reel]]``, ``tether[j].reel_rate_top`` / ``tether[j].reel_rate_bottom`` (m/s of
  unstretched length paid out, negative reels in) are applied at the start of each
  communication step and held over it; the model sub-steps with its internal step
  ``solver.dt`` and lands exactly on the communication point; a reel with ``control =
  "libration"`` follows its controller in either schedule (its rate input is not used);
- the parameter ``schedule`` = "scenario" (the start value where a climber of the
  scenario has a profile or an accel trapezoid) makes the climbers follow the scenario's
  own schedules (and the reels their profiles) instead, and the inputs are not used (a
  set warns once);
- NaN/inf speed or reel rate, one at or beyond the axial wave speed sqrt(E / density), a step size
  <= 0 or not finite, a communication point that is not the FMU's current time, a
  parameter value that was rejected: fmi2Discard, nothing changes;
- a climber driven past the end of its track (``position_min`` / ``position_max``) stops
  there and a warning is logged once; so does a reel at a limit of its free length
  (:meth:`pse_taichi.Simulation.reel_limits`);
- a Newton failure (after the step halvings of ``solver.max_retries``) or two climbers of
  one tether meeting: fmi2Discard, the
  state is that of the last good internal step;
- tether contact with ``contact.stop`` true: fmi2Discard at the contact time, ``contact``
  is true; with ``contact.stop`` false: a warning and the run goes on;
- the FMU state (get/set/serialize) is the whole internal state: model state, drive
  schedules, inputs as applied, parameters, output cache.

The slave's parts, each a module beside this one (copied with it into the FMU):
``slave_parameters`` (the parameter table, defaults, validation, the model's scenario),
``slave_variables`` (the FMI variables, their metadata and accessors) and
``slave_states`` (the FMU state and its rollback).  This module holds the set-up and the
stepping.
"""
from __future__ import annotations

import importlib
import math
import os
import sys
import traceback
import types
from pathlib import Path

from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status
from pythonfmu.fmi2slave import Fmi2Slave


def _part(name: str):
    """The slave's part ``name`` (``fmu/<name>.py``): ``pse_fmu.<name>`` in the package; where
    this file is not in it (an FMU's ``resources/worker/slave.py`` or, in-process,
    ``resources/<module>.py``), the file ``<name>.py`` beside it, as a submodule of a package
    made here for that folder (named after this module, which an in-process build makes
    unique to its sources: two FMUs' copies in one process stay apart)."""
    if __package__:
        return importlib.import_module(f"{__package__}.{name}")
    home = f"{__name__}_parts"
    if home not in sys.modules:
        pkg = types.ModuleType(home)
        pkg.__path__ = [os.path.dirname(os.path.abspath(__file__))]
        sys.modules[home] = pkg
    return importlib.import_module(f"{home}.{name}")


_parameters, _variables, _states = (_part(n) for n in ("slave_parameters", "slave_variables", "slave_states"))
SCHEDULE_INPUTS, SCHEDULE_SCENARIO = _parameters.SCHEDULE_INPUTS, _parameters.SCHEDULE_SCENARIO
STATE_FORMAT = _states.STATE_FORMAT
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


def cache_dir() -> str:
    """The folder of the FMU's caches, each entry named by the hash of what it is made
    from: ``$PSE_FMU_CACHE``, default ``$XDG_CACHE_HOME/pse_fmu`` or ``~/.cache/pse_fmu``;
    deleting it loses nothing but time."""
    return os.environ.get("PSE_FMU_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "pse_fmu")


def _persistent_bundle(bundle: Path, resources: Path) -> Path:
    """A copy of resources/python that outlives the extracted FMU (falls back to the bundle)."""
    import shutil
    import tempfile

    try:
        digest = (resources / BUNDLE_HASH_FILE).read_text().strip()
        base = cache_dir()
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


class PSE(_states.FmuStates, _variables.Variables, _parameters.Parameters, Fmi2Slave):
    """Partial space elevator (parallel tethers, moving climbers): NPFEM-ALE model of pse_taichi.

    The parameters, the variables and the FMU state are its parts (:class:`Parameters`,
    :class:`Variables`, :class:`FmuStates`); here: the set-up, the model build, the
    stepping and the inputs."""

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
        # (tether 0-based, end) of each [[reel]] table and its rate input (m/s paid out; at rest to start)
        self._reel_ends = [(r["tether"] - 1, r["end"]) for r in self._base.data["reel"]]
        self._reel_rate = [0.0] * len(self._reel_ends)
        # a reel with control = "libration" follows its controller: its rate input is not used
        self._reel_controlled = [r["control"] != "none" for r in self._base.data["reel"]]
        # the model: built now, on the instantiating thread, which also compiles the Taichi
        # kernels there (a master may call doStep from worker threads)
        self._build_model()
        self._register()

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
        self._reel_applied: list[float | None] = [None] * len(self._reel_ends)
        self._reel_end_warned = [False] * len(self._reel_ends)
        self._contact_warned = False
        self._out = sim.outputs(reset_window=True)
        self._built_params = dict(self._params)

    # ------------------------------------------------------------- inputs
    def _set_speed(self, i: int, value) -> bool:
        return self._store_input(self._speed, i, value, self._climber_name(i, "speed"), "climbers", "schedules")

    def _set_reel_rate(self, i: int, value) -> bool:
        return self._store_input(self._reel_rate, i, value, self._reel_name(i), "reels", "profiles")

    def _store_input(self, store: list, i: int, value, name: str, whose: str, plan: str) -> bool:
        # stored as given; doStep refuses a non-finite value or one beyond the limit (fmi2Discard),
        # so that a master sees the refusal where it can retry the step
        try:
            store[i] = float(value)
        except Exception:
            store[i] = math.nan
        if self.follows_scenario():
            if name not in self._unused_warned:
                self._unused_warned.add(name)
                self.log(f'input {name} = {value!r} is not used: the {whose} follow the scenario\'s {plan} '
                         f'(schedule = "{SCHEDULE_SCENARIO}"; set schedule = "{SCHEDULE_INPUTS}" before '
                         f'exitInitializationMode for the inputs to drive them)', Fmi2Status.warning)
        elif not math.isfinite(store[i]):
            self.log(f"input {name} = {value!r} is not finite: the next doStep will be discarded", Fmi2Status.warning)
        elif not abs(store[i]) < self.speed_limit():
            self.log(f"input {name} = {value!r} m/s is beyond the {whose}' limit {self.speed_limit():.6g} m/s: "
                     f"the next doStep will be discarded", Fmi2Status.warning)
        return True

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
        why = self._refusal(current_time, step_size) or self._input_refusal()
        if why:
            return self._discard(why)
        self.sim.set_time_step(self._params["solver.dt"])   # tunable; BDF2 takes the step ratio in its stride (generalized-alpha is one-step)
        self._apply_inputs()
        return self._advance((current_time - self._t0) + step_size, step_size)

    def _refusal(self, current_time: float, step_size: float) -> str | None:
        """Why a doStep from ``current_time`` over ``step_size`` s is refused (None: it is not)."""
        if self._failed and not hasattr(self, "sim"):
            return self._failed
        if self._rejected:
            return "doStep: rejected parameter values: " + "; ".join(f"{k} = {v}" for k, v in self._rejected.items())
        if self._failed:
            return self._failed
        sim = self.sim
        if sim.contact_event is not None and sim.stop_at_contact:
            return (f"doStep: the run stopped at the first tether contact ({sim.contact_event}); "
                    f"set contact.stop = false to go on through contacts")
        if not (math.isfinite(step_size) and step_size > 0):
            return f"doStep: communication step size {step_size!r} must be > 0 and finite"
        now = self.now()
        if not (math.isfinite(current_time) and abs(current_time - now) <= 1e-9 * max(1.0, abs(now))):
            return (f"doStep: communication point {current_time!r} s is not the current time "
                    f"{now!r} s of the FMU (roll back with fmi2SetFMUstate to step from another time)")
        return None

    def _input_refusal(self) -> str | None:
        """Why the speed and reel-rate inputs cannot drive the next step (None: they can;
        unused inputs are not checked)."""
        if self.follows_scenario():
            return None
        lim = self.speed_limit()
        given = [(self._climber_name(i, "speed"), v, "climbers", "speed") for i, v in enumerate(self._speed)]
        given += [(self._reel_name(i), v, "reels", "rate") for i, v in enumerate(self._reel_rate)]
        for name, v, whose, what in given:
            if not math.isfinite(v):
                return "doStep: input {} = {!r} is not finite".format(name, v)
            if not abs(v) < lim:
                return ("doStep: input {} = {!r} m/s is beyond the {}' limit: |{}| must be "
                        "below the axial wave speed sqrt(E / density) = {:.6g} m/s".format(name, v, whose, what, lim))
        return None

    def _apply_inputs(self) -> None:
        """Hand the model the speed and reel-rate inputs that changed since they were last
        applied (the climbers first, then the reels: the order of the direct API's calls
        does not change the numbers, both only cut drives before the next step)."""
        if self.follows_scenario():
            return
        for i, v in enumerate(self._speed):
            if self._applied[i] is None or v != self._applied[i]:
                self.sim.set_climber_speed(i, v)
                self._applied[i] = v
                self._end_warned[i] = False
        for i, ((j, end), v) in enumerate(zip(self._reel_ends, self._reel_rate)):
            if self._reel_controlled[i]:
                continue
            if self._reel_applied[i] is None or v != self._reel_applied[i]:
                self.sim.set_reel_rate(j, end, v)
                self._reel_applied[i] = v
                self._reel_end_warned[i] = False

    def _advance(self, t_target: float, step_size: float) -> bool:
        """Advance the model to ``t_target`` (s of model time): False where it stopped (a
        Newton failure, climbers meeting, a contact with contact.stop), logged."""
        sim = self.sim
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
        elif ev is not None and not self._contact_warned:
            self.log(f"tether contact: {ev}; going on (contact.stop = false, there is no contact force)",
                     Fmi2Status.warning)
            self._contact_warned = True
        self._out = sim.outputs(reset_window=True)
        return bool(going)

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
        for i, ((j, end), v) in enumerate(zip(self._reel_ends, self._reel_applied)):
            if v is None or v == 0.0 or self._reel_end_warned[i]:
                continue
            reel = sim.reel(j, end)
            if reel.drive.rate(sim.t) == 0.0:
                lo, hi = sim.reel_limits(reel)
                self.log("the reel at the {} of tether {} is at a limit (end node p = {:.6g} m, limits [{:.6g}, {:.6g}] m: "
                         "the free-length limits, the end element kept off the climbers' tracks): it stopped there "
                         "although its rate input is {:g} m/s".format(end, j + 1, reel.drive.position(sim.t), lo, hi, v),
                         Fmi2Status.warning)
                self._reel_end_warned[i] = True

    def terminate(self):
        pass

    def log(self, msg, status=Fmi2Status.ok, category=None, debug=None):
        # the host's logger takes the message as a printf format
        super().log(str(msg).replace("%", "%%"), status, category)
