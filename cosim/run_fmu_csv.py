#!/usr/bin/env python
"""Run PSE.fmu with fmpy, climber speeds from a CSV file.

The CSV has a ``time`` column and one column per speed input, named as the FMU inputs
(``tether[j].climber[k].speed``, m/s, positive upward).  fmpy interpolates the inputs
linearly between rows and holds them over each communication step (repeat a time to
get a jump).  Inputs missing from the CSV keep their start values (the scenario's
speeds).

    python cosim/run_fmu_csv.py PSE.fmu cosim/speeds_C.csv --step 1 --out result.csv
    python cosim/run_fmu_csv.py --build C cosim/speeds_C.csv      # build PSE.fmu first

Writes the outputs in the FMI cross-check CSV layout.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_rows  # noqa: E402


def read_inputs(csv_path: str | Path) -> np.ndarray:
    """The CSV as the structured array that fmpy.simulate_fmu takes as ``input``."""
    from fmpy.util import read_csv

    return read_csv(str(csv_path))


def run(fmu: str | Path, csv_path: str | Path, step: float = 1.0, stop_time: float | None = None,
        start_values: dict | None = None, out: str | Path | None = None):
    """Simulate ``fmu`` with the inputs of ``csv_path``; returns fmpy's result array."""
    from fmpy import simulate_fmu

    inputs = read_inputs(csv_path)
    if stop_time is None:
        stop_time = float(inputs["time"][-1])
    result = simulate_fmu(str(fmu), start_time=0.0, stop_time=stop_time, step_size=step, output_interval=step,
                          input=inputs, start_values=start_values or {})
    if out is not None:
        names = [n for n in result.dtype.names if n != "time"]
        write_rows(out, names, [[float(r[n]) for n in result.dtype.names] for r in result])
    return result


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    p.add_argument("fmu", nargs="?", help="PSE.fmu (or use --build)")
    p.add_argument("csv", help="input CSV: time + tether[j].climber[k].speed columns")
    p.add_argument("--build", metavar="SCENARIO", help="build PSE.fmu from this preset/scenario first")
    p.add_argument("--step", type=float, default=1.0, help="communication step, s (default 1)")
    p.add_argument("--stop-time", type=float, help="end time, s (default: last time in the CSV)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="FMU start value; repeatable")
    p.add_argument("--out", default="results/pse_fmu_result.csv", help="result CSV")
    args = p.parse_args(argv)
    if args.fmu is None and not args.build:
        p.error("give PSE.fmu or --build SCENARIO")
    start = {}
    for s in args.set:
        k, eq, v = s.partition("=")
        if not (k and eq):
            p.error(f"--set {s}: expected NAME=VALUE")
        if v.lower() in ("true", "false"):
            start[k] = v.lower() == "true"
        else:
            try:
                start[k] = float(v)
            except ValueError:
                start[k] = v
    with tempfile.TemporaryDirectory(prefix="pse_fmu_") as tmp:
        fmu = args.fmu
        if args.build:
            from pse_fmu.build import build_fmu

            fmu = build_fmu(args.build, Path(tmp) / "PSE.fmu")
        wall = time.perf_counter()
        res = run(fmu, args.csv, args.step, args.stop_time, start, args.out)
        wall = time.perf_counter() - wall
    print(f"{res['time'][-1]:g} s simulated in {wall:.2f} s wall (communication step {args.step:g} s); "
          f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
