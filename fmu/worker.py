"""The worker process of an out-of-process FMU: one per FMU instance, started by the C shim.

The FMU's binary (``fmu/shim/pse_fmu_shim.c`` with the FMI 2.0 or FMI 3.0 API layer,
compiled by ``pse fmu build``) holds no Python.  ``fmi2Instantiate`` (or
``fmi3InstantiateCoSimulation``) starts ``<interpreter> -E -s resources/worker/worker.py
--fd 3 --ppid <host pid>`` with one end of a Unix socket pair as file descriptor 3 and
forwards every FMI call over it; ``fmi2FreeInstance`` ends the process or, where the
binary keeps idle workers for the next instance of the FMU in the host process (its FREE
request says so), resets it: a new :class:`Worker` then waits for the next instantiate
request and builds the model from scratch, as a fresh process would.  Both versions
send the same requests (the FMI 3.0 layer maps its calls onto them); the instantiate
request says which version the binary is, for the words of the messages
(:func:`fmi3_text`), and an FMI 3.0 FMU's ``worker.json`` names the value reference of
its independent variable ``time``, whose get the worker answers.  The worker
drives the same :class:`pythonfmu.fmi2slave.Fmi2Slave` subclass an in-process PythonFMU
FMU would (``resources/worker/worker.json`` names its module and class: ``slave.PSE`` for
PSE.fmu, ``drive_slave.ClimberDrive`` for ClimberDrive.fmu), so the model side has one
implementation; this module does what PythonFMU's C++ wrapper does in process (value
references, FMU state handles, log messages) and adds the FMI 2.0 co-simulation state
machine.

Protocol (native byte order; the shim and the worker run on one machine):

- request: ``uint32 op, uint32 n, n bytes`` (the op's top bit, SPIN_HINT: the worker may
  poll for the next request after its reply);
- reply: any number of log frames ``uint32 1, uint32 n, int32 status, uint32 c,
  c bytes category, n - 8 - c bytes message`` and then one result frame ``uint32 2,
  uint32 n, int32 status, n - 4 bytes data``.

Each op has its handler, one method per FMI call (``Worker._HANDLERS``, chosen by
:meth:`Worker.dispatch`), which reads the payload and writes the reply data: ``uint32``
counts and value references, ``float64`` reals, ``int32`` integers and booleans, strings
as ``uint32`` length + UTF-8 bytes.

The worker's parts, each a module beside this one (copied with it into
``resources/worker/``): ``worker_protocol`` (op codes, statuses, frames, the request
reader), ``worker_transport`` (the socket, the log and result frames, the serve loop),
``worker_snapshot`` (the values snapshot of the replies) and ``worker_states`` (the FMU
states by handle, their serialized form).  This module holds :class:`Worker`'s FMI calls
and the process's start.

The replies of doStep, exitInitializationMode and setFMUstate carry a snapshot of every
Real, Integer and Boolean variable (``uint32 n`` and n pairs of ``uint32 vr`` and the
value, per type), then the table of quiet inputs (:meth:`Worker._quiet`).  Variables
change only through FMI calls, so the binary answers ``fmi2GetReal/Integer/Boolean`` from
the snapshot until the next call that is not a get or a kept set (any such call discards
it).  A ``fmi2SetReal`` of quiet inputs within their ranges, which the worker would answer
with fmi2OK and no message, the binary keeps (the snapshot shows the new values) and sends
before the next call that reaches the worker: in a doStep's own request (its op with the
SETS_FIRST bit, the SET_REAL payload before the doStep's), else as a SET_REAL request of
its own.  The usual set inputs / doStep / get outputs loop costs one round trip.

Life time: the worker ends when the socket reaches EOF (the host closed it, exited or
was killed), when the host process dies while it computes (``PR_SET_PDEATHSIG`` with
SIGTERM; the handler exits only if the host process is gone, not when the host thread
that started the worker ends), and after ``fmi2FreeInstance``.  SIGINT is ignored (a
Ctrl-C meant for the host must not kill its model).  An idle worker (after a FREE that
kept it) ends the same ways; the binary ends it after its idle time by closing the socket.
"""
from __future__ import annotations

import ctypes
import importlib
import json
import math
import os
import signal
import socket
import stat
import struct
import sys
import tempfile
import types
from pathlib import Path


