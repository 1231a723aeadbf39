#!/usr/bin/env python
"""Round-trip time of single FMI calls through any co-simulation FMU, with fmpy.

    python cosim/bench_call_latency.py FMU INPUT OUTPUT [--value 1.0] [--n 2000]

Times ``fmi2SetReal`` of the Real input INPUT and ``fmi2SetReal`` + ``fmi2GetReal`` of the
Real output OUTPUT after initialization, as the best of 20 batches of ``n / 20`` calls
(on a shared machine some wake-ups wait for a CPU), and ``fmi2Instantiate``.  Used in
docs/fmu.md to compare PSE.fmu (``tether[1].climber[1].speed tether[1].alpha[1]
--value 50``) with a UniFMU FMU (its Python example: ``real_a real_c``).
"""
from __future__ import annotations

import argparse
import sys
import time


def main(argv=None) -> int:
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    p = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    p.add_argument("fmu")
    p.add_argument("input")
    p.add_argument("output")
    p.add_argument("--value", type=float, default=1.0, help="value written to INPUT")
    p.add_argument("--n", type=int, default=2000)
    a = p.parse_args(argv)
    md = read_model_description(a.fmu)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    f = FMU2Slave(guid=md.guid, unzipDirectory=extract(a.fmu), modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="latency")
    w = time.perf_counter()
    f.instantiate()
    t_inst = time.perf_counter() - w
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    out, inp = [vr[a.output]], [vr[a.input]]
    res = {}
    for name, call in (("setReal(1)", lambda: f.setReal(inp, [a.value])),
                       ("setReal(1) + getReal(1)", lambda: (f.setReal(inp, [a.value]), f.getReal(out)))):
        call()
        best, k = 1e9, max(1, a.n // 20)
        for _ in range(20):
            w = time.perf_counter()
            for _ in range(k):
                call()
            best = min(best, (time.perf_counter() - w) / k)
        res[name] = best
    f.terminate()
    f.freeInstance()
    print(f"{a.fmu}: fmi2Instantiate {t_inst:.3f} s; " + ", ".join(f"{k} {v * 1e6:.1f} us" for k, v in res.items())
          + f" (best of 20 batches of {max(1, a.n // 20)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
