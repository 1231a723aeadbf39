"""PSE.fmu (FMI 2.0 co-simulation, out of process): build, modelDescription, reference
results (FMI cross-check layout) through fmpy, and the FMU behaviours (variable steps,
state rollback and serialization, reset, independent instances, threads, bad input,
climber limits, Newton failure, contact, the plain C host)."""
from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from suites import matrix
from test_fmu_plugin import REF_ROOT, ROOT, assert_close, build

pytest_plugins = ["test_fmu_plugin"]

fmpy = pytest.importorskip("fmpy")
pytest.importorskip("pythonfmu")
from fmpy.fmi1 import FMICallException  # noqa: E402

OK, DISCARD = 0, 2
WARNING, ERROR = 1, 3
S1, S2 = "tether[1].climber[1].speed", "tether[2].climber[1].speed"
P1, P2 = "tether[1].climber[1].position", "tether[2].climber[1].position"


def direct(case="C", overrides=None):
    from pse_taichi import Scenario, Simulation

    return Simulation(Scenario.load(case).with_overrides(overrides))


def same(a: dict, b: dict, names=None):
    """Bit-for-bit equal outputs (NaN == NaN)."""
    for n in names or a:
        x, y = a[n], b[n]
        assert x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y)), f"{n}: {x!r} != {y!r}"


# ------------------------------------------------------------------ build
def test_build_validate_and_model_description(pse_fmu):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(pse_fmu)) == []
    md = read_model_description(str(pse_fmu))
    cs = md.coSimulation
    assert cs.modelIdentifier == "PSE"
    assert cs.canHandleVariableCommunicationStepSize and cs.canGetAndSetFMUstate and cs.canSerializeFMUstate
    assert float(md.defaultExperiment.startTime) == 0.0 and float(md.defaultExperiment.stepSize) == 10.0
    units = {u.name: u for u in md.unitDefinitions}
    assert {"rad", "m", "m/s", "N", "kg", "s"} <= set(units)
    assert [d.name for d in units["rad"].displayUnits] == ["deg"]
    assert units["rad"].displayUnits[0].factor == pytest.approx(180 / math.pi, rel=1e-15)
    assert units["N"].baseUnit.kg == 1 and units["N"].baseUnit.m == 1 and units["N"].baseUnit.s == -2
    v = {x.name: x for x in md.modelVariables}
    assert v["tether[1].alpha[1]"].unit == "rad" and v["tether[1].alpha[1]"].displayUnit == "deg"
    assert float(v["tether[2].beta[2]"].min) == -math.pi / 2
    assert v[P1].unit == "m" and v[S1].unit == "m/s" and v["tether[1].tension_top"].unit == "N"
    assert v["satellites.main_mass"].unit == "kg" and v["solver.dt"].unit == "s"
    assert v[S1].causality == "input" and float(v[S1].start) == 50.0 and float(v[S2].start) == -50.0
    assert float(v[S1].max) == math.sqrt(72e9 / 1440.0) == -float(v[S2].min)   # the axial wave speed
    outputs = [x for x in md.modelVariables if x.causality == "output"]
    assert {x.name for x in outputs} == {
        *(f"tether[{j}].{q}[{i}]" for j in (1, 2) for q in ("alpha", "beta") for i in (1, 2)),
        *(f"tether[{j}].{q}" for j in (1, 2) for q in ("pitch", "roll")),
        P1, P2, *(f"tether[{j}].tension_{e}" for j in (1, 2) for e in ("top", "bottom")),
        "separation[1]", "separation_min", "contact"}
    assert all(x.initial == "exact" and x.start is not None for x in outputs)
    assert v["contact"].type == "Boolean" and v["contact"].variability == "discrete"
    params = [x for x in md.modelVariables if x.causality == "parameter"]
    assert {x.name for x in params if x.variability == "tunable"} == {"solver.dt"}
    assert all(x.variability in ("fixed", "tunable") for x in params)
    assert {x.name for x in params} >= {"orbit.radius", "tether.length", "tether.youngs_modulus", "tether.area",
                                        "tether.spacing_top", "tether.spacing_bottom", "satellites.main_mass",
                                        "satellites.sub_mass", "tether[1].climber[1].mass",
                                        "tether[2].climber[1].start", "solver.integrator", "solver.dt"}
    assert v["solver.integrator"].type == "String" and v["solver.integrator"].start == "generalized_alpha"
    assert [u.variable.name for u in md.initialUnknowns] == ["tether.EA"]
    assert {d.name for d in md.initialUnknowns[0].dependencies} == {"tether.youngs_modulus", "tether.area"}
    assert all(u.dependencies == [] for u in md.outputs)   # no direct feedthrough
    # start values carry all 17 digits of the initial equilibrium
    from pse_fmu.build import SLAVE_PARTS, WORKER_PARTS
    from pse_taichi import Scenario, Simulation

    o = Simulation(Scenario.load("C")).outputs()
    assert float(v["tether[1].alpha[1]"].start) == o["tether[1].alpha[1]"]
    with zipfile.ZipFile(pse_fmu) as z:
        names = set(z.namelist())
        interpreter = z.read("resources/worker/interpreter.txt").decode().strip()
        worker = json.loads(z.read("resources/worker/worker.json"))
    assert interpreter == str(Path(sys.executable).absolute())      # the building interpreter
    assert worker == {"module": "slave", "class": "PSE"}
    assert {"resources/scenario.toml", "resources/python/pse_taichi/simulation.py",
            "resources/python/pse_taichi/core/kernels.py", "binaries/linux64/PSE.so", "resources/worker/worker.py",
            "resources/worker/slave.py", *(f"resources/worker/{p.name}" for p in (*WORKER_PARTS, *SLAVE_PARTS))} <= names
    assert not any("__pycache__" in n or "pythonfmu" in n for n in names)


