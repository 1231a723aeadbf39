#!/usr/bin/env python
"""Wall time of two PSE.fmu slaves against one, stepped by libcosim, in one run.

    python benchmarks/fmu_parallel_libcosim.py [--fmu PSE.fmu] [--t-end 2000] [--step 10] [--repeat 3] [--pool N]

libcosim's fixed-step algorithm calls each slave's doStep from the threads of its pool;
with the out-of-process PSE.fmu each slave is a worker process of its own, so two slaves
can use two cores.  libcosim sizes that pool as std::thread::hardware_concurrency() - 1
(``fixed_step_algorithm``, whatever thread count is asked for): one thread on a 2-core
machine, which steps the two slaves one after the other.  ``--pool N`` gives libcosim an
N-thread pool on any machine: it compiles ``benchmarks/fmu_preload/hardware_concurrency.c`` and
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

Both modes time the machine's own pair in the same rounds: three processes of the direct
API (preset C, the same communication steps as the FMU's worker makes them: see
``direct_steps`` in ``fmu_overhead.py``), one stepping alone and two at once, with
no FMU, libcosim or socket in between.  Their ratio is what two busy processes cost on
this machine against one; the FMU pair's ratio over it is what the FMU and libcosim add.
All of them must end where the single slave does, bit for bit.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from fmu_common import alternating_blocks, quartiles, worker_trace  # noqa: E402


class _Execution:
    """A libcosim execution of ``n`` slaves of one FMU (PSE.fmu, or another) with a
    last-value observer of the Real ``variable``, stepped once (the slaves'
    initialization, untimed)."""

    def __init__(self, fmu: Path, n: int, step: float, variable: str = "tether[1].alpha[1]"):
        from fmpy import read_model_description
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        from libcosimpy.CosimObserver import CosimObserver
        from libcosimpy.CosimSlave import CosimLocalSlave

        log_output_level(CosimLogLevel.ERROR)
        names = {v.name: v.valueReference for v in read_model_description(str(fmu)).modelVariables}
        self.vr = names[variable]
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
        """Every slave's ``variable`` now (PSE.fmu's tether[1].alpha[1]: rad)."""
        return [self.obs.last_real_values(i, [self.vr])[0] for i in self.idx]


class _DirectProcess:
    """A process of the direct API that steps preset ``case`` in communication steps of
    ``step`` s on request (:func:`_direct_child`), one step made (untimed) when it is
    ready.  Requests are written first and answered later, so that two processes step
    at the same time."""

    def __init__(self, case: str, step: float):
        # the master's hardware_concurrency preload (--pool) is not the direct API's
        env = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "PSE_HW_CONCURRENCY")}
        self.p = subprocess.Popen([sys.executable, __file__, "--direct-child", case, repr(step)], env=env,
                                  stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)

    def ask(self, request: str) -> None:
        self.p.stdin.write(request + "\n")
        self.p.stdin.flush()

    def answer(self) -> list[float]:
        line = self.p.stdout.readline()
        if not line:
            raise RuntimeError(f"the direct API's process ended (exit status {self.p.wait()})")
        return [float(x) for x in line.split()]

    def close(self) -> None:
        self.p.stdin.close()
        self.p.wait(timeout=60)


def _direct_child(case: str, step: float) -> int:
    """The loop of a :class:`_DirectProcess`: ``step k`` makes the next k communication
    steps and answers their wall time (s) and tether[1].alpha[1] (rad); ``reset`` goes back
    to the state after the first step and answers 0 0."""
    from fmu_overhead import direct_steps

    from pse_taichi import Scenario, Simulation

    sim = Simulation(Scenario.load(case))
    direct_steps(sim, step, 0, 1)
    start, k = sim.get_state(), 1

    def say(*xs):
        sys.stdout.write(" ".join(repr(float(x)) for x in xs) + "\n")
        sys.stdout.flush()

    say(0, 0)
    for line in sys.stdin:
        what, *arg = line.split()
        if what == "reset":
            sim.set_state(start)
            k = 1
            say(0, 0)
        else:
            n = int(arg[0])
            wall = direct_steps(sim, step, k, k + n)
            k += n
            say(wall, sim.outputs()["tether[1].alpha[1]"])
    return 0


class DirectPair:
    """Three direct-API processes of preset ``case``: one to step alone, two to step at
    once (the machine's own cost of a pair, beside the FMU's)."""

    def __init__(self, case: str, step: float):
        self.procs = [_DirectProcess(case, step) for _ in range(3)]
        for d in self.procs:
            d.answer()
        self.finals: dict[int, list[float]] = {}   # n: the last tether[1].alpha[1] of each, rad

    def step(self, n: int, k: int) -> float:
        """The next k steps of the one (n = 1) or of the two at once (n = 2): wall s (for
        two, the slower one's)."""
        procs = self.procs[:1] if n == 1 else self.procs[1:]
        for d in procs:
            d.ask(f"step {k}")
        answers = [d.answer() for d in procs]
        self.finals[n] = [a[1] for a in answers]
        return max(a[0] for a in answers)

    def reset(self) -> None:
        for d in self.procs:
            d.ask("reset")
        for d in self.procs:
            d.answer()

    def close(self) -> None:
        for d in self.procs:
            d.close()


def run(fmu: Path, n: int, t_end: float, step: float) -> tuple[float, list[float]]:
    """Wall time (s) of libcosim stepping ``n`` slaves to t_end; their final tether[1].alpha[1]."""
    ex = _Execution(fmu, n, step)
    try:
        wall = ex.step(int(round(t_end / step)) - 1)
        return wall, ex.finals()
    finally:
        del ex


def interleaved(fmu: Path, t_end: float, step: float, block: int, trace: Path | None,
                direct: DirectPair | None = None, variable: str = "tether[1].alpha[1]") -> dict:
    """One slave and two slaves, two executions side by side, stepped to t_end in
    alternating blocks of ``block`` steps (which goes first alternates too): their summed
    wall times (s), the ratio of the sums, the median and quartiles of the per-block
    ratios, and the final ``variable`` of each slave (PSE.fmu's tether[1].alpha[1], rad;
    any FMU's Real output).  The two slaves' workers trace their calls to ``trace``
    (None: no trace).  With ``direct`` (fresh, one step made), its one and
    two processes step each block after the slaves: ``direct_one``, ``direct_two`` and
    ``direct_ratio`` likewise, and their finals in ``direct_finals``."""
    one = _Execution(fmu, 1, step, variable)
    with worker_trace(trace):
        two = _Execution(fmu, 2, step, variable)
    sides = {1: lambda k, k1: one.step(k1 - k), 2: lambda k, k1: two.step(k1 - k)}
    if direct is not None:
        sides.update({-1: lambda k, k1: direct.step(1, k1 - k), -2: lambda k, k1: direct.step(2, k1 - k)})
    times = alternating_blocks(sides, 1, int(round(t_end / step)), block)   # the first step made by _Execution
    t1, t2 = times[1], times[2]
    ratios = [b / a for a, b in zip(t1, t2)]
    q = quartiles(ratios)
    out = {"one": sum(t1), "two": sum(t2), "ratio": sum(t2) / sum(t1), "blocks": len(ratios),
           "block_q1": q[0], "block_median": q[1], "block_q3": q[2], "finals": {1: one.finals(), 2: two.finals()}}
    if direct is not None:
        out.update(direct_one=sum(times[-1]), direct_two=sum(times[-2]), direct_ratio=sum(times[-2]) / sum(times[-1]),
                   direct_finals=dict(direct.finals))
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
        direct = DirectPair("C", a.step)
        try:
            ratio, mine, finals, shared, head, result, which = _time_pairs(a, Path(fmu), trace, direct)
        finally:
            direct.close()
        mine_finals = direct.finals
    assert finals[2] == finals[1] * 2, finals   # both slaves end where the single one does
    # and so do the direct API's processes: the same steps, bit for bit
    assert mine_finals[1] == finals[1] and mine_finals[2] == finals[1] * 2, (mine_finals, finals)
    print(head)
    print(result)
    print(f"the machine's own pair, the direct API in three processes (the same steps, no FMU or libcosim): "
          f"one {mine[0]:.3f}  two at once {mine[1]:.3f}  ratio {mine[2]:.3f}")
    print(f"the FMU pair's ratio over the machine's own: {ratio / mine[2]:.3f}")
    print(f"two slaves: {100 * shared:.0f} % of one worker's doStep time overlaps the other's ({which})")
    pool = int(os.environ["PSE_HW_CONCURRENCY"]) - 1 if "PSE_HW_CONCURRENCY" in os.environ else max(
        1, (os.cpu_count() or 1) - 1)
    print(f"libcosim's thread pool: {pool} thread(s)" + (" (--pool: hardware_concurrency preloaded)"
                                                        if "PSE_HW_CONCURRENCY" in os.environ else ""))
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} CPUs")
    return 0


