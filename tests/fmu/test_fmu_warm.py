"""PSE.fmu's idle workers: a second instance in one host process costs milliseconds.

fmi2FreeInstance resets the worker and keeps it idle in the FMU's binary; the next
fmi2Instantiate of the same FMU (same extracted folder, interpreter, guid, working
directory and environment) takes it and the worker builds the model from scratch.  The
tests check that such a run equals one in a fresh worker bit for bit (the same code on
the same input), that the second instantiate is fast, that ``PSE_FMU_REUSE=0`` turns it
off, that no worker outlives the host (real host processes under a subreaper), that a
worker killed while idle is never handed out, that idle workers end after their idle time
or when their FMU's folder is deleted, that a serialized state moves into an instance on
a reused worker, and that ``PSE_FMU_SPARE_WORKERS=1`` serves a second instance created
while the first lives.  Real processes throughout; each test has an environment of its
own (its call trace), so it starts with no idle worker of its own key."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pse_fmu.worker import EXIT_INIT
from test_fmu_plugin import Instance, future
from test_fmu_process import REAPER, proc_state, worker_pids

pytest_plugins = ["test_fmu_plugin"]

fmpy = pytest.importorskip("fmpy")

OK, ERROR = 0, 3


@pytest.fixture(scope="module")
def where(pse_fmu, tmp_path_factory) -> str:
    """PSE.fmu extracted once: every instance of a test loads the binary from here."""
    from fmpy import extract

    return str(extract(str(pse_fmu), unzipdir=str(tmp_path_factory.mktemp("warm") / "PSE")))


@pytest.fixture
def trace(tmp_path, monkeypatch) -> Path:
    """The workers' call trace of this test ($PSE_FMU_TRACE; it also makes the test's
    workers a key of their own); idle workers end 30 s after their free."""
    path = tmp_path / "calls"
    monkeypatch.setenv("PSE_FMU_TRACE", str(path))
    monkeypatch.setenv("PSE_FMU_IDLE_TIMEOUT", "30")
    return path


def worker_of(trace: Path) -> int:
    """The pid of the worker that answered the trace's last fmi2ExitInitializationMode: the
    last instance's (a spare's warm-up, an instantiate and a free of its own, may end
    after it)."""
    rows = [line.split() for line in trace.read_text().splitlines()]
    return int(max((r for r in rows if int(r[1]) == EXIT_INIT), key=lambda r: float(r[3]))[0])


def until_gone(pid: int, seconds: float = 5.0) -> bool:
    """Whether process pid is gone (ended and reaped) within seconds."""
    t0 = time.monotonic()
    while proc_state(pid) is not None:
        if time.monotonic() - t0 > seconds:
            return False
        time.sleep(0.05)
    return True


def assert_same_rows(rows, ref):
    for k, (a, b) in enumerate(zip(rows, ref, strict=True)):
        names = sorted(b)
        assert np.array_equal([a[n] for n in names], [b[n] for n in names]), \
            (k, [n for n in names if a[n] != b[n]])


def test_a_reused_worker_builds_the_model_as_a_fresh_one(pse_fmu, where, trace, monkeypatch):
    """The worker of an instance with other parameters (8 elements per tether, another
    speed), freed, serves the next instance: its run equals, bit for bit, the run of the
    same parameters in a fresh worker (PSE_FMU_REUSE=0), whose free ends it at once."""
    a = Instance(pse_fmu, name="a", unzip=where, start={"tether.elements": 8, "tether[1].climber[1].speed": 20.0})
    try:
        pid = worker_of(trace)
        future(a, 2)
    finally:
        a.close()
    assert proc_state(pid) in ("S", "R")                      # idle, kept by the binary
    b = Instance(pse_fmu, name="b", unzip=where, start={})
    try:
        assert worker_of(trace) == pid
        assert not b.rec.find("", ERROR), b.rec.messages
        reused = future(b, 4)
    finally:
        b.close()
    monkeypatch.setenv("PSE_FMU_REUSE", "0")
    c = Instance(pse_fmu, name="c", unzip=where, start={})
    try:
        fresh_pid = worker_of(trace)
        assert fresh_pid != pid
        fresh = future(c, 4)
    finally:
        c.close()
    assert proc_state(fresh_pid) is None                      # reuse off: ended and reaped in fmi2FreeInstance
    assert_same_rows(reused, fresh)


HOST = r"""
import sys, time
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
fmu, mode = sys.argv[1], sys.argv[2]
import os
sys.path[:0] = [sys.argv[3], os.path.dirname(sys.argv[3])]   # tests/fmu, and tests/ (its suites)
from test_fmu_process import worker_pids
md = read_model_description(fmu)
where = extract(fmu)
def instance(name):
    f = FMU2Slave(guid=md.guid, unzipDirectory=where, modelIdentifier="PSE", instanceName=name)
    t0 = time.perf_counter()
    f.instantiate()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    t = time.perf_counter() - t0
    f.doStep(0.0, 10.0)
    return f, t