def test_the_binary_is_compiled_once_per_compiler_and_sources(tmp_path, monkeypatch):
    """compile_shim compiles the binary into $PSE_FMU_CACHE once; a second build copies it
    without running the compiler; another compiler is another entry (here one that fails)."""
    from pse_fmu.build import compile_shim

    monkeypatch.setenv("PSE_FMU_CACHE", str(tmp_path / "cache"))
    first = compile_shim(tmp_path / "a.so", 2)
    cached = list((tmp_path / "cache").glob("shim-fmi2-*.so"))
    assert len(cached) == 1 and cached[0].read_bytes() == first.read_bytes()
    with monkeypatch.context() as m:
        m.setattr(subprocess, "run", lambda *a, **k: pytest.fail(f"the compiler ran again: {a}"))
        assert compile_shim(tmp_path / "b.so", 2).read_bytes() == first.read_bytes()
    monkeypatch.setenv("CC", shutil.which("false") or "/bin/false")
    with pytest.raises(RuntimeError, match="compiling the FMU binary failed"):
        compile_shim(tmp_path / "c.so", 2)
    assert not list((tmp_path / "cache").glob(".shim-*"))


def test_cli_build(tmp_path, capsys):
    from pse_fmu.cli import register

    p = argparse.ArgumentParser(prog="pse")
    register(p.add_subparsers(dest="command", required=True))
    out = tmp_path / "sub" / "MyPSE.fmu"
    args = p.parse_args(["fmu", "build", "D", "-o", str(out), "--set", "climber.1.mass=2000",
                         "--model-name", "MyPSE"])
    assert args.func(args) == 0 and out.is_file()
    from fmpy import read_model_description

    md = read_model_description(str(out))
    assert md.coSimulation.modelIdentifier == "MyPSE"
    v = {x.name: x for x in md.modelVariables}
    assert float(v["tether[1].climber[1].mass"].start) == 2000.0
    assert float(v[S1].start) == -50.0          # case D: tether 1 goes down
    args = p.parse_args(["fmu", "build", "no_such_case", "-o", str(tmp_path / "x.fmu")])
    assert args.func(args) == 2
    assert "no preset or file" in capsys.readouterr().err
    args = p.parse_args(["fmu", "build"])       # default: preset C, PSE.fmu
    assert args.scenario == "C" and args.out == "PSE.fmu"


