"""PSE.fmu for FMI 3.0 co-simulation (``pse fmu build --fmi-version 3``): the same
variables as the FMI 2.0 FMU in FMI 3.0's schema, ``fmpy validate``, ``simulate_fmu``
against the direct API, fmpy's low-level FMI 3.0 API (``FMU3Slave``: state machine,
fixed and variable steps, rollback, serialized states into a second instance, reset,
bad input), the plain C FMI 3.0 host (cosim/c_host/pse_host3.c), and
fmu-manipulation-toolbox's checker on both FMUs."""
from __future__ import annotations

import argparse
import ctypes
import math
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from test_fmu_plugin import ROOT, unzipped

pytest_plugins = ["test_fmu_plugin"]

fmpy = pytest.importorskip("fmpy")
pytest.importorskip("pythonfmu")
from fmpy.fmi1 import FMICallException  # noqa: E402

OK, WARNING, DISCARD, ERROR = 0, 1, 2, 3
S1, S2 = "tether[1].climber[1].speed", "tether[2].climber[1].speed"
A1, P1 = "tether[1].alpha[1]", "tether[1].climber[1].position"


@pytest.fixture(scope="session")
def pse3_fmu(fmu_dir) -> Path:
    """PSE.fmu for FMI 3.0 from preset C (modelIdentifier PSE, as the FMI 2.0 one)."""
    from pse_fmu.build import build_fmu

    return build_fmu("C", fmu_dir / "fmi3" / "PSE.fmu", fmi_version=3)


def direct(case="C"):
    from pse_taichi import Scenario, Simulation

    return Simulation(Scenario.load(case))


class Instance3:
    """One FMU3Slave instance with name-based access and the log messages it got."""

    def __init__(self, fmu_path: Path, name: str = "pse", init: bool = True, **instantiate):
        from fmpy import read_model_description
        from fmpy.fmi3 import FMU3Slave

        self.md = read_model_description(str(fmu_path))
        self.dir = unzipped(fmu_path)
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.messages: list[tuple[int, str, str]] = []

        def log(_env, status, category, message):
            self.messages.append((status, (category or b"").decode(), (message or b"").decode()))

        self.fmu = FMU3Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate(loggingOn=True, logMessage=log, **instantiate)
        self.t = 0.0
        if init:
            self.fmu.enterInitializationMode(startTime=0.0)
            self.fmu.exitInitializationMode()

    def find(self, text: str, status: int | None = None) -> list[str]:
        return [m for s, _c, m in self.messages if text in m and (status is None or s == status)]

    def vr(self, name: str) -> int:
        return self.vars[name].valueReference

    def get(self, name: str):
        v = self.vars[name]
        fn = {"Float64": self.fmu.getFloat64, "Int32": self.fmu.getInt32, "Boolean": self.fmu.getBoolean,
              "String": self.fmu.getString}[v.type]
        x = fn([v.valueReference])[0]
        return x.decode() if isinstance(x, bytes) else x

    def set(self, name: str, value) -> int:
        v = self.vars[name]
        fn = {"Float64": self.fmu.setFloat64, "Int32": self.fmu.setInt32, "Boolean": self.fmu.setBoolean,
              "String": self.fmu.setString}[v.type]
        return status_of(fn, [v.valueReference], [value])

    def outputs(self) -> dict:
        return {n: self.get(n) for n, v in self.vars.items() if v.causality == "output"}

    def step(self, h: float, t: float | None = None) -> int:
        t = self.t if t is None else t
        try:
            _event, terminate, early, last = self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        except FMICallException as exc:
            return exc.status
        assert (terminate, early, last) == (False, False, t + h)
        self.t = last
        return OK

    def close(self):
        for f in (self.fmu.terminate, self.fmu.freeInstance):
            try:
                f()
            except FMICallException:
                pass


@pytest.fixture
def instances3():
    made = []

    def make(*a, **kw):
        inst = Instance3(*a, **kw)
        made.append(inst)
        return inst

    yield make
    for inst in reversed(made):
        inst.close()


