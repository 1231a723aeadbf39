"""Benchmark suite of the PSE simulator: speed, solver profile and accuracy.

    python benchmarks/bench.py            # full suite (make bench), ~5 min on 2 cores
    python benchmarks/bench.py --quick    # a few minutes: shorter spans, extrapolated

Sections (each can be skipped, see --help):

main     cases C and J (J: remeshing, tether contact; run on through contact with
         contact.stop = false) at the preset settings (read from the preset file; the
         full 16 000 s transfer; --quick: 2000 s, extrapolated) and at the paper's settings (Backward
         Euler, dt = 0.001 s, a short span, extrapolated per simulated second).  Wall time,
         real-time factor, steps, Newton iterations per step; the share of the stepping time
         in the element kernel, the assembly, the sparse LU (factorization and solves) and
         the rest, from a *separate* run with the stepper's timing hooks (the timed runs are plain); the
         max |alpha| error against a converged reference of the same span
         (generalized-alpha at dt = 0.125 s; its own error estimate is its distance
         from the same at dt = 0.25 s.  Not finer: over a C transfer 0.125 and 0.25 s
         are both ~7e-7 rad from 0.0625 s, the floor a near-grazing slack/taut switch
         near its end sets; benchmarks/sensitivity.py --dt-ladder).
floor    the least a SciPy-Newton iteration costs on case C's mesh (a bound launch of the
         element kernel, one SuperLU.solve of C's Newton matrix, the update copied and the
         convergence test), and C's and J's preset ms/step as multiples of it, in one run.
settings candidate steps (generalized-alpha dt = 1, 2/3, 1/2, 1/4 s; BDF2 1/2, 1/4 s) over the
         preset span against the main reference: the table the preset
         defaults are chosen from (the fastest within 1e-5 rad).
order    Backward Euler at dt = 1, 0.5, 0.25 s (quick: 1, 0.5) over the preset span against
         the same reference: observed order, and the error of the paper's dt = 0.001 s
         over the span extrapolated from it where the order is ~1 (labelled so).
scaling  one tether (preset ``single``, climber at rest) with 8 ... 4096 elements: wall
         time per step and per Newton iteration, its profile, and the Taichi element kernel
         against the NumPy reference implementation (pse_taichi.core.oracle.element).
startup  import + Taichi init + first kernel compile, with the offline cache warm and cold
         (TI_OFFLINE_CACHE_FILE_PATH pointed at an empty temporary directory).
rss      peak resident memory of a case J transfer and of a run ten times longer, in
         subprocesses.

Results are printed as tables and written to benchmarks/results/<mode>-<stamp>.json.
"""

import argparse
import datetime as _dt
import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import NamedTuple

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")

import numpy as np  # noqa: E402
import scipy  # noqa: E402
import scipy.sparse.linalg as spla  # noqa: E402

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

from pse_taichi import Scenario, simulate  # noqa: E402
from pse_taichi.core.oracle import element as _ref  # noqa: E402
from pse_taichi.core import evaluators as _evaluators  # noqa: E402
from pse_taichi.core import remesh as _remesh  # noqa: E402
from pse_taichi.core.launch import BoundKernel  # noqa: E402
from pse_taichi import simulation as _simulation  # noqa: E402
from pse_taichi.analysis.studies import accuracy_horizon, alpha_error  # noqa: E402

FULL_SPAN = 16000.0  # s, the full transfer (climbers 800 km at 50 m/s)

perf = time.perf_counter


# ----------------------------------------------------------------------------------------
# Exclusive-time profiler: the stepper's timing hooks (no cProfile)
# ----------------------------------------------------------------------------------------
class Profiler:
    """Exclusive times per category, from the stepper's timing hooks
    (:attr:`pse_taichi.core.stepper.Stepper.timer`) and timers around the public output
    methods of :class:`Simulation` and the public functions of :mod:`pse_taichi.core.remesh`.

    Times are *exclusive*: a timed call inside another (the kernel inside a velocity
    jump, say) is charged to the inner category only.  Categories:

    kernel        ElementEvaluator.evaluate (the Taichi launch, residual and Jacobian)
    assembly      NewtonSystem.assemble (residual and CSC values of the Newton matrix)
    factorize     scipy.sparse.linalg.splu
    solve         SuperLU.solve (back substitution)
    step_python   Stepper.step outside the calls above (predictor, history, updates,
                  convergence test)
    contact       the contact check's bookkeeping in a step (the geometry is computed in
                  the step's element launch and counts as kernel)
    observables   Simulation.outputs / diagnostics / snapshot and the row records of
                  simulate() (output rows)
    remesh        remesh.survey, survey_waiting, merge_falls_due and remesh.apply (the evaluator rebuilt after an event and its velocity
                  jump are other / velocity_jump)
    velocity_jump Stepper.velocity_jump outside the calls above (climber kinks)
    other         the measured wall minus all of the above (advance loop, simulate, the
                  contact check's own launch at the end of advance() and before a kink)

    ``attach(sim)`` starts counting on a Simulation (``simulate(prepare=prof.attach)``:
    after its set-up, the equilibrium solve, and before the first step); the timers
    around the output methods run while the profiler is entered.  Overhead: ~1 us per
    timed call; none once it has exited (the hooks are None).
    """

    CATS = ("kernel", "assembly", "factorize", "solve", "step_python", "contact", "observables",
            "remesh", "velocity_jump")
    _HOOK = {"step": "step_python"}      # the stepper's category names where they differ

    def __init__(self):
        self.reset()
        self._saved = []
        self._sims = []

    def reset(self):
        self.time = {c: 0.0 for c in self.CATS}
        self.calls = {c: 0 for c in self.CATS}
        self._stack = []                 # [category, start, time of timed children]

    # the timer protocol of Stepper.timer
    def enter(self, cat):
        self._stack.append([self._HOOK.get(cat, cat), perf(), 0.0])

    def exit(self, _cat):
        cat, t0, child = self._stack.pop()
        total = perf() - t0
        self.time[cat] += total - child
        self.calls[cat] += 1
        if self._stack:
            self._stack[-1][2] += total

    def attach(self, sim):
        """Count the steps of ``sim`` from now on (and restart the counts)."""
        self.reset()
        sim.stepper.timer = self
        self._sims.append(sim)

    def _wrap(self, cat, fn):
        prof = self

        def wrapper(*args, **kwargs):
            prof.enter(cat)
            try:
                return fn(*args, **kwargs)
            finally:
                prof.exit(cat)

        wrapper.__wrapped__ = fn
        return wrapper

    def _patch(self, owner, name, cat):
        fn = getattr(owner, name)
        self._saved.append((owner, name, fn))
        setattr(owner, name, self._wrap(cat, fn))

    # the calls timed besides the stepper's own hooks: (owner, names, category)
    _TIMED = ((_simulation.Simulation, ("outputs", "diagnostics", "snapshot", "_row_record"), "observables"),
              (_remesh, ("survey", "survey_waiting", "merge_falls_due", "apply"), "remesh"))

    def __enter__(self):
        for owner, names, cat in self._TIMED:
            for name in names:
                if hasattr(owner, name):
                    self._patch(owner, name, cat)
                else:   # code that moved: its time counts as other, said so rather than hidden
                    log(f"profile: {getattr(owner, '__name__', owner)}.{name} not found; its time counts as other")
        return self

    def __exit__(self, *exc):
        for owner, name, fn in reversed(self._saved):
            setattr(owner, name, fn)
        self._saved = []
        for sim in self._sims:
            sim.stepper.timer = None
        self._sims = []
        return False

    def shares(self, wall: float) -> dict:
        t = dict(self.time)
        t["other"] = max(wall - sum(t.values()), 0.0)
        out = {k: v / wall for k, v in t.items()}
        out["linear"] = out["factorize"] + out["solve"]
        out["rest"] = 1.0 - out["kernel"] - out["assembly"] - out["linear"]
        return {"wall": wall, "seconds": t, "share": out, "calls": dict(self.calls)}


