#!/usr/bin/env python
"""Wall time of two PSE.fmu slaves against one, stepped by libcosim, in one run.

    python cosim/bench_parallel_libcosim.py [--fmu PSE.fmu] [--t-end 2000] [--step 10] [--repeat 3]

libcosim's fixed-step algorithm calls each slave's doStep from its worker threads; with
the out-of-process PSE.fmu each slave is a worker process of its own, so two slaves can
use two cores.  For one and for two slaves (same parameters) it times ``execution.step``
over ``t_end`` (after a first, untimed step that initializes the slaves), best of
``--repeat`` interleaved runs, and checks that the two slaves end where the single one
does.  Prints the times and the ratio pair / one.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path


def run(fmu: Path, n: int, t_end: float, step: float) -> tuple[float, list[float]]:
    """Wall time (s) of libcosim stepping ``n`` slaves to t_end; their final tether[1].alpha[1]."""
    from fmpy import read_model_description
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.ERROR)
    vr = {v.name: v.valueReference for v in read_model_description(str(fmu)).modelVariables}["tether[1].alpha[1]"]
    ex = CosimExecution.from_step_size(int(round(step * 1e9)))
    try:
        idx = [ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmu), instance_name=f"pse{i}")) for i in range(n)]
        obs = CosimObserver.create_last_value()
        ex.add_observer(obs)
        if not ex.step(1):
            raise RuntimeError(f"libcosim: first step failed: {ex.status()}")
        steps = int(round(t_end / step)) - 1
        w = time.perf_counter()
        if not ex.step(steps):
            raise RuntimeError(f"libcosim: stepping failed: {ex.status()}")
        wall = time.perf_counter() - w
        return wall, [obs.last_real_values(i, [vr])[0] for i in idx]
    finally:
        del ex


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    p.add_argument("--fmu", help="PSE.fmu (default: build one from preset C)")
    p.add_argument("--t-end", type=float, default=2000.0)
    p.add_argument("--step", type=float, default=10.0)
    p.add_argument("--repeat", type=int, default=3)
    a = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="pse_par_") as tmp:
        fmu = a.fmu
        if fmu is None:
            from pse_fmu.build import build_fmu

            fmu = build_fmu("C", Path(tmp) / "PSE.fmu")
        best = {1: 1e9, 2: 1e9}
        finals = {}
        for _ in range(a.repeat):
            for n in (1, 2):
                wall, vals = run(Path(fmu), n, a.t_end, a.step)
                best[n] = min(best[n], wall)
                finals[n] = vals
    assert finals[2] == finals[1] * 2, finals   # both slaves end where the single one does
    print(f"libcosim, PSE.fmu (preset C), {a.t_end:g} s in steps of {a.step:g} s; wall s, best of {a.repeat}")
    print(f"one slave {best[1]:.3f}  two slaves {best[2]:.3f}  ratio {best[2] / best[1]:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