def test_in_process_build_still_validates(tmp_path):
    """--in-process: PythonFMU's FMU (not loaded here: it would embed an interpreter)."""
    from fmpy.validation import validate_fmu

    from pse_fmu.build import build_fmu

    fmu = build_fmu("C", tmp_path / "PSE.fmu", in_process=True)
    assert validate_fmu(str(fmu)) == []
    with zipfile.ZipFile(fmu) as z:
        names = set(z.namelist())
    assert {"resources/slavemodule.txt", "binaries/linux64/PSE.so", "resources/scenario.toml"} <= names
    assert "resources/worker/worker.py" not in names


def test_register_under_the_pse_command_line():
    from pse_fmu.cli import register
    from pse_taichi.cli import build_parser

    p = build_parser()
    sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    if "fmu" not in sub.choices:        # until pse_taichi.cli calls register() itself
        register(sub)
    args = p.parse_args(["fmu", "build", "C", "-o", "x.fmu"])
    assert args.func.__module__ == "pse_fmu.cli" and args.out == "x.fmu"
    assert p.parse_args(["fmu", "build-drive"]).out == "ClimberDrive.fmu"


# ------------------------------------------------------------------ reference results
@pytest.mark.parametrize("case", matrix(["C", "D"], default=["C"]))
def test_reference_results(case, fmu_dir, tmp_path):
    from fmpy import simulate_fmu
    from fmpy.cross_check.validate_vendor_repo import validate_test_fmu
    from fmpy.util import read_csv, read_ref_opt_file

    from pse_fmu.reference import model_dir
    from pse_taichi import Scenario, simulate

    ref_dir = model_dir(REF_ROOT, case)
    name = f"PSE_{case}"
    fmu = build(case, fmu_dir, model_name=name)
    # the cross-check layout, with the FMU in it, passes fmpy's cross-check validation
    layout = tmp_path / ref_dir.relative_to(REF_ROOT)
    shutil.copytree(ref_dir, layout)
    shutil.copy2(fmu, layout / f"{name}.fmu")
    assert validate_test_fmu(str(layout)) == []

    opt = read_ref_opt_file(str(ref_dir / f"{name}_ref.opt"))
    ref = read_csv(str(ref_dir / f"{name}_ref.csv"))
    inputs = read_csv(str(ref_dir / f"{name}_in.csv"))
    res = simulate_fmu(str(fmu), start_time=opt["StartTime"], stop_time=opt["StopTime"],
                       output_interval=opt["StepSize"], input=inputs)
    names = [n for n in ref.dtype.names if n != "time"]
    assert list(res["time"]) == list(ref["time"])
    assert_close(res, ref, names, rtol=opt["RelTol"])
    # ... and the direct Python API run of the same scenario
    d = simulate(Scenario.load(case), t_end=opt["StopTime"], output_interval=opt["StepSize"])
    assert assert_close(res, d.series, names, rtol=1e-9) == 0.0   # in fact bit for bit
    assert d.status == "completed"


# ------------------------------------------------------------------ behaviour
def test_variable_communication_steps_and_tunable_dt(pse_fmu, instances):
    inst = instances(pse_fmu, start={})
    sim = direct()
    steps = [1.0, 2.5, 0.5, 6.0, 10.0, 3.3, 0.7, 5.0]
    for k, h in enumerate(steps):
        if k == 5:
            inst.set("solver.dt", 0.5)     # tunable: smaller internal steps from here on
            sim.set_time_step(0.5)
        assert inst.step(h) == OK
        sim.advance(sim.t + h)
        same(inst.outputs(), sim.outputs())
    assert inst.t == pytest.approx(sum(steps))