# ----------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------
def echo_header(echo, hdr: str) -> None:
    """A table's column header and its rule."""
    echo(hdr)
    echo("-" * len(hdr))


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def jsonable(x):
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def machine_info() -> dict:
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                                text=True, timeout=10).stdout.strip()
    except Exception:  # pragma: no cover
        commit = ""
    import taichi as ti
    return {"platform": platform.platform(), "processor": platform.processor(), "cpus": os.cpu_count(),
            "python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
            "taichi": ".".join(map(str, ti.__version__)), "commit": commit, "loadavg_start": os.getloadavg()}


def case_scenario(case: str, overrides: dict) -> Scenario:
    over = dict(overrides)
    if case == "J":
        over["contact.stop"] = False  # go on through the contact (t ~ 14 662 s)
    return Scenario.load(case).with_overrides(over)


def preset_settings(case: str) -> tuple[str, float]:
    solver = Scenario.load(case).data["solver"]
    return solver["integrator"], solver["dt"]


def first_event_time(result, kinds) -> float:
    return next((e.time for e in result.events if e.kind in kinds), math.inf)


def timed_simulate(sc: Scenario, profile: bool = False):
    """simulate() with the stepping wall (total minus set-up); optionally profiled."""
    if profile:
        with Profiler() as prof:
            r = simulate(sc, prepare=prof.attach)
        stepping = r.stats["wall_time"] - r.stats["setup_time"]
        return r, stepping, prof.shares(stepping)
    r = simulate(sc)
    return r, r.stats["wall_time"] - r.stats["setup_time"], None


def best_of(fn, min_time: float = 0.3, min_reps: int = 3, max_reps: int = 200) -> float:
    """Min wall time of one call of fn over repetitions (at least min_reps, ~min_time s)."""
    best = math.inf
    spent = 0.0
    reps = 0
    while reps < min_reps or (spent < min_time and reps < max_reps):
        t0 = perf()
        fn()
        dt = perf() - t0
        best = min(best, dt)
        spent += dt
        reps += 1
    return best


# ----------------------------------------------------------------------------------------
# 1. main: cases C and J, preset and paper settings
# ----------------------------------------------------------------------------------------
class _MainJob(NamedTuple):
    case: str
    label: str
    integrator: str
    dt: float
    span: float
    base: dict
    scenario: Scenario
    ref_dt: float
    chk_dt: float
    reps: int
    runs: list            # (stepping wall, Result) of each timed run


def bench_main(args) -> list[dict]:
    rows = []
    quick = args.quick
    preset_span = args.preset_span or (2000.0 if quick else FULL_SPAN)
    paper_span = args.paper_span or (2.0 if quick else 5.0)
    settings = [
        # label, integrator, dt, span, output interval, reference dt, reference-check dt, repeats
        ("preset", None, None, preset_span, 10.0, args.ref_dt, 2 * args.ref_dt, 3),
        ("paper", "euler", 0.001, paper_span, 0.1, args.paper_ref_dt, 2 * args.paper_ref_dt, 3),
    ]
    # warm-up: compile the kernel (or load it from the offline cache) outside any timing
    simulate(Scenario.load("C").with_overrides({"solver.t_end": 2.0}))
    jobs = []
    for case in args.cases:
        for label, integ, dt, span, dto, ref_dt, chk_dt, reps in settings:
            if label == "preset":  # the settings of the preset file
                integ, dt = preset_settings(case)
            base = {"solver.t_end": span, "solver.output_interval": dto}
            sc = case_scenario(case, {**base, "solver.integrator": integ, "solver.dt": dt})
            jobs.append(_MainJob(case, label, integ, dt, span, base, sc, ref_dt, chk_dt, reps, []))
    # the timed runs in rounds over all settings, so that a slow spell of the shared
    # machine (seen lasting ~20 s) does not fall on every run of one setting
    for rnd in range(max(j.reps for j in jobs)):
        for case, label, integ, dt, span, base, sc, ref_dt, chk_dt, reps, runs in jobs:
            if rnd < reps:
                log(f"[main] {case} {label}: {integ} dt={dt} over {span:g} s, timed run {rnd + 1} of {reps}")
                r, stepping, _ = timed_simulate(sc)
                runs.append((stepping, r))
    for case, label, integ, dt, span, base, sc, ref_dt, chk_dt, reps, runs in jobs:
        stepping, r = min(runs, key=lambda x: x[0])
        log(f"[main] {case} {label}: stepping {stepping:.2f} s (runs: {', '.join(f'{s:.2f}' for s, _ in runs)}); "
            f"profiled run")
        _rp, stepping_prof, prof = timed_simulate(sc, profile=True)
        log(f"[main]   reference {args.ref_integrator} dt={ref_dt} and check dt={chk_dt}")
        t0 = perf()
        ref = simulate(case_scenario(case, {**base, "solver.integrator": args.ref_integrator, "solver.dt": ref_dt}))
        ref_wall = perf() - t0
        chk = simulate(case_scenario(case, {**base, "solver.integrator": args.ref_integrator, "solver.dt": chk_dt}))
        err = alpha_error(r, ref)
        if label == "preset":
            args.refs[case] = (ref, span)
        t_contact = first_event_time(ref, ("contact",))
        t_remesh = first_event_time(ref, ("divide", "merge"))
        err_split = {"first_3_4_span": alpha_error(r, ref, 0.75 * span),
                     "before_first_remesh": alpha_error(r, ref, t_remesh - 1e-6),
                     "first_remesh_time": t_remesh,
                     "before_contact": alpha_error(r, ref, t_contact - 1e-6),
                     "contact_time": t_contact,
                     # how long the run, and the reference's own check, stay within the bound
                     "horizon_run": accuracy_horizon(r, ref, ACCURACY_BOUND),
                     "horizon_check": accuracy_horizon(chk, ref, ACCURACY_BOUND)}
        # |chk - ref| itself, not Richardson's |chk - ref| / (2^p - 1): at the end of a C
        # transfer the runs at 0.25, 0.125 and 0.0625 s no longer converge at the
        # integrator's order (a near-grazing slack/taut switch), so the estimate must not
        # assume it
        ref_err = alpha_error(chk, ref)
        if label == "preset":
            args.ref_errors[case] = ref_err
        st = r.stats
        setup = st["setup_time"]
        extrapolated = span < FULL_SPAN * (1 - 1e-9)
        row = {
            "case": case, "settings": label, "integrator": integ, "dt": dt, "span": span,
            "extrapolated": extrapolated, "status": r.status,
            "wall_span": stepping + setup, "setup": setup, "stepping_wall": stepping,
            "stepping_wall_runs": [s for s, _ in runs],
            "wall_full_transfer": setup + stepping * FULL_SPAN / span,
            "rtf": span / stepping, "steps": st["steps"], "newton_iterations": st["newton_iterations"],
            "factorizations": st["factorizations"], "newton_per_step": st["newton_iterations"] / st["steps"],
            "energy_imbalance": st["energy_imbalance"],
            "wall_per_newton": stepping / st["newton_iterations"],
            "remesh": {k: v for k, v in st.items() if k.startswith("remesh_")},
            "contact": str(r.first_contact()) if r.first_contact() else None,
            "profile": prof, "profiled_stepping_wall": stepping_prof,
            "contact_times": {"run": first_event_time(r, ("contact",)), "reference": t_contact,
                              "check": first_event_time(chk, ("contact",))},
            "alpha_error": err, "alpha_error_split": err_split, "reference": {"integrator": args.ref_integrator, "dt": ref_dt, "wall": ref_wall,
                                              "status": ref.status, "self_error_estimate": ref_err,
                                              "check_dt": chk_dt,
                                              "contact": str(ref.first_contact()) if ref.first_contact() else None,
                                              "check_contact": (str(chk.first_contact()) if chk.first_contact()
                                                                else None)},
            "peak_alpha": max(float(np.max(np.abs(ref[n]))) for n in ref.names if ".alpha[" in n),
        }
        rows.append(row)
        log(f"[main]   -> RTF {row['rtf']:.1f}, {row['newton_per_step']:.2f} it/step, "
            f"alpha error {err:.2e} rad (ref self-error ~{ref_err:.1e})")
    return rows