def status_of(fn, *args) -> int:
    try:
        fn(*args)
    except FMICallException as exc:
        return exc.status
    return OK


def same(a: dict, b: dict):
    for n in a:
        assert a[n] == b[n], f"{n}: {a[n]!r} != {b[n]!r}"


def outputs_of(sim) -> dict:
    return dict(sim.outputs())


# ------------------------------------------------------------------ build and description
def test_fmpy_validate_command_is_clean(pse3_fmu, pse_fmu):
    exe = Path(sys.executable).with_name("fmpy")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "fmpy.command_line"]
    for fmu in (pse3_fmu, pse_fmu):
        p = subprocess.run([*cmd, "validate", str(fmu)], capture_output=True, text=True, timeout=120)
        assert p.returncode == 0 and "No problems found" in p.stdout, p.stdout + p.stderr


def test_the_variables_are_those_of_the_fmi2_fmu(pse3_fmu, pse_fmu):
    from fmpy import read_model_description

    md3, md2 = read_model_description(str(pse3_fmu)), read_model_description(str(pse_fmu))
    assert md3.fmiVersion == "3.0" and md2.fmiVersion == "2.0"
    cs = md3.coSimulation
    assert cs.modelIdentifier == "PSE" and cs.canHandleVariableCommunicationStepSize
    assert cs.canGetAndSetFMUstate and cs.canSerializeFMUstate and cs.needsExecutionTool   # fmpy: FMI 2.0 spelling
    types = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}
    v3 = {v.name: v for v in md3.modelVariables}
    time = v3.pop("time")
    assert (time.causality, time.variability, time.unit, time.type) == ("independent", "continuous", "s", "Float64")
    assert time.valueReference == max(v.valueReference for v in md2.modelVariables) + 1
    assert list(v3) == [v.name for v in md2.modelVariables]
    for v in md2.modelVariables:
        w = v3[v.name]
        assert types[v.type] == w.type, v.name
        for attr in ("valueReference", "causality", "variability", "initial", "start", "unit", "displayUnit", "min",
                     "max"):
            assert getattr(w, attr) == getattr(v, attr), (v.name, attr)
        assert w.description == v.description.replace("fmi2", "fmi3"), v.name
    assert v3[S1].start == "50.0" and float(v3[S1].max) == math.sqrt(72e9 / 1440.0)
    assert v3["schedule"].start == "inputs" and v3[A1].displayUnit == "deg"
    assert {u.name for u in md3.unitDefinitions} == {u.name for u in md2.unitDefinitions}
    assert [(u.variable.name, [d.name for d in u.dependencies]) for u in md3.outputs] == \
        [(u.variable.name, []) for u in md2.outputs]
    assert [(u.variable.name, sorted(d.name for d in u.dependencies)) for u in md3.initialUnknowns] == \
        [("tether.EA", ["tether.area", "tether.youngs_modulus"])]
    assert md3.defaultExperiment.stopTime == md2.defaultExperiment.stopTime
    with zipfile.ZipFile(pse3_fmu) as z:
        names = set(z.namelist())
        text = z.read("modelDescription.xml").decode()
    assert "binaries/x86_64-linux/PSE.so" in names and not any(n.startswith("binaries/linux64") for n in names)
    assert "fmi2" not in text and "ScalarVariable" not in text


def test_cli_fmi_version(tmp_path, capsys):
    from pse_fmu.build import start_value
    from pse_fmu.cli import register

    p = argparse.ArgumentParser(prog="pse")
    register(p.add_subparsers(dest="command", required=True))
    out = tmp_path / "PSE3.fmu"
    args = p.parse_args(["fmu", "build", "D", "--fmi-version", "3", "-o", str(out)])
    assert args.func(args) == 0
    assert 'parameter schedule = "inputs"' in capsys.readouterr().out
    assert start_value(out, "schedule") == "inputs" and start_value(out, S1) == "-50.0"   # case D: tether 1 down
    assert p.parse_args(["fmu", "build"]).fmi_version == 2
    with pytest.raises(SystemExit) as exc:
        p.parse_args(["fmu", "build", "--fmi-version", "4"])
    assert exc.value.code == 2 and "invalid choice: 4" in capsys.readouterr().err
    args = p.parse_args(["fmu", "build", "--fmi-version", "3", "--in-process", "-o", str(tmp_path / "x.fmu")])
    assert args.func(args) == 2
    assert "not with --fmi-version 3" in capsys.readouterr().err and not (tmp_path / "x.fmu").exists()


