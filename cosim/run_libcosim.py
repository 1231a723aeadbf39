#!/usr/bin/env python
"""System-level co-simulation with libcosim (Open Simulation Platform, pip ``libcosimpy``).

Runs ``OspSystemStructure.xml`` (PSE.fmu + two ClimberDrive.fmu) with libcosim's
fixed-step algorithm.  libcosim instantiates the FMUs on the calling thread and calls
doStep from its worker threads (PSE.fmu compiles its Taichi kernels when instantiated).

    python cosim/run_libcosim.py [--t-end 300] [--workdir DIR] [--out results/system_libcosim.csv]

Without ``--workdir`` the FMUs are built (preset C) into a temporary directory.
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import n_steps, read_osp, system_main  # noqa: E402


def run_system(osp_file: str | Path, t_end: float, record: list[tuple[str, str]] | None = None,
               log_level: str = "WARNING"):
    """Run the system with libcosim.  Returns (names, rows) like run_system_fmpy.run_system,
    but from the first communication point after the start (rows at t0 + h, t0 + 2h, ...)."""
    from libcosimpy.CosimEnums import CosimVariableCausality, CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(getattr(CosimLogLevel, log_level))
    osp = read_osp(osp_file)
    t0, h = osp["start"], osp["step"]
    ex = CosimExecution.from_osp_config_file(str(osp_file))
    try:
        obs = CosimObserver.create_last_value()
        ex.add_observer(obs)
        index, variables = {}, {}
        for name in osp["simulators"]:
            i = ex.slave_index_from_instance_name(name)
            index[name] = i
            variables[name] = {v.name.decode(): v for v in ex.slave_variables(i)}
        if record is None:
            record = [(s, n) for s in osp["simulators"] for n, v in variables[s].items()
                      if v.causality == CosimVariableCausality.OUTPUT.value]

        def sample(t):
            row = [t]
            for s, n in record:
                v = variables[s][n]
                if v.type == CosimVariableType.REAL.value:
                    row.append(obs.last_real_values(index[s], [v.reference])[0])
                elif v.type == CosimVariableType.BOOLEAN.value:
                    row.append(float(obs.last_boolean_values(index[s], [v.reference])[0]))
                else:
                    row.append(float(obs.last_integer_values(index[s], [v.reference])[0]))
            return row

        rows = []
        for n in range(n_steps(t_end - t0, h)):
            if not ex.step():
                raise RuntimeError(f"libcosim step {n} failed: {ex.status()}")
            rows.append(sample(t0 + (n + 1) * h))   # the first sample is after the first step
    finally:
        del ex   # frees the FMU instances now, not at interpreter exit
    return [f"{s}.{v}" for s, v in record], rows


def main(argv=None) -> int:
    return system_main(argv, __doc__.splitlines()[1], run_system, "results/system_libcosim.csv", "libcosim fixed-step")


if __name__ == "__main__":
    sys.exit(main())