ACCURACY_BOUND = 1e-5  # rad, max |alpha| error over the run (issue 5)
CANDIDATES = (("generalized_alpha", 1.0), ("generalized_alpha", 2 / 3), ("generalized_alpha", 0.5),
              ("generalized_alpha", 0.25), ("bdf2", 0.5), ("bdf2", 0.25))
CANDIDATES_QUICK = (("generalized_alpha", 1.0), ("generalized_alpha", 0.5), ("bdf2", 0.25))


def bench_settings(args) -> list[dict]:
    """Candidate integrator settings over the preset span against the main reference: the
    table the preset defaults are chosen from (the fastest whose error is within the bound)."""
    rows = []
    for case in args.cases:
        if case not in args.refs:
            log(f"[settings] {case}: no reference (run the main section first); skipped")
            continue
        ref, span = args.refs[case]
        for integ, dt in (CANDIDATES_QUICK if args.quick else CANDIDATES):
            log(f"[settings] {case}: {integ} dt={dt:g} over {span:g} s")
            r, stepping, _ = timed_simulate(case_scenario(case, {"solver.t_end": span, "solver.output_interval": 10.0,
                                                                 "solver.integrator": integ, "solver.dt": dt}))
            st = r.stats
            rows.append({"case": case, "integrator": integ, "dt": dt, "span": span, "stepping_wall": stepping,
                         "steps": st["steps"], "newton_per_step": st["newton_iterations"] / st["steps"],
                         "energy_imbalance": st["energy_imbalance"],
                         "alpha_error": alpha_error(r, ref), "preset": (integ, dt) == preset_settings(case),
                         "contact": first_event_time(r, ("contact",))})
        # within the bound even if the reference is off by its own error estimate
        ref_err = args.ref_errors.get(case, 0.0)
        for r in rows:
            if r["case"] == case:
                r["reference_self_error"] = ref_err
        ok = [r for r in rows if r["case"] == case and r["alpha_error"] + ref_err <= ACCURACY_BOUND]
        if ok:
            min(ok, key=lambda r: r["stepping_wall"])["fastest_within_bound"] = True
    return rows


def print_settings(rows, echo=print):
    echo("")
    echo(f"Settings: candidate steps over the preset span vs the main reference; bound {ACCURACY_BOUND:g} rad "
         "(* = fastest with error + the reference's own error estimate within the bound, P = the preset);")
    echo("  energy bal = the run's energy balance, % of the energy change (stats['energy_imbalance']): a check of "
         "each run by itself, which J's chaos does not blur")
    hdr = (f"{'case':4s} {'settings':18s} {'span s':>7s} {'stepping s':>10s} {'steps':>7s} {'Newton/step':>11s} "
           f"{'max|dalpha| rad':>15s} {'energy bal':>10s} {'contact s':>9s}")
    echo_header(echo, hdr)
    for r in rows:
        mark = ("*" if r.get("fastest_within_bound") else " ") + ("P" if r["preset"] else " ")
        echo(f"{r['case']:4s} {r['integrator'] + ' dt=' + format(r['dt'], '.4g'):18s} {r['span']:7g} "
             f"{r['stepping_wall']:10.2f} {r['steps']:7d} {r['newton_per_step']:11.3f} {r['alpha_error']:15.3e} "
             f"{_pct(r.get('energy_imbalance', math.nan)):>10s} {r['contact']:9.1f} {mark}")


def _pct(share: float) -> str:
    """A share as '%', '-' where not measured (NaN, or results written before the column)."""
    return f"{100 * share:.3g} %" if math.isfinite(share) else "-"


def bench_order(args) -> list[dict]:
    """Backward Euler at dt = 1, 0.5 (, 0.25) s over the preset span against the preset's
    reference: the max |alpha| error over the whole span and over its first 3/4, the
    observed order of the finest pair, and the error of the paper's dt = 0.001 s
    extrapolated from it -- only where the observed order is ~1 (asymptotic range)."""
    rows = []
    span_default = args.preset_span or (2000.0 if args.quick else FULL_SPAN)
    dts = (1.0, 0.5) if args.quick else (1.0, 0.5, 0.25)
    for case in args.cases:
        ref, span = args.refs.get(case, (None, span_default))
        base = {"solver.t_end": span, "solver.output_interval": 10.0}
        if ref is None:
            ref = simulate(case_scenario(case, {**base, "solver.integrator": args.ref_integrator, "solver.dt": args.ref_dt}))
        t_early = 0.75 * span
        errs = {}
        for dt in dts:
            log(f"[order] {case}: euler dt={dt} over {span:g} s")
            r = simulate(case_scenario(case, {**base, "solver.integrator": "euler", "solver.dt": dt}))
            errs[dt] = (alpha_error(r, ref), alpha_error(r, ref, t_early))
            rows.append({"case": case, "span": span, "t_early": t_early, "integrator": "euler", "dt": dt,
                         "alpha_error": errs[dt][0], "alpha_error_early": errs[dt][1],
                         "stepping_wall": r.stats["wall_time"] - r.stats["setup_time"], "steps": r.stats["steps"],
                         "newton_per_step": r.stats["newton_iterations"] / r.stats["steps"],
                         "contact": str(r.first_contact()) if r.first_contact() else None})
        d1, d2 = dts[-2], dts[-1]
        row = {"case": case, "span": span, "t_early": t_early, "integrator": "euler", "dt": 0.001,
               "extrapolated": True, "from_dts": [d1, d2]}
        for k, key in ((0, "whole"), (1, "early")):
            e1, e2 = errs[d1][k], errs[d2][k]
            order = math.log(e1 / e2) / math.log(d1 / d2) if e1 > 0 and e2 > 0 else math.nan
            ok = 0.7 <= order <= 1.3
            row[f"order_{key}"] = order
            row[f"alpha_error_{key}"] = e2 * (0.001 / d2) ** order if ok else math.nan
        rows.append(row)
    return rows