def test_rollback_and_serialized_state_reproduce_bit_for_bit(pse_fmu, instances):
    a = instances(pse_fmu, start={})
    for _ in range(5):
        assert a.step(10.0) == OK
    state = a.fmu.getFMUstate()
    assert not a.rec.find("getFMUstate failed"), a.rec.find("getFMUstate failed")
    blob = a.fmu.serializeFMUstate(state)
    assert len(blob) > 1000

    def future(inst):
        rows = []
        for k in range(6):
            if k == 2:
                inst.set(S1, 20.0)     # an input change inside the redone stretch
            assert inst.step(10.0) == OK, inst.rec.messages[-3:]
            rows.append(inst.outputs())
        return rows

    first = future(a)
    a.fmu.setFMUstate(state)
    a.t = 50.0
    assert a.get(S1) == 50.0                      # inputs are part of the state
    second = future(a)
    for x, y in zip(first, second):
        same(x, y)
    # deserialized into the same and into a fresh instance
    st2 = a.fmu.deSerializeFMUstate(blob)
    a.fmu.setFMUstate(st2)
    a.t = 50.0
    for x, y in zip(first, future(a)):
        same(x, y)
    b = instances(pse_fmu, name="other", start={})
    st3 = b.fmu.deSerializeFMUstate(blob)
    b.fmu.setFMUstate(st3)
    b.t = 50.0
    for x, y in zip(first, future(b)):
        same(x, y)
    for s in (state, st2):
        a.fmu.freeFMUstate(s)
    b.fmu.freeFMUstate(st3)


def test_serialized_state_with_other_parameters_rebuilds_the_model(pse_fmu, instances):
    a = instances(pse_fmu, start={"tether[1].climber[1].mass": 3000.0, "tether.elements": 4})
    for _ in range(3):
        assert a.step(10.0) == OK
    blob = a.fmu.serializeFMUstate(a.fmu.getFMUstate())
    ref = [a.outputs() for _ in range(3) if a.step(10.0) == OK]
    b = instances(pse_fmu, name="b", start={})
    b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(blob))
    assert b.get("tether[1].climber[1].mass") == 3000.0 and b.get("tether.elements") == 4
    b.t = 30.0
    for r in ref:
        assert b.step(10.0) == OK
        same(r, b.outputs())
    # a corrupted blob is refused (fmi2Error), the state stays
    before = b.outputs()
    with pytest.raises(FMICallException) as e:
        b.fmu.deSerializeFMUstate(b"\x80\x04garbage")
    assert e.value.status == ERROR and b.rec.find("fmi2DeSerializeFMUstate", ERROR)
    same(before, b.outputs())


def test_reset(pse_fmu, instances):
    fresh = instances(pse_fmu, name="fresh", start={})
    a = instances(pse_fmu, start={S1: 10.0})
    for _ in range(4):
        a.step(10.0)
    a.fmu.reset()
    a.initialize()
    assert a.get(S1) == 50.0                      # back to its start value
    for _ in range(4):
        assert a.step(10.0) == OK and fresh.step(10.0) == OK
    same(a.outputs(), fresh.outputs())


def test_start_time_offset(pse_fmu, instances):
    a = instances(pse_fmu).initialize(t0=1000.0)
    b = instances(pse_fmu, name="b", start={})
    for _ in range(3):
        assert a.step(10.0) == OK and b.step(10.0) == OK
    assert a.t == 1030.0
    same(a.outputs(), b.outputs())


def test_parameters_reach_the_model(pse_fmu, instances):
    over = {"tether[1].climber[1].mass": 2500.0, "satellites.sub_mass": 2e4, "tether.spacing_bottom": 12e3,
            "tether[2].climber[1].start": 150e3, "solver.integrator": "euler", "solver.dt": 2.0,
            "tether.youngs_modulus": 80e9}
    keys = {"tether[1].climber[1].mass": "climber.1.mass", "satellites.sub_mass": "satellites.sub_mass",
            "tether.spacing_bottom": "tether.spacing_bottom", "tether[2].climber[1].start": "climber.2.start",
            "solver.integrator": "solver.integrator", "solver.dt": "solver.dt",
            "tether.youngs_modulus": "tether.youngs_modulus"}
    inst = instances(pse_fmu, start=over)
    assert inst.get("tether.EA") == 80e9 * 2e-6
    sim = direct("C", {keys[k]: v for k, v in over.items()})
    for _ in range(3):
        assert inst.step(10.0) == OK
        sim.advance(sim.t + 10.0)
        same(inst.outputs(), sim.outputs())
    assert inst.get(P2) == 150e3 + 30 * 50.0


