"""Start-up: where the time of a fresh process that builds a model goes, cold and warm.

    python benchmarks/startup.py                      # C and J, 3 alternating rounds
    python benchmarks/startup.py --fmu --dask         # also fmi2Instantiate and a Dask worker's first task
    python benchmarks/startup.py --json out.json

Each round runs, one after another (so that a change of the machine's speed falls on all
of them alike):

- ``bare``: ``python -c "import taichi as ti; ti.init(arch=ti.cpu)"``, the floor of any
  process that uses Taichi;
- ``pse run C --t-end 10``: the whole command, with its CSV;
- a probe per case (a subprocess: imports, ``ti.init``, ``simulate`` to 10 s) that splits
  the model's part into Taichi's Python front end (the kernels' AST turned into IR, per
  kernel), the first launch of each kernel (the offline cache's load and LLVM's code
  generation from it, or a whole compile when the cache misses) and the rest (mesh,
  equilibrium, the steps, the output rows).

The cache is a private directory (``TI_OFFLINE_CACHE_FILE_PATH``): empty for the cold
run, then kept; its new files after a run are the kernels compiled (cache misses).  The
probe times Taichi's ``Kernel.materialize`` and ``Kernel.launch_kernel`` (Taichi 1.7
internals, used here to measure only).

``--fmu`` builds PSE.fmu from C and times, in one host process (fmpy's low-level API),
fmi2Instantiate and the initialization of a first instance, of a second one while the
first lives, and of a third after both are freed.  ``--dask`` starts a two-worker
``LocalCluster`` through :class:`pse_taichi.analysis.runner.Runner` and times 8 short
members of C: each worker's first against its later ones.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

PROBE = r"""
import json, sys, time
t0 = time.perf_counter()
import numpy, scipy.sparse.linalg
import pse_taichi
from pse_taichi.core.runtime import init_taichi
from pse_taichi.scenario import Scenario
from pse_taichi.simulation import simulate
t1 = time.perf_counter()
init_taichi()
t2 = time.perf_counter()
from taichi.lang import kernel_impl
front, first, seen = {}, {}, set()
materialize, launch = kernel_impl.Kernel.materialize, kernel_impl.Kernel.launch_kernel
def name(k):
    return k.func.__module__.rsplit(".", 1)[-1] + "." + k.func.__qualname__.split(".")[0]
def timed_materialize(self, *a, **kw):
    t = time.perf_counter()
    out = materialize(self, *a, **kw)
    front[name(self)] = front.get(name(self), 0.0) + time.perf_counter() - t
    return out
def timed_launch(self, t_kernel, *a, **kw):
    t = time.perf_counter()
    out = launch(self, t_kernel, *a, **kw)
    if id(t_kernel) not in seen:
        seen.add(id(t_kernel))
        first[name(self)] = first.get(name(self), 0.0) + time.perf_counter() - t
    return out
kernel_impl.Kernel.materialize, kernel_impl.Kernel.launch_kernel = timed_materialize, timed_launch
t3 = time.perf_counter()
r = simulate(Scenario.load(sys.argv[1]), t_end=10.0)
t4 = time.perf_counter()
print(json.dumps({"import": t1 - t0, "init": t2 - t1, "model": t4 - t3, "front": front, "first_launch": first,
                  "status": r.status}))