def print_order(rows, echo=print):
    echo("")
    echo("Backward Euler accuracy over the preset span vs the reference of the main table; "
         "dt = 0.001 extrapolated (observed order of the two finest dt) only where that order is 0.7-1.3")
    hdr = (f"{'case':4s} {'span s':>7s} {'settings':17s} {'max|dalpha| rad':>16s} {'t<=3/4 span':>12s} "
           f"{'stepping s':>10s} {'Newton/step':>11s}")
    echo_header(echo, hdr)

    def fmt(x):
        return f"{x:.3e}" if math.isfinite(x) else "n/a"
    for r in rows:
        sett = f"euler dt={r['dt']:g}"
        if r.get("extrapolated"):
            echo(f"{r['case']:4s} {r['span']:7g} {sett:17s} {fmt(r['alpha_error_whole']):>16s} "
                 f"{fmt(r['alpha_error_early']):>12s}  extrapolated (observed order: whole span "
                 f"{r['order_whole']:.2f}, t<=3/4 span {r['order_early']:.2f}; n/a = not asymptotic)")
        else:
            echo(f"{r['case']:4s} {r['span']:7g} {sett:17s} {r['alpha_error']:16.3e} {r['alpha_error_early']:12.3e} "
                 f"{r['stepping_wall']:10.2f} {r['newton_per_step']:11.3f}")


def _fmt_horizon(split: dict) -> str:
    """'run / check' horizons of an accuracy split ('-' in results written before them)."""
    if "horizon_run" not in split:
        return "-"
    return " / ".join(format(split[k], ".0f") for k in ("horizon_run", "horizon_check"))


def print_main(rows, echo=print):
    echo("")
    echo("Main: wall time, real-time factor (simulated s / stepping wall s), Newton iterations, accuracy")
    echo("  wall(16000 s) = set-up + stepping; 'extrap' = stepping wall of the span scaled to 16 000 s")
    hdr = (f"{'case':4s} {'settings':16s} {'span s':>7s} {'wall(span) s':>12s} {'setup s':>7s} "
           f"{'wall(16000 s) s':>16s} {'RTF':>8s} {'steps':>7s} {'Newton/step':>11s} {'ms/Newton':>9s} "
           f"{'max|dalpha| rad':>15s} {'vs reference':>16s}")
    echo_header(echo, hdr)
    for r in rows:
        sett = f"{r['integrator']} dt={r['dt']:g}"
        full = f"{r['wall_full_transfer']:.1f}" + (" extrap" if r["extrapolated"] else "       ")
        echo(f"{r['case']:4s} {sett:16s} {r['span']:7g} {r['wall_span']:12.2f} {r['setup']:7.2f} {full:>16s} "
             f"{r['rtf']:8.2f} {r['steps']:7d} {r['newton_per_step']:11.3f} {1e3 * r['wall_per_newton']:9.3f} "
             f"{r['alpha_error']:15.3e} {r['reference']['integrator'] + ' dt=' + format(r['reference']['dt'], 'g'):>16s}")
    echo("")
    echo("Accuracy detail: max|dalpha| (rad) over the whole span, its first 3/4, before the reference's first "
         "remesh event and before its first contact; reference self-error ~ |ref(2 dt_ref) - ref(dt_ref)|;")
    echo(f"  within {ACCURACY_BOUND:g}: until when the run and ref(2 dt_ref) stay within the bound of the reference "
         "(s; inf = the whole span); energy bal: the run's energy balance, % of the energy change")
    hdr = (f"{'case':4s} {'settings':16s} {'whole span':>11s} {'t<=3/4 span':>11s} {'pre-remesh':>11s} {'(t remesh)':>10s} "
           f"{'pre-contact':>11s} {'(t contact)':>11s} {'ref self-err':>12s} {'peak|alpha|':>11s} "
           f"{'contact t: run / ref / ref(2dt)':>32s} {'within: run / ref(2dt)':>22s} {'energy bal':>10s}")
    echo_header(echo, hdr)
    for r in rows:
        e = r["alpha_error_split"]
        ct = r["contact_times"]
        sett = f"{r['integrator']} dt={r['dt']:g}"
        echo(f"{r['case']:4s} {sett:16s} {r['alpha_error']:11.3e} {e['first_3_4_span']:11.3e} "
             f"{e['before_first_remesh']:11.3e} "
             f"{e['first_remesh_time']:10.1f} {e['before_contact']:11.3e} {e['contact_time']:11.1f} "
             f"{r['reference']['self_error_estimate']:12.2e} {r['peak_alpha']:11.4f} "
             f"{' / '.join(format(x, '.1f') if math.isfinite(x) else 'none' for x in ct.values()):>32s} "
             f"{_fmt_horizon(e):>22s} {_pct(r.get('energy_imbalance', math.nan)):>10s}")
    echo("")
    echo("Profile (separate run with the stepper's timing hooks; exclusive times, % of the stepping wall)")
    hdr = (f"{'case':4s} {'settings':16s} {'kernel':>7s} {'assembly':>8s} {'linear':>7s} {'(factor':>8s} "
           f"{'solve)':>7s} {'rest':>6s} | rest = {'step-py':>7s} {'contact':>7s} {'observ':>7s} "
           f"{'remesh':>7s} {'v-jump':>7s} {'other':>6s} | {'overhead':>8s}")
    echo_header(echo, hdr)
    for r in rows:
        s = r["profile"]["share"]
        sett = f"{r['integrator']} dt={r['dt']:g}"
        ovh = r["profiled_stepping_wall"] / r["stepping_wall"] - 1.0
        echo(f"{r['case']:4s} {sett:16s} {100 * s['kernel']:6.1f}% {100 * s['assembly']:7.1f}% "
             f"{100 * s['linear']:6.1f}% {100 * s['factorize']:7.1f}% {100 * s['solve']:6.1f}% "
             f"{100 * s['rest']:5.1f}% |        {100 * s['step_python']:6.1f}% {100 * s['contact']:6.1f}% "
             f"{100 * s['observables']:6.1f}% {100 * s['remesh']:6.1f}% {100 * s['velocity_jump']:6.1f}% "
             f"{100 * s['other']:5.1f}% | {100 * ovh:+7.1f}%")
    echo("  overhead: profiled stepping wall / timed stepping wall - 1 (wrappers + machine noise)")
    echo("")
    echo("Per call (profiled run), microseconds: kernel/assembly per Newton iteration, factor/solve per call, "
         "Python of step() per iteration, contact check per step")
    hdr = (f"{'case':4s} {'settings':16s} {'kernel':>8s} {'assembly':>9s} {'factor':>8s} {'solve':>8s} "
           f"{'step-py/it':>10s} {'contact/step':>12s} {'ms/step':>8s}")
    echo_header(echo, hdr)
    for r in rows:
        p = r["profile"]
        sec, calls = p["seconds"], p["calls"]
        sett = f"{r['integrator']} dt={r['dt']:g}"

        def us(c):
            return 1e6 * sec[c] / calls[c] if calls[c] else math.nan
        echo(f"{r['case']:4s} {sett:16s} {us('kernel'):8.1f} {us('assembly'):9.1f} {us('factorize'):8.1f} "
             f"{us('solve'):8.1f} {1e6 * sec['step_python'] / r['newton_iterations']:10.1f} "
             f"{us('contact'):12.1f} {1e3 * p['wall'] / r['steps']:8.3f}")