def test_bad_input_is_discarded_and_changes_nothing(pse_fmu, instances):
    a = instances(pse_fmu, start={})
    good = instances(pse_fmu, name="good", start={})
    assert a.step(10.0) == OK and good.step(10.0) == OK
    before = a.outputs()
    for bad in (math.nan, math.inf, -math.inf):
        a.rec.clear()
        a.set(S1, bad)
        assert a.step(10.0) == DISCARD
        assert a.rec.find("is not finite", ERROR)
        same(before, a.outputs())
    a.set(S1, 50.0)
    for h in (0.0, -1.0, math.nan, math.inf):
        a.rec.clear()
        assert a.step(h) == DISCARD
        assert a.rec.find("communication step size", ERROR)
    a.rec.clear()
    assert a.step(10.0, t=5.0) == DISCARD               # not the current time
    assert a.rec.find("is not the current time", ERROR)
    assert a.step(10.0, t=20.0) == DISCARD
    same(before, a.outputs())
    # nothing changed: the same future as an instance that never saw the bad calls
    for _ in range(3):
        assert a.step(10.0) == OK and good.step(10.0) == OK
        same(a.outputs(), good.outputs())
    # a bad tunable value is refused and holds the run until it is fixed
    a.rec.clear()
    dt0 = a.get("solver.dt")
    assert a.set("solver.dt", -1.0) == ERROR
    assert a.get("solver.dt") == dt0 and a.rec.find("rejected", ERROR)
    assert a.step(10.0) == DISCARD
    a.set("solver.dt", dt0)
    assert a.step(10.0) == OK and good.step(10.0) == OK
    same(a.outputs(), good.outputs())
    # a fixed parameter after initialization: refused, nothing changes, the run goes on
    a.rec.clear()
    assert a.set("tether.length", 2e6) == ERROR
    assert a.get("tether.length") == 1e6 and a.rec.find("before exitInitializationMode", ERROR)
    assert a.step(10.0) == OK and good.step(10.0) == OK
    same(a.outputs(), good.outputs())
    # an unknown value reference: fmi2Error, and the instance goes on
    with pytest.raises(FMICallException) as e:
        a.fmu.getReal([10 ** 6])
    assert e.value.status == ERROR and a.rec.find("unknown value reference", ERROR)
    assert a.step(10.0) == OK


@pytest.mark.parametrize("name, value, why", [
    ("tether.length", -1.0, "must be > 0"),
    ("orbit.eccentricity", 1.5, "must be in [0, 1)"),
    ("solver.integrator", "rk4", "must be one of 'euler', 'bdf2', 'generalized_alpha'"),
    ("tether[1].climber[1].start", 2e6, "strictly inside"),
    ("tether[1].climber[1].start", 50e3, "on its track"),
    ("satellites.main_mass", math.nan, "finite"),
    ("tether.elements", 0, ">= 1"),
])
def test_parameter_out_of_range(pse_fmu, instances, name, value, why):
    inst = instances(pse_fmu, start={name: value})
    default = {"tether.length": 1e6, "orbit.eccentricity": 0.0, "solver.integrator": "generalized_alpha",
               "tether[1].climber[1].start": 9e5, "satellites.main_mass": 1e7, "tether.elements": 2}[name]
    assert inst.get(name) == default                    # the old value is kept
    assert inst.rec.find("rejected", ERROR) and inst.rec.find(why)
    before = inst.outputs()
    assert inst.step(10.0) == DISCARD
    assert inst.rec.find("rejected parameter values", ERROR)
    same(before, inst.outputs())


def test_model_that_cannot_be_built_is_discarded(pse_fmu, instances):
    # one element per tether cannot hold a climber node: fmi2ExitInitializationMode says so
    inst = instances(pse_fmu)
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    assert inst.set("tether.elements", 1) == OK
    with pytest.raises(FMICallException) as e:
        inst.fmu.exitInitializationMode()
    assert e.value.status == ERROR and inst.rec.find("cannot be built", ERROR)
    assert inst.step(10.0) == DISCARD


