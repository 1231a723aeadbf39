#!/usr/bin/env python
"""Instructions per communication step: the direct API against the out-of-process PSE.fmu.

    python benchmarks/fmu_count_work.py [--fmu PSE.fmu] [--case C] [--step 10] [--n 100]

Wall times on a shared virtual machine change by tens of percent within minutes
(``fmu_overhead.py``); instruction counts do not.  This runs, under valgrind's
callgrind, one process of the direct API and one FMU host (fmpy's FMU2Slave, as the
overhead benchmark steps it) whose worker runs under callgrind too.  Each builds its
model and makes one communication step uncounted; then ``callgrind_control`` turns the
counting on, the process makes ``--n`` steps of ``--step`` s (the direct API:
``direct_steps``; the FMU: ``fmu_steps``, doStep and every output read), and the counting
is turned off.  Printed: the user-space instructions per step of the direct process, of
the worker and of the host, and the ratio of the FMU's two over the direct API's.  Both
must end in the same state, bit for bit.

What it leaves out is what the FMU adds in time but not in instructions: the kernel's
share of the round trip (send, recv, poll) and the waits for the other process and for
a CPU.  Every wait blocks (``PSE_FMU_SPIN_US=0``) so that polling is not counted.  Needs
valgrind; takes about a minute (each process starts at valgrind's speed).
"""
from __future__ import annotations

import argparse
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

ALPHA = "tether[1].alpha[1]"


def _ready_then_steps(first, steps, alpha) -> None:
    """The children's protocol: make the first step, say ``ready``, wait for a line, make
    the counted steps, say ``done <alpha>`` and wait for a line before ending."""
    first()
    print("ready", flush=True)
    sys.stdin.readline()
    steps()
    print("done", repr(alpha()), flush=True)
    sys.stdin.readline()


def _direct_child(case: str, h: float, n: int) -> None:
    from fmu_overhead import direct_steps

    from pse_taichi import Scenario, Simulation

    sim = Simulation(Scenario.load(case))
    _ready_then_steps(lambda: direct_steps(sim, h, 0, 1), lambda: direct_steps(sim, h, 1, 1 + n),
                      lambda: sim.outputs()[ALPHA])


def _host_child(fmu: str, h: float, n: int) -> None:
    from fmu_common import initialized_slave
    from fmu_overhead import fmu_steps, output_refs

    md, f, _ = initialized_slave(fmu, "counted")
    real, boolean = output_refs(md)
    alpha = next(v.valueReference for v in md.modelVariables if v.name == ALPHA)
    _ready_then_steps(lambda: fmu_steps(f, h, 0, 1, real, boolean), lambda: fmu_steps(f, h, 1, 1 + n, real, boolean),
                      lambda: f.getReal([alpha])[0])
    f.terminate()
    f.freeInstance()


def _callgrind(out: Path) -> list[str]:
    return ["valgrind", "-q", "--tool=callgrind", "--instr-atstart=no", f"--callgrind-out-file={out}"]


def _totals(out: Path) -> int:
    """The instructions callgrind counted in a process (its out file's ``totals:``)."""
    for line in reversed(out.read_text().splitlines()):
        if line.startswith("totals:"):
            return int(line.split()[1])
    raise RuntimeError(f"{out}: no totals line")


def _children(pid: int) -> list[int]:
    return [int(c) for t in Path(f"/proc/{pid}/task").iterdir() for c in (t / "children").read_text().split()]


