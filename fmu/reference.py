"""Reference results for the fmpy regression tests, in the FMI cross-check layout.

    python -m pse_fmu.reference [--out tests/data/fmu] [--t-end 200] [--step 10] C D

writes ``<out>/2.0/cs/linux64/pse_taichi/<version>/PSE_<case>/`` with (``pse fmu crosscheck``
also puts ``PSE_<case>.fmu`` there, see :func:`write_crosscheck`; for the FMI 3.0 FMU the
folder is ``<out>/3.0/cs/x86_64-linux/...``, the platform as FMI 3.0 names it)
``PSE_<case>_ref.csv`` (outputs of the direct Python API run, ``pse_taichi.simulate``),
``PSE_<case>_in.csv`` (the climber speeds of the scenario as inputs) and
``PSE_<case>_ref.opt`` (StartTime, StopTime, StepSize, RelTol).  The FMU built with
``build_fmu(case, "PSE_<case>.fmu", model_name="PSE_<case>")`` and run by
``fmpy.simulate_fmu`` with these inputs and step must reproduce the reference.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

# a reference's own tolerance: two roundings of a 200 s run differ by up to 5.7e-8 of a
# signal's largest magnitude (docs/fmu.md, references)
REL_TOL = 1e-6
TOOL = "pse_taichi"


# the cross-check repository's folders per FMI version: the version and the platform
# (FMI 2.0's "linux64", FMI 3.0's platform tuple "x86_64-linux")
LAYOUT = {2: ("2.0", "linux64"), 3: ("3.0", "x86_64-linux")}


def model_dir(root: str | Path, case: str, fmi_version: int = 2) -> Path:
    """``<root>/<FMI version>/cs/<platform>/pse_taichi/<version>/PSE_<case>``: the folder
    of one model in the cross-check layout, for ``fmi_version`` 2 or 3."""
    import pse_taichi

    if fmi_version not in LAYOUT:
        raise ValueError(f"FMI version {fmi_version!r}: must be 2 or 3")
    version, platform = LAYOUT[fmi_version]
    return Path(root) / version / "cs" / platform / TOOL / pse_taichi.__version__ / f"PSE_{case}"


def inputs_of(scenario) -> dict[str, float]:
    """Speed input name -> the scenario's speed (climbers numbered from the top per tether)."""
    from pse_taichi import outputs

    climbers = scenario.climbers()
    for c in climbers:
        if c.delay != 0:
            raise ValueError(f"climber {c.index + 1} has a start delay: a constant input cannot reproduce it")
    numbering = outputs.climber_numbering([c.tether for c in climbers], [c.start for c in climbers])
    named = sorted(zip(numbering, climbers), key=lambda x: x[0])
    return {outputs.name("speed", j, climber=k): c.speed for (j, k), c in named}


def write_reference(case: str, root: str | Path, t_end: float = 200.0, step: float = 10.0,
                    fmi_version: int = 2) -> Path:
    """Write the reference files of preset ``case`` (``t_end`` and ``step`` in s) into its
    :func:`model_dir` for ``fmi_version``; returns that folder."""
    from pse_taichi import Scenario, simulate
    from pse_taichi.io import write_csv

    d = model_dir(root, case, fmi_version)
    sc = Scenario.load(case)
    ins = inputs_of(sc)          # before anything is written: a start delay is refused
    d.mkdir(parents=True, exist_ok=True)
    res = simulate(sc, t_end=t_end, output_interval=step)
    if res.status != "completed":
        raise RuntimeError(f"case {case}: {res.message}")
    write_csv(res, d / f"PSE_{case}_ref.csv")
    with (d / f"PSE_{case}_in.csv").open("w") as f:
        f.write(",".join(f'"{n}"' for n in ["time", *ins]) + "\n")
        for t in (0.0, t_end):
            f.write(",".join(repr(float(x)) for x in [t, *ins.values()]) + "\n")
    (d / f"PSE_{case}_ref.opt").write_text(
        f"StartTime, 0.0\nStopTime, {t_end!r}\nStepSize, {step!r}\nRelTol, {REL_TOL!r}\n")
    (d / "ReadMe.txt").write_text(
        f"PSE_{case}: pse_taichi preset {case} (paper case {case}), {t_end:g} s, communication step {step:g} s.\n"
        f"Reference from the direct Python API (pse_taichi.simulate); regenerate with\n"
        f"    python -m pse_fmu.reference --t-end {t_end:g} --step {step:g} {case}\n")
    return d


def write_crosscheck(case: str, root: str | Path, t_end: float = 200.0, step: float = 10.0,
                     fmi_version: int = 2) -> tuple[Path, list[str]]:
    """The reference files of :func:`write_reference` and ``PSE_<case>.fmu`` (FMI
    ``fmi_version``, 2 or 3) next to them: a model folder as the FMI cross-check
    repository asks of exporters.  ``t_end`` and ``step`` in s.  Returns the folder and
    the problems fmpy's cross-check validator finds (none expected)."""
    from fmpy.cross_check.validate_vendor_repo import validate_test_fmu

    from .build import build_fmu

    d = write_reference(case, root, t_end, step, fmi_version)
    build_fmu(case, d / f"PSE_{case}.fmu", model_name=f"PSE_{case}", fmi_version=fmi_version)
    return d, validate_test_fmu(str(d))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description="write the FMU reference results (FMI cross-check layout)")
    p.add_argument("cases", nargs="*", default=["C", "D"])
    p.add_argument("--out", default="tests/data/fmu")
    p.add_argument("--t-end", type=float, default=200.0)
    p.add_argument("--step", type=float, default=10.0)
    a = p.parse_args(argv)
    for c in a.cases:
        print(f"wrote {write_reference(c, a.out, a.t_end, a.step)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