def test_drive_fmu_for_fmi3_validates(tmp_path):
    from fmpy.validation import validate_fmu

    from pse_fmu.build import build_drive_fmu

    fmu = build_drive_fmu(tmp_path / "ClimberDrive.fmu", fmi_version=3)
    assert validate_fmu(str(fmu)) == []


def test_fmu_manipulation_toolbox_checks_both_fmus(pse3_fmu, pse_fmu):
    """A checker from the package registry that is neither fmpy nor libcosim:
    fmu-manipulation-toolbox's ``fmutool -check`` (the standard's XSD schema, then its
    semantic checks), on the FMI 2.0 and the FMI 3.0 FMU."""
    pytest.importorskip("fmu_manipulation_toolbox")
    exe = Path(sys.executable).with_name("fmutool")
    for fmu, v in ((pse_fmu, 2), (pse3_fmu, 3)):
        p = subprocess.run([str(exe), "-input", str(fmu), "-check"], capture_output=True, text=True, timeout=120)
        out = p.stdout + p.stderr
        assert p.returncode == 0 and "ERROR" not in out and "WARNING" not in out, out
        assert f"This FMU seems to be compliant with FMI-{v}.0." in out and \
            f"No semantic error against the FMI-{v} standard." in out, out


# ------------------------------------------------------------------ simulate_fmu
def test_simulate_fmu_equals_the_direct_api_bit_for_bit(pse3_fmu):
    """fmpy's FMI 3.0 master with constant speeds; the signal goes on past the stop time
    (fmpy interpolates a signal ending at the stop time; test_fmu.py explains it)."""
    from fmpy import simulate_fmu

    T, h = 100.0, 10.0
    sig = np.array([(0.0, 50.0, -50.0), (2 * T, 50.0, -50.0)], dtype=[("time", float), (S1, float), (S2, float)])
    res = simulate_fmu(str(pse3_fmu), stop_time=T, output_interval=h, input=sig)
    assert list(res["time"]) == [k * h for k in range(11)]
    sim = direct()
    names = [n for n in res.dtype.names if n != "time"]
    assert len(names) >= 14
    worst = 0.0
    for k, t in enumerate(res["time"]):
        sim.advance(t)
        o = sim.outputs()
        for n in names:
            worst = max(worst, abs(float(res[n][k]) - float(o[n])))
            assert res[n][k] == o[n], (t, n)
    assert worst == 0.0


# ------------------------------------------------------------------ the FMI 3.0 API through fmpy
def test_fixed_and_variable_steps_land_exactly(pse3_fmu, instances3):
    a = instances3(pse3_fmu)
    sim = direct()
    assert a.get("time") == 0.0
    for h in (10.0, 10.0, 1.0, 2.5, 0.5, 6.0, 3.3, 0.7, 16.0):
        t = a.t
        assert a.step(h) == OK
        sim.advance(t + h)
        assert a.get("time") == t + h == a.t
        same(a.outputs(), sim.outputs())


