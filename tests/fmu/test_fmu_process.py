"""PSE.fmu's worker processes: what only separate worker processes give.

A worker killed with SIGKILL (between calls and during a doStep) makes the host's next
call fmi2Error and the instance can still be freed; no worker is left after
fmi2FreeInstance (with reuse off: tests/fmu/test_fmu_warm.py has the idle workers), after
the host exits without freeing, or after the host is killed
(idle or in a long doStep); two instances with different meshes (2 and 8 elements per
tether) stepped alternately in one process each equal the direct API run of their own
parameters.  Real processes and signals throughout."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from suites import matrix
from test_fmu_plugin import Instance

pytest_plugins = ["test_fmu_plugin"]

fmpy = pytest.importorskip("fmpy")

OK, DISCARD, ERROR = 0, 2, 3


def proc_state(pid: int) -> str | None:
    """The state letter of a process (R, S, Z, ...), None if it does not exist."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat.rsplit(")", 1)[1].split()[0]


def worker_pids(parent: int | None = None) -> set[int]:
    """Running FMU workers whose parent is ``parent`` (default: this process)."""
    parent = os.getpid() if parent is None else parent
    out = set()
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            cmd = (d / "cmdline").read_bytes()
        except OSError:
            continue
        if int(stat.rsplit(")", 1)[1].split()[1]) == parent and b"worker/worker.py" in cmd:
            out.add(int(d.name))
    return out


def new_instance(fmu, **kw) -> tuple[Instance, int]:
    before = worker_pids()
    inst = Instance(fmu, own_folder=True, **kw)       # a worker of its own, not a warm one
    (pid,) = worker_pids() - before
    return inst, pid


@pytest.mark.slow
def test_worker_killed_between_calls(pse_fmu):
    inst, pid = new_instance(pse_fmu, start={})
    try:
        assert inst.step(10.0) == OK
        os.kill(pid, signal.SIGKILL)
        assert inst.step(10.0) == ERROR
        assert inst.rec.find("killed by signal 9", ERROR)
        assert proc_state(pid) is None                       # reaped by the FMU's binary at once
        assert inst.step(10.0) == ERROR                      # every later call, too
        assert inst.rec.find("only fmi2FreeInstance is possible", ERROR)
    finally:
        inst.close()                                         # terminate fails, freeInstance works
    assert proc_state(pid) is None


def test_worker_killed_during_a_step(pse_fmu):
    inst, pid = new_instance(pse_fmu, start={"solver.dt": 0.01})
    try:
        result = {}

        def long_step():
            result["status"] = inst.step(2000.0)             # 200 000 internal steps: minutes

        th = threading.Thread(target=long_step)
        th.start()
        time.sleep(1.0)
        assert th.is_alive()
        os.kill(pid, signal.SIGKILL)
        th.join(30)
        assert not th.is_alive() and result["status"] == ERROR
        assert inst.rec.find("ended during fmi2DoStep", ERROR)
    finally:
        inst.close()
    assert proc_state(pid) is None


def test_free_instance_ends_and_reaps_the_worker(pse_fmu, monkeypatch):
    """With reuse off; with it, the free keeps the worker idle (tests/fmu/test_fmu_warm.py)."""
    monkeypatch.setenv("PSE_FMU_REUSE", "0")
    inst, pid = new_instance(pse_fmu, start={})
    assert inst.step(10.0) == OK
    inst.close()
    assert proc_state(pid) is None                           # no zombie: reaped in fmi2FreeInstance


HOST = r"""
import os, sys, time
from pathlib import Path
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
fmu, mode = sys.argv[1], sys.argv[2]
md = read_model_description(fmu)
vr = {v.name: v.valueReference for v in md.modelVariables}
f = FMU2Slave(guid=md.guid, unzipDirectory=extract(fmu), modelIdentifier="PSE", instanceName="h")
f.instantiate()
f.setupExperiment(startTime=0.0)
f.enterInitializationMode()
f.setReal([vr["solver.dt"]], [0.01])
f.exitInitializationMode()
f.doStep(0.0, 1.0)
me = str(os.getpid())
for d in Path("/proc").iterdir():
    try:
        if d.name.isdigit() and (d / "stat").read_text().rsplit(")", 1)[1].split()[1] == me \
                and b"worker/worker.py" in (d / "cmdline").read_bytes():
            print("WORKER", d.name, flush=True)
    except OSError:
        pass
if mode == "exit":
    sys.exit(0)                      # no fmi2FreeInstance
if mode == "kill-idle":
    time.sleep(600)
print("BUSY", flush=True)
f.doStep(1.0, 2000.0)                # minutes of work
"""

