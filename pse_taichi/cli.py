"""Command line: ``pse run``, ``pse cases``, ``pse study ...``, ``pse design`` and, where the FMU package
is installed, ``pse fmu ...``.

This module owns all argument parsing; the library functions it calls print nothing of
their own.  Everything heavy (Taichi, SciPy, matplotlib) is imported inside the command
that needs it, so ``pse --help`` and ``pse cases`` answer at once.
"""
from __future__ import annotations

import argparse
import contextlib
import math
import os
import signal
import sys
import threading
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


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the run is (a KeyboardInterrupt, so that the run's files are
    marked ``interrupted`` as for Ctrl-C)."""

    def __init__(self, signum: int = 15):
        super().__init__("SIGTERM")
        self.signum = signum


_SIGNAL_EXITS = (128 + signal.SIGINT, 128 + signal.SIGTERM)   # 130, 143


def _signal_exception(signum: int) -> KeyboardInterrupt:
    """What a signal raises where the run is: KeyboardInterrupt for SIGINT, :class:`Terminated`
    for SIGTERM."""
    return Terminated(signum) if signum == signal.SIGTERM else KeyboardInterrupt()


def _signal_name(exc: KeyboardInterrupt) -> tuple[str, int]:
    """The signal's name and the exit code a shell gives it (128 + number)."""
    return ("SIGTERM", 128 + exc.signum) if isinstance(exc, Terminated) else ("SIGINT", 130)


def _exit_at_once(signum, _frame):
    """SIGINT/SIGTERM before a run has its first output row: nothing to save yet, so end
    the process here, with one line.  (A KeyboardInterrupt would not do: Taichi's import
    swallows one that lands in its bare ``except`` clauses, and the run would go on.)"""
    name = "SIGTERM" if signum == signal.SIGTERM else "SIGINT"
    with contextlib.suppress(Exception):
        sys.stdout.flush()
    os.write(2, f"pse run: interrupted by {name} before the first output row: nothing was written\n".encode())
    os._exit(128 + signum)


class _SignalPhases:
    """``pse run``'s handling of SIGINT/SIGTERM: exit at once until the first output row
    exists (:func:`_exit_at_once`), then exceptions (KeyboardInterrupt, :class:`Terminated`)
    so that the run writes its rows, marked ``interrupted``.  A SIGINT that the process
    inherited as ignored (a background job of a shell) stays ignored."""

    def __init__(self, own_process: bool = False):
        from .io import ArrivalOrder, interrupting

        self.active = threading.current_thread() is threading.main_thread()
        self.own_process = own_process
        self.old = {}
        self.order = ArrivalOrder()
        # once rows exist: break the run off once, by the signal that came first, then hold
        # any further signal until the rows are written (pse_taichi.io.interrupting)
        self.raising = {s: interrupting(_signal_exception, self.order) for s in (signal.SIGINT, signal.SIGTERM)}
        if self.active:
            for s in (signal.SIGINT, signal.SIGTERM):
                self.old[s] = signal.getsignal(s)
                if self.old[s] is not signal.SIG_IGN:
                    signal.signal(s, _exit_at_once)

    def rows_exist(self) -> None:
        if self.active:
            self.order.start()
            for s, raising in self.raising.items():
                if signal.getsignal(s) is _exit_at_once:
                    signal.signal(s, raising)

    def restore(self, interrupted: bool = False) -> None:
        """Put the handlers back; after a run broken off by a signal in pse's own process,
        ignore SIGINT/SIGTERM instead (:func:`_ignore_signals`)."""
        if self.active:
            self.order.stop()
        if interrupted and self.own_process and self.active:
            _ignore_signals()
            return
        for s, h in self.old.items():
            if h is not None:
                signal.signal(s, h)


def _ignore_signals() -> None:
    """Ignore SIGINT/SIGTERM from here to the end of the process: an interrupted run has
    written its rows and is on its way out with the first signal's exit code.  A second
    signal may come at any moment, even after the interpreter has put the default
    handlers back for its shutdown, where it would end the process by the signal
    (exit -2) instead of 130 / 143."""
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, signal.SIG_IGN)


def _usage_error(text: str, command: str = "run") -> int:
    print(f"pse {command}: error: {text}", file=sys.stderr)
    return EXIT_USAGE


def _writable(path: str, flag: str, folder: bool = False) -> None:
    """Refuse an output path of option ``flag`` that cannot be written, before anything
    runs (:func:`pse_taichi.io.check_output_path`; any suffix): a file path must not be a
    folder and its folder must be writable; ``folder``: a folder of outputs, which must not
    be a file.  Raises OutputPathError (a ValueError) naming the option."""
    from .io import OutputPathError, check_output_path

    try:
        check_output_path(path, (), folder=folder)
    except OutputPathError as exc:
        raise OutputPathError(f"{flag} {exc}") from None


def _with_shorthands(sets, shorthands) -> list[str]:
    """The ``--set KEY=VALUE`` overrides followed by the options that stand for a key
    (``(flag, value, key)``: ``--t-end`` for ``solver.t_end``, ...), as one list of
    overrides.  A key given both ways is refused (ScenarioError), not settled silently
    by whichever comes last."""
    from .scenario import ScenarioError

    over = list(sets or [])
    named = {o.split("=", 1)[0].strip(): o for o in over}
    for flag, value, key in shorthands:
        if value is None:
            continue
        if key in named:
            raise ScenarioError(f"{flag} {value:g} and --set {named[key]} both set {key}: give one of them")
        over.append(f"{key}={value!r}")
    return over


