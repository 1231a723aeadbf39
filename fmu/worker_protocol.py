"""The worker's protocol with the FMU's binary: statuses, op codes, frames, the request reader.

The numbers are those of ``fmu/shim/pse_fmu_shim.c``; the layout of requests and replies is described in
``fmu/worker.py``.  Also here: the FMI 2.0 co-simulation states the worker keeps and the
FMI 3.0 words of its messages (:func:`fmi3_text`).
"""
from __future__ import annotations

import functools
import re
import struct

OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4
LOG_FRAME, RESULT_FRAME = 1, 2

# op codes: the same numbers as in pse_fmu_shim.c's enum, each with its handler in
# worker.Worker._HANDLERS (tests/fmu/test_fmu_safety.py reads the C enum and checks that they agree)
INSTANTIATE, SETUP_EXPERIMENT, ENTER_INIT, EXIT_INIT, TERMINATE, RESET, FREE = 1, 2, 3, 4, 5, 6, 7
SET_DEBUG_LOGGING = 8
GET_REAL, GET_INTEGER, GET_BOOLEAN, GET_STRING = 10, 11, 12, 13
SET_REAL, SET_INTEGER, SET_BOOLEAN, SET_STRING = 20, 21, 22, 23
DO_STEP, CANCEL_STEP, GET_STATUS = 30, 31, 32
GET_FMU_STATE, SET_FMU_STATE, FREE_FMU_STATE, SERIALIZE, DESERIALIZE = 40, 41, 42, 43, 44

# FMI 2.0 co-simulation states (the standard's names)
INSTANTIATED, INITIALIZATION, STEPPING, TERMINATED = "instantiated", "initializationMode", "slaveInitialized", "terminated"

SPIN_HINT = 0x80000000   # a request's op bit: the worker may poll for the next request (pse_fmu_shim.c)
SETS_FIRST = 0x40000000  # a doStep's op bit: a SET_REAL payload (the binary's deferred sets) precedes its own

HEAD = struct.Struct("=II")             # a request's op and length; a frame's kind and length
RESULT_HEAD = struct.Struct("=IIi")     # a result frame's kind, length and status


@functools.lru_cache(maxsize=256)
def _struct(fmt: str) -> struct.Struct:
    return struct.Struct("=" + fmt)


class Reader:
    """A request's payload, read in order: values, value references, strings."""

    def __init__(self, data: bytes):
        self.data, self.pos = data, 0

    def take(self, fmt: str):
        st = _struct(fmt)
        vals = st.unpack_from(self.data, self.pos)
        self.pos += st.size
        return vals

    def vrs(self) -> list[int]:
        (n,) = self.take("I")
        return list(self.take(f"{n}I")) if n else []

    def array(self, code: str, n: int) -> list:
        return list(self.take(f"{n}{code}")) if n else []

    def strings(self, n: int) -> list[str]:
        out = []
        for _ in range(n):
            (k,) = self.take("I")
            out.append(self.data[self.pos:self.pos + k].decode("utf-8", "replace"))
            self.pos += k
        return out

    def rest(self) -> bytes:
        return self.data[self.pos:]


def pack_strings(values) -> bytes:
    """Strings as a reply carries them: each a uint32 length and its UTF-8 bytes."""
    parts = []
    for s in values:
        b = str(s).encode("utf-8")
        parts.append(struct.pack("=I", len(b)) + b)
    return b"".join(parts)


class FmiError(Exception):
    """A call refused with a status (message logged)."""

    def __init__(self, msg: str, status: int = ERROR):
        super().__init__(msg)
        self.status = status


# FMI 3.0 spells some of the calls and states the worker names in its messages
# otherwise (the FMU's binary tells the worker its version in the instantiate request)
_FMI3_WORDS = (("fmi2SetupExperiment/fmi2EnterInitializationMode", "fmi3EnterInitializationMode"),
               ("fmi2SetupExperiment", "fmi3EnterInitializationMode"),
               ("fmi2SetReal", "fmi3SetFloat64"), ("fmi2GetReal", "fmi3GetFloat64"),
               ("fmi2SetInteger", "fmi3SetInt32"), ("fmi2GetInteger", "fmi3GetInt32"),
               ("fmi2DeSerializeFMUstate", "fmi3DeserializeFMUState"), ("FMUstate", "FMUState"),
               (STEPPING, "stepMode"), ("FMI 2.0", "FMI 3.0"))
_FMI2_PREFIX = re.compile(r"\bfmi2(?=[A-Z])")


def fmi3_text(text: str) -> str:
    """``text`` (a message or description that names FMI 2.0 calls) in FMI 3.0's words."""
    for a, b in _FMI3_WORDS:
        text = text.replace(a, b)
    return _FMI2_PREFIX.sub("fmi3", text)


# op code (and op bit) -> its name, for messages
OP_NAMES = {v: k for k, v in globals().items() if k.isupper() and isinstance(v, int) and k not in
            ("OK", "WARNING", "DISCARD", "ERROR", "FATAL", "LOG_FRAME", "RESULT_FRAME")}


def status_category(status: int) -> str:
    """The log category of a worker's own message of ``status``."""
    return {WARNING: "logStatusWarning", DISCARD: "logStatusDiscard", ERROR: "logStatusError",
            FATAL: "logStatusFatal"}.get(status, "logAll")