def test_track_clipped_by_the_mesh_is_a_warning(pse_fmu, instances):
    # 20 elements: the climber's neighbouring node is 50 km above it (its track: 800 km)
    inst = instances(pse_fmu, start={"tether.elements": 20, S1: 1000.0, S2: 0.0})
    assert inst.rec.find("is clipped to", WARNING)
    for _ in range(6):
        assert inst.step(10.0) == OK
    assert inst.rec.find("end of its track", WARNING)
    assert inst.get(P1) == pytest.approx(850.1e3, abs=1e-6)


def test_climber_driven_past_its_end_stops_there(pse_fmu, instances):
    inst = instances(pse_fmu, start={"tether[1].climber[1].position_min": 899e3,
                                     "tether[2].climber[1].position_max": 100.5e3})
    for _ in range(5):
        assert inst.step(10.0) == OK
    assert inst.get(P1) == 899e3 and inst.get(P2) == 100.5e3
    warn = inst.rec.find("end of its track", WARNING)
    assert len(warn) == 2 and "tether 1" in " ".join(warn) and "tether 2" in " ".join(warn)
    inst.set(S1, -50.0)                                # reversing moves it away again
    assert inst.step(10.0) == OK
    assert inst.get(P1) == 899e3 + 500.0


def test_newton_failure_is_a_discard_at_the_last_good_step(pse_fmu, instances):
    # one Newton iteration cannot reach a tolerance of 1e-15 L = 1 nm
    inst = instances(pse_fmu, start={"solver.max_iterations": 1, "solver.tolerance": 1e-15,
                                     "solver.max_retries": 1})
    before = inst.outputs()
    assert inst.step(10.0) == DISCARD
    assert inst.rec.find("Newton did not converge", ERROR) and inst.rec.find("last good step")
    same(before, inst.outputs())
    assert inst.fmu.getRealStatus(2) == 0.0            # fmi2LastSuccessfulTime


@pytest.mark.parametrize("stop", [True, False])
def test_contact(pse_fmu, instances, stop):
    # contact distance above the initial separation (9997.65 m): contact in the first step
    inst = instances(pse_fmu, start={"contact.distance": 9999.0, "contact.stop": stop})
    assert not inst.get("contact")
    status = inst.step(10.0)
    assert bool(inst.get("contact"))
    assert inst.rec.find("tether contact", WARNING)
    if stop:
        assert status == DISCARD and inst.step(10.0) == DISCARD     # the FMU stopped at t = 1 s
    else:
        assert status == OK and inst.step(10.0) == OK
        assert len(inst.rec.find("tether contact")) == 1


THREAD_SCRIPT = r"""
import json, sys, threading
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
fmu_path = sys.argv[1]
md = read_model_description(fmu_path)
d = extract(fmu_path)
vr = {v.name: v.valueReference for v in md.modelVariables}
f = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier="PSE", instanceName="t")
f.instantiate()                       # main thread: starts the worker, which builds the model
f.setupExperiment(startTime=0.0); f.enterInitializationMode(); f.exitInitializationMode()
out = {}
def work():
    try:
        t = 0.0
        for _ in range(5):
            f.doStep(t, 10.0); t += 10.0
        out["alpha"] = f.getReal([vr["tether[1].alpha[1]"]])[0]
        out["thread"] = threading.get_ident() != threading.main_thread().ident
    except Exception as e:
        out["error"] = repr(e)
th = threading.Thread(target=work); th.start(); th.join()
f.terminate(); f.freeInstance()
out["in_host"] = sorted(m for m in ("pse_taichi", "taichi", "scipy", "numpy") if m in sys.modules)
print("RESULT " + json.dumps(out), flush=True)
"""