"""

BARE = "import taichi as ti; ti.init(arch=ti.cpu)"


def _wall(cmd, env, cwd=None) -> tuple[float, str]:
    """(wall s, stdout) of a subprocess; run in a scratch folder by default, so that
    ``python -c`` imports pse_taichi from the environment (or PYTHONPATH: another
    revision's worktree), not from the checkout's folder."""
    t0 = time.perf_counter()
    if cwd is None:
        with tempfile.TemporaryDirectory() as scratch:
            return _wall(cmd, env, scratch)
    p = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=900)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError(f"{cmd[:3]} exit {p.returncode}: {p.stderr[-1500:]}")
    return wall, p.stdout


def _tic_files(cache: Path) -> set[str]:
    return {f.name for f in cache.rglob("*.tic")}


def probe(case: str, env, cache: Path) -> dict:
    before = _tic_files(cache)
    wall, out = _wall([sys.executable, "-c", PROBE, case], env)
    r = json.loads(out.strip().splitlines()[-1])
    r["process"] = wall
    r["compiled"] = len(_tic_files(cache) - before)   # kernels the cache missed
    r["kernels"] = len(r["first_launch"])
    r["front_total"] = sum(r["front"].values())
    r["jit_total"] = sum(r["first_launch"].values())
    r["rest"] = r["model"] - r["front_total"] - r["jit_total"]
    return r


def bench_processes(cases, rounds: int, echo=print) -> dict:
    env = dict(os.environ, TI_SKIP_VERSION_CHECK="ON")
    with tempfile.TemporaryDirectory(prefix="ticache-") as tmp, tempfile.TemporaryDirectory() as out:
        env["TI_OFFLINE_CACHE_FILE_PATH"] = tmp
        cache = Path(tmp)
        echo("[startup] cold: an empty private offline cache")
        cold = {case: probe(case, env, cache) for case in cases}
        runs = {"bare": [], "pse_run_C": [], **{case: [] for case in cases}}
        pse = [sys.executable, "-c", "import sys; from pse_taichi.cli import main; sys.exit(main())"]
        for k in range(rounds):
            echo(f"[startup] warm round {k + 1} of {rounds}")
            runs["bare"].append(_wall([sys.executable, "-c", BARE], env)[0])
            runs["pse_run_C"].append(_wall(pse + ["run", "C", "--t-end", "10", "--out", f"{out}/C.csv"], env)[0])
            for case in cases:
                runs[case].append(probe(case, env, cache))
    return {"cold": cold, "warm": runs}


def bench_fmu(echo=print) -> dict:
    """fmi2Instantiate + initialization of three instances of PSE.fmu in one host process."""
    env = dict(os.environ, TI_SKIP_VERSION_CHECK="ON")
    with tempfile.TemporaryDirectory() as tmp:
        fmu = Path(tmp) / "PSE.fmu"
        echo("[startup] building PSE.fmu from C")
        _wall([sys.executable, "-m", "pse_fmu.cli", "fmu", "build", "C", "-o", str(fmu)], env)
        host = r"""
import json, sys, time
from fmpy import read_model_description, extract
from fmpy.fmi2 import FMU2Slave
fmu = sys.argv[1]
md = read_model_description(fmu)
where = extract(fmu)
def start(name):
    s = FMU2Slave(guid=md.guid, unzipDirectory=where, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=name)
    t0 = time.perf_counter()
    s.instantiate()
    t1 = time.perf_counter()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    t2 = time.perf_counter()
    return s, {"instantiate": t1 - t0, "initialize": t2 - t1}
a, ra = start("first")
b, rb = start("second, the first alive")
a.terminate(); a.freeInstance(); b.terminate(); b.freeInstance()
c, rc = start("third, after both freed")
c.terminate(); c.freeInstance()
print(json.dumps({"first": ra, "second": rb, "third": rc}))
"""
        _wall_s, out = _wall([sys.executable, "-c", host, str(fmu)], env)
        return json.loads(out.strip().splitlines()[-1])


def _member(t_end: float) -> tuple[int, float]:
    from pse_taichi.scenario import Scenario
    from pse_taichi.simulation import simulate

    t0 = time.perf_counter()
    simulate(Scenario.load("C"), t_end=t_end)
    return os.getpid(), time.perf_counter() - t0


def bench_dask(echo=print) -> dict:
    """8 members of C (200 s each) on a two-worker LocalCluster: each worker's first
    member against its later ones, and the workers' warm-up at start."""
    sys.path.insert(0, str(HERE))
    from pse_taichi.analysis.runner import Runner

    t0 = time.perf_counter()
    with Runner(workers=2) as runner:
        started = time.perf_counter() - t0
        warm = runner.client.run(lambda dask_worker: getattr(dask_worker, "pse_warm_s", None))
        runner.client.upload_file(__file__)      # _member must be importable by the workers
        import startup as me
        got = runner.map(me._member, [200.0] * 8)
    by_pid: dict[int, list[float]] = {}
    for pid, wall in got:
        by_pid.setdefault(pid, []).append(wall)
    return {"cluster_start": started, "warm_up": list(warm.values()),
            "workers": [{"first": w[0], "later": w[1:]} for w in by_pid.values()]}


def report(res: dict, echo=print) -> None:
    warm, cold = res["processes"]["warm"], res["processes"]["cold"]
    bare = min(warm["bare"])
    run = min(warm["pse_run_C"])
    echo("")
    echo("Start-up of a process (s; warm: min and max of the rounds; the offline cache private)")
    hdr = (f"{'':28s} {'process':>13s} {'import':>6s} {'ti.init':>7s} {'front end':>9s} {'1st launch':>10s} "
           f"{'rest':>5s} {'kernels':>7s} {'compiled':>8s}")
    echo(hdr)
    echo("-" * len(hdr))
    echo(f"{'bare ti.init':28s} {bare:6.2f}-{max(warm['bare']):<6.2f}")
    echo(f"{'pse run C --t-end 10':28s} {run:6.2f}-{max(warm['pse_run_C']):<6.2f}   ratio to bare ti.init: "
         f"{run / bare:.2f} (min/min), {statistics.median(warm['pse_run_C']) / statistics.median(warm['bare']):.2f} "
         "(median/median)")

    def row(label, rs):
        best = min(rs, key=lambda r: r["process"])
        echo(f"{label:28s} {best['process']:6.2f}-{max(r['process'] for r in rs):<6.2f} {best['import']:6.2f} "
             f"{best['init']:7.2f} {best['front_total']:9.2f} {best['jit_total']:10.2f} {best['rest']:5.2f} "
             f"{best['kernels']:7d} {best['compiled']:8d}")
    for case, r in cold.items():
        row(f"{case} cold (empty cache)", [r])
    for case in cold:
        row(f"{case} warm", warm[case])
    case0 = next(iter(cold))
    best = min(warm[case0], key=lambda r: r["process"])
    parts = ", ".join(f"{k} {best['front'][k]:.2f} + {best['first_launch'].get(k, 0):.2f}" for k in best["front"])
    echo(f"  per kernel, {case0} warm (front end + 1st launch, s): {parts}")
    echo(f"  model build and 10 s of {case0} in a warm process / bare ti.init process: "
         f"{best['model'] / bare:.2f}; of which Taichi's front end and 1st launches "
         f"{(best['front_total'] + best['jit_total']) / best['model']:.0%}")
    if "fmu" in res:
        f = res["fmu"]
        echo("")
        echo("PSE.fmu in one host process (s): fmi2Instantiate, then setup + enter/exit initialization")
        for k in ("first", "second", "third"):
            echo(f"  {k:8s} instantiate {f[k]['instantiate']:6.2f}   initialize {f[k]['initialize']:6.2f}")
    if "dask" in res:
        d = res["dask"]
        echo("")
        echo(f"Dask LocalCluster of 2 workers: started in {d['cluster_start']:.2f} s, warm-up per worker "
             + ", ".join(f"{w:.2f}" for w in d["warm_up"] if w is not None) + " s")
        for k, w in enumerate(d["workers"]):
            later = statistics.median(w["later"]) if w["later"] else float("nan")
            echo(f"  worker {k + 1}: first member {w['first']:.3f} s, later ones (median of {len(w['later'])}) "
                 f"{later:.3f} s, ratio {w['first'] / later:.2f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", default="C,J", help="presets to probe (default C,J)")
    ap.add_argument("--rounds", type=int, default=3, help="warm rounds, alternating (default 3)")
    ap.add_argument("--fmu", action="store_true", help="also fmi2Instantiate in one host process")
    ap.add_argument("--dask", action="store_true", help="also a Dask worker's first member against later ones")
    ap.add_argument("--json", help="write the measurements to this file")
    args = ap.parse_args(argv)
    if args.rounds < 1:
        ap.error(f"--rounds must be at least 1, got {args.rounds}")
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    res = {"loadavg_start": os.getloadavg(), "processes": bench_processes(cases, args.rounds)}
    if args.fmu:
        res["fmu"] = bench_fmu()
    if args.dask:
        res["dask"] = bench_dask()
    res["loadavg_end"] = os.getloadavg()
    report(res)
    print(f"load average {tuple(round(x, 2) for x in res['loadavg_start'])} at start, "
          f"{tuple(round(x, 2) for x in res['loadavg_end'])} at end")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