def _positive(value, flag: str, unit: str, zero: bool = False) -> None:
    """Refuse a number of option ``flag`` that is not finite and > 0 (>= 0 with ``zero``)."""
    if value is None:
        return
    if not (math.isfinite(value) and (value >= 0 if zero else value > 0)):
        raise ValueError(f"{flag} {value:g}: must be a finite number {'>= 0' if zero else '> 0'}{unit}")


def _add_cluster_options(parser, workers_default, workers_help: str) -> None:
    """--workers (alias --jobs), --scheduler and --connect-timeout of the commands that run on
    the Dask runner (pse_taichi.analysis.runner)."""
    parser.add_argument("--workers", "--jobs", dest="workers", type=int, default=workers_default, metavar="N",
                        help=workers_help)
    parser.add_argument("--scheduler", metavar="tcp://HOST:PORT|FILE.json",
                        help="existing Dask scheduler, or its scheduler file (default: $PSE_SCHEDULER, "
                             "Dask's scheduler-address, else a LocalCluster)")
    parser.add_argument("--connect-timeout", type=float, default=5.0, metavar="S",
                        help="seconds to wait for an existing scheduler to answer (default 5)")


def _add_batch_option(parser) -> None:
    """--batch of the commands that send members to the runner as batches
    (pse_taichi.analysis.batching)."""
    parser.add_argument("--batch", type=int, metavar="N",
                        help="members per worker task, stepped together as one system, each member's numbers "
                             "its own run's (default: the members split over the workers, at most 16 a task; "
                             "1: one task per run)")
    parser.add_argument("--batch-solver", default="superlu", metavar="NAME",
                        help="the batches' linear solver: superlu (default: each member its own run bit for "
                             "bit) or dense (each member's own dense inverse: faster at ~100 unknowns a member, "
                             "each member its own run to rounding; docs/scale-out.md)")


def _check_cluster(a, inline: bool = False) -> None:
    """The cluster options, checked before anything runs (raises ValueError)."""
    from .analysis.batching import check_batch
    from .analysis.runner import check_scheduler

    check_batch(getattr(a, "batch", None))
    if hasattr(a, "batch_solver"):
        from .core.blocks import check_solver

        check_solver(a.batch_solver, "--batch-solver")
    if a.workers is not None and a.workers < 1:
        raise ValueError(f"--workers {a.workers}: the number of worker processes must be >= 1")
    _positive(a.connect_timeout, "--connect-timeout", " s")
    if not inline:
        check_scheduler(a.scheduler)


def _plot_into(plot_dir: str, result, **kw) -> list[Path]:
    """The run's figures, drawn into a hidden folder inside ``plot_dir`` and renamed into
    place (a reader sees a figure whole or not at all)."""
    import shutil
    import tempfile

    from .io import deferred_signals
    from .plotting import plot_result

    target = Path(plot_dir)
    target.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".pse-plot.", dir=target))
    try:
        drawn = plot_result(result, tmp, **kw)
        placed = []
        with deferred_signals():
            for f in drawn:
                os.replace(f, target / Path(f).name)
                placed.append(target / Path(f).name)
        return placed
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _equilibrium_progress(sc) -> None:
    """For a mesh whose initial equilibrium takes long: one line with the estimate, then
    the equilibrium's Newton iterations on stderr."""
    import logging

    from .core import equilibrium

    note = equilibrium.size_note(equilibrium.mesh_nodes(sc.per_tether("tether", "elements"), len(sc.climber)))
    if note is None:
        return
    print(f"pse run: {note}", file=sys.stderr)
    log = logging.getLogger(equilibrium.__name__)
    for old in [h for h in log.handlers if getattr(h, "pse_run", False)]:
        log.removeHandler(old)   # an earlier run's in this process, on the stderr it had then
    h = logging.StreamHandler(sys.stderr)
    h.pse_run = True
    h.setFormatter(logging.Formatter("pse run: %(message)s"))
    log.addHandler(h)
    log.setLevel(logging.INFO)


def cmd_run(args) -> int:
    phases = _SignalPhases(own_process=getattr(args, "own_process", False))
    code = None
    try:
        code = _run(args, phases)
        return code
    finally:
        phases.restore(interrupted=code in _SIGNAL_EXITS)


