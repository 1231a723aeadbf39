#!/usr/bin/env python
"""Round-trip time of single FMI calls through any co-simulation FMU, with fmpy.

    python benchmarks/fmu_call_latency.py FMU INPUT OUTPUT [--value 1.0] [--n 2000]

Times ``fmi2SetReal`` of the Real input INPUT and ``fmi2SetReal`` + ``fmi2GetReal`` of the
Real output OUTPUT after initialization, as the best of 20 batches of ``n / 20`` calls
(on a shared machine some wake-ups wait for a CPU), and ``fmi2Instantiate``.  Used in
docs/fmu.md to compare PSE.fmu (``tether[1].climber[1].speed tether[1].alpha[1]
--value 50``) with a UniFMU FMU (its Python example: ``real_a real_c``).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))


def main(argv=None) -> int:
    from fmu_common import initialized_slave, time_per_call

    p = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    p.add_argument("fmu")
    p.add_argument("input")
    p.add_argument("output")
    p.add_argument("--value", type=float, default=1.0, help="value written to INPUT")
    p.add_argument("--n", type=int, default=2000)
    a = p.parse_args(argv)
    md, f, t_inst = initialized_slave(a.fmu, "latency")
    vr = {v.name: v.valueReference for v in md.modelVariables}
    out, inp = [vr[a.output]], [vr[a.input]]
    res = {name: time_per_call(call, a.n) for name, call in (
        ("setReal(1)", lambda: f.setReal(inp, [a.value])),
        ("setReal(1) + getReal(1)", lambda: (f.setReal(inp, [a.value]), f.getReal(out))))}
    f.terminate()
    f.freeInstance()
    print(f"{a.fmu}: fmi2Instantiate {t_inst:.3f} s; " + ", ".join(f"{k} {v * 1e6:.1f} us" for k, v in res.items())
          + f" (best of 20 batches of {max(1, a.n // 20)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
