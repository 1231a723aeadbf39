"""PSE.fmu's FMI state machine through fmpy's FMU2Slave: bad FMU states refused with the
state kept, fmi2SetReal with an invalid reference applying nothing, doStep outside the
states FMI 2.0 allows, speeds beyond the climbers' limit, and host processes that go
through all of these and exit normally."""
from __future__ import annotations

import io
import math
import pickle
import subprocess
import sys
from pathlib import Path

import pytest

from test_fmu_plugin import Instance, future, same, status_of

pytest_plugins = ["test_fmu_plugin"]

fmpy = pytest.importorskip("fmpy")

OK, DISCARD, ERROR = 0, 2, 3
S1, S2 = "tether[1].climber[1].speed", "tether[2].climber[1].speed"
P1 = "tether[1].climber[1].position"


def test_bad_fmu_states_are_errors_and_keep_the_state(pse_fmu, instances):
    a = instances(pse_fmu, start={})
    ref = instances(pse_fmu, name="ref", start={})
    for inst in (a, ref):
        assert inst.step(10.0) == OK and inst.step(10.0) == OK
    blob = a.fmu.serializeFMUstate(a.fmu.getFMUstate())
    before = a.outputs()
    from pse_fmu.worker import open_state, seal_state

    guid = a.md.guid
    # junk, truncated, empty, an incomplete state: fmi2DeSerializeFMUstate -> fmi2Error, no state
    for bad in (b"junk", blob[: len(blob) // 2], b"", seal_state(guid, pickle.dumps({"format": "pse-fmu-state/1"}))):
        a.rec.clear()
        assert status_of(a.fmu.deSerializeFMUstate, bad) == ERROR
        assert a.rec.find("fmi2DeSerializeFMUstate", ERROR)
    # an intact state whose model part is broken: accepted by deserialization, refused by
    # fmi2SetFMUstate half way through, undone
    state = pickle.load(io.BytesIO(open_state(blob, guid)))
    del state["sim"]["step"]          # the integrator state (pse_taichi.core.stepper.StepState)
    bad_state = a.fmu.deSerializeFMUstate(seal_state(guid, pickle.dumps(state, protocol=4)))
    a.rec.clear()
    assert status_of(a.fmu.setFMUstate, bad_state) == ERROR
    assert a.rec.find("setFMUstate failed, state unchanged", ERROR)
    a.fmu.freeFMUstate(bad_state)
    same(before, a.outputs())
    for x, y in zip(future(a), future(ref)):
        same(x, y)


def test_set_real_with_an_invalid_reference_sets_nothing(pse_fmu, instances):
    a = instances(pse_fmu, start={})
    ref = instances(pse_fmu, name="ref", start={})
    vr = {n: v.valueReference for n, v in a.vars.items()}
    for bad in ([vr["tether[1].alpha[1]"], vr[S1]],           # an output and an input
                [vr[S1], 10 ** 6],                            # an unknown reference
                [vr[S1], vr["tether.EA"]],                    # a calculated parameter
                [vr[S1], vr["tether.elements"]]):             # an Integer through setReal
        a.rec.clear()
        assert status_of(a.fmu.setReal, bad, [20.0, 20.0]) == ERROR
        assert a.rec.find("nothing", ERROR)
        assert a.get(S1) == 50.0                              # the valid input was not applied
    # all references valid, one value refused: the others are set, fmi2Error names the refused one
    a.rec.clear()
    dt0 = a.get("solver.dt")
    assert status_of(a.fmu.setReal, [vr[S1], vr["solver.dt"]], [50.0, -1.0]) == ERROR
    assert a.rec.find("solver.dt = -1.0 rejected", ERROR)
    assert a.get("solver.dt") == dt0 and a.step(10.0, t=0.0) == DISCARD    # held until fixed
    assert a.set("solver.dt", dt0) == OK
    for x, y in zip(future(a), future(ref)):
        same(x, y)


def test_do_step_outside_the_stepping_states_is_an_error(pse_fmu):
    inst = Instance(pse_fmu)                                   # instantiated only
    try:
        assert inst.step(10.0) == ERROR
        assert inst.rec.find("fmi2DoStep before", ERROR)
        inst.fmu.setupExperiment(startTime=0.0, stopTime=30.0)
        assert inst.step(10.0) == ERROR
        inst.fmu.enterInitializationMode()
        assert inst.step(10.0) == ERROR
        assert inst.rec.find("in initialization mode", ERROR)
        inst.fmu.exitInitializationMode()
        before = inst.outputs()
        assert inst.step(40.0) == ERROR                        # past the stop time
        assert inst.rec.find("after the stop time", ERROR)
        same(before, inst.outputs())
        assert inst.step(10.0) == OK and inst.step(20.0) == OK    # up to the stop time exactly
        assert inst.step(1e-3) == ERROR
        inst.fmu.terminate()
        assert inst.step(10.0, t=30.0) == ERROR
        assert inst.rec.find("after fmi2Terminate", ERROR)
        assert inst.set(S1, 1.0) == ERROR
        assert status_of(lambda: inst.fmu.setupExperiment(startTime=0.0)) == ERROR    # not when terminated
        inst.fmu.reset()                                       # and a fresh start works
        inst.initialize({})
        assert inst.step(10.0) == OK
    finally:
        inst.close()


def test_speed_beyond_the_limit_is_a_discard(pse_fmu, instances):
    a = instances(pse_fmu, start={})
    ref = instances(pse_fmu, name="ref", start={})
    limit = math.sqrt(72e9 / 1440.0)
    assert a.step(10.0) == OK and ref.step(10.0) == OK
    before = a.outputs()
    for v in (1e6, -limit, limit * (1 + 1e-15)):
        a.rec.clear()
        assert a.set(S1, v) == OK                              # stored; the step refuses it
        assert a.rec.find("beyond the climbers' limit")
        assert a.step(10.0) == DISCARD
        assert a.rec.find("axial wave speed", ERROR)
        same(before, a.outputs())
    assert a.set(S1, 50.0) == OK
    for x, y in zip(future(a), future(ref)):
        same(x, y)


ERROR_PATHS = r"""
import pickle, sys
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
md = read_model_description(sys.argv[1])
d = extract(sys.argv[1])
vr = {v.name: v.valueReference for v in md.modelVariables}
f = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier="PSE", instanceName="e")
f.instantiate()
codes = []
def expect(status, fn, *a):
    try:
        fn(*a)
        codes.append(0 == status)
    except FMICallException as e:
        codes.append(e.status == status)
expect(3, f.doStep, 0.0, 10.0)                                   # before setup
f.setupExperiment(startTime=0.0, stopTime=50.0)
f.enterInitializationMode()
expect(3, f.doStep, 0.0, 10.0)                                   # initialization mode
expect(3, f.setReal, [vr["tether.length"], 10 ** 6], [1.0, 1.0])
f.exitInitializationMode()
expect(0, f.doStep, 0.0, 10.0)
expect(3, f.getReal, [10 ** 6])
expect(3, f.setReal, [vr["tether[1].alpha[1]"], vr["tether[1].climber[1].speed"]], [1.0, 1.0])
expect(3, f.deSerializeFMUstate, b"\x80\x04junk")
expect(3, f.deSerializeFMUstate, f.serializeFMUstate(f.getFMUstate())[:100])
f.setReal([vr["tether[1].climber[1].speed"]], [1e6])
expect(2, f.doStep, 10.0, 10.0)                                  # beyond the speed limit
f.setReal([vr["tether[1].climber[1].speed"]], [float("nan")])
expect(2, f.doStep, 10.0, 10.0)
f.setReal([vr["tether[1].climber[1].speed"]], [50.0])
expect(2, f.doStep, 10.0, -1.0)
expect(3, f.doStep, 10.0, 100.0)                                 # past the stop time
expect(0, f.doStep, 10.0, 10.0)
f.terminate()
expect(3, f.doStep, 20.0, 10.0)                                  # after terminate
f.freeInstance()
print("CODES", "".join("1" if c else "0" for c in codes), flush=True)
"""


def run_error_path_hosts(pse_fmu, tmp_path, n: int) -> list[int]:
    script = tmp_path / "error_paths.py"
    script.write_text(ERROR_PATHS)
    codes = []
    for _ in range(n):
        p = subprocess.run([sys.executable, str(script), str(pse_fmu)], capture_output=True, text=True, timeout=300)
        line = [x for x in p.stdout.splitlines() if x.startswith("CODES ")]
        assert line and set(line[0].split()[1]) == {"1"}, p.stdout + p.stderr[-3000:]
        assert p.returncode == 0, p.stderr[-3000:]
        codes.append(p.returncode)
    return codes


def test_host_processes_through_the_error_paths_exit_normally(pse_fmu, tmp_path):
    assert run_error_path_hosts(pse_fmu, tmp_path, 1) == [0]     # 50 of 50: in the slow suite


@pytest.mark.slow
def test_50_of_50_host_processes_through_the_error_paths_exit_0(pse_fmu, tmp_path):
    assert run_error_path_hosts(pse_fmu, tmp_path, 50) == [0] * 50


def test_fmu_build_refuses_a_bad_output_path_before_building(capsys, tmp_path):
    from pse_taichi.cli import main

    for out in ("/proc/version/x.fmu", str(tmp_path / "x.txt"), str(tmp_path)):
        assert main(["fmu", "build", "C", "-o", out]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("pse fmu build: error:"), err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow   # the default suite's schedule = "scenario" FMU: test_fmu_reels.py (a reel's profile)
def test_a_scenario_with_climber_profiles_follows_them(tmp_path, capsys, instances):
    """pse design's D-designed.toml (climber profiles) builds an FMU whose climbers follow
    the profiles (``schedule`` starts as "scenario"; the build says so): its outputs are
    the direct API's bit for bit, and a speed input set meanwhile is not used (a warning).
    With ``schedule = "inputs"`` the speed inputs (0 m/s) drive them: they stay."""
    from pse_taichi import Scenario, simulate
    from pse_taichi.cli import main

    scenario = Path(__file__).resolve().parents[2] / "examples" / "D-designed.toml"
    fmu = tmp_path / "PSE.fmu"
    assert main(["fmu", "build", str(scenario), "-o", str(fmu)]) == 0
    assert 'the climbers follow the scenario schedules (parameter schedule = "scenario"' in capsys.readouterr().out
    direct = simulate(Scenario.load(scenario), t_end=100.0, output_interval=10.0)
    a = instances(fmu, start={})
    assert a.get("schedule") == "scenario"
    a.rec.clear()
    assert a.set(S1, 30.0) == OK
    assert a.rec.find("is not used: the climbers follow the scenario's schedules")
    rows = [a.outputs()]
    for _ in range(10):
        assert a.step(10.0) == OK, a.rec.messages[-3:]
        rows.append(a.outputs())
    for n in direct.names:
        assert [r[n] for r in rows] == list(direct.series[n]), n
    assert rows[-1][P1] - rows[0][P1] > 10.0              # it moved down its tether
    b = instances(fmu, name="inputs")
    b.fmu.setupExperiment(startTime=0.0)
    b.fmu.enterInitializationMode()
    assert b.set("schedule", "profile") == ERROR and b.rec.find('schedule must be "inputs" or "scenario"', ERROR)
    assert b.set("schedule", "inputs") == OK
    b.fmu.exitInitializationMode()
    for _ in range(3):
        assert b.step(10.0) == OK
    assert b.get(P1) == rows[0][P1]
