#!/usr/bin/env python
"""Wall time of PSE.fmu (through fmpy) against the direct Python API, same scenario.

    python benchmarks/fmu_overhead.py [--case C] [--t-end 500] [--steps 1,10] [--repeat 3] [--latency 2000] [--split]
    python benchmarks/fmu_overhead.py --interleave 20 [--case C] [--t-end 8000] [--steps 10] [--split]

For each communication step h it times, best of ``--repeat`` interleaved runs:
- ``direct``: ``Simulation.advance(t + h, t + 2 h)`` and ``outputs()`` at every
  communication point (the work the FMU does per doStep, the next target announced as
  the FMU's worker does), model already built;
- ``simulate``: ``pse_taichi.simulate(output_interval=h)`` (also records diagnostics and
  state snapshots at every output);
- ``fmu_loop``: FMU2Slave.doStep + getReal/getBoolean of every output per step
  (instantiated and initialised beforehand);
- ``fmu_set_loop``: the same with fmi2SetReal of the climber speeds (their preset
  values) before each doStep, as a master with connected inputs makes it (the binary
  sends the sets with the doStep: the same one round trip);
- ``simulate_fmu``: the whole ``fmpy.simulate_fmu`` call (extract, instantiate, start the
  worker, build the model, run, free).
The out-of-process FMU runs the model in its worker process; the host (this process)
waits for each call.  Besides wall times it reports CPU times (``direct``: this process;
FMU loop: this process and the worker), which a shared machine does not inflate.  ``--latency N`` also times N single calls (``fmi2GetReal`` of all
outputs after a doStep, answered by the FMU's binary; ``fmi2SetReal`` of one speed
input, kept by the binary for the next doStep; ``fmi2SetReal`` of a parameter and
``fmi2GetRealStatus``, each a round trip to the worker) and ``fmi2Instantiate`` /
``fmi2FreeInstance``.  ``--split`` traces the worker's calls in the FMU loop and divides
its time per doStep into the worker's own (the model's steps, the checks, the values
snapshot) and the rest (the round trip and fmpy's calls): where the worker's own time
exceeds the direct API's, the model ran slower in the worker process, not in the protocol.

``--interleave K`` measures the ratio in another way: one direct simulation and one FMU
instance run side by side over ``t_end``, alternating blocks of K communication steps
(which of the two goes first alternates too), each block timed.  Their ratio, the sum of
the FMU's blocks over the sum of the direct ones, then compares the two over the same
seconds of the machine's drift, which on a shared virtual machine changes its speed
several times within a round of the default mode; both must end in the same state.
What the FMU pays at each block's start it would not pay in a plain loop: its worker
stopped polling and blocked while the direct side ran, and finds caches the other side
used (with ``--split``, the median of a block's first doStep is printed apart).
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))


def cpu_s(pid: int | str = "self") -> float:
    """CPU time of all threads of a process, s (Linux schedstat, ns resolution): on a shared
    machine wall times include waiting for a CPU, CPU times do not."""
    total = 0
    for t in Path(f"/proc/{pid}/task").iterdir():
        try:
            total += int((t / "schedstat").read_text().split()[0])
        except OSError:
            pass
    return total * 1e-9


def worker_pids() -> set[int]:
    """This process's FMU worker processes."""
    me, out = str(os.getpid()), set()
    for d in Path("/proc").iterdir():
        try:
            if d.name.isdigit() and (d / "stat").read_text().rsplit(")", 1)[1].split()[1] == me \
                    and b"worker/worker.py" in (d / "cmdline").read_bytes():
                out.add(int(d.name))
        except OSError:
            pass
    return out


def traced_step_times(trace: Path, n: int) -> list[float]:
    """The worker's own time of each of the last n doStep calls in a ``PSE_FMU_TRACE``
    file (from the request read to the reply's send: the model's steps, the checks and
    the values snapshot), s."""
    from pse_fmu.worker import DO_STEP, SETS_FIRST

    ops = (DO_STEP, DO_STEP | SETS_FIRST)
    rows = [line.split() for line in trace.read_text().splitlines()]
    return [float(end) - float(start) for _pid, op, start, end in rows if int(op) in ops][-n:]


def output_refs(md) -> tuple[list[int], list[int]]:
    """The value references of the FMU's Real and of its Boolean outputs."""
    outs = [v for v in md.modelVariables if v.causality == "output"]
    return [v.valueReference for v in outs if v.type == "Real"], [v.valueReference for v in outs if v.type == "Boolean"]


def direct_steps(sim, h: float, k0: int, k1: int) -> float:
    """Communication steps k0..k1-1 of h seconds through the direct API, as the FMU's
    worker makes them (each advance announces the next target) with ``outputs()`` at
    each; their wall time, s."""
    w = time.perf_counter()
    for k in range(k0, k1):
        sim.advance((k + 1) * h, (k + 2) * h)
        sim.outputs()
    return time.perf_counter() - w


