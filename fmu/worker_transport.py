"""The socket side of a worker: requests in, log frames and the result frame out, the serve loop.

:class:`Transport` is the part of :class:`worker.Worker` that reads a request, has it
dispatched (``self.dispatch``, the Worker's), and writes the reply: the log records of
the call (the worker's own and the slave's ``log_queue``) as log frames, then the result
frame.  The layout of the frames is described in ``fmu/worker.py``.
"""
from __future__ import annotations

import os
import select
import socket
import struct
import time
import traceback

from .worker_protocol import (ERROR, FREE, HEAD, INSTANTIATE, LOG_FRAME, OP_NAMES, RESULT_FRAME, RESULT_HEAD,
                              SPIN_HINT, WARNING, FmiError, Reader, fmi3_text, status_category)


class Transport:
    """Requests and replies of one worker on its socket (a mixin of :class:`worker.Worker`)."""

    def __init__(self, sock: socket.socket):
        self.sock = sock
        self._pending: list[tuple[int, str, str]] = []   # log records of the worker itself
        self._spin_s = _spin_budget_s()
        self._rx, self._rx_len = bytearray(1 << 16), 0   # receive buffer and the bytes in it
        self._trace = None         # $PSE_FMU_TRACE's file (serve)

    def recv_request(self) -> tuple[int, bytes] | None:
        """The next request (op word, payload), None at EOF.  The binary sends a request
        only after the reply to the last one, so one ``recv_into`` usually holds all of it;
        bytes past its end (none in this protocol) are kept for the next call."""
        buf, have = self._rx, self._rx_len
        while have < 8:
            have = self._fill(have)
            if have < 0:
                return None
        op, n = HEAD.unpack_from(buf)
        end = 8 + n
        if end > len(buf):
            self._rx = buf = buf + bytearray(end - len(buf))
        while have < end:
            have = self._fill(have)
            if have < 0:
                return None
        payload = bytes(buf[8:end])
        self._rx_len = have - end
        if self._rx_len:
            buf[:self._rx_len] = buf[end:have]
        return op, payload

    def _fill(self, have: int) -> int:
        """Read what has arrived (blocking for at least a byte) after the first ``have``
        bytes of the receive buffer: the new count, -1 at EOF."""
        with memoryview(self._rx) as view:
            k = self.sock.recv_into(view[have:])
        return have + k if k else -1

    def send_frame(self, kind: int, payload: bytes) -> None:
        self.sock.sendall(HEAD.pack(kind, len(payload)) + payload)

    def log(self, msg: str, status: int = ERROR, category: str | None = None) -> None:
        # the host's logger takes the message as a printf format
        self._pending.append((status, category or status_category(status), str(msg).replace("%", "%%")))

    def _flush_logs(self) -> None:
        records = list(self._pending)
        self._pending.clear()
        if self.slave is not None:
            escaped = getattr(self.slave, "escapes_printf", False)
            for m in self.slave.log_queue:
                records.append((int(m.status), m.category, m.msg if escaped else m.msg.replace("%", "%%")))
            self.slave.log_queue.clear()
        if self.fmi_version == 3:
            records = [(status, cat, fmi3_text(msg)) for status, cat, msg in records]
        for status, cat, msg in records:
            # errors always reach the host (a worker that cannot start must say why);
            # the rest only with loggingOn, as in PythonFMU, and the categories chosen
            if status < ERROR and not self.logging_on:
                continue
            if status < ERROR and self.categories is not None and cat not in self.categories \
                    and "logAll" not in self.categories:
                continue
            c = cat.encode()
            self.send_frame(LOG_FRAME, struct.pack("=iI", status, len(c)) + c + msg.encode("utf-8", "replace"))

    # ------------------------------------------------------------ main loop
    def serve(self) -> bool:
        """Answer requests until the host is gone or frees the instance: whether the free
        kept this process for another instance (:attr:`kept`)."""
        # $PSE_FMU_TRACE: append "pid op start end" (monotonic clock, s) per call, to see
        # how a master schedules its instances (benchmarks/fmu_parallel_libcosim.py)
        trace = os.environ.get("PSE_FMU_TRACE")
        self._trace = open(trace, "a", buffering=1) if trace else None
        spin = False
        try:
            while spin is not None:
                if spin:
                    self._spin_until_readable()
                spin = self.serve_one()
        finally:
            if self._trace is not None:
                self._trace.close()
        return self.kept

    def serve_one(self) -> bool | None:
        """Read one request, dispatch it and send the reply.  Returns whether the worker
        may poll for the next request (the request's SPIN_HINT), None when it is to end
        (EOF, fmi2FreeInstance, a failed fmi2Instantiate)."""
        got = self.recv_request()
        if got is None:
            return None                     # the host is gone
        op, payload = got
        spin, op = bool(op & SPIN_HINT), op & ~SPIN_HINT
        trace = self._trace
        if trace is not None:
            t_start = time.monotonic()
        try:
            status, data = self.dispatch(op, Reader(payload))
        except FmiError as exc:
            self.log(str(exc), exc.status)
            status, data = exc.status, b""
        except Exception as exc:
            self.log(f"{OP_NAMES.get(op, op)}: {type(exc).__name__}: {exc}\n{traceback.format_exc()}")
            status, data = ERROR, b""
            self.tainted = True
        if self._pending or (self.slave is not None and self.slave.log_queue):
            self._flush_logs()
        if trace is not None:
            trace.write(f"{os.getpid()} {op} {t_start:.6f} {time.monotonic():.6f}\n")
        self.sock.sendall(RESULT_HEAD.pack(RESULT_FRAME, len(data) + 4, status) + data)
        if op == FREE or (op == INSTANTIATE and status > WARNING):
            return None
        return spin

    def _spin_until_readable(self) -> None:
        """Poll for the next request for up to $PSE_FMU_SPIN_US (default 1000 us) before
        blocking in recv, where the last request allowed it (SPIN_HINT: the host had CPUs
        to spare): the host usually sends the next one within microseconds, and a process
        woken from a blocking recv on an idle virtual CPU waits for that CPU to wake (the
        shim polls for the replies likewise; docs/fmu.md, Performance).  sched_yield lets
        any other runnable process have the CPU meanwhile."""
        budget = self._spin_s
        if budget <= 0.0:
            return
        fd, t0 = [self.sock], time.perf_counter()
        while not select.select(fd, (), (), 0.0)[0]:
            if time.perf_counter() - t0 > budget:
                return
            os.sched_yield()


def _spin_budget_s() -> float:
    try:
        return max(0.0, float(os.environ.get("PSE_FMU_SPIN_US", "1000"))) * 1e-6
    except ValueError:
        return 1e-3
