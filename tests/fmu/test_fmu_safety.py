"""PSE.fmu against a careless or hostile host: FMU state handles that are not this
instance's (another instance's, freed, made up), serialized states that are corrupted or
of another FMU, a state whose model cannot be rebuilt; a host with an empty environment;
the two copies of the protocol's op codes (the C binary and the worker) and the
worker's handler of each."""
from __future__ import annotations

import ctypes
import io
import os
import pickle
import re
import stat
import subprocess
import tempfile
import zipfile
from pathlib import Path

import pytest

from arith import arithmetic_environment
from test_fmu_plugin import ROOT, Instance, build, future, same, status_of

pytest_plugins = ["test_fmu_plugin"]

fmpy = pytest.importorskip("fmpy")
from fmpy.fmi2 import fmi2FMUstate  # noqa: E402

from pse_fmu import worker as W  # noqa: E402

OK, ERROR = 0, 3
P1, P2 = "tether[1].climber[1].position", "tether[2].climber[1].position"


def resealed(inst: Instance, blob: bytes, edit) -> bytes:
    """``blob`` (a serialized state of inst's FMU) with its state dict edited by ``edit``,
    sealed again as the FMU seals it: an intact state that the checks let through."""
    state = pickle.load(io.BytesIO(W.open_state(blob, inst.md.guid)))
    edit(state)
    return W.seal_state(inst.md.guid, pickle.dumps(state, protocol=4))


# ------------------------------------------------------------------ rollback of a rebuild
@pytest.mark.parametrize("how", ["unbuildable", "broken_model_state", "bad_time_step"])
def test_set_fmu_state_whose_rebuild_fails_is_an_error_and_changes_nothing(pse_fmu, instances, how):
    """A state with other parameters rebuilds the model; when that fails (the parameters
    cannot be built), when the rebuilt model then refuses the state's model part (no
    integrator state), or when the model took the state and its time step is then refused
    (no rebuild), fmi2SetFMUstate is fmi2Error and the instance, its parameters and its
    model, is as before: at its own time, not at the state's 10 s earlier."""
    a = instances(pse_fmu, start={})
    ref = instances(pse_fmu, name="ref", start={})
    for inst in (a, ref):
        assert inst.step(10.0) == OK and inst.step(10.0) == OK
    blob = a.fmu.serializeFMUstate(a.fmu.getFMUstate())
    for inst in (a, ref):
        assert inst.step(10.0) == OK
    elements = a.get("tether.elements")

    def edit(state):
        if how == "bad_time_step":
            state["sim_dt"] = -1.0
            return
        state["scenario_toml"] += "\n# other parameters\n"
        state["built_params"]["tether.elements"] = 1 if how == "unbuildable" else elements + 2
        state["_params"]["tether.elements"] = state["built_params"]["tether.elements"]
        if how == "broken_model_state":
            del state["sim"]["step"]      # the integrator state (pse_taichi.core.stepper.StepState)

    bad = a.fmu.deSerializeFMUstate(resealed(a, blob, edit))
    before = a.outputs()
    a.rec.clear()
    assert status_of(a.fmu.setFMUstate, bad) == ERROR
    assert a.rec.find("setFMUstate failed, state unchanged", ERROR), a.rec.messages
    assert a.get("tether.elements") == elements
    same(before, a.outputs())
    for x, y in zip(future(a), future(ref)):
        same(x, y)
    a.fmu.freeFMUstate(bad)


# ------------------------------------------------------------------ state handles
def test_foreign_freed_and_made_up_state_handles_are_errors(pse_fmu, instances):
    """Each instance accepts only the states it handed out and has not freed: another
    instance's state with the same id in its own worker, a freed handle and a made-up
    address are fmi2Error (the binary never dereferences them), and the instance goes on
    as one that never saw them."""
    a = instances(pse_fmu, start={})
    b = instances(pse_fmu, name="b", start={})
    ref = instances(pse_fmu, name="ref", start={})
    mine = a.fmu.getFMUstate()                     # id 1 in a's worker
    theirs = b.fmu.getFMUstate()                   # id 1 in b's worker, at t = 0 too
    for inst in (a, b, ref):
        assert inst.step(10.0) == OK
    gone = a.fmu.getFMUstate()
    address = gone.value
    a.fmu.freeFMUstate(gone)
    assert gone.value is None                      # fmi2FreeFMUstate sets the handle to NULL
    before = a.outputs()
    cases = {"another instance's": theirs, "freed": fmi2FMUstate(address), "made up": fmi2FMUstate(12345)}
    for what, handle in cases.items():
        for call in (a.fmu.setFMUstate, a.fmu.serializeFMUstate):
            a.rec.clear()
            assert status_of(call, handle) == ERROR, (what, call.__name__)
            assert a.rec.find("is not a live FMU state of this instance", ERROR), (what, a.rec.messages)
        assert status_of(a.fmu.freeFMUstate, fmi2FMUstate(handle.value)) == ERROR, what
        same(before, a.outputs())
    # overwriting a state that is not this instance's (fmi2GetFMUstate with *FMUstate set)
    raw = fmi2FMUstate(12345)
    assert status_of(a.fmu.fmi2GetFMUstate, a.fmu.component, ctypes.byref(raw)) == ERROR
    assert raw.value == 12345
    same(before, a.outputs())
    for x, y in zip(future(a), future(ref)):
        same(x, y)
    # the instance's own state still rolls back, and b's is still b's
    a.fmu.setFMUstate(mine)
    a.t = 0.0
    ref.fmu.reset()
    ref.initialize({})
    for x, y in zip(future(a, 2), future(ref, 2)):
        same(x, y)
    b.fmu.setFMUstate(theirs)
    a.fmu.freeFMUstate(mine)
    b.fmu.freeFMUstate(theirs)


