"""Shared fixtures of the FMU tests (a local pytest plugin, no tests here).

FMU test modules load it with ``pytest_plugins = ["test_fmu_plugin"]``.  Session fixtures
build each FMU once per test session into a session temp directory.  The FMUs are the
out-of-process ones (``pse fmu build``): fmpy loads only their C binary into the pytest
process, the model runs in one worker process per instance.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
REF_ROOT = ROOT / "tests" / "data" / "fmu"


# ------------------------------------------------------------------ hooks
@pytest.hookimpl(hookwrapper=True)
def pytest_pyfunc_call(pyfuncitem):
    """The test body runs with one value of PYTEST_CURRENT_TEST.  The FMU keeps a freed
    instance's worker for the next instance only where the host's environment is the same
    (a worker runs in the environment it was started in), and pytest writes the test's
    name and phase into that variable: every test would start a fresh worker otherwise."""
    os.environ["PYTEST_CURRENT_TEST"] = "pse FMU tests"
    yield


# ------------------------------------------------------------------ fixtures
@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fmus")


_built: dict[str, Path] = {}


def build(case: str, where: Path, model_name: str = "PSE", **kw) -> Path:
    from pse_fmu.build import build_fmu

    key = f"{case}:{model_name}:{sorted(kw.items())}"
    if key not in _built:
        _built[key] = build_fmu(case, where / f"{model_name}.fmu", model_name=model_name, **kw)
    return _built[key]


@pytest.fixture(scope="session")
def pse_fmu(fmu_dir) -> Path:
    """PSE.fmu from preset C (the default build)."""
    return build("C", fmu_dir)


@pytest.fixture(scope="session")
def drive_fmu(fmu_dir) -> Path:
    from pse_fmu.build import build_drive_fmu

    if "drive" not in _built:
        _built["drive"] = build_drive_fmu(fmu_dir / "ClimberDrive.fmu")
    return _built["drive"]


# ------------------------------------------------------------------ helpers
def load_script(folder: str, name: str):
    """``<folder>/<name>.py`` of the repository (a script, not a package module) as a
    module, its sibling imports (such as cosim/_common.py) resolved from that folder."""
    import importlib.util
    import sys

    where = str(ROOT / folder)
    sys.path.insert(0, where)
    try:
        spec = importlib.util.spec_from_file_location(f"{folder}_{name}", ROOT / folder / f"{name}.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        return mod
    finally:
        sys.path.remove(where)


_unzipped: dict[Path, str] = {}


def unzipped(fmu_path: Path) -> str:
    """One extraction of each FMU for the whole session.  The FMU keeps a freed instance's
    worker idle for the next instance of the same folder, so tests that share the folder
    start their instances on a warm worker (the model is built afresh on it: see
    test_fmu_warm.py) instead of paying a fresh Python and Taichi each."""
    from fmpy import extract

    key = Path(fmu_path).resolve()
    if key not in _unzipped:
        _unzipped[key] = extract(str(key), unzipdir=str(key.with_suffix("")) + "_unzipped")
    return _unzipped[key]


class Recorder:
    """fmi2 logger callback that keeps (status, category, message)."""

    def __init__(self):
        from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2CallbackAllocateMemoryTYPE, \
            fmi2CallbackFreeMemoryTYPE
        from fmpy import calloc, free

        self.messages: list[tuple[int, str, str]] = []

        def log(_env, _inst, status, category, message):
            self.messages.append((status, (category or b"").decode(), (message or b"").decode()))

        self._log = fmi2CallbackLoggerTYPE(log)
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = self._log
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)

    def find(self, text: str, status: int | None = None) -> list[str]:
        return [m for s, _c, m in self.messages if text in m and (status is None or s == status)]

    def clear(self):
        self.messages.clear()


class Instance:
    """One FMU2Slave instance with name-based access (frees itself on close)."""

    def __init__(self, fmu_path: Path, name: str = "pse", start: dict | None = None, logging: bool = True,
                 unzip: str | None = None, own_folder: bool = False):
        """``unzip``: the FMU's extracted folder; by default the session's one (see
        :func:`unzipped`), with ``own_folder`` a fresh one, deleted at :meth:`close`."""
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        self.md = read_model_description(str(fmu_path))
        self.dir = extract(str(fmu_path)) if own_folder else unzip or unzipped(fmu_path)
        self._own_dir = own_folder
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.rec = Recorder()
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate(callbacks=self.rec.callbacks, loggingOn=logging)
        self.t = 0.0
        self.closed = False
        if start is not None:
            self.initialize(start)

    def initialize(self, start: dict | None = None, t0: float = 0.0):
        self.fmu.setupExperiment(startTime=t0)
        self.fmu.enterInitializationMode()
        for k, v in (start or {}).items():
            self.set(k, v)
        self.fmu.exitInitializationMode()
        self.t = t0
        return self

    def set(self, name, value) -> int:
        """fmi2SetXXX of one variable; returns the fmi2Status (0 ok, 3 error, ...)."""
        from fmpy.fmi1 import FMICallException

        v = self.vars[name]
        try:
            {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger, "Boolean": self.fmu.setBoolean,
             "String": self.fmu.setString}[v.type]([v.valueReference], [value])
        except FMICallException as exc:
            return exc.status
        return 0

    def get(self, name):
        v = self.vars[name]
        if v.type == "String":
            return self.fmu.getString([v.valueReference])[0].decode()
        return {"Real": self.fmu.getReal, "Integer": self.fmu.getInteger, "Boolean": self.fmu.getBoolean,
                "String": self.fmu.getString}[v.type]([v.valueReference])[0]

    def outputs(self) -> dict:
        return {n: self.get(n) for n, v in self.vars.items() if v.causality == "output"}

    def step(self, h: float, t: float | None = None) -> int:
        """doStep from the current time (or t); returns the fmi2Status (0 ok, 2 discard, ...)."""
        from fmpy.fmi1 import FMICallException

        t = self.t if t is None else t
        try:
            self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        except FMICallException as exc:
            return exc.status
        self.t = t + h
        return 0

    def close(self):
        if not self.closed:
            self.closed = True
            try:
                self.fmu.terminate()
            except Exception:
                pass
            self.fmu.freeInstance()
            if self._own_dir:
                import shutil

                shutil.rmtree(self.dir, ignore_errors=True)


@pytest.fixture
def instances():
    """Factory of Instance objects, all freed at the end of the test."""
    made = []

    def make(*a, **kw):
        inst = Instance(*a, **kw)
        made.append(inst)
        return inst

    yield make
    for inst in reversed(made):
        inst.close()


def same(a: dict, b: dict):
    """Every output of ``a`` equal to ``b``'s, bit for bit (the same code on the same input)."""
    for n in a:
        assert a[n] == b[n], f"{n}: {a[n]!r} != {b[n]!r}"


def status_of(fn, *args) -> int:
    """The FMI status of ``fn(*args)``: 0 (fmi2OK), or the status fmpy raised it with."""
    from fmpy.fmi1 import FMICallException

    try:
        fn(*args)
    except FMICallException as exc:
        return exc.status
    return 0


def future(inst, n=3):
    """The outputs after each of ``n`` further 10 s communication steps of ``inst``."""
    rows = []
    for _ in range(n):
        assert inst.step(10.0) == 0, inst.rec.messages[-3:]
        rows.append(inst.outputs())
    return rows


def rel_err(a, b, scale=None) -> float:
    """max |a - b| / max(|b|) per signal (signals that are all 0 compare absolutely)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    s = np.max(np.abs(b)) if scale is None else scale
    d = np.max(np.abs(a - b)) if a.size else 0.0
    return d / s if s > 0 else d


def assert_close(result, reference, names, rtol=1e-9):
    worst = {}
    for n in names:
        e = rel_err(result[n], reference[n])
        worst[n] = e
    bad = {n: e for n, e in worst.items() if not e <= rtol or math.isnan(e)}
    assert not bad, f"relative differences above {rtol}: {bad}"
    return max(worst.values()) if worst else 0.0
