"""Studies behind the presets and the documented numbers (``pse study cases|timestep|mesh|ensemble``).

Each study returns its rows (one dict per row, SI units unless the column name says
otherwise); ``echo``, where given, receives each row as a line of text while the study
runs (the command line passes ``print``).

- ``cases``: run presets (full transfers): final and peak |alpha|, minimum separation
  and first contact time.
- ``timestep``: time-step convergence of one case for both integrators against a
  reference run at a small step; the libration error and the angular-momentum drift per
  setting: the study the preset integrator and dt are chosen by.
- ``mesh``: the paper's Table 5, climber positions between mesh refinements.
- ``ensemble``: runs from nudged initial states (:mod:`pse_taichi.analysis.ensemble`).
"""
from __future__ import annotations

import math
import time

import numpy as np

from ..outputs import of_kind
from ..scenario import Scenario
from ..simulation import Result, simulate
from .metrics import min_separation


def alpha_names(result: Result) -> list[str]:
    """The in-plane libration outputs of a result, in column order."""
    return of_kind(result.names, "alpha")


def peak_alpha(result: Result) -> float:
    return max(float(np.max(np.abs(result[n]))) for n in alpha_names(result))


def final_alpha(result: Result) -> float:
    return max(abs(float(result[n][-1])) for n in alpha_names(result))


def alpha_error_series(result: Result, reference: Result) -> np.ndarray:
    """At each output time of ``result``: max over lines of |alpha - alpha_ref| (the
    reference interpolated linearly to that time), rad."""
    t = result.time
    err = np.zeros(len(t))
    for n in alpha_names(result):
        np.maximum(err, np.abs(result[n] - np.interp(t, reference.time, reference[n])), out=err)
    return err


def alpha_error(result: Result, reference: Result, t_max: float = math.inf) -> float:
    """max over lines and output times t <= t_max of |alpha - alpha_ref|, rad (NaN if none)."""
    err = alpha_error_series(result, reference)[result.time <= t_max + 1e-9]
    return float(err.max()) if len(err) else math.nan


def accuracy_horizon(result: Result, reference: Result, bound: float) -> float:
    """First output time at which ``result`` is more than ``bound`` (rad) off the
    reference in alpha (inf if never), s."""
    over = np.flatnonzero(alpha_error_series(result, reference) > bound)
    return float(result.time[over[0]]) if len(over) else math.inf


def momentum_drift(result: Result) -> float:
    h = result["angular_momentum_z"]
    return float(np.max(np.abs(h - h[0])) / abs(h[0]))


def _quiet(*_args, **_kw) -> None:
    pass


def cases_table(cases=("A", "B", "C", "D", "E", "F", "G"), overrides=None, echo=_quiet) -> list[dict]:
    """One row per preset: status, final and peak |alpha| (deg), minimum separation (km),
    first contact time (s, NaN without contact), wall time (s), steps."""
    rows = []
    scenarios = [Scenario.load(c).with_overrides(overrides) for c in cases]  # bad names fail before any run
    echo(f"{'case':5s} {'status':9s} {'final|alpha| deg':>17s} {'peak|alpha| deg':>16s} "
         f"{'min sep km':>11s} {'contact s':>10s} {'wall s':>7s}")
    for c, sc in zip(cases, scenarios):
        t0 = time.perf_counter()
        r = simulate(sc)
        wall = time.perf_counter() - t0
        ev = r.first_contact()
        row = {"case": c, "status": r.status, "final_alpha_deg": math.degrees(final_alpha(r)),
               "peak_alpha_deg": math.degrees(peak_alpha(r)), "min_separation_km": min_separation(r) / 1e3,
               "contact_time_s": ev.time if ev else math.nan, "wall_s": wall,
               "steps": r.stats["steps"]}
        rows.append(row)
        echo(f"{c:5s} {r.status:9s} {row['final_alpha_deg']:17.4f} {row['peak_alpha_deg']:16.4f} "
             f"{_num(row['min_separation_km'], 11, 3)} {_num(row['contact_time_s'], 10, 1)} {wall:7.1f}")
    return rows


def _num(x: float, width: int, digits: int) -> str:
    """A table cell: '-' where there is no value (no contact, a single tether)."""
    return f"{'-':>{width}s}" if math.isnan(x) else f"{x:{width}.{digits}f}"


