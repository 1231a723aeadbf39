"""Ensembles of runs from nudged initial states: ``pse study ensemble``.

The moving-mesh cases (H-L) are chaotic: the rounding of one run already moves case J's
libration by ~1e-3 rad within 4000 s and its first contact by thousands of seconds, for
any time step and Newton tolerance (``benchmarks/sensitivity.py``).  One run of such a case
is one sample; what a time step, a mesh or a design change has to preserve is the
distribution.  An ensemble runs the scenario ``members`` times, member 0 as given and
member k >= 1 with the first climber's node moved by ``eps`` metres in a random direction
(seeded, so an ensemble repeats bit for bit), at one or several time steps, and reports
per time step:

- the first contact: how many members touch (k of n), the 95 % one-sided
  Clopper-Pearson upper bound of the contact probability that k of n allows
  (:func:`pse_taichi.analysis.metrics.contact_probability_bound`; ``P95 <=``), and the
  mean, spread and range of the time;
- peak and final |alpha| (max over libration lines, deg) and the minimum separation;
- the spread of alpha over the members at each output time (max over lines of the
  standard deviation, rad) and the *horizon*: the first time it exceeds ``bound``, up to
  which one run gives the libration to ``bound``;
- against the ensemble at the first time step: Fisher's exact p-value of the number of
  members that touch (scipy.stats.fisher_exact), and the two-sample Kolmogorov-Smirnov
  p-values of the contact times and of the peak |alpha| (scipy.stats.ks_2samp).  A small
  p says that the two steps sample different distributions.

Members run on the Dask runner of :mod:`pse_taichi.analysis.runner` (worker processes,
each with its own Taichi runtime; or an existing cluster), in this process for one job,
as batches: the members of one time step stepped together by one task
(:mod:`pse_taichi.analysis.batching`), each member's numbers those of its single run.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..scenario import Scenario, ScenarioError
from .metrics import contact_probability_bound, finite_min

HORIZON_BOUND = 1e-5  # rad: the libration accuracy the benchmark targets ask of one run


MAX_EPS = 1.0  # m: a nudge samples the rounding-level spread of a chaotic case, not another scenario


def eps_problem(eps: float) -> str | None:
    """What is wrong with a nudge length ``eps`` (m), or None: it must be 0 < eps <= MAX_EPS."""
    if eps > 0 and eps <= MAX_EPS:
        return None
    return f"must be a length 0 < eps <= {MAX_EPS:g} m (a nudge of the first climber's node), got {eps:g}"


def nudges(members: int, eps: float, seed: int = 0) -> np.ndarray:
    """(members, 3) displacements, m: row 0 zero, the others of length ``eps`` (0 < eps <=
    :data:`MAX_EPS`) in random directions from ``numpy.random.default_rng(seed)``."""
    if members < 1:
        raise ValueError(f"an ensemble needs at least one member, got {members}")
    if problem := eps_problem(eps):
        raise ValueError(f"eps {problem}")
    d = np.random.default_rng(seed).normal(size=(members, 3))
    d *= eps / np.linalg.norm(d, axis=1, keepdims=True)
    d[0] = 0.0
    return d


def _member_scenario(source: str, overrides, dt: float | None) -> Scenario:
    """The members' scenario: ``source`` (preset or TOML path) with ``overrides``, at ``dt``
    (s; None: the scenario's)."""
    sc = Scenario.load(source).with_overrides(overrides)
    if dt is not None:
        sc = sc.with_overrides({"solver.dt": dt})
    if not sc.climbers():
        raise ScenarioError(f"{source}: an ensemble nudges the first climber, and there is none")
    return sc


def _nudger(displacement):
    return lambda sim: sim.nudge_climber(0, displacement)


def member_measures(result, wall: float) -> dict:
    """A member's numbers from its Result: the time series of alpha and the summary numbers
    (picklable: a worker's return value); ``wall``: its wall time, s."""
    from .metrics import min_separation
    from .studies import alpha_names, final_alpha, peak_alpha

    names = alpha_names(result)
    ev = result.first_contact()
    return {"dt": result.scenario.solver.dt, "status": result.status, "time": result.time, "alpha_names": names,
            "alpha": np.array([result[n] for n in names]),
            "contact_time": ev.time if ev is not None else math.nan,
            "peak_alpha": peak_alpha(result), "final_alpha": final_alpha(result),
            "min_separation": min_separation(result), "steps": result.stats["steps"], "wall": wall}


def run_member(source: str, overrides, dt: float | None, displacement) -> dict:
    """One member: the scenario ``source`` (preset or TOML path) with ``overrides``, at
    ``dt`` (s; None: the scenario's), its first climber's node moved by ``displacement``
    (m).  Returns :func:`member_measures`."""
    from ..simulation import simulate     # here: the nudges and the spec checks need no Taichi

    sc = _member_scenario(source, overrides, dt)
    t0 = time.perf_counter()
    r = simulate(sc, prepare=_nudger(displacement))
    return member_measures(r, time.perf_counter() - t0)


def run_members(source: str, overrides, dt: float | None, displacements, solver: str = "superlu") -> list[dict]:
    """Members of one time step as one batch (:func:`pse_taichi.analysis.batch.run_batch`;
    where they cannot batch, it runs them one after another): what :func:`run_member`
    returns for each displacement, in order, each member's ``wall`` its share of the
    batch's wall time, s.  ``solver``: the batch's (:func:`~pse_taichi.analysis.batch.run_batch`)."""
    from .batch import run_batch

    sc = _member_scenario(source, overrides, dt)
    t0 = time.perf_counter()
    results, _info = run_batch(sc, [_nudger(d) for d in displacements], solver=solver)
    wall = (time.perf_counter() - t0) / len(results)
    return [member_measures(r, wall) for r in results]


@dataclass
class Ensemble:
    """The members of each time step (in member order) and the nudges they started from."""
    source: str
    eps: float
    seed: int
    displacements: np.ndarray                       # (members, 3), m
    runs: dict[float, list[dict]] = field(default_factory=dict)  # dt -> members
    bound: float = HORIZON_BOUND

    def spread(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Output times at which every member is still running, and there the max over
        libration lines of the standard deviation of alpha over the members, rad."""
        runs = self.runs[dt]
        n = min(len(m["time"]) for m in runs)
        a = np.stack([m["alpha"][:, :n] for m in runs])        # (members, lines, times)
        s = np.std(a, axis=0, ddof=1).max(axis=0) if len(runs) > 1 else np.zeros(n)
        return runs[0]["time"][:n], s

    def horizon(self, dt: float) -> float:
        """First output time at which the spread exceeds ``bound`` (inf if it never does
        while every member runs), s."""
        t, s = self.spread(dt)
        over = np.flatnonzero(s > self.bound)
        return float(t[over[0]]) if len(over) else math.inf

    def summary(self) -> list[dict]:
        """One row per time step (in the order run): the statistics of the module doc."""
        from scipy.stats import fisher_exact, ks_2samp

        rows, first = [], None
        for dt, runs in self.runs.items():
            ct = np.array([m["contact_time"] for m in runs])
            touched = ct[np.isfinite(ct)]
            peak = np.degrees([m["peak_alpha"] for m in runs])
            final = np.degrees([m["final_alpha"] for m in runs])
            row = {"dt": dt, "members": len(runs), "contacts": len(touched),
                   "contact_mean_s": _mean(touched), "contact_std_s": _std(touched),
                   "contact_min_s": float(touched.min()) if len(touched) else math.nan,
                   "contact_max_s": float(touched.max()) if len(touched) else math.nan,
                   "peak_alpha_mean_deg": _mean(peak), "peak_alpha_std_deg": _std(peak),
                   "final_alpha_mean_deg": _mean(final), "final_alpha_std_deg": _std(final),
                   "contact_p_upper": contact_probability_bound(len(touched), len(runs)),
                   "min_separation_km": finite_min([m["min_separation"] for m in runs]) / 1e3,
                   "horizon_s": self.horizon(dt), "wall_mean_s": _mean([m["wall"] for m in runs])}
            if first is None:
                first = (touched, peak)
                row["fisher_p_contacts"] = row["ks_p_contact"] = row["ks_p_peak_alpha"] = math.nan
            else:
                n0, k0 = len(first[1]), len(first[0])
                row["fisher_p_contacts"] = float(fisher_exact([[k0, n0 - k0], [len(touched), len(runs) - len(touched)]]).pvalue)
                row["ks_p_contact"] = (float(ks_2samp(first[0], touched).pvalue)
                                       if len(first[0]) > 1 and len(touched) > 1 else math.nan)
                row["ks_p_peak_alpha"] = (float(ks_2samp(first[1], peak).pvalue)
                                          if len(first[1]) > 1 and len(peak) > 1 else math.nan)
            rows.append(row)
        return rows

    def member_row(self, dt: float, k: int) -> dict:
        """The CSV row of member k at time step dt (units in the names)."""
        m, d = self.runs[dt][k], self.displacements[k]
        return {"dt": dt, "member": k, "nudge_x_m": float(d[0]), "nudge_y_m": float(d[1]), "nudge_z_m": float(d[2]),
                "status": m["status"], "contact_time_s": m["contact_time"],
                "peak_alpha_deg": math.degrees(m["peak_alpha"]), "final_alpha_deg": math.degrees(m["final_alpha"]),
                "min_separation_km": m["min_separation"] / 1e3, "steps": m["steps"], "wall_s": m["wall"]}

    def member_rows(self) -> list[dict]:
        """One row per (time step, member), in that order, for the CSV file."""
        return [self.member_row(dt, k) for dt, runs in self.runs.items() for k in range(len(runs))]


def _mean(x) -> float:
    return float(np.mean(x)) if len(x) else math.nan


def _std(x) -> float:
    return float(np.std(x, ddof=1)) if len(x) > 1 else math.nan


def run_ensemble(source: str, members: int = 8, eps: float = 1e-6, dts=None, seed: int = 0, overrides=None,
                 jobs: int = 1, bound: float = HORIZON_BOUND, echo=print, on_member=None,
                 scheduler: str | None = None, connect_timeout: float | None = None,
                 batch: int | None = None, batch_solver: str = "superlu") -> Ensemble:
    """Run the ensemble of ``members`` runs at each of ``dts`` (s; None: the scenario's
    step) on :class:`pse_taichi.analysis.runner.Runner`: ``jobs`` worker processes of a
    LocalCluster, or the Dask cluster at ``scheduler`` (or ``$PSE_SCHEDULER``); one job
    and no scheduler runs them in this process.  See the module doc.  ``eps`` in m.
    ``on_member(ens, dt, k)`` is called as each member finishes (in the order they
    finish), e.g. to save it.  ``connect_timeout``: seconds to wait for ``scheduler``
    (default the runner's).  ``batch``: members per worker task (one stacked run,
    :mod:`pse_taichi.analysis.batching`; None: chosen for the runner's workers, 1: one task
    per member); ``batch_solver``: their linear solver (:func:`pse_taichi.analysis.batch.run_batch`;
    "superlu": each member its single run bit for bit)."""
    from pse_taichi.analysis.batching import check_batch

    check_batch(batch)
    base = Scenario.load(source).with_overrides(overrides)   # bad names and keys fail here, not in a worker
    if not base.climbers():
        raise ScenarioError(f"{source}: an ensemble nudges the first climber, and there is none")
    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    dts = [base.solver.dt] if not dts else [float(d) for d in dts]
    for dt in dts:
        if not dt > 0 or not math.isfinite(dt):
            raise ScenarioError(f"time step must be > 0 s, got {dt}")
    if len(set(dts)) != len(dts):
        raise ScenarioError(f"time steps must differ, got {dts}")
    disp = nudges(members, eps, seed)
    ens = Ensemble(source, eps, seed, disp, {dt: [None] * members for dt in dts}, bound)
    tasks = [(dt, k) for dt in dts for k in range(members)]
    done = 0

    def report(dt, k, m):
        nonlocal done
        done += 1
        ens.runs[dt][k] = m
        contact = "no contact" if math.isnan(m["contact_time"]) else f"contact at {m['contact_time']:.1f} s"
        echo(f"[{done}/{len(tasks)}] dt = {dt:g} s, member {k}: {m['status']}, {contact}, "
             f"peak |alpha| {math.degrees(m['peak_alpha']):.3f} deg, {m['wall']:.1f} s wall")
        if on_member is not None:
            on_member(ens, dt, k)

    from pse_taichi.analysis.batching import batch_key, plan, slots
    from pse_taichi.analysis.runner import Runner, run_key, scheduler_address

    # keyed by the run's scenario and nudge, as pse sweep keys its runs
    keys = {(dt, k): f"member-{run_key(base.with_overrides({'solver.dt': dt}).to_toml(), disp[k])}" for dt, k in tasks}
    inline = jobs == 1 and scheduler_address(scheduler) is None
    extra = {} if connect_timeout is None else {"connect_timeout": connect_timeout}
    with Runner(jobs, scheduler, inline=inline, **extra) as runner:
        # one batch per task (pse_taichi.analysis.batching): a batch of one is run_member's task
        batches = plan([[(dt, k) for k in range(members)] for dt in dts], slots(runner), batch)
        work = {}
        for b in batches:
            dt, ks = b[0][0], [k for _dt, k in b]
            if len(b) == 1:
                work[keys[b[0]]] = (b, run_member, (source, overrides, dt, disp[ks[0]]))
            else:
                work[batch_key([keys[m] for m in b], batch_solver)] = (
                    b, run_members, (source, overrides, dt, disp[ks], batch_solver))
        for key, value, error in runner.as_completed(_call, {key: (fn, args) for key, (_b, fn, args) in work.items()}):
            if error is not None:
                raise error   # leaving the runner cancels the members not finished
            b = work[key][0]
            for member, m in zip(b, [value] if len(b) == 1 else value):
                report(*member, m)
    return ens


def _call(fn, args):
    """``fn(*args)``: one task of :func:`run_ensemble` (a member or a batch of them)."""
    return fn(*args)


def print_summary(ens: Ensemble, echo=print) -> None:
    echo(f"{ens.source}: {len(ens.displacements)} members, nudge {ens.eps:g} m (seed {ens.seed}); "
         f"horizon = first time the spread of alpha over the members exceeds {ens.bound:g} rad")
    echo(f"{'dt s':>7s} {'contacts':>8s} {'P95 <=':>6s} {'contact t mean +- std s':>24s} {'[min, max] s':>18s} "
         f"{'peak|alpha| deg':>16s} {'final|alpha| deg':>17s} {'min sep km':>10s} {'horizon s':>9s} "
         f"{'p: contacts':>11s} {'KS contact t':>12s} {'KS peak':>7s}")

    def pm(m, s, f):
        return f"{m:{f}} +- {s:{f}}" if math.isfinite(m) else "-"

    for r in ens.summary():
        rng = f"[{r['contact_min_s']:.0f}, {r['contact_max_s']:.0f}]" if r["contacts"] else "-"
        echo(f"{r['dt']:7g} {r['contacts']:4d}/{r['members']:<3d} {r['contact_p_upper']:6.3f} {pm(r['contact_mean_s'], r['contact_std_s'], '.0f'):>24s} "
             f"{rng:>18s} {pm(r['peak_alpha_mean_deg'], r['peak_alpha_std_deg'], '.3f'):>16s} "
             f"{pm(r['final_alpha_mean_deg'], r['final_alpha_std_deg'], '.3f'):>17s} {r['min_separation_km']:10.3f} "
             f"{r['horizon_s']:9.0f} {r['fisher_p_contacts']:11.3f} {r['ks_p_contact']:12.3f} {r['ks_p_peak_alpha']:7.3f}")
