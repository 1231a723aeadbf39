"""Shared helpers of the co-simulation examples: building the FMUs, the OSP system file, CSV."""
from __future__ import annotations

import contextlib
import csv
import math
import os
import shutil
import statistics
import time
from pathlib import Path
from xml.etree import ElementTree as ET

HERE = Path(__file__).resolve().parent
OSP_FILE = HERE / "OspSystemStructure.xml"
NS = {"osp": "http://opensimulationplatform.com/MSMI/OSPSystemStructure"}


def build_system(workdir: str | Path, scenario: str = "C", osp_file: str | Path = OSP_FILE) -> Path:
    """Build PSE.fmu (from ``scenario``) and ClimberDrive.fmu into workdir, next to a copy of
    the OSP system file.  Returns the path of that copy."""
    from pse_fmu.build import build_drive_fmu, build_fmu

    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    if not (workdir / "PSE.fmu").is_file():
        build_fmu(scenario, workdir / "PSE.fmu")
    if not (workdir / "ClimberDrive.fmu").is_file():
        build_drive_fmu(workdir / "ClimberDrive.fmu")
    dest = workdir / Path(osp_file).name
    if Path(osp_file).resolve() != dest.resolve():
        shutil.copy2(osp_file, dest)
    return dest


def read_osp(osp_file: str | Path) -> dict:
    """The parts of an OspSystemStructure.xml the fmpy master needs.

    Returns {"start": s, "step": s, "simulators": {name: {"source": path, "initial": {var: (type, value)}}},
    "connections": [(src_sim, src_var, dst_sim, dst_var)]}.
    """
    osp_file = Path(osp_file)
    root = ET.parse(osp_file).getroot()

    def text(tag, default):
        e = root.find(f"osp:{tag}", NS)
        return float(e.text) if e is not None else default

    sims = {}
    for s in root.find("osp:Simulators", NS).findall("osp:Simulator", NS):
        init = {}
        iv = s.find("osp:InitialValues", NS)
        for v in (iv.findall("osp:InitialValue", NS) if iv is not None else []):
            val = v[0]
            kind = val.tag.split("}")[-1]
            raw = val.get("value")
            init[v.get("variable")] = (kind, {"Real": float, "Integer": int, "String": str,
                                              "Boolean": lambda x: x.lower() in ("true", "1")}[kind](raw))
        sims[s.get("name")] = {"source": (osp_file.parent / s.get("source")).resolve(), "initial": init,
                               "step": float(s.get("stepSize")) if s.get("stepSize") else None}
    conns = []
    for c in root.find("osp:Connections", NS).findall("osp:VariableConnection", NS):
        a, b = c.findall("osp:Variable", NS)
        conns.append((a.get("simulator"), a.get("name"), b.get("simulator"), b.get("name")))
    return {"start": text("StartTime", 0.0), "step": text("BaseStepSize", 1.0), "simulators": sims,
            "connections": conns}


def write_rows(path: str | Path, names: list[str], rows: list[list[float]]) -> Path:
    """CSV in the FMI cross-check layout: quoted header, ``time`` first."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.writer(f, quoting=csv.QUOTE_NONNUMERIC)
        w.writerow(["time", *names])
        for r in rows:
            w.writerow([float(x) for x in r])
    return path


def n_steps(t_end: float, step: float) -> int:
    n = int(math.floor(t_end / step + 1e-9))
    if n * step < t_end - 1e-9 * step:
        raise ValueError(f"t_end {t_end} is not a multiple of the step {step}")
    return n


def system_main(argv, description: str, run_system, default_out: str, label: str) -> int:
    """Command line shared by the system examples: build PSE.fmu + drives, run, write CSV."""
    import argparse
    import tempfile
    import time

    p = argparse.ArgumentParser(description=description)
    p.add_argument("--t-end", type=float, default=300.0, help="end time, s (default 300)")
    p.add_argument("--workdir", help="directory with PSE.fmu and ClimberDrive.fmu (built there if missing)")
    p.add_argument("--osp", default=str(OSP_FILE), help="system structure file (default: cosim/OspSystemStructure.xml)")
    p.add_argument("--out", default=default_out, help="result CSV")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="pse_system_") as tmp:
        osp = build_system(args.workdir or tmp, osp_file=args.osp)
        wall = time.perf_counter()
        names, rows = run_system(osp, args.t_end)
        wall = time.perf_counter() - wall
    write_rows(args.out, names, rows)
    print(f"{label}: {args.t_end:g} s simulated in {wall:.2f} s wall; wrote {args.out}")
    return 0


@contextlib.contextmanager
def environ_set(name: str, value: str):
    """``os.environ[name]`` = value while the block runs; then as it was before."""
    old = os.environ.get(name)
    os.environ[name] = value
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = old


@contextlib.contextmanager
def worker_trace(trace: str | Path | None):
    """``PSE_FMU_TRACE`` = trace while the block runs: PSE.fmu's workers started in it
    (fmi2Instantiate) append "pid op start end" per call to that file; None: no trace."""
    if trace is None:
        yield
        return
    with environ_set("PSE_FMU_TRACE", str(trace)):   # the workers inherit it
        yield


def alternating_blocks(sides: dict, k0: int, n: int, block: int) -> dict[object, list[float]]:
    """Steps k0..n-1 in blocks of ``block``, each block made by every side in turn: in the
    order of ``sides`` for the even blocks, the reverse for the odd ones, so that no side
    always goes first.  ``sides`` maps a name to a call (k, k1) -> wall s of steps
    k..k1-1.  Each side's block times, s, in order."""
    times = {name: [] for name in sides}
    k, j = k0, 0
    while k < n:
        k1 = min(n, k + block)
        for name in (sides if j % 2 == 0 else reversed(sides)):
            times[name].append(sides[name](k, k1))
        k, j = k1, j + 1
    return times


def quartiles(ratios: list[float]) -> list[float]:
    """The first quartile, median and third quartile of per-block ratios (the one ratio
    thrice where there is one block)."""
    return statistics.quantiles(ratios, n=4) if len(ratios) > 1 else [ratios[0]] * 3


def initialized_slave(fmu: str | Path, instance_name: str):
    """An FMU instance through fmpy, instantiated and initialized: (model description,
    FMU2Slave, wall time of fmi2Instantiate in s)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu))
    f = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)), modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=instance_name)
    w = time.perf_counter()
    f.instantiate()
    t_inst = time.perf_counter() - w
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    return md, f, t_inst


def time_per_call(call, n: int, batches: int = 20) -> float:
    """Time of one ``call()``, s: the best of ``batches`` batches of n / batches calls, after
    one untimed call (on a shared machine some wake-ups wait for a CPU)."""
    call()
    k, best = max(1, n // batches), math.inf
    for _ in range(batches):
        w = time.perf_counter()
        for _ in range(k):
            call()
        best = min(best, (time.perf_counter() - w) / k)
    return best