def timestep_study(case="C", t_end=16000.0, dts=(8.0, 4.0, 2.0, 1.0), ref_dt=0.25,
                   integrators=("generalized_alpha", "bdf2", "euler"), echo=_quiet,
                   ref_integrator="generalized_alpha") -> list[dict]:
    """Time-step convergence of ``case`` against a reference at ``ref_dt`` (s): one row per
    (integrator, dt) with the max libration error (rad) and angular-momentum drift."""
    base = {"solver.t_end": t_end, "solver.output_interval": 10.0}
    # every setting is a scenario before the reference runs: a bad step or integrator fails at once
    ref_sc = Scenario.load(case).with_overrides({**base, "solver.dt": ref_dt, "solver.integrator": ref_integrator})
    settings = [(integ, dt, Scenario.load(case).with_overrides({**base, "solver.dt": dt, "solver.integrator": integ}))
                for integ in integrators for dt in dts]
    t0 = time.perf_counter()
    ref = simulate(ref_sc)
    echo(f"reference: {case}, {ref_integrator}, dt = {ref_dt} s, {time.perf_counter() - t0:.1f} s wall, "
         f"peak |alpha| = {math.degrees(peak_alpha(ref)):.4f} deg")
    echo(f"{'integrator':17s} {'dt s':>6s} {'max|dalpha| rad':>16s} {'|dH|/H':>10s} {'Newton it/step':>15s} {'wall s':>7s}")
    rows = []
    for integ, dt, sc in settings:
        t0 = time.perf_counter()
        r = simulate(sc)
        wall = time.perf_counter() - t0
        row = {"integrator": integ, "dt": dt, "alpha_error_rad": alpha_error(r, ref),
               "momentum_drift": momentum_drift(r),
               "newton_per_step": r.stats["newton_iterations"] / max(r.stats["steps"], 1), "wall_s": wall}
        rows.append(row)
        echo(f"{integ:17s} {dt:6.3g} {row['alpha_error_rad']:16.3e} {row['momentum_drift']:10.2e} "
             f"{row['newton_per_step']:15.2f} {wall:7.1f}")
    return rows


def climber_positions(result: Result) -> np.ndarray:
    """Inertial positions (S, C, 3) of the climbers (in [[climber]] order) at each snapshot.

    The climber nodes of a tether are its interior nodes with a lumped mass, in order of p;
    climbers never pass each other, so that order is the order of their start positions.
    """
    from ..io import snapshot_nodes

    climbers = result.scenario.climbers()
    out = np.zeros((len(result.time), len(climbers), 3))
    for k in range(len(result.time)):
        s = snapshot_nodes(result.snapshots, k)
        for j in {c.tether for c in climbers}:
            nodes = np.flatnonzero(s["node_tether"] == j)[1:-1]
            nodes = nodes[s["node_mass"][nodes] > 0]
            mine = sorted((c for c in climbers if c.tether == j), key=lambda c: c.start)
            for c, n in zip(mine, nodes):
                out[k, c.index] = s["node_r"][n]
    return out


def mesh_study(ns=(2, 4, 6, 8, 12), t_end=100.0, moving=False, case="C", echo=_quiet,
               overrides=None) -> list[dict]:
    """Paper Table 5: ratio R_{j,k} (%) of climber positions between discretisations.

    Labels are total element counts (two tethers), as in the paper: R_{4,8} compares 2 and
    4 elements per tether.  Climbers at rest (SPEC) unless ``moving``.  ``overrides``: more
    scenario overrides for every run (the paper's ``solver.integrator = "euler"``,
    ``solver.dt = 0.001``; an ``initial`` state: from the equilibrium, climbers at rest
    stay put and R only measures the meshes' different equilibria).
    """
    scenarios = {}
    for n in ns:     # all of them first: a bad element count fails before any run
        over = {**(overrides or {}), "tether.elements": n, "solver.t_end": t_end, "solver.output_interval": 10.0,
                "mesh.remesh": bool(moving and n > 2)}
        if not moving:
            over.update({f"climber.{i + 1}.speed": 0.0 for i in range(2)})
        scenarios[n] = Scenario.load(case).with_overrides(over)
    runs = {}
    for n, sc in scenarios.items():
        runs[n] = simulate(sc)
        echo(f"{2 * n} elements: {runs[n].status}, {runs[n].stats['wall_time']:.1f} s wall")
    pos = {n: climber_positions(r) for n, r in runs.items()}
    times = runs[ns[0]].time
    rows = []
    pairs = list(zip(ns[:-1], ns[1:]))
    for k, t in enumerate(times):
        if k == 0:
            continue
        row = {"time": float(t)}
        for ci in range(pos[ns[0]].shape[1]):
            for a, b in pairs:
                xa, xb = pos[a][k, ci], pos[b][k, ci]
                row[f"R{2 * a},{2 * b} climber {ci + 1} %"] = float(np.linalg.norm(xb - xa) / np.linalg.norm(xa) * 100)
        rows.append(row)
    cols = list(rows[0])
    echo("  ".join(f"{c:>22s}" for c in cols))
    for row in rows:
        echo("  ".join(f"{row[c]:22.3e}" if c != "time" else f"{row[c]:22.0f}" for c in cols))
    return rows