# ----------------------------------------------------------------------------------------
# 2. scaling: one tether, 8 ... 4096 elements, climber at rest
# ----------------------------------------------------------------------------------------
def numpy_element(sim, sv, sa, jacobian=True):
    en = sim.mesh.elem_nodes
    prop = sim.mesh.elem_prop
    q, v, a = sim.q, sim.v, sim.acc
    qe, ve, ae = (np.concatenate([x[en[:, 0]], x[en[:, 1]]], axis=1) for x in (q, v, a))
    mu = sim.mu
    r = _ref.element_residual(qe, ve, ae, prop[:, 0], prop[:, 1], prop[:, 2], mu)
    J = _ref.element_jacobian(qe, ve, ae, prop[:, 0], prop[:, 1], prop[:, 2], mu, sv, sa) if jacobian else None
    _ref.node_residual(q[:, :3], a[:, :3], sim.mesh.node_mass, mu)
    return r, J


def bench_scaling(args) -> list[dict]:
    rows = []
    steps = args.scaling_steps or (10 if args.quick else 20)
    for n in args.elements:
        sc = Scenario.load("single").with_overrides({"tether.elements": n, "climber.1.speed": 0.0})
        log(f"[scaling] {n} elements: set-up (equilibrium)")
        row = {"elements": n, "steps": steps}
        try:
            t0 = perf()
            sim = _simulation.Simulation(sc)
            row["setup"] = perf() - t0
            dt = sim.dt
            row["integrator"], row["dt"] = sim.integrator, dt
            sim.advance(sim.t + 2 * dt)  # warm-up
            it0 = sim.stats["newton_iterations"]
            per = []
            for _ in range(steps):
                t0 = perf()
                sim.advance(sim.t + dt)
                per.append(perf() - t0)
            iters = sim.stats["newton_iterations"] - it0
            row.update(nodes=sim.mesh.n_nodes, unknowns=sim.newton.n, nnz=sim.newton.nnz,
                       step_min=min(per), step_median=float(np.median(per)), step_total=sum(per),
                       newton_iterations=iters, per_newton=sum(per) / iters)
            with Profiler() as prof:
                prof.attach(sim)
                t0 = perf()
                for _ in range(steps):
                    sim.advance(sim.t + dt)
                wall = perf() - t0
            row["profile"] = prof.shares(wall)
            # element kernel: Taichi (residual + Jacobian, 8x8 per element) vs NumPy reference
            sv, sa = 1.5, 2.25  # BDF2 c0/h and (c0/h)^2 at h = 1 s
            ev = sim.ev
            ev.evaluate(sim.q, sim.v, sim.acc, sv, sa, jacobian=True)
            r_np, J_np = numpy_element(sim, sv, sa)
            scale_J = np.abs(J_np).max(axis=(1, 2), keepdims=True)
            row["kernel_vs_numpy_maxrel_jac"] = float(np.max(np.abs(ev.elem_jac - J_np) / scale_J))
            row["taichi_jac"] = best_of(lambda: ev.evaluate(sim.q, sim.v, sim.acc, sv, sa, jacobian=True))
            row["taichi_res"] = best_of(lambda: ev.evaluate(sim.q, sim.v, sim.acc, sv, sa, jacobian=False))
            row["numpy_jac"] = best_of(lambda: numpy_element(sim, sv, sa, True), min_time=0.3, min_reps=3)
            row["numpy_res"] = best_of(lambda: numpy_element(sim, sv, sa, False), min_time=0.3, min_reps=3)
            row["status"] = "ok"
        except Exception as exc:  # report, do not hide
            row["status"] = f"failed: {type(exc).__name__}: {exc}"
            log(f"[scaling]   {row['status']}")
        rows.append(row)
    return rows


def print_scaling(rows, echo=print):
    echo("")
    first = rows[0] if rows else {}
    echo(f"Scaling: preset 'single' (1 tether), climber at rest, {first.get('integrator')} dt = {first.get('dt')} s "
         "(the preset's; the factorization is reused across steps); per step after 2 warm-up steps")
    hdr = (f"{'elements':>8s} {'unknowns':>8s} {'setup s':>8s} {'ms/step min':>11s} {'ms/step med':>11s} "
           f"{'Newton/step':>11s} {'ms/Newton':>9s} {'kernel':>7s} {'assem':>6s} {'linear':>7s} {'rest':>6s} | "
           f"{'Taichi ms':>9s} {'NumPy ms':>9s} {'NumPy/Ti':>8s} | {'Ti res ms':>9s} {'NumPy res':>9s} {'ratio':>6s}")
    echo_header(echo, hdr)
    for r in rows:
        if r["status"] != "ok":
            echo(f"{r['elements']:8d} {r['status']}")
            continue
        s = r["profile"]["share"]
        echo(f"{r['elements']:8d} {r['unknowns']:8d} {r['setup']:8.2f} {1e3 * r['step_min']:11.3f} "
             f"{1e3 * r['step_median']:11.3f} {r['newton_iterations'] / r['steps']:11.2f} "
             f"{1e3 * r['per_newton']:9.3f} {100 * s['kernel']:6.1f}% {100 * s['assembly']:5.1f}% "
             f"{100 * s['linear']:6.1f}% {100 * s['rest']:5.1f}% | {1e3 * r['taichi_jac']:9.3f} "
             f"{1e3 * r['numpy_jac']:9.2f} {r['numpy_jac'] / r['taichi_jac']:8.1f} | {1e3 * r['taichi_res']:9.3f} "
             f"{1e3 * r['numpy_res']:9.2f} {r['numpy_res'] / r['taichi_res']:6.1f}")
    echo("  setup: Simulation() incl. the equilibrium solve (excluded from the per-step times)")
    echo("  Taichi/NumPy: one evaluation of all elements (+ lumped masses) with the 8x8 Jacobians "
         "(NumPy: complex step), min of repeats; 'res': residual only")


