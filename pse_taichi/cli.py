"""Command line: ``pse run``, ``pse cases`` (and the sub-commands registered below)."""
from __future__ import annotations

import argparse
import math
import sys
import time
import warnings
from pathlib import Path

EXIT_OK, EXIT_USAGE, EXIT_FAILED = 0, 2, 3


def _progress(total: float, enabled: bool):
    """A tqdm bar in simulated seconds with the speed (simulated s per wall s), or None."""
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="s", unit_scale=False, dynamic_ncols=True,
                bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} s simulated [{elapsed}<{remaining}{postfix}]")


def cmd_run(args) -> int:
    from .io import write_result
    from .scenario import Scenario, ScenarioError
    from .simulation import simulate

    try:
        sc = Scenario.load(args.scenario)
        over = list(args.set or [])
        for flag, key in ((args.t_end, "solver.t_end"), (args.dt, "solver.dt"),
                          (args.output_interval, "solver.output_interval")):
            if flag is not None:
                over.append(f"{key}={flag!r}")
        sc = sc.with_overrides(over)
        for out in args.out:
            if Path(out).suffix.lower() not in (".csv", ".npz"):
                raise ScenarioError(f"--out {out}: must end in .csv or .npz")
    except ScenarioError as exc:
        print(f"pse run: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    t_end = sc.data["solver"]["t_end"]
    show = sys.stderr.isatty() if args.progress is None else args.progress
    bar = _progress(t_end, show)
    wall0 = time.perf_counter()

    def on_output(sim):
        if bar is not None:
            bar.update(sim.t - bar.n)
            el = time.perf_counter() - wall0
            bar.set_postfix_str(f"{sim.t / el if el > 0 else 0:.0f}x real time, {sim.stats['steps']} steps")

    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", RuntimeWarning)
            result = simulate(sc, callback=on_output)
    except ScenarioError as exc:
        if bar is not None:
            bar.close()
        print(f"pse run: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if bar is not None:
        bar.close()
    for w in caught:  # after the bar, as one line each
        print(f"pse run: warning: {w.message}", file=sys.stderr)
    for out in args.out:
        write_result(result, out)
    if args.plot:
        from .plotting import plot_result

        compare = None
        if args.compare:
            csc = Scenario.load(args.compare).with_overrides(over)
            compare = simulate(csc)
            print(f"compare run {csc.name}: {compare.status} — {compare.message}")
        for f in plot_result(result, args.plot, compare=compare, label=sc.name,
                             compare_label=compare.scenario.name if compare else None):
            print(f"wrote {f}")
    st = result.stats
    c = result.first_contact()
    print(f"{sc.name}: {result.status} — {result.message}; simulated {st['simulated_time']:.1f} s in "
          f"{st['wall_time']:.2f} s wall ({st['simulated_time'] / max(st['wall_time'], 1e-9):.0f}x real time), "
          f"{st['steps']} steps, {st['newton_iterations'] / max(st['steps'], 1):.2f} Newton it/step"
          + (f"; first contact at t = {c.time:.1f} s" if c else "")
          + (f"; energy balance {100 * st['energy_imbalance']:.3g} %" if math.isfinite(st["energy_imbalance"]) else "")
          + "".join(f"; wrote {o}" for o in args.out))
    return EXIT_OK if result.status != "failed" else EXIT_FAILED


def cmd_cases(_args) -> int:
    from .scenario import list_cases

    for name, desc in list_cases().items():
        print(f"{name:8s} {desc}")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pse", description="Partial space elevator simulator (NPFEM-ALE, Taichi).")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="simulate a preset or a scenario TOML file")
    r.add_argument("scenario", help="preset name (see 'pse cases') or path to a .toml file")
    r.add_argument("--t-end", type=float, help="end time, s")
    r.add_argument("--dt", type=float, help="internal time step, s")
    r.add_argument("--output-interval", type=float, help="time between output rows, s")
    r.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="override a scenario key (climber.N.key for the N-th [[climber]]); repeatable")
    r.add_argument("--out", action="append", required=True, metavar="FILE.csv|FILE.npz",
                   help="result file; repeatable")
    r.add_argument("--plot", metavar="DIR", help="write PNG figures into DIR")
    r.add_argument("--compare", metavar="CASE_OR_FILE",
                   help="with --plot: also run this scenario (same --set/--t-end/--dt) and draw it dashed")
    r.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar (default: when stderr is a terminal)")
    r.set_defaults(func=cmd_run)
    c = sub.add_parser("cases", help="list the preset scenarios")
    c.set_defaults(func=cmd_cases)
    from pse_fmu.build import register as register_fmu  # the FMU builder (fmu/ in the repo)

    from . import studies

    studies.register(sub)
    register_fmu(sub)
    _register_sweep(sub)
    return p


def _register_sweep(sub) -> None:
    """``pse sweep`` (pse_taichi.analysis.sweep; Dask is imported only when it runs)."""
    from .analysis.sweep import register

    register(sub)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