def _run(args, phases: _SignalPhases) -> int:
    outs = list(args.out or [])
    if not outs and not args.plot:
        return _usage_error("nothing to write: give --out FILE.csv|FILE.npz (repeatable) and/or --plot DIR")
    if args.compare and not args.plot:
        return _usage_error("--compare draws the second run into the figures: it needs --plot DIR")
    if not (args.flush > 0 and math.isfinite(args.flush)):
        return _usage_error(f"--flush {args.flush}: must be > 0 seconds")
    from .io import OutputPathError, ResultWriter, check_output_path
    from .scenario import Scenario, ScenarioError

    # every input and every output path is checked before anything is simulated
    try:
        sc = Scenario.load(args.scenario)
        over = _with_shorthands(args.set, (("--t-end", args.t_end, "solver.t_end"), ("--dt", args.dt, "solver.dt"),
                                           ("--output-interval", args.output_interval, "solver.output_interval")))
        sc = sc.with_overrides(over)
        try:
            csc = Scenario.load(args.compare).with_overrides(over) if args.compare else None
        except ScenarioError as exc:
            raise ScenarioError(f"--compare {args.compare}: {exc}") from None
        for out in outs:
            check_output_path(out)
        if args.plot:
            check_output_path(args.plot, folder=True)
        writer = ResultWriter(outs) if outs else None
    except ScenarioError as exc:
        return _usage_error(str(exc))
    except OutputPathError as exc:
        return _usage_error(f"output {exc}")
    from .simulation import simulate

    _equilibrium_progress(sc)
    t_end = sc.solver.t_end
    show = sys.stderr.isatty() if args.progress is None else args.progress
    bar = _progress(t_end, show)
    wall0 = time.perf_counter()

    def on_output(sim):
        phases.rows_exist()
        if bar is not None:
            bar.update(sim.t - bar.n)
            el = time.perf_counter() - wall0
            bar.set_postfix_str(f"{sim.t / el if el > 0 else 0:.0f}x real time, {sim.stats['steps']} steps")

    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", RuntimeWarning)
            result = simulate(sc, callback=on_output, sink=writer, sink_interval=args.flush)
    except ScenarioError as exc:
        return _usage_error(str(exc))
    except KeyboardInterrupt as exc:
        name, code = _signal_name(exc)
        if writer is not None and writer.writes:
            what = f"the rows simulated are in {', '.join(outs)} (status {writer.last_status})"
        else:
            what = "nothing was written" + (" (earlier files left as they were)" if outs else "")
        print(f"pse run: interrupted by {name} before the end: {what}", file=sys.stderr)
        return code
    finally:
        if bar is not None:
            bar.close()
    for w in caught:  # after the bar, as one line each
        print(f"pse run: warning: {w.message}", file=sys.stderr)
    figures = []
    if args.plot:
        compare = None
        if csc is not None:
            compare = simulate(csc)
            print(f"compare run {csc.name}: {compare.status} — {compare.message}")
        figures = _plot_into(args.plot, result, compare=compare, label=sc.name,
                             compare_label=compare.scenario.name if compare else None)
        for f in figures:
            print(f"wrote {f}")
    st = result.stats
    c = result.first_contact()
    print(f"{sc.name}: {result.status} — {result.message}; simulated {st['simulated_time']:.1f} s in "
          f"{st['wall_time']:.2f} s wall ({st['simulated_time'] / max(st['wall_time'], 1e-9):.0f}x real time), "
          f"{st['steps']} steps, {st['newton_iterations'] / max(st['steps'], 1):.2f} Newton it/step"
          + (f"; first contact at t = {c.time:.1f} s" if c else "")
          + (f"; energy balance {100 * st['energy_imbalance']:.3g} %" if math.isfinite(st["energy_imbalance"]) else "")
          + (f"; kept the earlier {', '.join(map(str, writer.kept))} (the run has no row past t = 0)"
             if writer is not None and writer.kept else "".join(f"; wrote {o}" for o in outs)))
    return EXIT_OK if result.status != "failed" else EXIT_FAILED


def cmd_cases(_args) -> int:
    from .cases import list_cases

    for name, desc in list_cases().items():
        print(f"{name:8s} {desc}")
    return EXIT_OK


# ----------------------------------------------------------------- pse study
def _list_of(kind):
    """argparse type: a comma-separated list of ``kind`` (float or int)."""
    def parse(text: str) -> list:
        try:
            return [kind(x) for x in text.split(",")]
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected comma-separated {kind.__name__}s, got {text!r}") from None
    return parse


def _guarded(fn):
    """A study command that reports bad input (unknown case, bad key or value, an output
    that cannot be written) as one line and exit code 2, as ``pse run`` does, instead of
    a traceback; the output paths are checked before the study runs."""
    def run(a) -> int:
        from .scenario import ScenarioError

        try:
            if getattr(a, "out", None):
                _writable(a.out, "--out")
            if getattr(a, "plot", None):
                _writable(a.plot, "--plot")
            return fn(a)
        except (ScenarioError, ValueError) as exc:
            print(f"pse study {a.study}: error: {exc}", file=sys.stderr)
            return EXIT_USAGE
    return run


def _save_rows(rows: list[dict], out: str | None) -> None:
    if out:
        from .io import write_rows

        write_rows(rows, out)
        print(f"wrote {out}")


def _study_cases(a) -> int:
    from .analysis.studies import cases_table

    _save_rows(cases_table(a.cases.split(","), a.set, echo=print), a.out)
    return EXIT_OK


def _study_timestep(a) -> int:
    from .analysis.studies import timestep_study

    _save_rows(timestep_study(a.case, a.t_end, a.dts, a.ref_dt, a.integrators.split(","), echo=print), a.out)
    return EXIT_OK


def _study_mesh(a) -> int:
    from .analysis.studies import mesh_study

    _save_rows(mesh_study(a.elements, a.t_end, a.moving, echo=print), a.out)
    return EXIT_OK