def _part(name: str):
    """The worker's part ``name`` (``fmu/<name>.py``): ``pse_fmu.<name>`` in the package; where
    this file is not in it (an FMU's ``resources/worker/worker.py`` run as a script, or a
    copy loaded from its path), the file ``<name>.py`` beside it, as a submodule of a
    package made here for that folder (named after this module: two copies loaded in one
    process stay apart)."""
    if __package__:
        return importlib.import_module(f"{__package__}.{name}")
    home = f"{__name__}_parts"
    if home not in sys.modules:
        pkg = types.ModuleType(home)
        pkg.__path__ = [os.path.dirname(os.path.abspath(__file__))]
        sys.modules[home] = pkg
    return importlib.import_module(f"{home}.{name}")


_protocol, _transport, _snapshot, _states = (_part(n) for n in ("worker_protocol", "worker_transport",
                                                                "worker_snapshot", "worker_states"))
# the protocol's numbers and the worker's names for them (the tests read them here)
OK, WARNING, DISCARD, ERROR, FATAL = _protocol.OK, _protocol.WARNING, _protocol.DISCARD, _protocol.ERROR, _protocol.FATAL
LOG_FRAME, RESULT_FRAME, SPIN_HINT, SETS_FIRST = (_protocol.LOG_FRAME, _protocol.RESULT_FRAME, _protocol.SPIN_HINT,
                                                  _protocol.SETS_FIRST)
globals().update({name: op for op, name in _protocol.OP_NAMES.items()})   # INSTANTIATE ... DESERIALIZE
_OP_NAMES = _protocol.OP_NAMES
INSTANTIATED, INITIALIZATION, STEPPING, TERMINATED = (_protocol.INSTANTIATED, _protocol.INITIALIZATION,
                                                      _protocol.STEPPING, _protocol.TERMINATED)
FmiError, _Reader, fmi3_text, _strings = _protocol.FmiError, _protocol.Reader, _protocol.fmi3_text, _protocol.pack_strings
STATE_MAGIC, GUID_FILE, seal_state, open_state = (_states.STATE_MAGIC, _states.GUID_FILE, _states.seal_state,
                                                  _states.open_state)

_STOP_TOL = 1e-9   # relative slack of the stop time check (a master's summed steps)