# the peak RSS of a subprocess, prepended to the start-up and RSS snippets
HWM_SNIPPET = r"""
import resource
def _hwm_kib():
    # VmHWM: peak RSS of this process image (ru_maxrss would also count the parent's RSS
    # at fork time: Linux keeps the high-water mark across fork + execve)
    try:
        for line in open("/proc/self/status"):
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
"""


# ----------------------------------------------------------------------------------------
# 3. start-up
# ----------------------------------------------------------------------------------------
def bench_startup(args) -> dict:
    """benchmarks/startup.py's process measurements (C and J, cold and warm, 2 rounds)."""
    import startup
    return {"processes": startup.bench_processes(args.cases, 2, echo=log)}


def print_startup(s, echo=print):
    import startup
    startup.report(s, echo)


# ----------------------------------------------------------------------------------------
# 3a. floor: the least a SciPy-Newton iteration costs; the preset steps as multiples of it
# ----------------------------------------------------------------------------------------
FLOOR_ITERATIONS = 10000   # ~0.1 s a loop, as long as a case run: a burst of the machine favours neither
FLOOR_ROUNDS = 7    # interleaved rounds (minimum of each): the machine changes speed between them
STEP_ALONE = 1000   # steps of Simulation.step alone, from t = 10 s (J remeshes first at ~2240 s)


def floor_parts(case: str = "C"):
    """(loop, launch, solve) on ``case``'s mesh after 10 s of its preset run: callables of
    FLOOR_ITERATIONS iterations of the floor loop, of the bound launch alone and of the
    solve alone.  The floor loop is what a Newton iteration cannot do without: one bound
    launch of the element kernel (residual only: the matrix is reused), one
    SuperLU.solve of the case's Newton matrix (factorized at that state), the update
    copied into a preallocated array (it has to reach the kernel's inputs) and the
    convergence test max |dz| <= tol."""
    from pse_taichi.core.integrators import implicit_form, tangent_scales
    sim = _simulation.Simulation(Scenario.load(case))
    sim.advance(10.0)
    st, ev, h = sim, sim.ev, sim.dt
    cv, ca, *_ = implicit_form(sim.integrator, h, st.h_prev, st.depth, st.q, st.v, st.acc, st.acc_b, st.q_prev,
                               st.v_prev)
    sv, sa = tangent_scales(h, cv, ca)
    ev.evaluate(st.q, st.v, st.acc, sv, sa, jacobian=True)
    res, J = sim.newton.assemble(ev, st.q, st.mult, sim.p_target(sim.t), h * h)
    lu = spla.splu(J)
    rhs = -res
    ev.evaluate(st.q, st.v, st.acc, sv, sa, jacobian=False)  # the header now asks for the residual only
    launch = ev.launch
    solve, tol, dzbuf = lu.solve, sim.tol, np.empty_like(rhs)
    n = FLOOR_ITERATIONS

    def loop():
        for _ in range(n):
            launch()
            dz = solve(rhs)
            dzbuf[:] = dz
            _converged = np.abs(dz).max() <= tol

    def launches():
        for _ in range(n):
            launch()

    def solves():
        for _ in range(n):
            solve(rhs)

    return loop, launches, solves


def bench_floor(args) -> dict:
    """The floor (floor_parts) and cases C and J at their preset settings over the preset
    span, with the output rows every 10 s and without (one row at the end: the same
    steps), in interleaved rounds; the minimum of each."""
    span = args.preset_span or (2000.0 if args.quick else FULL_SPAN)
    rounds = FLOOR_ROUNDS
    loop, launches, solves = floor_parts("C")
    own_j, _l, _s = floor_parts("J")     # J's floor loop on its own mesh: what its iterations cost at least
    simulate(Scenario.load("C").with_overrides({"solver.t_end": 2.0}))   # warm-up
    parts = {"floor": loop, "launch": launches, "solve": solves, "floor_J": own_j}
    best = {k: math.inf for k in parts}
    runs = {(c, rows): [] for c in ("C", "J") for rows in (True, False)}
    alone = {"C": math.inf, "J": math.inf}
    for rnd in range(rounds):
        for k, fn in parts.items():
            t0 = perf()
            fn()
            best[k] = min(best[k], (perf() - t0) / FLOOR_ITERATIONS)
        for case in alone:
            # Simulation.step alone: no advance loop, output rows, contact checks or remeshing
            sim = _simulation.Simulation(case_scenario(case, {}))
            sim.advance(10.0)
            t0 = perf()
            for _ in range(STEP_ALONE):
                sim.step(sim.dt)
            alone[case] = min(alone[case], (perf() - t0) / STEP_ALONE)
        for (case, rows), out in runs.items():
            log(f"[floor] round {rnd + 1} of {rounds}: {case} preset over {span:g} s, "
                f"{'rows every 10 s' if rows else 'no output rows'}")
            r, stepping, _ = timed_simulate(case_scenario(case, {"solver.t_end": span,
                                                                 "solver.output_interval": 10.0 if rows else span}))
            out.append((stepping, r.stats["steps"], r.stats["newton_iterations"]))
    cases = {}
    for (case, rows), out in runs.items():
        stepping, steps, its = min(out)
        cases.setdefault(case, {"steps": steps, "newton_per_step": its / steps,
                                "step_alone": {"ms_per_step": 1e3 * alone[case],
                                               "floor_multiple": alone[case] / best["floor"]}})[
            "with_rows" if rows else "no_rows"] = {"ms_per_step": 1e3 * stepping / steps,
                                                   "floor_multiple": stepping / steps / best["floor"],
                                                   "stepping_runs": [x[0] for x in out]}
    return {"span": span, "rounds": rounds, "iterations": FLOOR_ITERATIONS, "floor": best["floor"],
            "launch": best["launch"], "solve": best["solve"], "floor_J": best["floor_J"], "cases": cases}