def test_corrupted_and_foreign_serialized_states_are_errors(pse_fmu, fmu_dir, instances):
    """A serialized state carries the SHA-256 of its bytes and the guid of its FMU: one
    flipped byte anywhere, or a state of another FMU (another build, another guid), is
    fmi2Error with no state created and the instance unchanged; an intact state of the
    same FMU goes into another instance of it."""
    a = instances(pse_fmu, start={})
    ref = instances(pse_fmu, name="ref", start={})
    for inst in (a, ref):
        assert inst.step(10.0) == OK
    blob = a.fmu.serializeFMUstate(a.fmu.getFMUstate())
    head = len(W.STATE_MAGIC) + 4 + 32
    assert blob.startswith(W.STATE_MAGIC) and a.md.guid.encode() == blob[head:head + len(a.md.guid)]
    before = a.outputs()
    for pos in (0, len(W.STATE_MAGIC), head - 1, head + 3, len(blob) // 2, len(blob) - 1):
        bad = bytearray(blob)
        bad[pos] ^= 0x01
        a.rec.clear()
        assert status_of(a.fmu.deSerializeFMUstate, bytes(bad)) == ERROR, pos
        msg = a.rec.find("fmi2DeSerializeFMUstate", ERROR)
        assert msg and ("corrupted" in msg[0] or "not a serialized state" in msg[0]), (pos, a.rec.messages)
        assert "no state created" in msg[0]
    for cut in (0, 10, head, len(blob) - 1):
        assert status_of(a.fmu.deSerializeFMUstate, blob[:cut]) == ERROR, cut
    same(before, a.outputs())
    # another FMU: the same scenario built again has another guid
    other = instances(build("C", fmu_dir, model_name="PSE_other"), name="other", start={})
    assert other.md.guid != a.md.guid
    other.rec.clear()
    assert status_of(other.fmu.deSerializeFMUstate, blob) == ERROR
    assert other.rec.find(f"another FMU (guid {a.md.guid!r}", ERROR), other.rec.messages
    for x, y in zip(future(a), future(ref)):
        same(x, y)
    # the same FMU's other instance takes it (FMI 2.0 allows it): ref at t = 10 s again
    state = ref.fmu.deSerializeFMUstate(blob)
    ref.fmu.setFMUstate(state)
    ref.t = 10.0
    a.fmu.setFMUstate(a.fmu.deSerializeFMUstate(blob))
    a.t = 10.0
    for x, y in zip(future(a, 2), future(ref, 2)):
        same(x, y)


# ------------------------------------------------------------------ a host with no environment
def _c_host_rows(exe: Path, unzip: Path, vrs: list[int], env: dict) -> list[list[float]]:
    p = subprocess.run([str(exe), str(unzip), "PSE", "20", "10", *map(str, vrs)], capture_output=True, text=True,
                       env=env, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    return [list(map(float, line.split(","))) for line in p.stdout.split()]


@pytest.mark.slow   # the default suite runs the C host in test_fmu.py and test_fmu3.py, with PATH and HOME
def test_c_host_with_an_empty_environment(pse_fmu, tmp_path):
    """The C host under ``env -i``: no HOME, no PATH, nothing (but the variables that choose
    the arithmetic, where this run has them, so that the worker computes as the direct API
    here does).  The worker makes a home of its own (``<temp dir>/pse-fmu-<uid>``, mode
    0700) where Taichi keeps its offline cache of compiled kernels, and the host prints the
    direct API's numbers."""
    from fmpy import read_model_description
    from pse_taichi import Scenario, Simulation
    from test_fmu import _c_host

    exe = _c_host(tmp_path)
    unzip = tmp_path / "PSE"
    with zipfile.ZipFile(pse_fmu) as z:
        z.extractall(unzip)
    vr = {v.name: v.valueReference for v in read_model_description(str(pse_fmu)).modelVariables}
    names = ["tether[1].alpha[1]", P1, P2]
    sim = Simulation(Scenario.load("C"))
    expected = []
    for t in (0.0, 10.0, 20.0):
        sim.advance(t)
        expected.append([t] + [sim.outputs()[n] for n in names])
    vrs = [vr[n] for n in names]
    bare = arithmetic_environment()
    assert _c_host_rows(exe, unzip, vrs, bare) == expected
    # the same with only TMPDIR, to see the home and its cache
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    assert _c_host_rows(exe, unzip, vrs, {**bare, "TMPDIR": str(tmp)}) == expected
    home = tmp / f"pse-fmu-{os.getuid()}"
    assert stat.S_IMODE(home.stat().st_mode) == 0o700 and home.stat().st_uid == os.getuid()
    assert list((home / ".cache" / "taichi" / "ticache").glob("*.tic")), sorted(p for p in home.rglob("*"))


def test_worker_home_is_private(tmp_path, monkeypatch):
    """A HOME the host gives is kept; without one the worker's home is its user's folder
    closed to others, and never a folder another user could have prepared."""
    monkeypatch.setenv("HOME", "/given")
    W._ensure_home()
    assert os.environ["HOME"] == "/given"
    monkeypatch.delenv("HOME")
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    mine = tmp_path / f"pse-fmu-{os.getuid()}"
    W._ensure_home()
    assert os.environ["HOME"] == str(mine) and stat.S_IMODE(mine.stat().st_mode) == 0o700
    mine.chmod(0o755)                              # open to others: not used
    monkeypatch.delenv("HOME")
    W._ensure_home()
    home = Path(os.environ["HOME"])
    assert home != mine and home.parent == tmp_path and stat.S_IMODE(home.stat().st_mode) == 0o700


# ------------------------------------------------------------------ the protocol's two copies
def test_op_codes_of_the_binary_and_the_worker_agree():
    """fmu/shim/pse_fmu_shim.c and fmu/worker_protocol.py (which pse_fmu.worker re-exports)
    each spell the protocol's numbers: the op codes (every one on both sides, the same
    number), the op bits and the frame kinds."""
    src = (ROOT / "fmu" / "shim" / "pse_fmu_shim.c").read_text()
    enum = re.search(r"enum\s*\{([^}]*OP_INSTANTIATE[^}]*)\}", src).group(1)
    c_ops = {m.group(1): int(m.group(2)) for m in re.finditer(r"OP_(\w+)\s*=\s*(\d+)", enum)}
    py_ops = {name: W.__dict__[name] for name in W._OP_NAMES.values() if name not in ("SPIN_HINT", "SETS_FIRST")}
    assert len(c_ops) > 20 and c_ops == py_ops
    for name in ("SPIN_HINT", "SETS_FIRST"):
        assert int(re.search(rf"#define {name} (0x[0-9a-fA-F]+)u", src).group(1), 16) == getattr(W, name)
    frames = dict(re.findall(r"FRAME_(LOG|RESULT)\s*=\s*(\d+)", src))
    assert (int(frames["LOG"]), int(frames["RESULT"])) == (W.LOG_FRAME, W.RESULT_FRAME)
    # every op the binary sends has its handler, and the worker answers no other
    assert set(W.Worker._HANDLERS) == set(c_ops.values()) | {W.DO_STEP | W.SETS_FIRST}
    assert all(callable(h) and h.__qualname__.startswith("Worker.") for h in W.Worker._HANDLERS.values())


def test_worker_refuses_requests_out_of_order_and_unknown_ops():
    """A request before fmi2Instantiate, an op code the binary does not have and an op bit
    on an op that takes none are fmi2Fatal with a message that says so (the worker of
    ClimberDrive.fmu's slave, dispatched directly)."""
    import json
    import struct

    from pse_fmu.drive_slave import ClimberDrive

    wk = W.Worker(None, slave_cls=ClimberDrive)
    with pytest.raises(W.FmiError, match="the instance was not created") as err:
        wk.dispatch(W.GET_STATUS, W._Reader(struct.pack("=ii", 1, 2)))
    assert err.value.status == W.FATAL
    args = json.dumps({"resources": str(ROOT / "no-resources"), "instance_name": "drive"}).encode()
    assert wk.dispatch(W.INSTANTIATE, W._Reader(args)) == (W.OK, b"")
    for op in (99, W.GET_REAL | W.SETS_FIRST, W.DO_STEP | W.SPIN_HINT):
        with pytest.raises(W.FmiError, match=f"unknown operation {op}$") as err:
            wk.dispatch(op, W._Reader(b""))
        assert err.value.status == W.FATAL
    assert wk.dispatch(W.GET_STATUS, W._Reader(struct.pack("=ii", 1, 2))) == (W.OK, struct.pack("=d", 0.0))


def test_generation_tool_is_this_project(pse_fmu):
    from fmpy import read_model_description
    from pse_taichi import __version__

    assert read_model_description(str(pse_fmu)).generationTool == f"pse-taichi {__version__}"
