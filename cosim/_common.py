"""Shared helpers of the co-simulation masters: building the FMUs, reading the OSP system
file, the command line of a system run and the result CSV."""
from __future__ import annotations

import csv
import math
import shutil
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


def checked_system(p, osp_file: str | Path, t_end: float | None = None, option: str = "--t-end") -> dict:
    """The system of ``osp_file`` (:func:`read_osp`), once ``t_end`` (s; None: no run) is
    checked to be a whole number of its steps after its start; else the argparse parser
    ``p``'s error (exit 2), before any FMU is built."""
    try:
        osp = read_osp(osp_file)
    except (OSError, ET.ParseError, AttributeError) as exc:
        p.error(f"--osp {osp_file}: not a readable OspSystemStructure.xml ({exc})")
    if t_end is not None:
        try:
            if not t_end > osp["start"]:
                raise ValueError(f"the end time must be after the start, {osp['start']:g} s")
            n_steps(t_end - osp["start"], osp["step"])
        except ValueError as exc:
            p.error(f"{option} {t_end:g}: {exc}")
    return osp


def run_and_write(run, source: str | Path, t_end: float, out: str | Path, label: str) -> None:
    """``run(source, t_end)`` -> (names, rows), written to the CSV ``out`` (:func:`write_rows`),
    and a line with the simulated and the wall time, s."""
    wall = time.perf_counter()
    names, rows = run(source, t_end)
    wall = time.perf_counter() - wall
    write_rows(out, names, rows)
    print(f"{label}: {t_end:g} s simulated in {wall:.2f} s wall; wrote {out}")


def system_main(argv, description: str, run_system, default_out: str, label: str) -> int:
    """Command line shared by the system examples: build PSE.fmu + drives, run, write CSV."""
    import argparse
    import tempfile

    p = argparse.ArgumentParser(description=description)
    p.add_argument("--t-end", type=float, default=300.0, help="end time, s (default 300)")
    p.add_argument("--workdir", help="directory with PSE.fmu and ClimberDrive.fmu (built there if missing)")
    p.add_argument("--osp", default=str(OSP_FILE), help="system structure file (default: cosim/OspSystemStructure.xml)")
    p.add_argument("--out", default=default_out, help="result CSV")
    args = p.parse_args(argv)
    checked_system(p, args.osp, args.t_end)
    with tempfile.TemporaryDirectory(prefix="pse_system_") as tmp:
        run_and_write(run_system, build_system(args.workdir or tmp, osp_file=args.osp), args.t_end, args.out, label)
    return 0
