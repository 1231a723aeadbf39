#!/usr/bin/env python
"""Wall time of PSE.fmu (through fmpy) against the direct Python API, same scenario.

    python cosim/bench_fmu_overhead.py [--case C] [--t-end 500] [--steps 1,10] [--repeat 3] [--latency 2000] [--split]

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


def bench(case: str, t_end: float, steps: list[float], repeat: int, fmu: Path, split: bool = False) -> list[dict]:
    from fmpy import extract, read_model_description, simulate_fmu
    from fmpy.fmi2 import FMU2Slave

    from pse_taichi import Scenario, Simulation, simulate

    sc = Scenario.load(case)
    md = read_model_description(str(fmu))
    outs = [v for v in md.modelVariables if v.causality == "output"]
    real_vr = [v.valueReference for v in outs if v.type == "Real"]
    bool_vr = [v.valueReference for v in outs if v.type == "Boolean"]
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
            w, c = time.perf_counter(), cpu_s()
            for k in range(n):
                sim.advance((k + 1) * h, (k + 2) * h)   # as the FMU's worker calls it
                sim.outputs()
            direct = time.perf_counter() - w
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
                if trace is not None:
                    os.environ["PSE_FMU_TRACE"] = str(trace)   # the worker inherits it
                f.instantiate()
                os.environ.pop("PSE_FMU_TRACE", None)
                (wpid,) = worker_pids() - before
                f.setupExperiment(startTime=0.0)
                f.enterInitializationMode()
                f.exitInitializationMode()
                w, c = time.perf_counter(), cpu_s() + cpu_s(wpid)
                for k in range(n):
                    if sets:
                        f.setReal(in_vr, in_start)
                    f.doStep(k * h, h)
                    f.getReal(real_vr)
                    f.getBoolean(bool_vr)
                loop = time.perf_counter() - w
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


def latency(fmu: Path, n: int) -> dict[str, float]:
    """Mean time per call, s, of single FMI calls through the FMU's binary."""
    from _common import initialized_slave, time_per_call

    md, f, t_inst = initialized_slave(fmu, "lat")
    vr = {v.name: v.valueReference for v in md.modelVariables}
    outs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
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
    a = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="pse_bench_") as tmp:
        fmu = a.fmu
        if fmu is None:
            from pse_fmu.build import build_fmu

            fmu = build_fmu(a.case, Path(tmp) / "PSE.fmu")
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


if __name__ == "__main__":
    sys.exit(main())