a, t_first = instance("first")
a.terminate(); a.freeInstance()                  # fmpy also unloads the binary here
b, t_second = instance("second, after a free")
b.terminate(); b.freeInstance()
(pid,) = worker_pids()                           # one worker, idle
print("TIMES", t_first, t_second, file=sys.stderr, flush=True)
print("WORKER", pid, flush=True)
if mode == "exit":
    sys.exit(0)                                  # the binary's destructor ends the idle worker
time.sleep(600)                                  # killed: the idle worker sees EOF
"""


@pytest.mark.parametrize("mode, expected", [
    ("exit", "gone"),                    # the binary's destructor ends and reaps the idle worker
    pytest.param("kill-idle", "orphan-exited-0", marks=pytest.mark.slow),  # the host killed: EOF of the socket
])
def test_instantiate_after_a_free_is_fast_and_no_worker_outlives_the_host(pse_fmu, tmp_path, mode, expected):
    """In a real host process (fmpy, which unloads the binary at each free): the second
    instantiate + initialization, after the first instance was freed, takes the idle
    worker: under 0.5 s and a fifth of the first at most; one
    worker served both; it is gone when the host exits or is killed."""
    (tmp_path / "host.py").write_text(HOST)
    (tmp_path / "reaper.py").write_text(REAPER)
    env = {k: v for k, v in os.environ.items() if not k.startswith("PSE_FMU_")}
    p = subprocess.run([sys.executable, str(tmp_path / "reaper.py"), str(tmp_path / "host.py"), str(pse_fmu), mode,
                        str(Path(__file__).parent)], capture_output=True, text=True, timeout=300, env=env)
    line = [x for x in p.stdout.splitlines() if x.startswith("RESULT")]
    times = [x for x in p.stderr.splitlines() if x.startswith("TIMES")]
    assert line and times, p.stdout + p.stderr[-3000:]
    t_first, t_second = map(float, times[0].split()[1:])
    assert t_second < 0.5 and t_second < t_first / 5, (t_first, t_second)
    _, result, seconds, host_rc = line[0].split()
    assert result == expected, p.stderr[-3000:]
    assert float(seconds) < 5.0
    assert int(host_rc) == (0 if mode == "exit" else -9)


def test_a_worker_killed_while_idle_is_not_handed_out(pse_fmu, where, trace):
    """SIGKILL to an idle worker just before the next instantiate: the instance gets a
    fresh worker, without an error message (the binary notices the death when it takes the
    worker, when its instantiate request finds the socket closed, or its watcher first);
    the killed one is reaped."""
    a = Instance(pse_fmu, name="a", unzip=where, start={})
    pid = worker_of(trace)
    a.close()
    os.kill(pid, signal.SIGKILL)
    b = Instance(pse_fmu, name="b", unzip=where, start={})
    try:
        assert worker_of(trace) != pid
        assert b.step(10.0) == OK
        assert not b.rec.find("", ERROR), b.rec.messages
    finally:
        b.close()
    assert until_gone(pid, 3.0)                               # reaped, not left a zombie


def test_an_idle_worker_ends_after_its_idle_time(pse_fmu, where, trace, monkeypatch):
    """PSE_FMU_IDLE_TIMEOUT=1: the idle worker is ended and reaped within seconds."""
    monkeypatch.setenv("PSE_FMU_IDLE_TIMEOUT", "1")
    a = Instance(pse_fmu, name="a", unzip=where, start={})
    pid = worker_of(trace)
    a.close()
    assert proc_state(pid) in ("S", "R")
    assert until_gone(pid, 5.0)                               # 1 s idle, then ended and reaped


@pytest.mark.slow
def test_an_idle_worker_ends_when_its_fmu_folder_goes(pse_fmu, trace, monkeypatch):
    """An instance in a folder of its own, deleted after the free (as fmpy's simulate_fmu
    and the test helper do), leaves no idle worker behind, whatever its idle time."""
    monkeypatch.setenv("PSE_FMU_IDLE_TIMEOUT", "300")
    b = Instance(pse_fmu, name="b", start={}, own_folder=True)   # deleted at close
    pid = worker_of(trace)
    b.close()
    assert not Path(b.dir).exists()
    assert until_gone(pid, 5.0)


@pytest.mark.slow
def test_a_serialized_state_moves_into_an_instance_on_a_reused_worker(pse_fmu, where, trace):
    """A state serialized in an instance, restored in the next instance of the same worker
    after the first was freed: the continuation equals the first instance's own."""
    a = Instance(pse_fmu, name="a", unzip=where, start={"tether[1].climber[1].speed": 30.0})
    try:
        pid = worker_of(trace)
        future(a, 2)
        t = a.t
        blob = a.fmu.serializeFMUstate(a.fmu.getFMUstate())
        ref = future(a, 3)
    finally:
        a.close()
    b = Instance(pse_fmu, name="b", unzip=where, start={"tether[1].climber[1].speed": 30.0})
    try:
        assert worker_of(trace) == pid
        b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(blob))
        b.t = t
        assert_same_rows(future(b, 3), ref)
    finally:
        b.close()