# A subreaper: the host's orphaned workers become its children, so it sees them end
REAPER = r"""
import ctypes, os, subprocess, sys, time
ctypes.CDLL(None).prctl(36, 1, 0, 0, 0)                        # PR_SET_CHILD_SUBREAPER
host = subprocess.Popen([sys.executable] + sys.argv[1:], stdout=subprocess.PIPE, text=True)
worker = None
for line in host.stdout:
    if line.startswith("WORKER"):
        worker = int(line.split()[1])
        if sys.argv[3] == "kill-idle":
            time.sleep(0.5); host.kill(); break
    if line.startswith("BUSY"):
        time.sleep(1.5); host.kill(); break
host.wait()
t0 = time.time()
result = "running"
while time.time() - t0 < 30:
    try:
        pid, st = os.waitpid(worker, os.WNOHANG)
    except ChildProcessError:          # never became ours: the host reaped it before it exited
        result = "gone" if not os.path.exists(f"/proc/{worker}") else "elsewhere"
        break
    if pid == worker:
        result = f"orphan-exited-{os.waitstatus_to_exitcode(st)}"
        break
    time.sleep(0.02)
print("RESULT", result, f"{time.time() - t0:.2f}", host.returncode, flush=True)
"""


# the default suite runs kill-busy; test_fmu_warm.py's host exits and is killed idle in it
@pytest.mark.parametrize("mode, expected", matrix([
    ("exit", "gone"),                       # the FMU binary's destructor ends and reaps it
    ("kill-idle", "orphan-exited-0"),       # EOF of the socket
    ("kill-busy", "orphan-exited-0"),       # PR_SET_PDEATHSIG while it computes
], default=[("kill-busy", "orphan-exited-0")]))
def test_no_worker_left_after_the_host_ends(pse_fmu, tmp_path, mode, expected):
    (tmp_path / "host.py").write_text(HOST)
    (tmp_path / "reaper.py").write_text(REAPER)
    p = subprocess.run([sys.executable, str(tmp_path / "reaper.py"), str(tmp_path / "host.py"), str(pse_fmu), mode],
                       capture_output=True, text=True, timeout=300)
    line = [x for x in p.stdout.splitlines() if x.startswith("RESULT")]
    assert line, p.stdout + p.stderr[-3000:]
    _, result, seconds, host_rc = line[0].split()
    assert result == expected, p.stderr[-3000:]
    assert float(seconds) < 5.0
    assert int(host_rc) == (0 if mode == "exit" else -9)


def test_two_instances_with_different_meshes_in_one_process(pse_fmu):
    """2 and 8 elements per tether, stepped alternately from one process: each equals the
    direct API run of its own parameters, bit for bit."""
    from pse_taichi import Scenario, Simulation

    a = Instance(pse_fmu, name="two", start={"tether.elements": 2})
    b = Instance(pse_fmu, name="eight", start={"tether.elements": 8, "tether[1].climber[1].speed": 20.0})
    try:
        sa = Simulation(Scenario.load("C").with_overrides({"tether.elements": 2}))
        # a fixed mesh of 8 elements: the direct run needs tracks between the climbers' neighbouring nodes
        sb = Simulation(Scenario.load("C").with_overrides({"tether.elements": 8, "climber.1.speed": 20.0,
                                                           "climber.1.stop": 890e3, "climber.2.stop": 110e3}))
        for _ in range(5):
            assert a.step(10.0) == OK and b.step(10.0) == OK
            sa.advance(sa.t + 10.0)
            sb.advance(sb.t + 10.0)
            for inst, sim in ((a, sa), (b, sb)):
                o, ref = inst.outputs(), sim.outputs()
                assert all(o[n] == ref[n] for n in o), [n for n in o if o[n] != ref[n]]
        assert a.outputs()["tether[1].alpha[1]"] != b.outputs()["tether[1].alpha[1]"]
    finally:
        a.close()
        b.close()