def _time_pairs(a, fmu: Path, trace: Path, direct: DirectPair):
    """The rounds of main (the default mode or --interleave): the FMU pair's ratio, the
    direct API's (one s, two s, ratio), the slaves' finals, the doStep overlap and the
    lines to print."""
    if a.interleave is not None:
        r = interleaved(fmu, a.t_end, a.step, a.interleave, trace, direct)
        finals, shared = r["finals"], overlap(trace)
        ratio, mine = r["ratio"], (r["direct_one"], r["direct_two"], r["direct_ratio"])
        head = (f"libcosim, PSE.fmu (preset C), {a.t_end:g} s in steps of {a.step:g} s; one slave and two "
                f"slaves side by side, in {r['blocks']} alternating blocks of {a.interleave} steps each; wall s")
        result = (f"one slave {r['one']:.3f}  two slaves {r['two']:.3f}  ratio {r['ratio']:.3f}  (block ratio: "
                  f"median {r['block_median']:.3f}, quartiles {r['block_q1']:.3f}-{r['block_q3']:.3f})")
        which = "the whole run"
    else:
        best = {1: 1e9, 2: 1e9, -1: 1e9, -2: 1e9}
        finals = {}
        for _ in range(a.repeat):
            for n in (1, 2):
                trace.unlink(missing_ok=True)
                with worker_trace(trace if n == 2 else None):
                    wall, vals = run(fmu, n, a.t_end, a.step)
                best[n] = min(best[n], wall)
                finals[n] = vals
            direct.reset()
            for n in (1, 2):
                best[-n] = min(best[-n], direct.step(n, int(round(a.t_end / a.step)) - 1))
        shared = overlap(trace)
        head = f"libcosim, PSE.fmu (preset C), {a.t_end:g} s in steps of {a.step:g} s; wall s, best of {a.repeat}"
        result = f"one slave {best[1]:.3f}  two slaves {best[2]:.3f}  ratio {best[2] / best[1]:.3f}"
        ratio, mine = best[2] / best[1], (best[-1], best[-2], best[-2] / best[-1])
        which = "last run"
    return ratio, mine, finals, shared, head, result, which


def _rerun_with_pool(n: int) -> None:
    """exec this benchmark again with hardware_concurrency() = n + 1 in this process."""
    if n < 1:
        sys.exit("--pool must be at least 1")
    src = Path(__file__).resolve().parent / "fmu_preload" / "hardware_concurrency.c"
    lib = Path(tempfile.mkdtemp(prefix="pse_pool_")) / "hardware_concurrency.so"
    subprocess.run(["gcc", "-shared", "-fPIC", "-O2", "-o", str(lib), str(src)], check=True)
    env = dict(os.environ, LD_PRELOAD=str(lib), PSE_HW_CONCURRENCY=str(n + 1))
    os.execve(sys.executable, [sys.executable, *sys.argv], env)


if __name__ == "__main__":
    if sys.argv[1:2] == ["--direct-child"]:      # a process of DirectPair
        sys.exit(_direct_child(sys.argv[2], float(sys.argv[3])))
    sys.exit(main())