class Worker(_transport.Transport, _snapshot.Snapshots):
    """Dispatches the FMI calls of one instance to an Fmi2Slave object: the FMI 2.0 state
    machine and one handler per call (the socket side: :class:`worker_transport.Transport`;
    the values snapshot: :class:`worker_snapshot.Snapshots`)."""

    def __init__(self, sock: socket.socket, slave_cls=None):
        _transport.Transport.__init__(self, sock)
        _snapshot.Snapshots.__init__(self)
        self.slave_cls = slave_cls
        self.slave = None
        self.mode = INSTANTIATED
        self.logging_on = False
        self.categories: set[str] | None = None   # None: all
        self.instance_name = "?"
        self.guid = ""             # the FMU's guid: the identity of its serialized states
        self.fmi_version = 2       # the binary's FMI version: the words of the messages (fmi3_text)
        self.time_vr = None        # FMI 3.0: the value reference of the independent variable time
        self.args: dict = {}
        self.stop_time: float | None = None
        self.states = _states.StateStore()
        self._last_ok_time = 0.0
        self.kept = False          # FREE kept this process for the next instance (serve's result)
        self.tainted = False       # a call raised an unexpected exception: not fit to be kept

    def successor(self) -> "Worker":
        """A new Worker on this socket for the next instance (after a FREE that kept the
        process): nothing of this instance's model, FMU states or settings; the slave class
        and the bytes already received carry over."""
        nxt = Worker(self.sock, slave_cls=self.slave_cls)
        nxt._rx, nxt._rx_len = self._rx, self._rx_len
        return nxt

    # ------------------------------------------------------------ helpers
    def _need(self, *modes: str, what: str) -> None:
        if self.mode not in modes:
            raise FmiError(f"{what} is not allowed in state {self.mode} (FMI 2.0 allows it in {', '.join(modes)})")

    def _var(self, vr: int, kind: str, what: str):
        if vr == self.time_vr:
            raise FmiError(f"{what}: value reference {vr} is the independent variable time: it is read with "
                           f"fmi3GetFloat64 and cannot be set; nothing done")
        var = self.slave.vars.get(vr) if self.slave is not None else None
        if var is None:
            raise FmiError(f"{what}: unknown value reference {vr}; nothing done")
        if type(var).__name__ != kind:
            raise FmiError(f"{what}: value reference {vr} ({var.name}) is a {type(var).__name__}, not a {kind}; "
                           "nothing done")
        return var

    def _new_slave(self) -> None:
        self.slave = self.slave_cls(instance_name=self.instance_name, resources=self.args["resources"],
                                    visible=self.args.get("visible", False), out_of_process=True)
        failed = getattr(self.slave, "_failed", None)
        if failed and not getattr(self.slave, "vars", None):
            err = getattr(self.slave, "setup_error", "")
            raise FmiError(f"{failed}\n{err}".rstrip())

    def _now(self) -> float:
        now = getattr(self.slave, "now", None)
        try:
            return float(now()) if now is not None else self._last_ok_time
        except Exception:
            return self._last_ok_time

    # ------------------------------------------------------------ calls
    def dispatch(self, op: int, r: _Reader) -> tuple[int, bytes]:
        """Answer request ``op`` (without SPIN_HINT) with payload ``r``: (status, reply
        data).  The handler is the method :attr:`_HANDLERS` names for the op; a refused
        call raises :class:`FmiError`."""
        if op not in _snapshot.KEEPS_FIXED:
            self._fixed_values = None
        if self.slave is None and op != INSTANTIATE:
            raise FmiError("the instance was not created", FATAL)
        handler = self._HANDLERS.get(op)
        if handler is None:
            raise FmiError(f"unknown operation {op}", FATAL)
        return handler(self, op, r)

    # Each handler takes (op, payload reader) and returns (status, reply data): one per
    # FMI call, the gets and sets one per value type (the op says which).
    def _instantiate(self, op: int, r: _Reader) -> tuple[int, bytes]:
        self.args = json.loads(r.rest().decode())
        self.instance_name = self.args.get("instance_name", "?")
        self.logging_on = bool(self.args.get("logging_on", False))
        self.fmi_version = int(self.args.get("fmi_version", 2))
        self.time_vr = _worker_config().get("time_vr")
        self.guid = _fmu_guid(self.args["resources"]) or str(self.args.get("guid", ""))
        if self.slave_cls is None:
            self.slave_cls = _load_slave_class(self.args["resources"])
        self._new_slave()
        return OK, b""

    def _do_step_request(self, op: int, r: _Reader) -> tuple[int, bytes]:
        if op & SETS_FIRST:
            st, _ = self._set(SET_REAL, r)
            if st > WARNING:
                raise FmiError("fmi2DoStep: the fmi2SetReal values sent with it were refused; no step taken")
        t, h, _no_prior = r.take("ddi")
        return self._do_step(t, h)

    def _set_debug_logging(self, op: int, r: _Reader) -> tuple[int, bytes]:
        on, n = r.take("iI")
        cats = r.strings(n)
        self.logging_on = bool(on)
        self.categories = set(cats) if cats else None
        return OK, b""

    def _setup_experiment(self, op: int, r: _Reader) -> tuple[int, bytes]:
        tol_def, tol, start, stop_def, stop = r.take("iddid")
        self._need(INSTANTIATED, what="fmi2SetupExperiment")
        if not math.isfinite(start):
            raise FmiError(f"fmi2SetupExperiment: start time {start!r} is not finite")
        if stop_def and not stop >= start:
            raise FmiError(f"fmi2SetupExperiment: stop time {stop!r} is before the start time {start!r}")
        self.stop_time = float(stop) if stop_def else None
        self.slave.setup_experiment(start, stop if stop_def else None, tol if tol_def else None)
        self._last_ok_time = float(start)
        return OK, b""

    def _enter_init(self, op: int, r: _Reader) -> tuple[int, bytes]:
        self._need(INSTANTIATED, what="fmi2EnterInitializationMode")
        self.slave.enter_initialization_mode()
        self.mode = INITIALIZATION
        return OK, b""

    def _exit_init(self, op: int, r: _Reader) -> tuple[int, bytes]:
        self._need(INITIALIZATION, what="fmi2ExitInitializationMode")
        self.slave.exit_initialization_mode()
        self.mode = STEPPING
        failed = getattr(self.slave, "_failed", None)
        return (ERROR if failed else OK), self._snapshot()

    def _terminate(self, op: int, r: _Reader) -> tuple[int, bytes]:
        self._need(STEPPING, what="fmi2Terminate")
        self.slave.terminate()
        self.mode = TERMINATED
        return OK, b""

    def _reset(self, op: int, r: _Reader) -> tuple[int, bytes]:
        self.slave = None
        self._new_slave()
        self.mode, self.stop_time, self._last_ok_time = INSTANTIATED, None, 0.0
        return OK, b""

    def _free(self, op: int, r: _Reader) -> tuple[int, bytes]:
        # payload uint32 1: the binary would keep this process for another instance;
        # the reply's byte says whether it may (not after an unexpected exception,
        # which may have left the process in a state a fresh one would not be in)
        want = len(r.rest()) >= 4 and r.take("I")[0] == 1
        self.kept = want and not self.tainted
        return OK, (b"\x01" if self.kept else b"\x00") if want else b""

    def _get_values(self, op: int, r: _Reader) -> tuple[int, bytes]:
        return self._get(op, r.vrs())

    def _cancel_step(self, op: int, r: _Reader) -> tuple[int, bytes]:
        raise FmiError("fmi2CancelStep: doStep is synchronous (canRunAsynchronuously = false)")

    def _get_status(self, op: int, r: _Reader) -> tuple[int, bytes]:
        kind, which = r.take("ii")
        return self._status(kind, which)

    def _get_fmu_state(self, op: int, r: _Reader) -> tuple[int, bytes]:
        (sid,) = r.take("I")
        state = self.slave._get_fmu_state()
        if isinstance(state, dict) and state.get("format") == "invalid":
            raise FmiError(f"fmi2GetFMUstate failed: {state.get('error')}")
        return OK, struct.pack("=I", self.states.keep(sid, state))

    def _set_fmu_state(self, op: int, r: _Reader) -> tuple[int, bytes]:
        (sid,) = r.take("I")
        if sid not in self.states:
            raise FmiError(f"fmi2SetFMUstate: no FMU state {sid} in this instance; state unchanged")
        if self.slave._set_fmu_state(self.states[sid]) is False:
            raise FmiError("fmi2SetFMUstate: the state was refused (see the message before); state unchanged")
        return OK, self._snapshot()

    def _free_fmu_state(self, op: int, r: _Reader) -> tuple[int, bytes]:
        (sid,) = r.take("I")
        if not self.states.free(sid):
            raise FmiError(f"fmi2FreeFMUstate: no FMU state {sid} in this instance")
        return OK, b""

    def _serialize(self, op: int, r: _Reader) -> tuple[int, bytes]:
        (sid,) = r.take("I")
        if sid not in self.states:
            raise FmiError(f"fmi2SerializeFMUstate: no FMU state {sid} in this instance")
        blob = self.slave._fmu_state_to_bytes(self.states[sid])
        if not blob:
            raise FmiError("fmi2SerializeFMUstate: the state cannot be serialized")
        return OK, seal_state(self.guid, blob)

    def _deserialize(self, op: int, r: _Reader) -> tuple[int, bytes]:
        (sid,) = r.take("I")
        try:
            payload = open_state(r.rest(), self.guid)
        except ValueError as exc:
            raise FmiError(f"fmi2DeSerializeFMUstate: {exc}; no state created") from None
        s = self.slave
        state = s._fmu_state_from_bytes(payload)
        check = getattr(s, "check_fmu_state", None)
        why = check(state) if check is not None else None
        if why:
            raise FmiError(f"fmi2DeSerializeFMUstate: {why}; no state created")
        return OK, struct.pack("=I", self.states.keep(sid, state))

    def _get(self, op: int, vrs: list[int]) -> tuple[int, bytes]:
        if op == GET_REAL and self.time_vr is not None and self.time_vr in vrs:
            # FMI 3.0's independent variable: the FMU's current time
            rest = [vr for vr in vrs if vr != self.time_vr]
            st, packed = self._get(op, rest) if rest else (OK, b"")
            vals, now = iter(struct.unpack(f"={len(rest)}d", packed)), self._now()
            return st, struct.pack(f"={len(vrs)}d", *[now if vr == self.time_vr else next(vals) for vr in vrs])
        kind, what = {GET_REAL: ("Real", "fmi2GetReal"), GET_INTEGER: ("Integer", "fmi2GetInteger"),
                      GET_BOOLEAN: ("Boolean", "fmi2GetBoolean"), GET_STRING: ("String", "fmi2GetString")}[op]
        for vr in vrs:
            self._var(vr, kind, what)
        s = self.slave
        vals = {GET_REAL: s.get_real, GET_INTEGER: s.get_integer, GET_BOOLEAN: s.get_boolean,
                GET_STRING: s.get_string}[op](vrs)
        if op == GET_REAL:
            return OK, struct.pack(f"={len(vals)}d", *map(float, vals))
        if op in (GET_INTEGER, GET_BOOLEAN):
            return OK, struct.pack(f"={len(vals)}i", *map(int, vals))
        return OK, _strings(vals)

    def _set(self, op: int, r: _Reader) -> tuple[int, bytes]:
        vrs = r.vrs()
        kind, what = {SET_REAL: ("Real", "fmi2SetReal"), SET_INTEGER: ("Integer", "fmi2SetInteger"),
                      SET_BOOLEAN: ("Boolean", "fmi2SetBoolean"), SET_STRING: ("String", "fmi2SetString")}[op]
        if op == SET_REAL:
            vals = r.array("d", len(vrs))
        elif op == SET_STRING:
            vals = r.strings(len(vrs))
        else:
            vals = r.array("i", len(vrs))
            if op == SET_BOOLEAN:
                vals = [bool(v) for v in vals]
        if self.mode == TERMINATED:
            raise FmiError(f"{what} is not allowed after fmi2Terminate; nothing done")
        # every reference is checked before any value is applied: one bad reference, nothing set
        for vr in vrs:
            var = self._var(vr, kind, what)
            if var.causality.name not in ("parameter", "input") or var.setter is None:
                raise FmiError(f"{what}: {var.name} (value reference {vr}) is a{'n' if var.causality.name[0] in 'aeiou' else ''} "
                               f"{var.causality.name} and cannot be set; nothing done")
        if any(self.slave.vars[vr].causality.name != "input" for vr in vrs):
            self._fixed_values = None        # a parameter may change (and with it the quiet ranges)
        s = self.slave
        st = {SET_REAL: s.set_real, SET_INTEGER: s.set_integer, SET_BOOLEAN: s.set_boolean,
              SET_STRING: s.set_string}[op](vrs, vals)
        return (int(st) if st is not None else OK), b""

    def _do_step(self, t: float, h: float) -> tuple[int, bytes]:
        if self.mode == INITIALIZATION:
            raise FmiError("fmi2DoStep in initialization mode: call fmi2ExitInitializationMode first")
        if self.mode == INSTANTIATED:
            raise FmiError("fmi2DoStep before fmi2SetupExperiment/fmi2EnterInitializationMode/"
                           "fmi2ExitInitializationMode")
        if self.mode == TERMINATED:
            raise FmiError("fmi2DoStep after fmi2Terminate (fmi2Reset to start again)")
        if self.stop_time is not None and math.isfinite(t) and math.isfinite(h) and \
                t + h > self.stop_time + _STOP_TOL * max(1.0, abs(self.stop_time)):
            raise FmiError(f"fmi2DoStep({t!r}, {h!r}) would end at {t + h!r} s, after the stop time "
                           f"{self.stop_time!r} s given to fmi2SetupExperiment; state unchanged")
        ok = self.slave.do_step(t, h)
        if ok is False:
            return DISCARD, self._snapshot()
        self._last_ok_time = t + h
        return OK, self._snapshot()

    def _status(self, kind: int, which: int) -> tuple[int, bytes]:
        # kind: 0 status, 1 real, 2 integer, 3 boolean, 4 string (fmi2StatusKind in which)
        if kind == 1 and which == 2:                       # fmi2LastSuccessfulTime
            return OK, struct.pack("=d", self._now())
        if kind == 3 and which == 3:                       # fmi2Terminated
            return OK, struct.pack("=i", 0)
        raise FmiError(f"fmi2Get*Status: status kind {which} is not provided", DISCARD)

    # op code -> handler; a DO_STEP may carry SETS_FIRST (the binary's deferred sets first)
    _HANDLERS = {
        INSTANTIATE: _instantiate, SETUP_EXPERIMENT: _setup_experiment, ENTER_INIT: _enter_init,
        EXIT_INIT: _exit_init, TERMINATE: _terminate, RESET: _reset, FREE: _free,
        SET_DEBUG_LOGGING: _set_debug_logging,
        GET_REAL: _get_values, GET_INTEGER: _get_values, GET_BOOLEAN: _get_values, GET_STRING: _get_values,
        SET_REAL: _set, SET_INTEGER: _set, SET_BOOLEAN: _set, SET_STRING: _set,
        DO_STEP: _do_step_request, DO_STEP | SETS_FIRST: _do_step_request, CANCEL_STEP: _cancel_step,
        GET_STATUS: _get_status,
        GET_FMU_STATE: _get_fmu_state, SET_FMU_STATE: _set_fmu_state, FREE_FMU_STATE: _free_fmu_state,
        SERIALIZE: _serialize, DESERIALIZE: _deserialize,
    }


