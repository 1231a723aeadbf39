"""The command line of the FMU package: ``pse fmu build``, ``build-drive`` and ``crosscheck``.

    pse fmu build [SCENARIO] [-o PSE.fmu] [--set section.key=value ...] [--model-name PSE]
                  [--fmi-version {2,3}] [--python PATH] [--bundle] [--in-process]
    pse fmu build-drive [-o ClimberDrive.fmu] [--fmi-version {2,3}] [--python PATH]
    pse fmu crosscheck [CASES] [--out DIR] [--t-end 200] [--step 10] [--fmi-version {2,3}]

(also ``python -m pse_fmu.cli fmu build ...``).  The builders are :mod:`pse_fmu.build`'s, the
reference runs :mod:`pse_fmu.reference`'s; this module imports both, neither imports it.
"""
from __future__ import annotations

import argparse
import sys

from .build import FMI_VERSIONS, build_drive_fmu, build_fmu, start_value


def _cmd_build(args) -> int:
    from pse_taichi import ScenarioError
    from pse_taichi.io import OutputPathError, check_output_path

    try:
        check_output_path(args.out, suffixes=(".fmu",))      # before the model is built
        fmu = build_fmu(args.scenario, args.out, overrides=list(args.set or []), model_name=args.model_name,
                        in_process=args.in_process, python=args.python, bundle=args.bundle,
                        fmi_version=args.fmi_version)
    except (ScenarioError, OutputPathError, ValueError, RuntimeError) as exc:
        print(f"pse fmu build: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {fmu}")
    schedule = start_value(fmu, "schedule")
    print(f'the climbers follow {"the speed inputs" if schedule == "inputs" else "the scenario schedules"} '
          f'(parameter schedule = "{schedule}"; "inputs" or "scenario")')
    return 0


def _cmd_build_drive(args) -> int:
    try:
        fmu = build_drive_fmu(args.out, python=args.python, fmi_version=args.fmi_version)
    except (ValueError, RuntimeError) as exc:
        print(f"pse fmu build-drive: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {fmu}")
    return 0


def _cmd_crosscheck(args) -> int:
    from pse_taichi import Scenario, ScenarioError

    from .reference import inputs_of, write_crosscheck

    import math

    for name, value in (("--t-end", args.t_end), ("--step", args.step)):
        if not (math.isfinite(value) and value > 0):
            print(f"pse fmu crosscheck: error: {name} {value:g}: must be a finite number of seconds > 0",
                  file=sys.stderr)
            return 2
    for case in args.cases:        # every case checked before any folder is written
        try:
            inputs_of(Scenario.load(case))
        except (ScenarioError, ValueError) as exc:
            print(f"pse fmu crosscheck: error: {case}: {exc}", file=sys.stderr)
            return 2
    bad = 0
    for case in args.cases:
        try:
            d, problems = write_crosscheck(case, args.out, args.t_end, args.step, args.fmi_version)
        except (ScenarioError, ValueError, RuntimeError) as exc:
            print(f"pse fmu crosscheck: error: {case}: {exc}", file=sys.stderr)
            return 2
        print(f"wrote {d}: " + ("fmpy cross-check validation passed" if not problems else "; ".join(problems)))
        bad += bool(problems)
    return 1 if bad else 0


def register(subparsers) -> argparse.ArgumentParser:
    """Add ``fmu build`` and ``fmu build-drive`` to an argparse sub-parsers object."""
    f = subparsers.add_parser("fmu", help="build the FMI 2.0 or 3.0 co-simulation FMU")
    fsub = f.add_subparsers(dest="fmu_command", required=True)
    b = fsub.add_parser("build", help="build PSE.fmu from a preset or scenario file")
    b.add_argument("scenario", nargs="?", default="C",
                   help="preset name or .toml file (default C: two tethers, one climber each, up/down)")
    b.add_argument("-o", "--out", default="PSE.fmu", help="FMU file to write (default PSE.fmu)")
    b.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE", help="override a scenario key; repeatable")
    b.add_argument("--model-name", default="PSE", help="model name / modelIdentifier (default PSE)")
    b.add_argument("--fmi-version", type=int, choices=FMI_VERSIONS, default=2,
                   help="FMI 2.0 or 3.0 co-simulation (default 2)")
    b.add_argument("--python", metavar="PATH",
                   help="the Python (with taichi, numpy, scipy, pythonfmu) the FMU's worker runs under "
                        "(default: this one)")
    b.add_argument("--bundle", action="store_true",
                   help="put a relocatable Python with the packages into the FMU (runs where no Python is installed; "
                        "a few hundred MB)")
    b.add_argument("--in-process", action="store_true",
                   help="PythonFMU's FMU instead: the model runs inside the host process (needs libpython there)")
    b.set_defaults(func=_cmd_build)
    x = fsub.add_parser("crosscheck", help="write PSE_<case>.fmu with its _in.csv, _ref.csv, _ref.opt and ReadMe "
                                          "in the FMI cross-check layout")
    x.add_argument("cases", nargs="*", default=["C", "D"], help="presets (default C D)")
    x.add_argument("--out", default="crosscheck", help="root folder (default crosscheck/)")
    x.add_argument("--t-end", type=float, default=200.0, help="stop time, s (default 200)")
    x.add_argument("--step", type=float, default=10.0, help="communication step, s (default 10)")
    x.add_argument("--fmi-version", type=int, choices=FMI_VERSIONS, default=2,
                   help="FMI 2.0 (<out>/2.0/cs/linux64/...) or 3.0 (<out>/3.0/cs/x86_64-linux/...) (default 2)")
    x.set_defaults(func=_cmd_crosscheck)
    d = fsub.add_parser("build-drive", help="build the example climber-drive FMU (speed profile with limits)")
    d.add_argument("-o", "--out", default="ClimberDrive.fmu", help="FMU file to write")
    d.add_argument("--fmi-version", type=int, choices=FMI_VERSIONS, default=2,
                   help="FMI 2.0 or 3.0 co-simulation (default 2)")
    d.add_argument("--python", metavar="PATH", help="the Python its worker runs under (default: this one)")
    d.set_defaults(func=_cmd_build_drive)
    return f


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="pse")
    register(p.add_subparsers(dest="command", required=True))
    args = p.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
