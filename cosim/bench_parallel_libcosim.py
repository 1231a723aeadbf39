#!/usr/bin/env python
"""Wall time of two PSE.fmu slaves against one, stepped by libcosim, in one run.

    python cosim/bench_parallel_libcosim.py [--fmu PSE.fmu] [--t-end 2000] [--step 10] [--repeat 3] [--pool N]

libcosim's fixed-step algorithm calls each slave's doStep from the threads of its pool;
with the out-of-process PSE.fmu each slave is a worker process of its own, so two slaves
can use two cores.  libcosim sizes that pool as std::thread::hardware_concurrency() - 1
(``fixed_step_algorithm``, whatever thread count is asked for): one thread on a 2-core
machine, which steps the two slaves one after the other.  ``--pool N`` gives libcosim an
N-thread pool on any machine: it compiles ``cosim/preload/hardware_concurrency.c`` and
runs this benchmark again with it preloaded into this (the master's) process only, where
hardware_concurrency() then returns N + 1.  For one and for two slaves (same parameters) it times ``execution.step``
over ``t_end`` (after a first, untimed step that initializes the slaves), best of
``--repeat`` interleaved runs, and checks that the two slaves end where the single one
does.  Prints the times, the ratio pair / one, how much the two workers' doStep calls
overlapped in time (``PSE_FMU_TRACE``: libcosim does call them in parallel) and the
load average (on a shared machine the ratio says more about the other users).

``--interleave K`` times the two in another way: an execution of one slave and one of two
exist side by side (three workers), stepped to ``t_end`` in alternating blocks of K steps,
each block timed, so that the ratio of their sums compares them over the same seconds of
the machine's drift.  A block's first step wakes workers that have blocked meanwhile: about
one wake-up per K steps that a plain run would not have.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path


class _Execution:
    """A libcosim execution of ``n`` PSE.fmu slaves with a last-value observer, stepped
    once (the slaves' initialization, untimed)."""

    def __init__(self, fmu: Path, n: int, step: float):
        from fmpy import read_model_description
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        from libcosimpy.CosimObserver import CosimObserver
        from libcosimpy.CosimSlave import CosimLocalSlave

        log_output_level(CosimLogLevel.ERROR)
        names = {v.name: v.valueReference for v in read_model_description(str(fmu)).modelVariables}
        self.vr = names["tether[1].alpha[1]"]
        self.ex = CosimExecution.from_step_size(int(round(step * 1e9)))
        self.idx = [self.ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmu), instance_name=f"pse{i}"))
                    for i in range(n)]
        self.obs = CosimObserver.create_last_value()
        self.ex.add_observer(self.obs)
        self.step(1)

    def step(self, k: int) -> float:
        """k steps; their wall time, s."""
        w = time.perf_counter()
        if not self.ex.step(k):
            raise RuntimeError(f"libcosim: stepping failed: {self.ex.status()}")
        return time.perf_counter() - w

    def finals(self) -> list[float]:
        """Every slave's tether[1].alpha[1] now, rad."""
        return [self.obs.last_real_values(i, [self.vr])[0] for i in self.idx]


def run(fmu: Path, n: int, t_end: float, step: float) -> tuple[float, list[float]]:
    """Wall time (s) of libcosim stepping ``n`` slaves to t_end; their final tether[1].alpha[1]."""
    ex = _Execution(fmu, n, step)
    try:
        wall = ex.step(int(round(t_end / step)) - 1)
        return wall, ex.finals()
    finally:
        del ex


def interleaved(fmu: Path, t_end: float, step: float, block: int, trace: Path) -> dict:
    """One slave and two slaves, two executions side by side, stepped to t_end in
    alternating blocks of ``block`` steps (which goes first alternates too): their summed
    wall times (s), the ratio of the sums, the median and quartiles of the per-block
    ratios, and the final tether[1].alpha[1] of each slave, rad.  The two slaves' workers
    trace their calls to ``trace``."""
    import statistics

    one = _Execution(fmu, 1, step)
    os.environ["PSE_FMU_TRACE"] = str(trace)   # the pair's workers inherit it
    try:
        two = _Execution(fmu, 2, step)
    finally:
        os.environ.pop("PSE_FMU_TRACE", None)
    left, t1, t2 = int(round(t_end / step)) - 1, [], []
    while left > 0:
        k = min(block, left)
        if len(t1) % 2:
            t2.append(two.step(k))
            t1.append(one.step(k))
        else:
            t1.append(one.step(k))
            t2.append(two.step(k))
        left -= k
    ratios = [b / a for a, b in zip(t1, t2)]
    q = statistics.quantiles(ratios, n=4) if len(ratios) > 1 else ratios * 3
    out = {"one": sum(t1), "two": sum(t2), "ratio": sum(t2) / sum(t1), "blocks": len(ratios),
           "block_q1": q[0], "block_median": q[1], "block_q3": q[2], "finals": {1: one.finals(), 2: two.finals()}}
    del one, two
    return out