def print_floor(r, echo=print):
    echo("")
    echo(f"Floor: per Newton iteration, one bound launch of the element kernel (residual) on case C's mesh + one "
         f"SuperLU.solve of C's Newton matrix + the update copied and max|dz| <= tol; min of {r['rounds']} rounds "
         f"of {r['iterations']} iterations, interleaved with the runs below")
    echo(f"  floor {1e6 * r['floor']:.1f} us (launch alone {1e6 * r['launch']:.1f} us, solve alone "
         f"{1e6 * r['solve']:.1f} us)")
    hdr = (f"{'case':4s} {'span s':>7s} {'steps':>6s} {'Newton/step':>11s} {'ms/step':>8s} {'x floor':>8s} | "
           f"{'no rows: ms/step':>16s} {'x floor':>8s} | {'step alone: ms':>14s} {'x floor':>8s}")
    echo_header(echo, hdr)
    for case, c in r["cases"].items():
        a, b = c["with_rows"], c["no_rows"]
        d = c.get("step_alone", {"ms_per_step": math.nan, "floor_multiple": math.nan})
        echo(f"{case:4s} {r['span']:7g} {c['steps']:6d} {c['newton_per_step']:11.3f} {a['ms_per_step']:8.4f} "
             f"{a['floor_multiple']:8.2f} | {b['ms_per_step']:16.4f} {b['floor_multiple']:8.2f} | "
             f"{d['ms_per_step']:14.4f} {d['floor_multiple']:8.2f}")
    echo("  ms/step: the preset run's stepping wall per step (output rows every 10 s, contact checks, remeshing "
         "included); no rows: the same steps with one output row at the end; step alone: Simulation.step(dt) "
         f"{STEP_ALONE} times from t = 10 s (no advance loop, rows, contact checks or remeshing)")
    if "floor_J" in r and "J" in r["cases"]:
        nj = r["cases"]["J"]["newton_per_step"]
        echo(f"  J's own floor (the same loop on J's mesh and Newton matrix) {1e6 * r['floor_J']:.1f} us: its "
             f"{nj:.3f} Newton iterations per step cost at least {nj * r['floor_J'] / r['floor']:.2f}x C's floor")


# ----------------------------------------------------------------------------------------
# 3b. kernel launch overhead (empty kernels with the evaluator's signature)
# ----------------------------------------------------------------------------------------
def bench_launch(args) -> dict:
    import taichi as ti
    _evaluators.init_taichi()
    f64 = ti.f64

    def nd(k, dt=f64):
        return ti.types.ndarray(dtype=dt, ndim=k)

    @ti.kernel
    def empty14(q: nd(2), v: nd(2), a: nd(2), en: nd(2, ti.i32), ep: nd(2), nm: nd(1), sc: nd(2), mu: f64,
                wj: ti.i32, er: nd(2), ej: nd(3), et: nd(1), nr: nd(2), nj: nd(3)):
        for e in range(en.shape[0]):
            er[e, 0] = q[e, 0]
        for n in range(nm.shape[0]):
            nr[n, 0] = a[n, 0]

    @ti.kernel
    def empty4(qva: nd(3), en: nd(2, ti.i32), prop: nd(2), mu: f64, wj: ti.i32, out: nd(2)):
        for e in range(en.shape[0]):
            out[e, 0] = qva[0, e, 0]
        for n in range(prop.shape[0]):
            out[n, 1] = qva[1, n, 0]

    @ti.kernel
    def empty1(q: nd(2)):
        for e in range(q.shape[0]):
            q[e, 0] += 1.0

    N, E = 9, 8
    q = np.zeros((N, 4))
    en = np.c_[np.arange(E), np.arange(1, E + 1)].astype(np.int32)
    a14 = (q, q.copy(), q.copy(), en, np.zeros((E, 3)), np.zeros(N), np.zeros((3, 4)), 1.0, 1, np.zeros((E, 8)),
           np.zeros((E, 8, 8)), np.zeros(E), np.zeros((N, 3)), np.zeros((N, 3, 3)))
    a4 = (np.zeros((3, N, 4)), en, np.zeros((N, 3)), 1.0, 1, np.zeros((N, 85)))
    ev = _evaluators.ElementEvaluator(en, np.tile([2.88e-3, 1.44e5, 0.0], (E, 1)), np.zeros(N), 3.986e14)
    q[:, 0] = 4.3e7 - np.linspace(0, 1e6, N)
    q[:, 3] = np.linspace(0, 1e6, N)
    z = q * 0
    fns = {"evaluate (8 elements, jacobian)": lambda: ev.evaluate(q, z, z, 1.5, 2.25),
           "evaluate (8 elements, residual only)": lambda: ev.evaluate(q, z, z, 1.5, 2.25, jacobian=False),
           "empty kernel, same 12 ndarray + 2 scalar args": lambda: empty14(*a14),
           "empty kernel, 4 ndarray + 2 scalar args (packed)": lambda: empty4(*a4),
           "element kernel launch (8 elements), Taichi's call": lambda: ev._kernel._plain(),
           "element kernel launch (8 elements), bound": lambda: ev._kernel(),
           "empty kernel, 1 ndarray arg": lambda: empty1(q),
           "empty kernel, 1 ndarray arg, bound": BoundKernel(empty1, q)}
    ts = {k: [] for k in fns}
    for fn in fns.values():
        fn()
    for _ in range(2000):  # interleaved, so that load changes hit all alike
        for k, fn in fns.items():
            t0 = perf()
            fn()
            ts[k].append(perf() - t0)
    return {k: {"min": min(v), "median": float(np.median(v))} for k, v in ts.items()}


def print_launch(r, echo=print):
    echo("")
    echo("Kernel launch overhead (2000 calls each, interleaved, microseconds)")
    hdr = f"{'kernel':52s} {'min':>7s} {'median':>7s}"
    echo_header(echo, hdr)
    for k, v in r.items():
        echo(f"{k:52s} {1e6 * v['min']:7.1f} {1e6 * v['median']:7.1f}")


# ----------------------------------------------------------------------------------------
# 4. peak RSS of a case J transfer
# ----------------------------------------------------------------------------------------
RSS_SNIPPET = HWM_SNIPPET + r"""
import json, sys, time
from pse_taichi import Scenario, simulate
if sys.argv[1] == "single":
    from pse_taichi.simulation import Simulation
    t0 = time.perf_counter()
    sim = Simulation(Scenario.load("single").with_overrides({"tether.elements": int(sys.argv[2]),
                                                             "climber.1.speed": 0.0}))
    t1 = time.perf_counter()
    hwm_setup = _hwm_kib()
    sim.advance(5.0)
    print(json.dumps({"status": "ok", "setup": t1 - t0, "steps": sim.stats["steps"], "wall": time.perf_counter() - t0,
                      "maxrss_setup_kib": hwm_setup, "maxrss_kib": _hwm_kib()}))
    sys.exit(0)
t_end = float(sys.argv[2])
over = {"contact.stop": False, "solver.t_end": t_end}
if len(sys.argv) > 3:
    over["solver.dt"] = float(sys.argv[3])
r = simulate(Scenario.load("J").with_overrides(over))
print(json.dumps({"status": r.status, "steps": r.stats["steps"], "wall": r.stats["wall_time"],
                  "remesh": {k: v for k, v in r.stats.items() if k.startswith("remesh_")},
                  "contact": str(r.first_contact()) if r.first_contact() else None,
                  "maxrss_kib": _hwm_kib(), "ru_maxrss_kib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}))
"""


def _rss_run(argv) -> dict:
    p = subprocess.run([sys.executable, "-c", RSS_SNIPPET, *map(str, argv)], cwd=ROOT,
                       env=dict(os.environ, TI_SKIP_VERSION_CHECK="ON"), capture_output=True, text=True,
                       timeout=3600)
    if p.returncode != 0:
        return {"status": "failed", "stderr": p.stderr[-2000:]}
    return json.loads(p.stdout.strip().splitlines()[-1])