def _instantiate_failure(fmu, env_python: str) -> list[str]:
    """fmi2Instantiate with $PSE_FMU_PYTHON = env_python: must fail (NULL); the log messages."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from test_fmu_plugin import Recorder

    md = read_model_description(str(fmu))
    rec = Recorder()
    f = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)), modelIdentifier="PSE", instanceName="x")
    old = os.environ.get("PSE_FMU_PYTHON")
    os.environ["PSE_FMU_PYTHON"] = env_python
    try:
        with pytest.raises(Exception, match="nstantiate"):
            f.instantiate(callbacks=rec.callbacks, loggingOn=False)    # errors are logged even so
    finally:
        if old is None:
            os.environ.pop("PSE_FMU_PYTHON")
        else:
            os.environ["PSE_FMU_PYTHON"] = old
    return [m for s, _c, m in rec.messages if s == ERROR]


def test_worker_that_cannot_start_fails_instantiate_and_says_why(pse_fmu, tmp_path):
    before = worker_pids()
    msgs = _instantiate_failure(pse_fmu, str(tmp_path / "nowhere" / "python"))
    assert any("does not exist" in m and "PSE_FMU_PYTHON" in m for m in msgs), msgs
    # an interpreter without the packages: a bare virtual environment
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(tmp_path / "bare")], check=True)
    msgs = _instantiate_failure(pse_fmu, str(tmp_path / "bare" / "bin" / "python"))
    assert any("is missing in the interpreter" in m and "pythonfmu" in m for m in msgs), msgs
    assert worker_pids() == before                         # the worker that failed was reaped


@pytest.mark.slow
def test_bundled_environment_runs_without_the_build_python(tmp_path):
    """--bundle: the worker runs the interpreter, libpython, standard library and packages
    inside the extracted FMU (fmpy's extract drops the executable bit; the binary restores
    it); no file of the building Python or its virtual environment is mapped."""
    from pse_fmu.build import build_fmu
    from pse_taichi import Scenario, Simulation

    fmu = build_fmu("C", tmp_path / "PSE.fmu", bundle=True)
    size = fmu.stat().st_size
    assert 50e6 < size < 400e6, size
    inst, pid = new_instance(fmu, start={})
    try:
        where = str(inst.dir)
        exe = os.readlink(f"/proc/{pid}/exe")
        assert exe.startswith(where), exe
        mapped = {line.split()[-1] for line in Path(f"/proc/{pid}/maps").read_text().splitlines()
                  if len(line.split()) >= 6 and line.split()[-1].startswith("/")}
        foreign = [m for m in mapped if m.startswith((sys.base_prefix, sys.prefix)) and not m.startswith(where)]
        assert not foreign, foreign
        assert any("libpython" in m and m.startswith(where) for m in mapped)
        sim = Simulation(Scenario.load("C"))
        for _ in range(3):
            assert inst.step(10.0) == OK
            sim.advance(sim.t + 10.0)
            o, ref = inst.outputs(), sim.outputs()
            assert all(o[n] == ref[n] for n in o)
    finally:
        inst.close()


def test_speed_sets_ride_on_the_next_do_step(pse_fmu, tmp_path, monkeypatch):
    """fmi2SetReal of climber speeds below the limit is kept by the FMU's binary and sent
    in the next doStep's request: the set / doStep / get loop costs one round trip per
    communication step (the workers' call trace), a get of a speed shows the value set,
    and the outputs equal, bit for bit, those of a second instance whose every set goes
    to its worker at once (a call before it, fmi2GetRealStatus, discards the snapshot the
    binary keeps sets against).  A speed beyond the limit goes to the worker at once,
    whose warning the host sees at the set."""
    trace = tmp_path / "calls"
    monkeypatch.setenv("PSE_FMU_TRACE", str(trace))
    kept, pid = new_instance(pse_fmu, name="kept")
    sent, pid_sent = new_instance(pse_fmu, name="sent")
    try:
        names = ["tether[1].climber[1].speed", "tether[2].climber[1].speed"]
        vrs = [kept.vars[n].valueReference for n in names]

        def ops(p: int) -> list[int]:
            return [int(line.split()[1]) for line in trace.read_text().splitlines() if int(line.split()[0]) == p]

        for inst in (kept, sent):
            inst.initialize()
        before, before_sent = len(ops(pid)), len(ops(pid_sent))
        schedule = [(50.0, -50.0), (50.0, -50.0), (30.0, -50.0), (30.0, 20.0), (0.0, 20.0), (-10.0, 0.0)]
        for speeds in schedule:
            kept.fmu.setReal(vrs, list(speeds))
            assert kept.fmu.getReal(vrs) == list(speeds)
            sent.fmu.getRealStatus(2)                    # fmi2LastSuccessfulTime: a call to the worker
            sent.fmu.setReal(vrs, list(speeds))
            assert kept.step(10.0) == OK and sent.step(10.0) == OK
            o, ref = kept.outputs(), sent.outputs()
            assert all(o[n] == ref[n] for n in o), [n for n in o if o[n] != ref[n]]
        assert ops(pid)[before:] == [30 | 0x40000000] * len(schedule)   # doStep with the sets in its request
        assert ops(pid_sent)[before_sent:] == [32, 20, 30] * len(schedule)
        # the speeds reached the model: 10 s at each, upward (p decreasing) positive
        assert kept.get("tether[1].climber[1].position") == pytest.approx(900e3 - 10.0 * 150.0, abs=1e-6)

        kept.rec.clear()
        assert kept.set(names[0], 1e6) == OK
        assert kept.rec.find("beyond the climbers' limit"), kept.rec.messages
        assert ops(pid)[-1] == 20                                      # a SET_REAL of its own
        assert kept.step(10.0) == DISCARD
    finally:
        kept.close()
        sent.close()


def test_snapshot_of_the_slaves_bulk_getter_equals_the_getters_one_by_one(pse_fmu, tmp_path):
    """The worker packs the Real inputs and outputs after every doStep through the slave's
    ``values_getter`` (one call): the snapshot, byte for byte, is the one packed with a
    getter call per variable, after steps with new speeds and after a rollback."""
    import importlib.util
    import json
    import struct
    import zipfile

    from pse_fmu import worker as W

    zipfile.ZipFile(pse_fmu).extractall(tmp_path)
    spec = importlib.util.spec_from_file_location("pse_fmu_slave_under_test", tmp_path / "resources/worker/slave.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    wk = W.Worker(None, slave_cls=mod.PSE)
    assert wk.dispatch(W.INSTANTIATE, W._Reader(json.dumps({"resources": str(tmp_path / "resources"),
                                                             "instance_name": "bulk"}).encode()))[0] == W.OK
    for op, payload in ((W.SETUP_EXPERIMENT, struct.pack("=iddid", 0, 0.0, 0.0, 0, 0.0)),
                        (W.ENTER_INIT, b""), (W.EXIT_INIT, b"")):
        assert wk.dispatch(op, W._Reader(payload))[0] == W.OK
    s = wk.slave
    speeds = [vr for vr, v in s.vars.items() if v.causality.name == "input"]

    moving = [v.name for v in s.vars.values() if type(v).__name__ == "Real" and v.causality.name in ("input", "output")]
    assert s.values_getter(moving) is not None       # the worker's snapshot takes the slave's one call

    def one_by_one() -> bytes:
        s.values_getter = None                       # hides the method: the worker's generic path
        wk._plan = None
        try:
            return wk._snapshot()
        finally:
            del s.values_getter
            wk._plan = None

    st0 = wk.dispatch(W.GET_FMU_STATE, W._Reader(struct.pack("=I", 0)))[1]
    for k, (v1, v2) in enumerate([(50.0, -50.0), (20.0, 0.0), (-10.0, 30.0)]):
        payload = struct.pack("=I2I2d", 2, *speeds, v1, v2) + struct.pack("=ddi", 10.0 * k, 10.0, 1)
        status, snap = wk.dispatch(W.DO_STEP | W.SETS_FIRST, W._Reader(payload))
        assert status == W.OK
        assert snap == wk._snapshot() == one_by_one()
    status, snap = wk.dispatch(W.SET_FMU_STATE, W._Reader(st0))
    assert status == W.OK and snap == one_by_one()
