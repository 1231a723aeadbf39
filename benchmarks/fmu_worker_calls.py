#!/usr/bin/env python
"""The Python work of PSE.fmu's worker per call, in one process, against another revision's worker.

    python benchmarks/fmu_worker_calls.py [--against HEAD~1] [--rounds 15]

Builds PSE.fmu from preset C, loads its slave once and drives two workers in this
process: the checkout's ``fmu/worker.py`` and the one of ``--against`` (``git show``; by
default none).  For each it times, in alternating rounds, the values snapshot that every
doStep reply carries and one call served as the worker process serves it (a request read
from a socket pair, dispatched, the reply sent and read: ``fmi2GetRealStatus``, whose
model work is nil; for workers with ``Worker.serve_one``, the serve loop's body).  Both
workers share the slave class and the process, so what differs is their own code; the
paired ratio over the rounds is the number to quote (the machine's speed drifts between
rounds more than within one).
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import socket
import statistics
import struct
import subprocess
import sys
import tempfile
import timeit
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def _worker(W, slave_cls, resources: Path):
    """A worker of module W past one doStep of 10 s, and the host's end of its socket pair."""
    wk = W.Worker(None, slave_cls=slave_cls)
    for op, payload in ((W.INSTANTIATE, json.dumps({"resources": str(resources), "instance_name": "b"}).encode()),
                        (W.SETUP_EXPERIMENT, struct.pack("=iddid", 0, 0.0, 0.0, 0, 0.0)),
                        (W.ENTER_INIT, b""), (W.EXIT_INIT, b""), (W.DO_STEP, struct.pack("=ddi", 0.0, 10.0, 1))):
        status, _ = wk.dispatch(op, W._Reader(payload))
        assert status == W.OK, (op, status)
    wk.sock, host = socket.socketpair()
    return wk, host


def _status_call(W, wk, host: socket.socket):
    """One fmi2GetRealStatus request through the worker's own read, dispatch and reply
    (``Worker.serve_one``, its serve loop's body); None for a worker without it."""
    if not hasattr(wk, "serve_one"):
        return None
    request = struct.pack("=II", W.GET_STATUS, 8) + struct.pack("=ii", 1, 2)

    def call():
        host.sendall(request)
        wk.serve_one()
        host.recv(65536)

    return call


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    p.add_argument("--against", help="a git revision whose fmu/worker.py to time beside the checkout's")
    p.add_argument("--rounds", type=int, default=15)
    a = p.parse_args(argv)
    from pse_fmu.build import build_fmu

    with tempfile.TemporaryDirectory(prefix="pse_worker_bench_") as tmp:
        tmp = Path(tmp)
        fmu = build_fmu("C", tmp / "PSE.fmu")
        import zipfile

        zipfile.ZipFile(fmu).extractall(tmp / "x")
        resources = tmp / "x" / "resources"
        slave = _load("pse_bench_slave", resources / "worker" / "slave.py")
        workers = {"checkout": _load("pse_bench_worker", ROOT / "fmu" / "worker.py")}
        if a.against:
            old = tmp / "worker_against.py"
            old.write_text(subprocess.run(["git", "show", f"{a.against}:fmu/worker.py"], cwd=ROOT, check=True,
                                          capture_output=True, text=True).stdout)
            workers[a.against] = _load("pse_bench_worker_against", old)
        timed = {}                      # (what, worker): the call timed
        for name, W in workers.items():
            wk, host = _worker(W, slave.PSE, resources)
            timed[("snapshot", name)] = wk._snapshot
            call = _status_call(W, wk, host)
            if call is not None:
                timed[("status call", name)] = call
        times = {key: [] for key in timed}
        for _ in range(a.rounds):
            for key, fn in timed.items():
                times[key].append(min(timeit.repeat(fn, number=1000, repeat=3)) / 1000)
    print(f"the worker's Python per call, us (median over {a.rounds} rounds, each the best of 3 x 1000 calls)")
    for what in ("status call", "snapshot"):
        line = f"  {what:11s}"
        for name in workers:
            line += f"  {name}: " + (f"{statistics.median(times[(what, name)]) * 1e6:6.2f}"
                                     if (what, name) in times else "(no serve_one)")
        if a.against and (what, a.against) in times:
            ratio = statistics.median(x / y for x, y in zip(times[(what, "checkout")], times[(what, a.against)]))
            line += f"  checkout / {a.against} {ratio:.3f} (paired over the rounds)"
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