@pytest.mark.slow
def test_a_spare_worker_serves_a_second_instance_while_the_first_lives(pse_fmu, where, trace, monkeypatch):
    """PSE_FMU_SPARE_WORKERS=1: the first instantiate starts a spare worker in the
    background; a second instance created while the first lives takes it (and a new
    spare starts); both run the same parameters alike, bit for bit."""
    monkeypatch.setenv("PSE_FMU_SPARE_WORKERS", "1")
    before = worker_pids()
    a = Instance(pse_fmu, name="a", unzip=where, start={})
    b = None
    try:
        first = worker_of(trace)
        (spare,) = worker_pids() - before - {first}
        b = Instance(pse_fmu, name="b", unzip=where, start={})
        assert worker_of(trace) == spare
        assert len(worker_pids() - before - {first, spare}) == 1     # the next spare
        assert_same_rows(future(b, 3), future(a, 3))
    finally:
        a.close()
        if b is not None:
            b.close()


def test_the_worker_stays_for_another_instance_only_after_a_clean_one(where):
    """The worker's side, on a socket pair in this process: a FREE that asks to keep the
    process (payload 1) after a clean instance is answered 1 and the next Worker starts
    with nothing of the model; after a call that raised an unexpected exception (a
    truncated request) it is answered 0 and the process ends."""
    import importlib.util
    import json
    import socket
    import struct

    from pse_fmu import worker as W

    spec = importlib.util.spec_from_file_location("pse_fmu_slave_warm", Path(where) / "resources/worker/slave.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    host, mine = socket.socketpair()

    def request(op, payload=b""):
        host.sendall(struct.pack("=II", op, len(payload)) + payload)

    def reply():
        while True:
            kind, n = struct.unpack("=II", host.recv(8, socket.MSG_WAITALL))
            body = host.recv(n, socket.MSG_WAITALL) if n else b""
            if kind == W.RESULT_FRAME:
                return struct.unpack_from("=i", body)[0], body[4:]

    start = json.dumps({"resources": str(Path(where) / "resources"), "instance_name": "w"}).encode()
    wk = W.Worker(mine, slave_cls=mod.PSE)
    request(W.INSTANTIATE, start)
    request(W.FREE, struct.pack("=I", 1))
    assert wk.serve() is True
    assert reply() == (W.OK, b"") and reply() == (W.OK, b"\x01")
    nxt = wk.successor()
    assert nxt.slave is None and nxt.states == {} and nxt.slave_cls is mod.PSE
    request(W.INSTANTIATE, start)
    request(W.GET_REAL, b"\x05\x00")                       # 2 bytes of a count: struct.error
    request(W.FREE, struct.pack("=I", 1))
    assert nxt.serve() is False
    assert reply()[0] == W.OK and reply()[0] == W.ERROR and reply() == (W.OK, b"\x00")
    host.close()
    mine.close()