def test_state_machine(pse3_fmu, instances3):
    a = instances3(pse3_fmu, init=False)
    assert a.step(10.0) == ERROR and a.find("fmi3DoStep before fmi3EnterInitializationMode", ERROR)
    assert status_of(a.fmu.exitInitializationMode) == ERROR
    a.fmu.enterInitializationMode(startTime=0.0, stopTime=50.0)
    assert status_of(a.fmu.enterInitializationMode) == ERROR
    assert a.step(10.0) == ERROR
    assert a.set("solver.max_iterations", 50) == OK and a.get("solver.max_iterations") == 50
    a.fmu.exitInitializationMode()
    assert status_of(a.fmu.enterStepMode) == ERROR and a.find("hasEventMode = false", ERROR)
    assert status_of(a.fmu.enterEventMode) == ERROR
    assert a.set("solver.max_iterations", 60) == ERROR and a.get("solver.max_iterations") == 50   # fixed now
    vr_t, vr_a = a.vr("time"), a.vr(A1)
    # every value of the FMU is a scalar; it has no Float32 (or other) variables
    assert status_of(a.fmu.fmi3GetFloat64, a.fmu.component, (fmpy.fmi3.fmi3ValueReference * 1)(vr_a), 1,
                     (fmpy.fmi3.fmi3Float64 * 2)(), 2) == ERROR
    assert a.find("nValues = 2 for 1 value references", ERROR)
    assert status_of(a.fmu.getFloat32, [vr_a]) == ERROR and a.find("no variables of this type", ERROR)
    assert a.fmu.getFloat32([]) == []
    assert a.set("time", 5.0) == ERROR and a.find("independent variable time", ERROR)
    assert a.set(A1, 0.1) == ERROR and a.find("is an output and cannot be set", ERROR)
    assert a.fmu.getFloat64([vr_t, vr_a]) == [0.0, direct().outputs()[A1]]
    for _ in range(5):
        assert a.step(10.0) == OK
    assert a.step(10.0) == ERROR and a.find("after the stop time 50.0", ERROR)
    assert a.get("time") == 50.0
    a.fmu.terminate()
    assert a.step(10.0, t=50.0) == ERROR and a.find("fmi3DoStep after fmi3Terminate", ERROR)
    # fmi3Reset: back to the instantiated state, the parameters at their start values
    a.fmu.reset()
    assert a.get("solver.max_iterations") == 100
    a.fmu.enterInitializationMode(startTime=0.0)
    a.fmu.exitInitializationMode()
    a.t = 0.0
    sim = direct()
    for _ in range(2):
        assert a.step(10.0) == OK
        sim.advance(a.t)
    same(a.outputs(), sim.outputs())
    assert not [m for m in a.messages if "fmi2" in m[2]]


def test_instantiation_with_event_mode_is_refused(pse3_fmu):
    with pytest.raises(Exception, match="Failed to instantiate"):
        Instance3(pse3_fmu, init=False, eventModeUsed=True)


@pytest.mark.slow
def test_rollback_and_serialized_state_into_a_second_instance(pse3_fmu, instances3):
    a = instances3(pse3_fmu)
    b = instances3(pse3_fmu, name="b")
    a.set(S1, 30.0)
    for _ in range(2):
        assert a.step(10.0) == OK
    state = a.fmu.getFMUState()
    blob = a.fmu.serializeFMUState(state)
    t0 = a.t

    def future(inst):
        rows = []
        for h in (10.0, 5.0, 15.0):
            assert inst.step(h) == OK
            rows.append(inst.outputs())
        return rows

    first = future(a)
    a.fmu.setFMUState(state)
    a.t = t0
    assert a.get("time") == t0 and a.get(S1) == 30.0
    for x, y in zip(future(a), first):
        same(x, y)
    # into another instance that ran elsewhere (b steps with its own speed first)
    b.set(S1, -10.0)
    assert b.step(10.0) == OK
    restored = b.fmu.deserializeFMUState(blob)
    b.fmu.setFMUState(restored)
    b.t = t0
    assert b.get("time") == t0 and b.get(S1) == 30.0
    for x, y in zip(future(b), first):
        same(x, y)
    b.fmu.freeFMUState(restored)
    # a corrupted copy, a state of another instance: refused, the state kept
    before = b.outputs()
    assert status_of(b.fmu.deserializeFMUState, blob[:-1] + bytes([blob[-1] ^ 1])) == ERROR
    assert b.find("fmi3DeserializeFMUState: the serialized state is corrupted", ERROR)
    assert status_of(b.fmu.setFMUState, state) == ERROR
    assert b.find("fmi3SetFMUState", ERROR) and b.find("is not a live FMU state of this instance", ERROR)
    same(before, b.outputs())
    a.fmu.freeFMUState(state)


