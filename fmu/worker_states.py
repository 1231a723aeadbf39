"""The FMU states of one worker: the handles the binary holds, and their serialized form.

:class:`StateStore` keeps the slave's state objects by handle (fmi2GetFMUstate's, which the
binary passes back in the later calls); :func:`seal_state` and :func:`open_state` wrap the
slave's state bytes for fmi2SerializeFMUstate with a checksum and the FMU's guid.
"""
from __future__ import annotations

import hashlib
import struct

# A serialized FMU state (fmi2SerializeFMUstate's bytes): STATE_MAGIC, uint32 length of
# the FMU's guid, the SHA-256 of all the other bytes (magic, length, guid, payload), the
# guid (UTF-8), the payload (the slave's bytes).  The checksum catches a corrupted copy;
# the guid refuses a state of another FMU (a state moves between instances of one FMU only).
STATE_MAGIC = b"PSEFMUS1"
_STATE_HEAD = struct.Struct("=8sI32s")
GUID_FILE = "guid.txt"     # resources/worker/guid.txt: the FMU's guid, as in modelDescription.xml


def seal_state(guid: str, payload: bytes) -> bytes:
    """The serialized form of the slave's state bytes ``payload`` of the FMU ``guid``."""
    g = guid.encode("utf-8")
    return _STATE_HEAD.pack(STATE_MAGIC, len(g), _state_digest(STATE_MAGIC, len(g), g + payload)) + g + payload


def _state_digest(magic: bytes, n: int, rest: bytes) -> bytes:
    return hashlib.sha256(magic + struct.pack("=I", n) + rest).digest()


def open_state(blob: bytes, guid: str) -> bytes:
    """The slave's state bytes in ``blob`` (from :func:`seal_state`); ValueError says why
    ``blob`` is not an intact serialized state of the FMU ``guid``."""
    head = _STATE_HEAD.size
    if len(blob) < head or not blob.startswith(STATE_MAGIC):
        raise ValueError(f"not a serialized state of this FMU ({len(blob)} bytes without its header "
                         f"{STATE_MAGIC.decode()})")
    magic, n, digest = _STATE_HEAD.unpack_from(blob)
    if head + n > len(blob) or _state_digest(magic, n, blob[head:]) != digest:
        raise ValueError(f"the serialized state is corrupted (its SHA-256 checksum does not match its "
                         f"{len(blob)} bytes)")
    theirs = blob[head:head + n].decode("utf-8", "replace")
    if theirs != guid:
        raise ValueError(f"the serialized state is one of another FMU (guid {theirs!r}; this FMU's is {guid!r})")
    return blob[head + n:]


class StateStore(dict):
    """The slave's FMU states by handle (uint32 > 0), with the handles' allocation."""

    def __init__(self):
        super().__init__()
        self._next_id = 1

    def keep(self, sid: int, state) -> int:
        """Store ``state`` under the handle ``sid`` (0: a new one); the handle."""
        if not sid:
            sid, self._next_id = self._next_id, self._next_id + 1
        self[sid] = state
        return sid

    def free(self, sid: int) -> bool:
        """Drop handle ``sid``: whether there was one."""
        return self.pop(sid, None) is not None