def test_fresh_process_bundled_model_and_steps_from_another_thread(pse_fmu, tmp_path):
    """A fresh host process: the model runs in the worker (the host never imports it, nor
    taichi or scipy), from the FMU's bundled sources (no cache directory is written); the
    host steps from a worker thread and exits normally."""
    env = dict(os.environ, PSE_FMU_CACHE=str(tmp_path / "cache"))
    env.pop("PYTHONPATH", None)
    script = tmp_path / "thread_host.py"
    script.write_text(THREAD_SCRIPT)
    p = subprocess.run([sys.executable, str(script), str(pse_fmu)], capture_output=True, text=True, env=env,
                       cwd=tmp_path, timeout=300)
    line = [x for x in p.stdout.splitlines() if x.startswith("RESULT ")]
    assert line, p.stdout + p.stderr
    out = json.loads(line[0][7:])
    assert "error" not in out and out["thread"]
    assert out["in_host"] == ["numpy"]          # fmpy's own import; no pse_taichi, taichi, scipy
    assert not (tmp_path / "cache").exists()
    sim = direct()
    sim.advance(50.0)
    assert out["alpha"] == sim.outputs()["tether[1].alpha[1]"]
    assert p.returncode == 0, p.stderr[-2000:]


# the default suite runs L: a moving mesh as J has, and two climbers per tether
@pytest.mark.parametrize("case", matrix(["J", "L"], default=["L"]))
def test_moving_mesh_and_two_climbers_per_tether_match_the_direct_api(case, fmu_dir):
    """J: remeshing on; L: two climbers per tether (inputs numbered from the top down)."""
    from fmpy import read_model_description, simulate_fmu

    from pse_fmu.reference import inputs_of
    from pse_taichi import Scenario, simulate

    sc = Scenario.load(case)
    fmu = build(case, fmu_dir, model_name=f"PSE_{case}")
    md = read_model_description(str(fmu))
    starts = {v.name: float(v.start) for v in md.modelVariables if v.causality == "input"}
    assert starts == inputs_of(sc)
    if case == "L":
        assert starts == {"tether[1].climber[1].speed": 50.0, "tether[1].climber[2].speed": 50.0,
                          "tether[2].climber[1].speed": -50.0, "tether[2].climber[2].speed": -50.0}
        pos = {v.name: float(v.start) for v in md.modelVariables if v.name.endswith("].start")}
        assert pos["tether[1].climber[2].start"] == 910e3 and pos["tether[2].climber[1].start"] == 90e3
    res = simulate_fmu(str(fmu), stop_time=50.0, output_interval=10.0)
    d = simulate(sc, t_end=50.0, output_interval=10.0)
    assert assert_close(res, d.series, d.names, rtol=1e-9) == 0.0


def _c_host(tmp_path) -> Path:
    gcc = shutil.which("gcc") or shutil.which("cc")
    if not gcc:
        pytest.skip("needs a C compiler")
    exe = tmp_path / "pse_host"
    if not exe.exists():
        inc = Path(fmpy.__file__).parent / "c-code"
        subprocess.run([gcc, "-O2", f"-I{inc}", str(ROOT / "cosim" / "c_host" / "pse_host.c"), "-ldl", "-o",
                        str(exe)], check=True, capture_output=True)
    return exe


