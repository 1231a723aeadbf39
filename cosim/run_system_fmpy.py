#!/usr/bin/env python
"""System-level co-simulation with fmpy's low-level API (FMU2Slave): PSE.fmu + ClimberDrive.fmu.

The system (FMUs, initial values, connections) is read from the same
``OspSystemStructure.xml`` that libcosim runs (``run_libcosim.py``), and stepped the same
way as libcosim's fixed-step algorithm: in initialization mode the connected outputs
are copied to the inputs; then at every communication point all FMUs do one step
(Jacobi) and the outputs are copied to the connected inputs.

    python cosim/run_system_fmpy.py [--t-end 300] [--workdir DIR] [--out results/system_fmpy.csv]

Without ``--workdir`` the FMUs are built (preset C) into a temporary directory.
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import n_steps, read_osp, system_main  # noqa: E402


def _vr_type(md):
    return {v.name: (v.valueReference, v.type) for v in md.modelVariables}


def _set(fmu, vrt, name, value):
    vr, kind = vrt[name]
    {"Real": fmu.setReal, "Integer": fmu.setInteger, "Boolean": fmu.setBoolean,
     "String": fmu.setString}[kind]([vr], [value])


def _get(fmu, vrt, name):
    vr, kind = vrt[name]
    return {"Real": fmu.getReal, "Integer": fmu.getInteger, "Boolean": fmu.getBoolean,
            "String": fmu.getString}[kind]([vr])[0]


def run_system(osp_file: str | Path, t_end: float, record: list[tuple[str, str]] | None = None):
    """Run the system of ``osp_file`` to ``t_end``.  Returns (names, rows) with rows
    [time, value of each (simulator, variable) in ``record``] at every communication point
    (default: every output of every FMU)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    osp = read_osp(osp_file)
    t0, h = osp["start"], osp["step"]
    units = {}
    dirs = []
    try:
        for name, s in osp["simulators"].items():
            md = read_model_description(str(s["source"]))
            d = extract(str(s["source"]))
            dirs.append(d)
            fmu = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
                            instanceName=name)
            fmu.instantiate()
            units[name] = (fmu, md, _vr_type(md))
        if record is None:
            record = [(n, v.name) for n, (_f, md, _t) in units.items() for v in md.modelVariables
                      if v.causality == "output"]
        for name, s in osp["simulators"].items():
            fmu, _md, vrt = units[name]
            for var, (_kind, value) in s["initial"].items():
                _set(fmu, vrt, var, value)
            fmu.setupExperiment(startTime=t0)
            fmu.enterInitializationMode()

        def transfer():
            vals = [_get(units[a][0], units[a][2], av) for a, av, _b, _bv in osp["connections"]]
            for (_a, _av, b, bv), v in zip(osp["connections"], vals):
                _set(units[b][0], units[b][2], bv, v)

        transfer()
        for fmu, _md, _vrt in units.values():
            fmu.exitInitializationMode()

        # one getReal/getBoolean/... call per FMU and type per sample
        groups = {}
        for pos, (s, v) in enumerate(record):
            vr, kind = units[s][2][v]
            groups.setdefault((s, kind), []).append((pos, vr))

        def sample(t):
            row = [0.0] * len(record)
            for (s, kind), items in groups.items():
                fmu = units[s][0]
                get = {"Real": fmu.getReal, "Integer": fmu.getInteger, "Boolean": fmu.getBoolean}[kind]
                for (pos, _vr), val in zip(items, get([vr for _p, vr in items])):
                    row[pos] = float(val)
            return [t] + row

        rows = [sample(t0)]
        for n in range(n_steps(t_end - t0, h)):
            t = t0 + n * h
            for fmu, _md, _vrt in units.values():
                fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
            transfer()
            rows.append(sample(t0 + (n + 1) * h))
        for fmu, _md, _vrt in units.values():
            fmu.terminate()
    finally:
        for fmu, _md, _vrt in units.values():
            fmu.freeInstance()
        import shutil

        for d in dirs:
            shutil.rmtree(d, ignore_errors=True)
    return [f"{s}.{v}" for s, v in record], rows


def main(argv=None) -> int:
    return system_main(argv, __doc__.splitlines()[1], run_system, "results/system_fmpy.csv", "fmpy FMU2Slave master")


if __name__ == "__main__":
    sys.exit(main())