def test_bad_input_is_discarded_and_keeps_the_state(pse3_fmu, instances3):
    a = instances3(pse3_fmu)
    ref = direct()
    assert a.step(10.0) == OK
    ref.advance(10.0)
    for bad in (math.nan, math.inf, 1e9):
        a.set(S1, bad)
        assert a.step(10.0) == DISCARD
        assert a.get("time") == 10.0
        same(a.outputs(), ref.outputs())
    assert a.find("(fmi3Discard; state unchanged)", ERROR) and not a.find("fmi2")
    # fmpy raises on the discard: the C call itself tells where the FMU stands
    flags, last = [ctypes.c_bool(True) for _ in range(3)], ctypes.c_double(-1.0)
    status = a.fmu.dll.fmi3DoStep(a.fmu.component, ctypes.c_double(10.0), ctypes.c_double(10.0), ctypes.c_bool(True),
                                  *map(ctypes.byref, flags), ctypes.byref(last))
    assert (status, [f.value for f in flags], last.value) == (DISCARD, [False] * 3, 10.0)
    assert a.step(0.0) == DISCARD and a.step(10.0, t=5.0) == DISCARD
    a.set(S1, 50.0)
    assert a.step(10.0) == OK
    ref.advance(20.0)
    same(a.outputs(), ref.outputs())


@pytest.mark.slow       # the FMI 2.0 FMU's two instances run in the default suite (test_fmu.py)
def test_two_instances_are_independent(pse3_fmu, instances3):
    a = instances3(pse3_fmu, name="a")
    b = instances3(pse3_fmu, name="b")
    b.set(S1, 0.0)
    sa, sb = direct(), direct()
    sb.set_climber_speed(0, 0.0)
    for _ in range(3):                 # interleaved
        assert a.step(10.0) == OK and b.step(10.0) == OK
        sa.advance(a.t)
        sb.advance(b.t)
        same(a.outputs(), sa.outputs())
        same(b.outputs(), sb.outputs())
    assert a.get(P1) != b.get(P1)


# ------------------------------------------------------------------ the plain C host
@pytest.mark.slow
def test_c_host_without_python(pse3_fmu, tmp_path):
    """cosim/c_host/pse_host3.c: dlopen + FMI 3.0 C calls, no Python in its environment;
    the rows equal the direct API, the second run after fmi3SetFMUState the first."""
    from fmpy import read_model_description

    from test_fmu import _host_env

    gcc = shutil.which("gcc") or shutil.which("cc")
    if not gcc:
        pytest.skip("needs a C compiler")
    exe = tmp_path / "pse_host3"
    inc = Path(fmpy.__file__).parent / "c-code"
    subprocess.run([gcc, "-O2", "-Wall", f"-I{inc}", str(ROOT / "cosim" / "c_host" / "pse_host3.c"), "-ldl", "-o",
                    str(exe)], check=True, capture_output=True)
    unzip = tmp_path / "PSE3"
    with zipfile.ZipFile(pse3_fmu) as z:
        z.extractall(unzip)
    md = read_model_description(str(pse3_fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    names = ["time", A1, P1, "tether[2].climber[1].position", "separation[1]"]
    sim, expected = direct(), []
    for t in (0.0, 10.0, 20.0, 30.0):
        sim.advance(t)
        o = sim.outputs()
        expected.append([t, t] + [o[n] for n in names[1:]])
    env = {k: v for k, v in _host_env().items() if not k.startswith("PYTHON")}
    assert "VIRTUAL_ENV" not in env and "LD_PRELOAD" not in env and env["PATH"] == "/usr/bin:/bin"
    p = subprocess.run([str(exe), "-r", str(unzip), "PSE", "30", "10", *(str(vr[n]) for n in names)],
                       capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    rows = [list(map(float, line.split(","))) for line in p.stdout.split()]
    assert rows == expected + expected