def _fmu_guid(resources: str) -> str:
    """The FMU's guid as the build recorded it (resources/worker/guid.txt), "" if none."""
    try:
        return (Path(resources) / "worker" / GUID_FILE).read_text().strip()
    except (OSError, UnicodeDecodeError):
        return ""


def _worker_config() -> dict:
    """resources/worker/worker.json, next to this file: the slave's ``module`` and
    ``class``; in an FMI 3.0 FMU ``time_vr``, the value reference of the independent
    variable time.  {} where there is none (a worker run from the sources)."""
    try:
        return json.loads((Path(__file__).resolve().parent / "worker.json").read_text())
    except (OSError, ValueError):
        return {}


def _load_slave_class(resources: str):
    """The Fmi2Slave subclass named by resources/worker/worker.json (imported from there)."""
    import importlib

    here = Path(__file__).resolve().parent
    cfg = _worker_config()
    if str(here) not in sys.path:
        sys.path.insert(0, str(here))
    try:
        mod = importlib.import_module(cfg["module"])
    except ModuleNotFoundError as exc:
        raise FmiError(f"the FMU's worker cannot import {cfg['module']}: the Python package {exc.name!r} is missing "
                       f"in the interpreter {sys.executable} (Python {sys.version.split()[0]}); it needs taichi, "
                       f"numpy, scipy and pythonfmu: set PSE_FMU_PYTHON to one that has them or rebuild the FMU "
                       f"with `pse fmu build --python PATH`") from None
    return getattr(mod, cfg["class"])