def overlap(trace: Path) -> float:
    """Of the time the first worker spent in doStep, the share the second one was in doStep too."""
    calls: dict[int, list[tuple[float, float]]] = {}
    for line in trace.read_text().split("\n"):
        if line:
            pid, op, t0, t1 = line.split()
            if int(op) == 30:   # DO_STEP
                calls.setdefault(int(pid), []).append((float(t0), float(t1)))
    if len(calls) != 2:
        return float("nan")
    a, b = calls.values()
    both = sum(max(0.0, min(a1, b1) - max(a0, b0)) for a0, a1 in a for b0, b1 in b)
    return both / sum(t1 - t0 for t0, t1 in a)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    p.add_argument("--fmu", help="PSE.fmu (default: build one from preset C)")
    p.add_argument("--t-end", type=float, default=2000.0)
    p.add_argument("--step", type=float, default=10.0)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--interleave", type=int, metavar="K",
                   help="instead of whole runs: one execution of one slave and one of two, side by side, stepped "
                        "in alternating blocks of K steps (the ratio over the same seconds of the machine's drift)")
    p.add_argument("--pool", type=int, metavar="N",
                   help="threads of libcosim's pool (default: libcosim's own, hardware_concurrency - 1)")
    a = p.parse_args(argv)
    if a.interleave is not None and a.interleave < 1:
        p.error("--interleave must be at least 1")
    if a.pool is not None and os.environ.get("PSE_HW_CONCURRENCY") != str(a.pool + 1):
        _rerun_with_pool(a.pool)
    with tempfile.TemporaryDirectory(prefix="pse_par_") as tmp:
        fmu = a.fmu
        if fmu is None:
            from pse_fmu.build import build_fmu

            fmu = build_fmu("C", Path(tmp) / "PSE.fmu")
        trace = Path(tmp) / "trace.txt"
        if a.interleave is not None:
            r = interleaved(Path(fmu), a.t_end, a.step, a.interleave, trace)
            finals, shared = r["finals"], overlap(trace)
            head = (f"libcosim, PSE.fmu (preset C), {a.t_end:g} s in steps of {a.step:g} s; one slave and two "
                    f"slaves side by side, in {r['blocks']} alternating blocks of {a.interleave} steps each; wall s")
            result = (f"one slave {r['one']:.3f}  two slaves {r['two']:.3f}  ratio {r['ratio']:.3f}  (block ratio: "
                      f"median {r['block_median']:.3f}, quartiles {r['block_q1']:.3f}-{r['block_q3']:.3f})")
            which = "the whole run"
        else:
            best = {1: 1e9, 2: 1e9}
            finals = {}
            for _ in range(a.repeat):
                for n in (1, 2):
                    if n == 2:
                        trace.unlink(missing_ok=True)
                        os.environ["PSE_FMU_TRACE"] = str(trace)
                    wall, vals = run(Path(fmu), n, a.t_end, a.step)
                    os.environ.pop("PSE_FMU_TRACE", None)
                    best[n] = min(best[n], wall)
                    finals[n] = vals
            shared = overlap(trace)
            head = f"libcosim, PSE.fmu (preset C), {a.t_end:g} s in steps of {a.step:g} s; wall s, best of {a.repeat}"
            result = f"one slave {best[1]:.3f}  two slaves {best[2]:.3f}  ratio {best[2] / best[1]:.3f}"
            which = "last run"
    assert finals[2] == finals[1] * 2, finals   # both slaves end where the single one does
    print(head)
    print(result)
    print(f"two slaves: {100 * shared:.0f} % of one worker's doStep time overlaps the other's ({which})")
    pool = int(os.environ["PSE_HW_CONCURRENCY"]) - 1 if "PSE_HW_CONCURRENCY" in os.environ else max(
        1, (os.cpu_count() or 1) - 1)
    print(f"libcosim's thread pool: {pool} thread(s)" + (" (--pool: hardware_concurrency preloaded)"
                                                        if "PSE_HW_CONCURRENCY" in os.environ else ""))
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} CPUs")
    return 0


def _rerun_with_pool(n: int) -> None:
    """exec this benchmark again with hardware_concurrency() = n + 1 in this process."""
    import subprocess

    if n < 1:
        sys.exit("--pool must be at least 1")
    src = Path(__file__).resolve().parent / "preload" / "hardware_concurrency.c"
    lib = Path(tempfile.mkdtemp(prefix="pse_pool_")) / "hardware_concurrency.so"
    subprocess.run(["gcc", "-shared", "-fPIC", "-O2", "-o", str(lib), str(src)], check=True)
    env = dict(os.environ, LD_PRELOAD=str(lib), PSE_HW_CONCURRENCY=str(n + 1))
    os.execve(sys.executable, [sys.executable, *sys.argv], env)


if __name__ == "__main__":
    sys.exit(main())
