#!/usr/bin/env python
"""libcosim's own cost of a pair: one and two slaves of an FMU that only computes.

    python benchmarks/fmu_libcosim_own_pair.py [--step-us 600] [--steps 400] [--interleave 20] [--pool 2]

Busy.fmu (``benchmarks/fmu_busy/busy.c``, compiled here with gcc) does a fixed amount of
scalar arithmetic in doStep, in the thread that calls it: no worker process, socket or
model.  Its work per doStep is calibrated so that one doStep takes ``--step-us`` on the
machine at hand (choose it near PSE.fmu's time per step).  An execution of one
slave and one of two are stepped side by side in alternating blocks of ``--interleave``
steps, as ``fmu_parallel_libcosim.py --interleave`` steps PSE.fmu, and the ratio of
their sums is what libcosim's pool and the machine cost a pair of slaves that need no
process boundary.  Against it, ``fmu_parallel_libcosim.py`` shows what PSE.fmu's
workers add.  All slaves must end equal, bit for bit.  ``--pool N`` as there (default 2:
libcosim's own pool has one thread on a 2-core machine).
"""
from __future__ import annotations

import ctypes
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from fmu_common import environ_set  # noqa: E402
from fmu_parallel_libcosim import _rerun_with_pool, interleaved  # noqa: E402

HERE = Path(__file__).resolve().parent
MODEL_DESCRIPTION = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Busy" guid="{8c4e810f-3df3-4a00-8276-176fa3c9f000}"
  description="doStep: a fixed amount of arithmetic (benchmarks/fmu_busy/busy.c)" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="Busy" canHandleVariableCommunicationStepSize="true"/>
  <ModelVariables>
    <ScalarVariable name="x" valueReference="0" causality="output" variability="continuous" initial="exact">
      <Real start="1"/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure><Outputs><Unknown index="1"/></Outputs></ModelStructure>
</fmiModelDescription>
"""


def build_busy_fmu(out: Path) -> Path:
    """Compile busy.c against fmpy's FMI 2.0 headers into the FMU ``out``."""
    import fmpy

    if shutil.which("gcc") is None:
        raise RuntimeError("Busy.fmu is compiled with gcc, which is not on PATH")
    with tempfile.TemporaryDirectory(prefix="pse_busy_") as tmp:
        lib = Path(tmp) / "Busy.so"
        subprocess.run(["gcc", "-O2", "-shared", "-fPIC", "-I", str(Path(fmpy.__file__).parent / "c-code"),
                        str(HERE / "fmu_busy" / "busy.c"), "-o", str(lib)], check=True)
        with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", MODEL_DESCRIPTION)
            z.write(lib, "binaries/linux64/Busy.so")
    return out


def iterations_for(fmu: Path, step_us: float) -> int:
    """The $PSE_BUSY_ITERATIONS that make one doStep take ``step_us`` here now (the median
    of 21 doSteps of a trial count, scaled)."""
    with tempfile.TemporaryDirectory(prefix="pse_busy_") as tmp:
        with zipfile.ZipFile(fmu) as z:
            z.extract("binaries/linux64/Busy.so", tmp)
        lib = ctypes.CDLL(str(Path(tmp) / "binaries" / "linux64" / "Busy.so"))
        lib.fmi2Instantiate.restype = ctypes.c_void_p
        lib.fmi2DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
        lib.fmi2FreeInstance.argtypes = [ctypes.c_void_p]
        trial = 100_000
        with environ_set("PSE_BUSY_ITERATIONS", str(trial)):
            c = lib.fmi2Instantiate(b"calibrate", 1, b"", b"", None, 0, 0)
        walls = []
        for _ in range(21):
            w = time.perf_counter()
            lib.fmi2DoStep(c, 0.0, 1.0, 1)
            walls.append(time.perf_counter() - w)
        lib.fmi2FreeInstance(c)
    return max(1, round(trial * step_us * 1e-6 / statistics.median(walls)))


def own_pair(fmu: Path, iterations: int, steps: int, block: int) -> dict:
    """One Busy slave and two, stepped ``steps`` times (the first untimed) in alternating
    blocks: ``fmu_parallel_libcosim.interleaved`` of Busy.fmu, with its output x."""
    with environ_set("PSE_BUSY_ITERATIONS", str(iterations)):   # read by each fmi2Instantiate
        return interleaved(fmu, float(steps), 1.0, block, None, variable="x")


def main(argv=None) -> int:
    import argparse

    p = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    p.add_argument("--step-us", type=float, default=600.0, help="wall time of one doStep, us (calibrated here)")
    p.add_argument("--steps", type=int, default=400)
    p.add_argument("--interleave", type=int, default=20, metavar="K", help="steps per alternating block")
    p.add_argument("--pool", type=int, default=2, metavar="N", help="threads of libcosim's pool")
    a = p.parse_args(argv)
    if min(a.steps - 1, a.interleave, a.pool) < 1 or a.step_us <= 0:
        p.error("--steps must be at least 2, --interleave and --pool at least 1, --step-us positive")
    if os.environ.get("PSE_HW_CONCURRENCY") != str(a.pool + 1):
        _rerun_with_pool(a.pool)
    with tempfile.TemporaryDirectory(prefix="pse_busy_") as tmp:
        fmu = build_busy_fmu(Path(tmp) / "Busy.fmu")
        n = iterations_for(fmu, a.step_us)
        r = own_pair(fmu, n, a.steps, a.interleave)
    x1 = r["finals"][1][0]
    assert r["finals"] == {1: [x1], 2: [x1, x1]}, r["finals"]   # the same arithmetic in every slave
    print(f"libcosim, Busy.fmu ({n} iterations per doStep, calibrated to {a.step_us:g} us), {a.steps} steps, "
          f"one slave and two side by side in {r['blocks']} alternating blocks of {a.interleave}; wall s")
    print(f"one slave {r['one']:.3f} ({r['one'] / (a.steps - 1) * 1e6:.0f} us per step)  two slaves {r['two']:.3f}  "
          f"ratio {r['ratio']:.3f}  (block ratio: median {r['block_median']:.3f}, "
          f"quartiles {r['block_q1']:.3f}-{r['block_q3']:.3f})")
    print(f"libcosim's thread pool: {a.pool} thread(s) (hardware_concurrency preloaded); "
          f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} CPUs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