def _die_with_host(host_pid: int) -> None:
    """SIGTERM when the thread that started this process ends; exit only if the host is gone."""
    def on_term(_sig, _frame):
        if os.getppid() != host_pid:
            os._exit(0)

    signal.signal(signal.SIGTERM, on_term)
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)        # PR_SET_PDEATHSIG
    except Exception:
        pass                                              # not Linux: EOF of the socket still ends it
    if os.getppid() != host_pid:                          # the host died before prctl
        os._exit(0)


def _save_kernel_cache() -> None:
    """Write the kernels this process compiled to Taichi's offline cache.  Taichi writes
    it when its program is finalized, which the worker's ``os._exit`` would skip; with
    nothing new to write it only checks the cache."""
    if "pse_taichi.core.taichi_private" in sys.modules:   # a worker that ran no model has no cache to write
        from pse_taichi.core.taichi_private import write_offline_cache

        write_offline_cache()


def _ensure_home() -> None:
    """Give the worker a home of its own where the host gave none (``HOME`` unset or
    empty, as under ``env -i``): Taichi needs one, for its offline cache of compiled
    kernels (``$HOME/.cache/taichi``).  The folder is ``<temp dir>/pse-fmu-<uid>``,
    created with mode 0700 and kept, so later workers find the cache; if that path is
    not a folder of this user closed to the others, a new private folder is made (no
    cache from earlier starts)."""
    if os.environ.get("HOME"):
        return
    uid = os.getuid()
    home = os.path.join(tempfile.gettempdir(), f"pse-fmu-{uid}")
    try:
        os.mkdir(home, 0o700)
    except FileExistsError:
        pass
    except OSError:
        home = None
    if home is not None:
        st = os.lstat(home)
        if not stat.S_ISDIR(st.st_mode) or st.st_uid != uid or st.st_mode & 0o077:
            home = None
    if home is None:
        home = tempfile.mkdtemp(prefix=f"pse-fmu-{uid}-")
    os.environ["HOME"] = home


def main(argv=None) -> int:
    import argparse

    p = argparse.ArgumentParser(description="FMU worker (started by the FMU's binary)")
    p.add_argument("--fd", type=int, required=True, help="the socket to the FMU's binary")
    p.add_argument("--ppid", type=int, default=0, help="the host's process id")
    a = p.parse_args(argv)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if a.ppid:
        _die_with_host(a.ppid)
    os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")
    _ensure_home()
    sock = socket.socket(fileno=a.fd)
    try:
        worker = Worker(sock)
        while worker.serve():
            # the freed instance's model goes with the old Worker, to Python's collector
            # in its time: a full collection now would delay the next instantiate
            worker = worker.successor()
    except (BrokenPipeError, ConnectionResetError):
        pass
    _save_kernel_cache()
    # no interpreter teardown: nothing else is left to write, and Taichi's and OpenBLAS'
    # shutdown only costs time
    sys.stderr.flush()
    os._exit(0)


if __name__ == "__main__":
    main()