def bench_rss(args) -> dict:
    span = args.rss_span or (2000.0 if args.quick else FULL_SPAN)
    log(f"[rss] case J over {span:g} s in a subprocess")
    out = _rss_run(["J", span])
    out["span"] = span
    # ten times longer (climbers at rest after the transfer): at dt = 1 s to keep the
    # suite short -- the memory held does not depend on the step, only on the output rows
    log(f"[rss] case J over {10 * span:g} s (dt = 1 s) in a subprocess")
    out["ten_times"] = dict(_rss_run(["J", 10 * span, 1.0]), span=10 * span, dt=1.0)
    n = max(args.elements)
    log(f"[rss] preset single, {n} elements: set-up + 5 steps in a subprocess")
    big = _rss_run(["single", n])
    big["elements"] = n
    out["single_largest"] = big
    return out


def bench_cprofile(args, path: Path) -> str:
    import cProfile
    import io
    import pstats
    span = 2000.0
    log(f"[cprofile] case C preset over {span:g} s under cProfile -> {path}")
    simulate(Scenario.load("C").with_overrides({"solver.t_end": 2.0}))
    sc = Scenario.load("C").with_overrides({"solver.t_end": span})
    pr = cProfile.Profile()
    pr.enable()
    simulate(sc)
    pr.disable()
    buf = io.StringIO()
    st = pstats.Stats(pr, stream=buf)
    st.sort_stats("tottime").print_stats(30)
    st.sort_stats("cumulative").print_stats(40)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(buf.getvalue())
    return str(path)


def print_rss(r, echo=print):
    echo("")
    echo("Peak RSS (VmHWM of /proc/self/status in a fresh subprocess)")
    if r.get("status") == "failed":
        echo(f"  case J over {r['span']:g} s: FAILED\n{r['stderr']}")
        return
    label = "full transfer" if r["span"] >= FULL_SPAN else f"{r['span']:g} s only (quick), not the full transfer"
    echo(f"  case J (contact.stop = false), {label}: {r['maxrss_kib'] / 1024:.1f} MiB peak RSS; "
         f"{r['steps']} steps, {r['wall']:.1f} s wall, status {r['status']}, {r['remesh']}, contact: {r['contact']}")
    x = r.get("ten_times")
    if x:
        if x.get("status") == "failed":
            echo(f"  case J over {x['span']:g} s: FAILED\n{x['stderr']}")
        else:
            echo(f"  case J, {x['span']:g} s (10x, dt = {x['dt']:g} s): {x['maxrss_kib'] / 1024:.1f} MiB peak RSS; "
                 f"{x['steps']} steps, {x['wall']:.1f} s wall, status {x['status']}")
    b = r.get("single_largest")
    if b:
        if b.get("status") != "ok":
            echo(f"  preset single, {b['elements']} elements: FAILED\n{b.get('stderr', '')}")
        else:
            echo(f"  preset single, {b['elements']} elements (climber at rest): {b['maxrss_setup_kib'] / 1024:.1f} MiB "
                 f"after Simulation() (equilibrium {b['setup']:.1f} s), {b['maxrss_kib'] / 1024:.1f} MiB after "
                 f"{b['steps']} steps")


# ----------------------------------------------------------------------------------------
def main(argv=None) -> int:
    import warnings

    # the runs' energy balance is a column of the tables; its warning would only repeat it
    warnings.filterwarnings("ignore", message=".*energy balance is off", category=RuntimeWarning)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="short spans (extrapolated), a few minutes")
    ap.add_argument("--cases", default="C,J")
    ap.add_argument("--only", default="main,floor,settings,order,scaling,startup,launch,rss", help="sections to run")
    ap.add_argument("--cprofile", action="store_true",
                    help="also run case C (preset, quick span) under cProfile; top functions to a .txt")
    ap.add_argument("--preset-span", type=float, help="span of the preset runs, s (default 16000, quick 2000)")
    ap.add_argument("--paper-span", type=float, help="span of the paper-settings runs, s (default 5, quick 2)")
    ap.add_argument("--ref-integrator", default="generalized_alpha", help="integrator of the reference runs")
    ap.add_argument("--ref-dt", type=float, default=0.125, help="reference dt for the preset runs, s")
    ap.add_argument("--paper-ref-dt", type=float, default=0.0005, help="reference dt for the paper runs, s")
    ap.add_argument("--elements", default="8,64,512,4096", help="scaling: elements per tether")
    ap.add_argument("--scaling-steps", type=int, help="scaling: timed steps (default 20, quick 10)")
    ap.add_argument("--rss-span", type=float, help="span of the RSS run, s (default 16000, quick 2000)")
    ap.add_argument("--out", help="JSON file (default benchmarks/results/<mode>-<stamp>.json)")
    args = ap.parse_args(argv)
    args.cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    args.refs = {}
    args.ref_errors = {}
    args.elements = [int(x) for x in args.elements.split(",") if x.strip()]
    only = set(args.only.split(","))
    mode = "quick" if args.quick else "full"
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    out_path = Path(args.out) if args.out else HERE / "results" / f"{mode}-{stamp}.json"
    t_start = perf()
    res = {"mode": mode, "started": stamp, "machine": machine_info(), "argv": sys.argv[1:],
           "profile_method": "the stepper's timing hooks and timers around the public output and remesh calls (exclusive times), separate run"}
    log(f"bench ({mode}); load average {os.getloadavg()}")
    out_path.parent.mkdir(parents=True, exist_ok=True)
    # (name, measure, print), in the order they run and print
    sections = (("main", bench_main, print_main), ("floor", bench_floor, print_floor),
                ("settings", bench_settings, print_settings),
                ("order", bench_order, print_order), ("scaling", bench_scaling, print_scaling),
                ("startup", bench_startup, print_startup), ("launch", bench_launch, print_launch),
                ("rss", bench_rss, print_rss))
    for name, fn, _print in sections:
        if name in only:
            res[name] = fn(args)
            out_path.write_text(json.dumps(jsonable(res), indent=1))  # partial results survive a crash
    if args.cprofile:
        res["cprofile"] = bench_cprofile(args, out_path.with_suffix(".cprofile.txt"))
    res["machine"]["loadavg_end"] = os.getloadavg()
    res["bench_wall"] = perf() - t_start
    lines = []
    echo = lines.append
    m = res["machine"]
    echo(f"PSE benchmark ({mode}), commit {m['commit']}, {m['cpus']} CPUs, Python {m['python']}, NumPy {m['numpy']}, "
         f"SciPy {m['scipy']}, Taichi {m['taichi']}")
    echo(f"load average at start {tuple(round(x, 2) for x in m['loadavg_start'])}, "
         f"at end {tuple(round(x, 2) for x in m['loadavg_end'])}; suite wall {res['bench_wall']:.0f} s")
    for name, _fn, print_section in sections:
        if name in res:
            print_section(res[name], echo)
    text = "\n".join(lines)
    print(text)
    res["table"] = text
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(json.dumps(jsonable(res), indent=1))
    print(f"\nwrote {out_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
