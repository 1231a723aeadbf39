"""Peak memory and wall time of the initial equilibrium against the mesh size: the data
behind the estimate and the limit in pse_taichi/core/equilibrium.py.

    python benchmarks/equilibrium_size.py 500 1000 2000 4000     # elements per tether

Each size runs in a process of its own (case C, remeshing on, both climbers at rest at
mid-tether; the size check is lifted for the measurement), and prints the node count,
the wall time of ``Simulation(...)`` (the equilibrium and the kernels' start) and the
process's peak resident memory above what it held before.
"""
from __future__ import annotations

import os
import subprocess
import sys

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")

CHILD = """
import resource, sys, time, warnings
warnings.simplefilter("ignore")
import pse_taichi.core.equilibrium as eq
eq.MEMORY_LIMIT = float("inf")
eq._available_memory = lambda: float("inf")
from pse_taichi import Scenario, Simulation
n = int(sys.argv[1])
mid = {f"climber.{i}.{k}": 500e3 for i in (1, 2) for k in ("start", "stop")}
sc = Scenario.load("C").with_overrides({"tether.elements": n, "mesh.remesh": True, **mid,
                                        "climber.1.speed": 0.0, "climber.2.speed": 0.0})
r0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t0 = time.perf_counter()
sim = Simulation(sc)
wall = time.perf_counter() - t0
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(f"{n:6d} elements/tether  {sim.mesh.n_nodes:6d} nodes  {wall:7.1f} s  {(peak - r0) / 1024:7.0f} MB "
      f"(estimate {eq.memory_estimate(sim.mesh.n_nodes) / 2**20:7.0f} MB, {eq.time_estimate(sim.mesh.n_nodes):6.1f} s)")
"""


def main(argv=None) -> int:
    sizes = [int(x) for x in (argv if argv is not None else sys.argv[1:])] or [500, 1000, 2000, 4000]
    for n in sizes:
        r = subprocess.run([sys.executable, "-c", CHILD, str(n)], capture_output=True, text=True)
        print(r.stdout.strip() or r.stderr.strip().splitlines()[-1], flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