def _study_ensemble(a) -> int:
    import csv

    from .analysis import ensemble
    from .io import ResultTable

    table = None

    def save(ens, dt, k):
        # each member appended as it finishes, so that an interrupted or killed ensemble
        # keeps what it ran; the file is rewritten in (step, member) order at the end
        nonlocal table
        row = ens.member_row(dt, k)
        if table is None:
            table = ResultTable(a.out, list(row), lambda r: (r["dt"], r["member"]), what="ensemble table",
                                quoting=csv.QUOTE_NONNUMERIC)
        table.add(row)

    _check_cluster(a)
    ens = ensemble.run_ensemble(a.case, a.members, a.eps, a.dts, a.seed, a.set, a.workers, a.bound,
                                on_member=save if a.out else None, scheduler=a.scheduler,
                                connect_timeout=a.connect_timeout, batch=a.batch, batch_solver=a.batch_solver)
    ensemble.print_summary(ens)
    _save_rows(ens.member_rows(), a.out)
    if a.plot:
        from .plotting import plot_ensemble

        print(f"wrote {plot_ensemble(ens, a.plot)}")
    return EXIT_OK


ENSEMBLE_DESCRIPTION = """\
Runs from nudged initial states: the statistics of a chaotic case (the moving-mesh
presets H-L).  Member 0 is the scenario as given; the others move the first climber's
node by --eps metres in a seeded random direction before the first step.  Per time
step it prints the contact count (with Fisher's exact p against the first step), the
contact time, peak and final |alpha|, the minimum separation and the horizon (the first
time the spread of alpha over the members exceeds --bound).  The members of a time step
run as batches, several stepped together by one worker task (--batch), each member's
numbers those of its own run."""