def _host_env() -> dict:
    """The environment of a host with no Python of its own: no PYTHONPATH, PYTHONHOME, LD_PRELOAD."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "LD_PRELOAD",
                                                            "VIRTUAL_ENV")}
    env["PATH"] = "/usr/bin:/bin"
    return env


def run_c_host(pse_fmu, tmp_path, runs: int):
    """cosim/c_host/pse_host.c: dlopen + FMI C calls, nothing preloaded, normal exit from main."""
    from fmpy import read_model_description

    exe = _c_host(tmp_path)
    unzip = tmp_path / "PSE"
    if not unzip.exists():
        with zipfile.ZipFile(pse_fmu) as z:
            z.extractall(unzip)
    needed = subprocess.run(["readelf", "-d", str(unzip / "binaries/linux64/PSE.so")], capture_output=True,
                            text=True).stdout if shutil.which("readelf") else ""
    assert "libpython" not in needed
    md = read_model_description(str(pse_fmu))
    names = ["tether[1].alpha[1]", P1, P2, "separation[1]"]
    vr = {v.name: v.valueReference for v in md.modelVariables}
    sim = direct()
    expected = []
    for t in (0.0, 10.0, 20.0, 30.0):
        sim.advance(t)
        o = sim.outputs()
        expected.append([t] + [o[n] for n in names])
    cmd = [str(exe), str(unzip), "PSE", "30", "10", *(str(vr[n]) for n in names)]
    codes = []
    for _ in range(runs):
        p = subprocess.run(cmd, capture_output=True, text=True, env=_host_env(), timeout=300)
        codes.append(p.returncode)
        assert p.returncode == 0, p.stderr[-3000:]
        rows = [list(map(float, line.split(","))) for line in p.stdout.split()]
        assert rows == expected
    return codes


def test_non_python_host(pse_fmu, tmp_path):
    assert run_c_host(pse_fmu, tmp_path, 1) == [0]     # 20 of 20: in the slow suite


@pytest.mark.slow
def test_non_python_host_20_of_20_exits(pse_fmu, tmp_path):
    assert run_c_host(pse_fmu, tmp_path, 20) == [0] * 20


def test_climbers_driven_into_each_other_is_a_discard(fmu_dir, instances):
    fmu = build("L", fmu_dir, model_name="PSE_L")
    inst = instances(fmu, start={"tether[1].climber[1].speed": 0.0, "tether[1].climber[2].speed": 50.0})
    status = [inst.step(50.0) for _ in range(4)]
    assert status == [OK, OK, OK, DISCARD]          # 10 km apart, closing at 50 m/s
    assert inst.rec.find("meet", ERROR) and inst.rec.find("last good step", ERROR)


@pytest.mark.slow
def test_fmpy_input_interpolation_explains_the_signal_ending_at_the_stop_time(pse_fmu):
    """simulate_fmu with a constant input signal sampled at 0 and 1000 s (the stop time)
    differs from the direct API from 670 s on (~1e-7 relative).  fmpy interpolates
    ``w0 * v0 + (1 - w0) * v1``, which at t = 660 s gives 50 - 7.1e-15 m/s; a signal to
    2000 s gives 50 at every step.  The FMU applies what it is given: the direct API with
    the speeds fmpy applies is bit for bit the FMU's run."""
    import numpy as np
    from fmpy import simulate_fmu
    from fmpy.simulation import Input

    T, h = 1000.0, 10.0
    table = np.array([[50.0, 50.0], [-50.0, -50.0]])
    applied = [Input.interpolate(time=k * h, t=np.array([0.0, T]), table=table)[0] for k in range(100)]
    assert [k * h for k, v in enumerate(applied) if list(v) != [50.0, -50.0]] == [660.0]
    sig = np.array([(0.0, 50.0, -50.0), (T, 50.0, -50.0)], dtype=[("time", float), (S1, float), (S2, float)])
    res = simulate_fmu(str(pse_fmu), stop_time=T, output_interval=h, input=sig)
    sim, prev = direct(), [50.0, -50.0]
    for k, v in enumerate(applied):
        for i in (0, 1):
            if v[i] != prev[i]:                      # as the FMU does: only a changed input
                sim.set_climber_speed(i, float(v[i]))
                prev[i] = v[i]
        sim.advance((k + 1) * h)
        o = sim.outputs()
        assert all(res[n][k + 1] == o[n] for n in o if n in res.dtype.names), (k + 1) * h


def test_crosscheck_command_writes_the_exporter_layout(tmp_path, capsys):
    from pse_fmu.cli import register

    p = argparse.ArgumentParser(prog="pse")
    register(p.add_subparsers(dest="command", required=True))
    args = p.parse_args(["fmu", "crosscheck", "D", "--out", str(tmp_path), "--t-end", "20"])
    assert args.func(args) == 0
    d = next(tmp_path.glob("2.0/cs/linux64/pse_taichi/*/PSE_D"))
    assert {f.name for f in d.iterdir()} == {"PSE_D.fmu", "PSE_D_in.csv", "PSE_D_ref.csv", "PSE_D_ref.opt",
                                            "ReadMe.txt"}
    assert "validation passed" in capsys.readouterr().out