def fmu_steps(f, h: float, k0: int, k1: int, real_vr: list[int], bool_vr: list[int], sets=None) -> float:
    """Communication steps k0..k1-1 of h seconds of the FMU instance f (fmpy's
    FMU2Slave): doStep, then getReal and getBoolean of every output; with ``sets`` =
    (value references, values), fmi2SetReal of them before each doStep.  Their wall time, s."""
    w = time.perf_counter()
    for k in range(k0, k1):
        if sets is not None:
            f.setReal(*sets)
        f.doStep(k * h, h)
        f.getReal(real_vr)
        f.getBoolean(bool_vr)
    return time.perf_counter() - w


def bench(case: str, t_end: float, steps: list[float], repeat: int, fmu: Path, split: bool = False) -> list[dict]:
    from fmu_common import worker_trace
    from fmpy import extract, read_model_description, simulate_fmu
    from fmpy.fmi2 import FMU2Slave

    from pse_taichi import Scenario, Simulation, simulate

    sc = Scenario.load(case)
    md = read_model_description(str(fmu))
    real_vr, bool_vr = output_refs(md)
    ins = [v for v in md.modelVariables if v.causality == "input"]
    in_vr, in_start = [v.valueReference for v in ins], [float(v.start) for v in ins]
    unzip = extract(str(fmu))
    rows = []
    for h in steps:
        n = int(round(t_end / h))
        best = {"direct": 1e9, "simulate": 1e9, "fmu_loop": 1e9, "fmu_set_loop": 1e9, "simulate_fmu": 1e9,
                "direct_cpu": 1e9, "fmu_cpu": 1e9}
        paired, paired_set = [], []   # fmu_loop (fmu_set_loop) / direct of each round (run back to back)
        worker, transport = [], []    # --split: per round, the worker's own time per doStep and the rest
        directs = []
        for _ in range(repeat):
            sim = Simulation(sc)
            c = cpu_s()
            direct = direct_steps(sim, h, 0, n)
            directs.append(direct)
            best["direct"] = min(best["direct"], direct)
            best["direct_cpu"] = min(best["direct_cpu"], cpu_s() - c)

            w = time.perf_counter()
            simulate(sc, t_end=t_end, output_interval=h)
            best["simulate"] = min(best["simulate"], time.perf_counter() - w)

            for key, sets, pairs in (("fmu_loop", False, paired), ("fmu_set_loop", True, paired_set)):
                f = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                              instanceName="bench")
                before = worker_pids()
                trace = Path(tempfile.mkdtemp(prefix="pse_trace_")) / "trace.txt" if split and not sets else None
                with worker_trace(trace):
                    f.instantiate()
                (wpid,) = worker_pids() - before
                f.setupExperiment(startTime=0.0)
                f.enterInitializationMode()
                f.exitInitializationMode()
                c = cpu_s() + cpu_s(wpid)
                loop = fmu_steps(f, h, 0, n, real_vr, bool_vr, (in_vr, in_start) if sets else None)
                best[key] = min(best[key], loop)
                pairs.append(loop / direct)
                if not sets:
                    best["fmu_cpu"] = min(best["fmu_cpu"], cpu_s() + cpu_s(wpid) - c)
                f.terminate()
                f.fmi2FreeInstance(f.component)   # keep the library loaded for the next round
                if trace is not None:
                    own = sum(traced_step_times(trace, n))
                    worker.append(own / n)
                    transport.append((loop - own) / n)
                    trace.unlink()
                    trace.parent.rmdir()

            w = time.perf_counter()
            simulate_fmu(str(fmu), stop_time=t_end, output_interval=h)
            best["simulate_fmu"] = min(best["simulate_fmu"], time.perf_counter() - w)
        best.update(step=h, n=n, ratio_loop=best["fmu_loop"] / best["direct"],
                    ratio_paired=sorted(paired)[len(paired) // 2],
                    ratio_set_paired=sorted(paired_set)[len(paired_set) // 2],
                    ratio_simulate_fmu=best["simulate_fmu"] / best["simulate"],
                    ratio_cpu=best["fmu_cpu"] / best["direct_cpu"])
        if worker:
            best.update(worker_step=sorted(worker)[len(worker) // 2], transport=sorted(transport)[len(transport) // 2],
                        direct_step=sorted(directs)[len(directs) // 2] / n)
        rows.append(best)
    return rows


def interleaved(case: str, t_end: float, h: float, block: int, fmu: Path, split: bool = False) -> dict:
    """A direct simulation and an FMU instance stepped in alternating blocks of ``block``
    communication steps of h seconds up to t_end (after a first step each, untimed): the
    summed wall times (s) of each, the ratio of the sums, the median and quartiles of the
    per-block ratios, and both ends' tether[1].alpha[1], rad (they must agree: the same
    steps).  ``split``: also the worker's own time of the FMU's doStep calls (s, summed),
    and its median for a block's first doStep and for the others."""
    import statistics

    from fmu_common import alternating_blocks, initialized_slave, quartiles, worker_trace

    from pse_taichi import Scenario, Simulation

    trace = Path(tempfile.mkdtemp(prefix="pse_trace_")) / "trace.txt" if split else None
    with worker_trace(trace):
        md, f, _ = initialized_slave(fmu, "interleave")
    real_vr, bool_vr = output_refs(md)
    alpha_vr = {v.name: v.valueReference for v in md.modelVariables}["tether[1].alpha[1]"]
    sim = Simulation(Scenario.load(case))
    n = int(round(t_end / h))
    direct_steps(sim, h, 0, 1)   # untimed: the first launches of this process's kernels
    fmu_steps(f, h, 0, 1, real_vr, bool_vr)
    times = alternating_blocks({"direct": lambda k, k1: direct_steps(sim, h, k, k1),
                                "fmu": lambda k, k1: fmu_steps(f, h, k, k1, real_vr, bool_vr)}, 1, n, block)
    direct, fmu_loop = times["direct"], times["fmu"]
    ratios = [b / a for a, b in zip(direct, fmu_loop)]
    ends = (sim.outputs()["tether[1].alpha[1]"], f.getReal([alpha_vr])[0])
    f.terminate()
    f.freeInstance()
    q = quartiles(ratios)
    row = {"step": h, "n": n - 1, "block": block, "blocks": len(ratios), "direct": sum(direct),
           "fmu_loop": sum(fmu_loop), "ratio": sum(fmu_loop) / sum(direct), "block_median": q[1],
           "block_q1": q[0], "block_q3": q[2], "ends": ends}
    if trace is not None:
        own = traced_step_times(trace, n - 1)            # the timed doStep calls, in order
        firsts = own[::block]
        row.update(worker=sum(own), worker_first=statistics.median(firsts),
                   worker_other=statistics.median([t for i, t in enumerate(own) if i % block] or firsts))
        trace.unlink()
        trace.parent.rmdir()
    return row


def latency(fmu: Path, n: int) -> dict[str, float]:
    """Mean time per call, s, of single FMI calls through the FMU's binary."""
    from fmu_common import initialized_slave, time_per_call

    md, f, t_inst = initialized_slave(fmu, "lat")
    vr = {v.name: v.valueReference for v in md.modelVariables}
    outs = output_refs(md)[0]
    speed, dt = [vr["tether[1].climber[1].speed"]], [vr["solver.dt"]]
    res = {"instantiate": t_inst}
    f.doStep(0.0, 1.0)
    dt_value = f.getReal(dt)
    # after doStep the binary answers gets from the values the worker sent with its reply
    # and keeps a set of speed inputs for the next doStep; a parameter's set and a status
    # query go to the worker
    for name, call in ((f"getReal({len(outs)}) after doStep", lambda: f.getReal(outs)),
                       ("setReal(1) of a speed, kept", lambda: f.setReal(speed, [50.0])),
                       ("setReal(1) of a parameter", lambda: f.setReal(dt, dt_value)),
                       ("getRealStatus", lambda: f.getRealStatus(2))):
        res[name] = time_per_call(call, n)
    f.terminate()
    w = time.perf_counter()
    f.freeInstance()
    res["freeInstance"] = time.perf_counter() - w
    return res


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    p.add_argument("--case", default="C")
    p.add_argument("--t-end", type=float, default=500.0)
    p.add_argument("--steps", default="1,10", help="communication steps, s (comma separated)")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--fmu", help="an existing PSE.fmu of the same case (default: build one)")
    p.add_argument("--latency", type=int, default=0, metavar="N",
                   help="also time single calls: N of each, in 20 batches (the best batch counts)")
    p.add_argument("--split", action="store_true",
                   help="trace the worker's calls in the FMU loop (PSE_FMU_TRACE) and split its time per doStep "
                        "into the worker's own (the model's steps, checks, snapshot) and the rest (the round trip, "
                        "fmpy's calls, the trace's write)")
    p.add_argument("--interleave", type=int, metavar="K",
                   help="instead: one direct simulation and one FMU instance stepped side by side in alternating "
                        "blocks of K communication steps (the ratio over the same seconds of the machine's drift)")
    a = p.parse_args(argv)
    if a.interleave is not None and a.interleave < 1:
        p.error("--interleave must be at least 1")
    with tempfile.TemporaryDirectory(prefix="pse_bench_") as tmp:
        fmu = a.fmu
        if fmu is None:
            from pse_fmu.build import build_fmu

            fmu = build_fmu(a.case, Path(tmp) / "PSE.fmu")
        if a.interleave is not None:
            return _print_interleaved([interleaved(a.case, a.t_end, float(x), a.interleave, Path(fmu), a.split)
                                       for x in a.steps.split(",")], a)
        rows = bench(a.case, a.t_end, [float(x) for x in a.steps.split(",")], a.repeat, Path(fmu), a.split)
        lat = latency(Path(fmu), a.latency) if a.latency else {}
    print(f"case {a.case}, {a.t_end:g} s simulated, internal step = scenario dt; wall s (best of {a.repeat})")
    print(f"{'h':>6} {'steps':>6} {'direct':>9} {'fmu_loop':>9} {'ratio':>6} {'paired':>6} {'set_loop':>9} "
          f"{'paired':>6} {'simulate':>9} {'sim_fmu':>9} {'ratio':>6} {'cpu_dir':>8} {'cpu_fmu':>8} {'ratio':>6}")
    for r in rows:
        print(f"{r['step']:6g} {r['n']:6d} {r['direct']:9.3f} {r['fmu_loop']:9.3f} {r['ratio_loop']:6.3f} "
              f"{r['ratio_paired']:6.3f} {r['fmu_set_loop']:9.3f} {r['ratio_set_paired']:6.3f} "
              f"{r['simulate']:9.3f} {r['simulate_fmu']:9.3f} {r['ratio_simulate_fmu']:6.3f} "
              f"{r['direct_cpu']:8.3f} {r['fmu_cpu']:8.3f} {r['ratio_cpu']:6.3f}")
    print("paired: the median over the rounds of fmu_loop (set_loop: with fmi2SetReal of the speeds before each "
          "doStep) / direct within a round")
    print("cpu_dir / cpu_fmu: CPU seconds of this process / of this process and the FMU's worker (which polls "
          "while it waits: $PSE_FMU_SPIN_US)")
    for r in rows:
        if "worker_step" in r:
            print(f"h = {r['step']:g} s, per doStep (median over the rounds): direct {r['direct_step'] * 1e6:.0f} us, "
                  f"the worker's own {r['worker_step'] * 1e6:.0f} us, the rest of the FMU loop "
                  f"(round trip, fmpy's doStep and gets) {r['transport'] * 1e6:.0f} us")
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} CPUs")
    if lat:
        print(f"per call (best of 20 batches of {max(1, a.latency // 20)}): " + ", ".join(
            f"{k} {v * 1e6:.1f} us" for k, v in lat.items() if k not in ("instantiate", "freeInstance")))
        print(f"fmi2Instantiate {lat['instantiate']:.2f} s (worker start, imports, model build), "
              f"fmi2FreeInstance {lat['freeInstance'] * 1e3:.1f} ms")
    return 0


def _print_interleaved(rows: list[dict], a) -> int:
    print(f"case {a.case}, {a.t_end:g} s simulated, internal step = scenario dt; a direct simulation and a PSE.fmu "
          f"instance (fmpy) in alternating blocks of {a.interleave} communication steps")
    print(f"{'h':>6} {'steps':>6} {'blocks':>6} {'direct':>9} {'fmu_loop':>9} {'ratio':>6} "
          f"{'block ratio: median':>20} {'quartiles':>13}")
    for r in rows:
        print(f"{r['step']:6g} {r['n']:6d} {r['blocks']:6d} {r['direct']:9.3f} {r['fmu_loop']:9.3f} {r['ratio']:6.3f} "
              f"{r['block_median']:20.3f} {r['block_q1']:6.3f}-{r['block_q3']:.3f}")
    print("direct / fmu_loop: summed wall s of the blocks; ratio: fmu_loop / direct; block ratio: of each block "
          "against its partner")
    for r in rows:
        if "worker" in r:
            per = 1e6 / r["n"]
            print(f"h = {r['step']:g} s, per doStep: direct {r['direct'] * per:.0f} us, the worker's own "
                  f"{r['worker'] * per:.0f} us (median: a block's first doStep {r['worker_first'] * 1e6:.0f} us, the "
                  f"others {r['worker_other'] * 1e6:.0f} us), the rest {(r['fmu_loop'] - r['worker']) * per:.0f} us")
    for r in rows:
        if r["ends"][0] != r["ends"][1]:
            print(f"h = {r['step']:g} s: the two ended apart (tether[1].alpha[1] {r['ends'][0]!r} against "
                  f"{r['ends'][1]!r} rad)")
            return 1
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} CPUs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