def _counting(pids: list[int], on: bool) -> None:
    for pid in pids:
        subprocess.run(["callgrind_control", "-i", "on" if on else "off", str(pid)], check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _count(what: str, cmd: list[str], env: dict, counted_pids) -> str:
    """Run a child (``_ready_then_steps``) called ``what`` in errors; count the processes
    ``counted_pids(child)`` between its ``ready`` and its ``done``; its alpha (repr)."""
    p = subprocess.Popen(cmd, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        if p.stdout.readline().strip() != "ready":
            raise RuntimeError(f"{what} ended before it was ready (status {p.wait()})")
        pids = counted_pids(p.pid)
        _counting(pids, True)
        p.stdin.write("go\n")
        p.stdin.flush()
        done = p.stdout.readline().split()
        _counting(pids, False)
        p.stdin.write("end\n")
        p.stdin.flush()
        if p.wait(timeout=600) != 0 or not done or done[0] != "done":
            raise RuntimeError(f"{what} failed (status {p.returncode})")
        return done[1]
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


def count(fmu: Path, case: str, h: float, n: int, tmp: Path) -> dict:
    """Instructions per communication step of the direct process, the FMU's worker and
    its host; the two processes' final alpha."""
    me = [sys.executable, str(Path(__file__).resolve())]
    env = dict(os.environ, PSE_FMU_SPIN_US="0", PSE_FMU_START_TIMEOUT="3000")
    outs = {k: tmp / f"{k}.callgrind" for k in ("direct", "worker", "host")}
    alpha_direct = _count("the direct API's process",
                          _callgrind(outs["direct"]) + me + ["--direct-child", case, repr(h), str(n)], env,
                          lambda pid: [pid])
    # the worker's interpreter ($PSE_FMU_PYTHON): this Python, under callgrind
    wrapper = tmp / "python-under-callgrind"
    wrapper.write_text("#!/bin/sh\nexec " + shlex.join(_callgrind(outs["worker"]) + [sys.executable]) + ' "$@"\n')
    wrapper.chmod(0o755)
    alpha_fmu = _count("the FMU's host", _callgrind(outs["host"]) + me + ["--host-child", str(fmu), repr(h), str(n)],
                       dict(env, PSE_FMU_PYTHON=str(wrapper)), lambda pid: [pid, *_children(pid)])
    per = {k: _totals(out) / n for k, out in outs.items()}
    return {**per, "ratio": (per["worker"] + per["host"]) / per["direct"],
            "alpha_direct": alpha_direct, "alpha_fmu": alpha_fmu}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--fmu", help="an existing PSE.fmu of the same case (default: build one)")
    p.add_argument("--case", default="C")
    p.add_argument("--step", type=float, default=10.0, help="communication step, s")
    p.add_argument("--n", type=int, default=100, help="communication steps counted")
    p.add_argument("--direct-child", nargs=3, metavar=("CASE", "STEP", "N"), help=argparse.SUPPRESS)
    p.add_argument("--host-child", nargs=3, metavar=("FMU", "STEP", "N"), help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.direct_child:
        return _direct_child(a.direct_child[0], float(a.direct_child[1]), int(a.direct_child[2])) or 0
    if a.host_child:
        return _host_child(a.host_child[0], float(a.host_child[1]), int(a.host_child[2])) or 0
    if a.n < 1:
        p.error("--n must be at least 1")
    missing = [t for t in ("valgrind", "callgrind_control") if shutil.which(t) is None]
    if missing:
        p.error(f"needs {' and '.join(missing)} (Debian: apt install valgrind)")
    with tempfile.TemporaryDirectory(prefix="pse_count_") as tmp:
        fmu = a.fmu
        if fmu is None:
            from pse_fmu.build import build_fmu

            fmu = build_fmu(a.case, Path(tmp) / "PSE.fmu")
        r = count(Path(fmu), a.case, a.step, a.n, Path(tmp))
    print(f"case {a.case}, {a.n} communication steps of {a.step:g} s, user-space instructions per step (callgrind):")
    print(f"  direct API {r['direct']:12,.0f}")
    print(f"  FMU worker {r['worker']:12,.0f}")
    print(f"  FMU host   {r['host']:12,.0f}   (fmpy's doStep, getReal and getBoolean, the binary)")
    print(f"  (worker + host) / direct = {r['ratio']:.4f}")
    if r["alpha_direct"] != r["alpha_fmu"]:
        print(f"the two ended apart: {ALPHA} = {r['alpha_direct']} (direct), {r['alpha_fmu']} (FMU)")
        return 1
    print(f"both end at {ALPHA} = {r['alpha_direct']} rad, bit for bit")
    return 0


if __name__ == "__main__":
    sys.exit(main())