def _add_study(sub) -> None:
    s = sub.add_parser("study", help="studies: case table, time-step convergence, mesh refinement, ensembles")
    ss = s.add_subparsers(dest="study", required=True)
    c = ss.add_parser("cases", help="final/peak |alpha|, min separation and contact time of presets (full transfers)")
    c.add_argument("--cases", default="A,B,C,D,E,F,G", help="comma-separated presets (default A,B,C,D,E,F,G)")
    c.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE", help="override a key in every run; repeatable")
    c.add_argument("--out", metavar="FILE.csv", help="write the table as CSV")
    c.set_defaults(func=_guarded(_study_cases))
    t = ss.add_parser("timestep", help="time-step convergence of the integrators against a fine reference")
    t.add_argument("--case", default="C", help="preset or scenario file (default C)")
    t.add_argument("--t-end", type=float, default=16000.0, help="simulated span, s (default 16000)")
    t.add_argument("--dts", type=_list_of(float), default=[8.0, 4.0, 2.0, 1.0],
                   help="time steps, s, comma-separated (default 8,4,2,1)")
    t.add_argument("--ref-dt", type=float, default=0.25, help="time step of the reference run, s (default 0.25)")
    t.add_argument("--integrators", default="generalized_alpha,bdf2,euler",
                   help="comma-separated integrators (default generalized_alpha,bdf2,euler)")
    t.add_argument("--out", metavar="FILE.csv", help="write the table as CSV")
    t.set_defaults(func=_guarded(_study_timestep))
    m = ss.add_parser("mesh", help="paper Table 5: climber-position ratio R between mesh refinements")
    m.add_argument("--elements", type=_list_of(int), default=[2, 4, 6, 8, 12],
                   help="elements per tether, comma-separated (default 2,4,6,8,12)")
    m.add_argument("--t-end", type=float, default=100.0, help="simulated span, s (default 100)")
    m.add_argument("--moving", action="store_true", help="climbers move as in case C (default: at rest)")
    m.add_argument("--out", metavar="FILE.csv", help="write the table as CSV")
    m.set_defaults(func=_guarded(_study_mesh))
    e = ss.add_parser("ensemble", help="runs from nudged initial states: the statistics of a chaotic case (H-L)",
                      description=ENSEMBLE_DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    e.add_argument("case", help="preset name or scenario TOML file")
    e.add_argument("--members", type=int, default=8, help="runs per time step, the first one un-nudged (default 8)")
    e.add_argument("--eps", type=float, default=1e-6, help="nudge of the first climber's node, m (default 1e-6)")
    e.add_argument("--dts", type=_list_of(float), default=None,
                   help="time steps, s, comma-separated; the first is the one compared against (default: the scenario's)")
    e.add_argument("--seed", type=int, default=0, help="seed of the nudge directions (default 0)")
    _add_cluster_options(e, 1, "Dask LocalCluster worker processes (default 1: in this process)")
    _add_batch_option(e)
    e.add_argument("--bound", type=float, default=1e-5, help="spread of alpha that ends the horizon, rad (default 1e-5)")
    e.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE", help="override a key in every run; repeatable")
    e.add_argument("--out", metavar="FILE.csv", help="CSV file, one row per run (written as members finish)")
    e.add_argument("--plot", metavar="FILE.png", help="figure of the members and the spread")
    e.set_defaults(func=_guarded(_study_ensemble))


# ----------------------------------------------------------------- pse design
DESIGN_DESCRIPTION = """\
Searches climber schedules (start delay, cruise speed, acceleration, an optional
reversal or pause) and reel schedules (pay out or reel in to a length, hold, back to the
tether's length, also after the climbers' arrival) within bounds for the named objectives (residual: the tethers'
libration at arrival, the chord from main satellite to sub-satellite; climber_residual:
that of the climbers' lines; swing: the climbers' distance from the chord after
arrival, m; peak libration; transfer time; each scaled by its value for the scenario as
given) under constraints (no contact, minimum separation, transfer-time limit), with
SciPy's differential evolution (or Optuna's CMA-ES or TPE: --search).  Writes into
--out: candidates.csv (every candidate, as it is judged), best.toml (a scenario for
pse run), summary.csv (before/after), pareto.png and convergence.png.  A candidate's
members at a step run as batches, stepped together by one worker task (--batch), each
member's measures those of its own run.  Example:

  pse design single --vary climber.1.speed=40:100 --fix climber.1.accel=0.05 \\
      --vary climber.1.reverse_at=1000:12000 --vary climber.1.reverse_for=0:4000 \\
      --vary climber.1.reverse_speed=0:50 --max-time 17600 --out results/design"""


def _design(a) -> int:
    from .analysis import design as dz
    from .scenario import ScenarioError

    try:
        for flag, value, unit in (("--max-time", a.max_time, " s"), ("--max-speed", a.max_speed, " m/s"),
                                  ("--max-accel", a.max_accel, " m/s^2"), ("--dt", a.dt, " s")):
            _positive(value, flag, unit)
        _positive(a.min_separation, "--min-separation", " m", zero=True)
        _positive(a.tol, "--tol", " (a share)", zero=True)
        dz.check_search(a.search)
        for flag, value, least in (("--popsize", a.popsize, 1), ("--maxiter", a.maxiter, 0), ("--local", a.local, 0),
                                   ("--holdout", a.holdout, 0)):
            if value < least:
                raise ValueError(f"{flag} {value}: must be >= {least}")
        _writable(a.out, "--out", folder=True)
        from .analysis.runner import scheduler_address

        # one worker and no cluster: the candidates run here, one after another (no Dask)
        inline = a.workers == 1 and scheduler_address(a.scheduler) is None
        _check_cluster(a, inline)
        quantile = None
        if a.robust != "worst":
            try:
                quantile = float(a.robust)
            except ValueError:
                raise dz.DesignError(f"--robust {a.robust!r}: 'worst' or a quantile between 0 and 1") from None
        prob = dz.make_problem(a.scenario, a.vary, a.fix, a.objective, a.max_time, a.min_separation, a.dt,
                               a.half_step, a.members, a.eps, a.seed, a.set, a.max_speed, a.max_accel, a.tie,
                               a.uncertain, quantile, a.corners)
        if a.start is not None and len(a.start) != len(prob.variables):
            raise dz.DesignError(f"--start: {len(a.start)} values for {len(prob.variables)} varied parameters")
        holdout_seed = a.seed + 1 if a.holdout_seed is None else a.holdout_seed
        if a.holdout and holdout_seed == a.seed:
            raise dz.DesignError(f"--holdout-seed {holdout_seed} is the search's --seed: its members would not be "
                                 "held out")
    except (ValueError, ScenarioError) as exc:     # DesignError, OutputPathError, SchedulerError included
        return _usage_error(str(exc), "design")
    out = Path(a.out)
    from .analysis.runner import Runner

    runner = Runner(workers=a.workers, scheduler=a.scheduler, inline=inline, connect_timeout=a.connect_timeout)
    try:
        runner.start()
    except (OSError, ValueError) as exc:           # SchedulerError: no answer within --connect-timeout
        runner.close()
        return _usage_error(str(exc), "design")
    out.mkdir(parents=True, exist_ok=True)
    try:
        with runner:
            d = dz.run_design(prob, runner.map, a.popsize, a.maxiter, out / "candidates.csv", a.resume, echo=print,
                              tol=a.tol, local=a.local, x0=a.start, search=a.search, batch=a.batch,
                              batch_solver=a.batch_solver)
            held, held_members = None, []
            if a.holdout and d.best is not None and d.best.get("feasible"):
                print(f"held-out check: the best schedule on {a.holdout} members of seed {holdout_seed}, "
                      "at the design step and at half of it")
                held = dz.holdout(prob, dz.candidate_scenario(prob, d.best["x"]), a.holdout, holdout_seed, runner.map,
                                  member_rows=held_members, batch=a.batch, batch_solver=a.batch_solver)
    except (dz.DesignError, ScenarioError) as exc:  # a resumed table of another design, a base with no equilibrium
        return _usage_error(str(exc), "design")
    from .io import write_rows

    rows = dz.summary_rows(d)
    write_rows(rows, out / "summary.csv")
    for r in rows:
        print(f"{r['schedule']:>9s}: feasible {r['feasible']}, contacts {r['contacts']}/{r['members']}, "
              f"min separation {dz.separation_text(1e3 * r['min_separation_km'])}, "
              f"peak |alpha| {r['peak_alpha_deg']:.4f} deg, "
              f"residual {r['residual_deg']:.4f} deg, transfer {r['transfer_time_s']:.0f} s")
    files = [out / "candidates.csv", out / "summary.csv"]
    if held is not None:
        write_rows(held, out / "holdout.csv")
        write_rows(held_members, out / "holdout_members.csv")
        files += [out / "holdout.csv", out / "holdout_members.csv"]
        for r in held:
            print("held out, " + dz.holdout_line(r))
    feasible = d.best is not None and d.best.get("feasible")
    if feasible:
        best = dz.best_scenario(d)
        (out / "best.toml").write_text(best.to_toml())
        files.append(out / "best.toml")
    files += [dz.plot_pareto(d, out / "pareto.png"), dz.plot_convergence(d, out / "convergence.png")]
    print(f"{d.evaluations} candidates ({d.simulations} simulations) in {d.wall:.0f} s wall; {d.message}")
    print("wrote " + ", ".join(str(f) for f in files))
    if not feasible:
        print(f"pse design: no candidate was feasible (of {d.evaluations}); no best.toml written", file=sys.stderr)
    return EXIT_OK


def _add_design(sub) -> None:
    g = sub.add_parser("design", help="search climber schedules for objectives under constraints",
                       description=DESIGN_DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    g.add_argument("scenario", help="preset name or scenario TOML file")
    g.add_argument("--vary", action="append", metavar="climber.K.NAME=LO:HI", default=[],
                   help="search NAME (delay s, speed m/s, accel m/s^2, decel m/s^2 (needs accel), "
                        "reverse_at s, reverse_for s, reverse_speed m/s (these two need reverse_at)) "
                        "of climber K within [LO, HI]; or reel.K.NAME of the K-th [[reel]] (delay s, "
                        "ramp s, out_rate m/s, length m (signed), hold s, length2 m, hold2 s, in_rate m/s; "
                        "for a reel with control = 'libration' its keys rate_gain, angle_gain, filter_time s, "
                        "control_interval s, control_until s, ramp_down s, max_rate m/s; "
                        "docs/design.md section 6); repeatable")
    g.add_argument("--fix", action="append", metavar="climber.K.NAME=VALUE", default=[],
                   help="hold a schedule parameter at VALUE; repeatable")
    g.add_argument("--tie", action="append", metavar="climber.K=climber.J", default=[],
                   help="climber K's schedule takes climber J's parameters (on its own start and stop); repeatable")
    g.add_argument("--objective", action="append", metavar="NAME[:WEIGHT]",
                   help="residual (the tethers' chords), climber_residual (the climbers' lines), swing (m, the "
                        "climbers about the chord), peak or time (default residual); repeatable (weighted sum)")
    g.add_argument("--max-time", type=float, help="transfer-time limit, s")
    g.add_argument("--min-separation", type=float, default=0.0, help="separation margin, m (default 0: no contact)")
    g.add_argument("--max-speed", type=float, help="speed limit, m/s (the bounds must respect it)")
    g.add_argument("--max-accel", type=float, help="acceleration limit, m/s^2 (the bounds must respect it)")
    g.add_argument("--dt", type=float, help="design time step, s (default the scenario's)")
    g.add_argument("--half-step", action="store_true", help="recheck candidates that pass at half the step")
    g.add_argument("--members", type=int, default=1, help="nudged runs per candidate (default 1)")
    g.add_argument("--eps", type=float, default=1e-6, help="nudge of the members' first climber, m (default 1e-6)")
    g.add_argument("--seed", type=int, default=0, help="seed of the search, the nudges and the samples (default 0)")
    g.add_argument("--uncertain", action="append", default=[], metavar="KEY=LO:HI",
                   help="a scenario key (or schedule.time_scale) drawn uniformly from LO..HI for each member after "
                        "the first, the same draws for every candidate; repeatable")
    g.add_argument("--corners", action="store_true",
                   help="members 2..2^d+1 take the 2^d corners of the box of the d --uncertain values (the worst "
                        "cases of a value that moves one way with each), the members after them draws")
    g.add_argument("--robust", default="worst", metavar="worst|Q",
                   help="a candidate's measures: its worst member's, or their quantile Q (for instance 0.9; "
                        "default worst); contacts always count")
    g.add_argument("--search", default="de", metavar="de|cmaes|tpe",
                   help="de: SciPy's differential evolution; cmaes, tpe: Optuna's CMA-ES or TPE, as many candidates "
                        "per generation (default de)")
    g.add_argument("--popsize", type=int, default=8, help="population per variable (default 8)")
    g.add_argument("--maxiter", type=int, default=10, help="generations after the first (default 10)")
    g.add_argument("--start", type=_list_of(float), metavar="X1,X2,...",
                   help="a first candidate for the population (one value per --vary, in their order)")
    g.add_argument("--local", type=int, default=0, metavar="N",
                   help="then up to N candidates of a Nelder-Mead search from the best (default 0)")
    g.add_argument("--tol", type=float, default=0.01, help="relative convergence tolerance of de (default 0.01)")
    g.add_argument("--holdout", type=int, default=0, metavar="N",
                   help="then run the best schedule on N members the search never saw, at the design step and "
                        "half of it: contacts with a 95 %% upper bound, into DIR/holdout.csv (default 0: none)")
    g.add_argument("--holdout-seed", type=int, metavar="S",
                   help="seed of the held-out members' nudges (default --seed + 1; must differ from --seed)")
    _add_cluster_options(g, 1, "Dask LocalCluster worker processes (default 1: the candidates run in this process)")
    _add_batch_option(g)
    g.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE", help="override a scenario key; repeatable")
    g.add_argument("--out", required=True, metavar="DIR", help="output folder (created if missing)")
    g.add_argument("--resume", action="store_true", help="answer candidates already in DIR/candidates.csv from it")
    g.set_defaults(func=_design)


# ----------------------------------------------------------------- pse sweep
def _sweep_progress(total: int, kept: int, enabled: bool):
    """Runs done of ``total`` (``kept`` of them before this sweep: not in its rate), elapsed
    and remaining time, and the postfix the sweep sets (running, failed)."""
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=kept, unit="run", dynamic_ncols=True, file=sys.stderr,
                bar_format="{l_bar}{bar}| {n}/{total} runs [{elapsed}<{remaining}{postfix}]")


def _sweep(a) -> int:
    from .analysis.sweep import (ERROR, INVALID, MAX_RUNS, SweepError, Table, build_sweep, expand, read_table,
                                 run_sweep, table_columns)
    from .scenario import ScenarioError

    # every input and output is checked before the cluster starts and before any file is written
    try:
        over = _with_shorthands(a.set, (("--t-end", a.t_end, "solver.t_end"),))
        if a.resume and not a.out:
            raise SweepError("--resume needs --out FILE.csv (the table to resume)")
        if not a.out and not a.plot:
            raise SweepError("nothing to write: give --out FILE.csv (the table) and/or --plot DIR")
        if a.out and Path(a.out).suffix.lower() != ".csv":
            raise SweepError(f"--out {a.out}: the table is a .csv file")
        for flag, path, folder in (("--out", a.out, False), ("--plot", a.plot, True), ("--npz", a.npz, True)):
            if path:
                _writable(path, flag, folder)
        _check_cluster(a, a.inline)
        sw = build_sweep(a.scenario, a.grid or [], a.sample or [], a.samples, a.sampler, a.seed, a.members,
                         a.eps, over, max_runs=None if a.allow_large else MAX_RUNS)
        runs = expand(sw)
        columns = table_columns(sw, runs)
        if a.resume:
            read_table(a.out, columns)   # not a table of this sweep: refused before the cluster starts
    except (ScenarioError, ValueError) as exc:     # SweepError, OutputPathError, SchedulerError included
        return _usage_error(str(exc), "sweep")
    from .analysis.runner import Runner, SchedulerError

    show = sys.stderr.isatty() if a.progress is None else a.progress
    bar = table = interrupted = None
    counts = {}
    runner = Runner(a.workers, a.scheduler, inline=a.inline, connect_timeout=a.connect_timeout)
    try:
        runner.start()
    except (OSError, SchedulerError, KeyboardInterrupt) as exc:
        runner.close()
        if isinstance(exc, KeyboardInterrupt):
            name, code = _signal_name(exc)
            print(f"pse sweep: interrupted by {name} while the cluster started: nothing was run", file=sys.stderr)
            return code
        if isinstance(exc, SchedulerError):
            return _usage_error(str(exc), "sweep")
        return _usage_error(f"cannot start the Dask LocalCluster: {exc}", "sweep")
    t0 = time.perf_counter()    # the sweep, not the cluster's start and close
    try:
        with runner:
            table = Table(a.out, columns, runs, a.resume) if a.out else None
            kept = len(table.rows) if table else 0
            link = runner.dashboard_link
            if link:
                print(f"pse sweep: dashboard {link}", file=sys.stderr)
            print(f"pse sweep: {len(runs)} runs ({kept} in {a.out} already) on {runner.describe()}", file=sys.stderr)
            bar = _sweep_progress(len(runs), kept, show)

            def on_row(row):
                counts[row["status"]] = counts.get(row["status"], 0) + 1

            def on_progress(done, running, failed, total):
                if bar is not None:
                    bar.n = kept + counts.get(INVALID, 0) + done
                    bad = sum(counts.get(s, 0) for s in ("failed", ERROR, INVALID))
                    bar.set_postfix_str(f"running {running}, failed {bad}", refresh=True)

            rows = run_sweep(runs, runner, table, a.npz, on_row, on_progress, a.batch, a.batch_solver)
    except KeyboardInterrupt as exc:
        interrupted = exc
    finally:
        if bar is not None:
            bar.close()
        if table is not None:
            table.finish()
    wall = time.perf_counter() - t0
    done = len(table.rows) if table is not None else sum(counts.values())
    summary = ", ".join(f"{n} {s}" for s, n in sorted(counts.items()))
    if interrupted is not None:
        name, code = _signal_name(interrupted)
        print(f"pse sweep: interrupted by {name} after {wall:.1f} s: {done} of {len(runs)} runs in "
              f"{a.out or '(no table)'}; rerun with --resume to run the rest", file=sys.stderr)
        return code
    print(f"pse sweep: {len(runs)} runs in {wall:.1f} s ({summary or 'nothing new'}; {kept} kept)"
          + (f"; wrote {a.out}" if a.out else ""))
    if a.plot:
        from .analysis.sweep import plot_sweep

        all_rows = [table.rows[r.key] for r in runs] if table is not None else [rows[r.key] for r in runs]
        for f in plot_sweep(all_rows, sw.columns, a.plot):
            print(f"wrote {f}")
    return EXIT_FAILED if counts.get(ERROR) else EXIT_OK


SWEEP_DESCRIPTION = """\
Runs a scenario over a grid (--grid KEY=v1,v2,... or KEY=lo:hi:n, crossed) or a
Latin-hypercube / Sobol sample (--sample KEY=lo:hi --samples N) of any scenario keys
(KEY1+KEY2 sets two keys to one value), optionally with nudged members, on the Dask
runner: one row per run in --out (written as runs finish, keyed by a hash of the run's
full scenario; --resume runs only what is missing), optional NPZ files and summary
figures.  The nudged members of a point run as batches, several stepped together by one
worker task (--batch), each row that of the run's own.  See docs/scale-out.md."""


def _add_sweep(sub) -> None:
    """``pse sweep`` (pse_taichi.analysis.sweep; NumPy and Dask are imported when it runs)."""
    s = sub.add_parser("sweep", help="parameter sweep (grid, LHS/Sobol samples, nudged members) on Dask",
                       description=SWEEP_DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    s.add_argument("scenario", help="preset name or scenario TOML file")
    s.add_argument("--grid", action="append", metavar="KEY=v1,v2,...|KEY=lo:hi:n", help="grid values; repeatable (crossed)")
    s.add_argument("--sample", action="append", metavar="KEY=lo:hi", help="sampled range; repeatable (one design)")
    s.add_argument("--samples", type=int, default=0, help="number of sample points")
    s.add_argument("--sampler", default="lhs", help="lhs (Latin hypercube, default) or sobol")
    s.add_argument("--seed", type=int, default=0, help="seed of the samples and the nudges (default 0)")
    s.add_argument("--members", type=int, default=1, help="nudged runs per point, the first un-nudged (default 1)")
    s.add_argument("--eps", type=float, default=1e-6, help="nudge of the first climber's node, m (default 1e-6)")
    s.add_argument("--t-end", type=float, help="end time, s (solver.t_end)")
    s.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE", help="override a scenario key; repeatable")
    s.add_argument("--out", metavar="FILE.csv", help="the results table, one row per run (optional with --plot)")
    s.add_argument("--resume", action="store_true", help="keep the rows in --out and run only the missing ones")
    s.add_argument("--npz", metavar="DIR", help="write each run's NPZ file to DIR/KEY.npz (a folder the workers reach)")
    s.add_argument("--plot", metavar="DIR", help="summary figures: metrics against each swept key, contact map")
    _add_cluster_options(s, None, "LocalCluster worker processes (default: the cores)")
    _add_batch_option(s)
    s.add_argument("--allow-large", action="store_true",
                   help="run a sweep larger than the limit on runs (refused without it; the refusal states the limit)")
    s.add_argument("--inline", action="store_true", help="run in this process, without Dask (debugging)")
    s.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar (default: when stderr is a terminal)")
    s.set_defaults(func=_sweep)


def _add_fmu(sub) -> None:
    """``pse fmu ...`` from the FMU package (``pse-taichi[fmu]``), or a pointer to it."""
    from importlib.util import find_spec

    try:
        from pse_fmu import build, cli as fmu_cli
    except ImportError as exc:
        missing = [str(exc)]
    else:
        missing = [m for m in getattr(build, "REQUIRES", ("fmpy", "pythonfmu")) if find_spec(m) is None]
    if not missing:
        fmu_cli.register(sub)
        return
    f = sub.add_parser("fmu", help="build the FMI 2.0/3.0 co-simulation FMU (needs pse-taichi[fmu])")
    f.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)

    def unavailable(_a) -> int:
        print(f"pse fmu: error: the FMU tools need {', '.join(missing)}; "
              "install them with: pip install 'pse-taichi[fmu]'", file=sys.stderr)
        return EXIT_USAGE
    f.set_defaults(func=unavailable)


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
    r.add_argument("--out", action="append", metavar="FILE.csv|FILE.npz",
                   help="result file, written as the run goes (status in the NPZ and in FILE.csv.json); "
                        "repeatable; optional with --plot")
    r.add_argument("--flush", type=float, default=5.0, metavar="S",
                   help="rewrite the result files with the rows so far every S wall seconds (default 5; "
                        "at least 10x the time one write takes)")
    r.add_argument("--plot", metavar="DIR", help="write PNG figures into DIR")
    r.add_argument("--compare", metavar="CASE_OR_FILE",
                   help="with --plot: also run this scenario (same --set/--t-end/--dt) and draw it dashed")
    r.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar (default: when stderr is a terminal)")
    r.set_defaults(func=cmd_run)
    c = sub.add_parser("cases", help="list the preset scenarios")
    c.set_defaults(func=cmd_cases)
    _add_study(sub)
    _add_sweep(sub)
    _add_design(sub)
    _add_fmu(sub)
    return p


def _raise_terminated(signum, _frame):
    raise Terminated(signum)


def main(argv=None) -> int:
    """The ``pse`` command.  Ctrl-C (SIGINT) and SIGTERM at any point, imports included,
    end it with one line and the exit code of the first signal (130, 143).  Called with
    ``argv`` None it is the process's own command line: once a signal has broken it off,
    later ones are ignored up to the process's exit (:func:`_ignore_signals`); called
    with a list (from Python) the caller's handlers are put back."""
    in_main = threading.current_thread() is threading.main_thread()
    own = argv is None and in_main
    old = signal.signal(signal.SIGTERM, _raise_terminated) if in_main else None
    code = None
    try:
        args = build_parser().parse_args(argv)
        args.own_process = own
        code = args.func(args)
        return code
    except KeyboardInterrupt as exc:
        name, code = _signal_name(exc)
        print(f"pse: interrupted by {name}", file=sys.stderr)
        return code
    finally:
        if own and code in _SIGNAL_EXITS:
            _ignore_signals()
        elif in_main:
            signal.signal(signal.SIGTERM, old)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
