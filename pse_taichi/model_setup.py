"""What a :class:`~pse_taichi.simulation.Simulation` is set up from, made of its scenario:
the mesh, the remeshing rule, the climbers' drives, the reels, the pairs of climbers that
must not meet and the initial state with the rigid rotation's history.  Units SI (m, s, kg, rad).
"""
from __future__ import annotations

import math

import numpy as np

from .core.drives import ScheduleDrive
from .core.equilibrium import (EquilibriumError, interpolated_state, quasi_static_strain,
                               relative_equilibrium, straight_state)
from .core.evaluators import ElementEvaluator
from .core.mesh import MeshError, SupportConstraints, build_mesh
from .core.reel import Reel
from .core.remesh import RemeshRule
from .scenario import Scenario, ScenarioError, reel_drive, reel_gap


def scenario_mesh(scenario: Scenario, params, climbers, elements=None):
    """The mesh of the tethers ``params`` with the ``climbers`` at their starts; ``elements``
    per tether (default: the scenario's ``tether.elements``)."""
    if elements is None:
        elements = scenario.per_tether("tether", "elements")
    try:
        return build_mesh(params, [c.tether for c in climbers], [c.start for c in climbers],
                          [c.mass for c in climbers], elements)
    except MeshError as exc:
        raise ScenarioError(str(exc)) from None


def remesh_rule(scenario: Scenario, params) -> RemeshRule | None:
    """The scenario's remeshing rule (standard length per tether, default the tether
    length over its elements), or None without ``mesh.remesh``."""
    m = scenario.mesh
    if not m.remesh:
        return None
    n_el = scenario.per_tether("tether", "elements")
    ls = scenario.per_tether("mesh", "standard_length")
    ls = tuple(p.length / n if x is None else x for p, n, x in zip(params, n_el, ls))
    return RemeshRule(ls, m.max_ratio, m.min_ratio, m.delta)


def climber_drives(climbers, mesh, params, rule: RemeshRule | None) -> list[ScheduleDrive]:
    """One drive per climber, limited to stay inside its two fixed neighbouring nodes
    (fixed mesh) or half an L_min off the satellites (remeshing, ``rule``)."""
    drives = []
    if rule is not None:
        for c in climbers:
            gap = 0.5 * rule.min_ratio * rule.standard[c.tether]
            L = params[c.tether].length
            drv = ScheduleDrive(c.start, c.stop, c.speed, c.delay, limits=(gap, L - gap), profile=c.profile)
            for p in drv.extent():
                if not gap <= p <= L - gap:
                    raise ScenarioError(f"climber {c.index + 1} (tether {c.tether + 1}): {p} m is closer than "
                                        f"L_min/2 = {gap:.6g} m to a satellite")
            drives.append(drv)
        return drives
    for c in climbers:
        n = mesh.climber_node[c.index]
        lo, hi = mesh.node_p[n - 1], mesh.node_p[n + 1]
        gap = 1e-3 * (hi - lo)
        drv = ScheduleDrive(c.start, c.stop, c.speed, c.delay, limits=(lo + gap, hi - gap), profile=c.profile)
        for p in drv.extent():
            if not lo + gap <= p <= hi - gap:
                raise ScenarioError(
                    f"climber {c.index + 1} (tether {c.tether + 1}) moves from {c.start} to {c.stop} m"
                    + (f" (reaching {p:.6g} m)" if p not in (c.start, c.stop) else "") + ", past "
                    f"its neighbouring mesh node ({lo:.6g} or {hi:.6g} m): on a fixed mesh a climber stays "
                    f"between its neighbours; use fewer elements or mesh.remesh")
        drives.append(drv)
    return drives


def reels(scenario: Scenario, params, mesh, rule: RemeshRule | None, climbers, drives) -> list[Reel]:
    """One :class:`~pse_taichi.core.reel.Reel` per ``[[reel]]`` table.  Its end element
    must keep a length: on a fixed mesh at least a tenth of its initial length; with
    remeshing (a merge removes the normal nodes next to the end as it comes near) the end
    stays L_min/2 off every climber of its tether (``climbers`` and their ``drives``)."""
    out = []
    for i, r in enumerate(scenario.data["reel"], start=1):
        j = r["tether"] - 1
        tp = params[j]
        drv = reel_drive(r, tp.length)
        bottom = r["end"] == "bottom"
        reel = Reel(j, r["end"], drv, tp.rhoA, tp.sub_mass if bottom else tp.main_mass,
                    tp.length if bottom else 0.0)
        if rule is None:
            n = reel.node(mesh)
            p_nb = mesh.node_p[n - 1 if bottom else n + 1]
            keep = 0.1 * abs(mesh.node_p[n] - p_nb)
            # the neighbour's material coordinate is fixed: a drive standing at it
            near = [ScheduleDrive(p_nb, p_nb, 0.0)]
            what = "a tenth of its initial length on a fixed mesh (use fewer elements or mesh.remesh)"
        else:
            keep = 0.5 * rule.min_ratio * rule.standard[j]
            near = [d for c, d in zip(climbers, drives) if c.tether == j]
            what = "L_min/2 off the climbers (the remeshing merges the elements between)"
        for other in near:
            t_gap, gap = reel_gap(r, tp.length, other)
            if gap < keep:
                raise ScenarioError(f"reel.{i}: at t = {t_gap:g} s the {r['end']} end comes within {gap:.6g} m of "
                                    f"p = {other.position(t_gap):.6g} m; the end element keeps {what}")
        out.append(reel)
    return out


def climber_pairs(climbers, n_tethers: int) -> list[tuple[int, int]]:
    """(a, b) climber indices of consecutive climbers on one tether (in order of p):
    they must not meet."""
    pairs = []
    for j in range(n_tethers):
        mine = sorted((c for c in climbers if c.tether == j), key=lambda c: c.start)
        pairs += [(a.index, b.index) for a, b in zip(mine, mine[1:])]
    return pairs


def initial_state(scenario: Scenario, initial: str, mesh, support, ev, climbers, params,
                  mu: float) -> tuple[np.ndarray, float]:
    """Node array q (N, 4; m) on ``mesh`` and rotation rate Omega (rad/s) of the initial
    state ``initial`` (:data:`~pse_taichi.core.equilibrium.INITIAL_STATES`); ``support``
    and ``ev`` are the mesh's constraints and element evaluator."""
    t = scenario.tether
    geometry = (scenario.orbit.radius, mu, t.spacing_top, t.spacing_bottom)
    if initial.startswith("straight-"):
        strain = quasi_static_strain(mesh, *geometry[:2]) if initial == "straight-stretched" else 0.0
        return straight_state(mesh, *geometry, strain=strain)
    at = mesh
    if initial == "interpolated":
        # the coarsest mesh of these climbers: one element between consecutive anchors
        counts = [1 + sum(c.tether == j for c in climbers) for j in range(len(params))]
        at = scenario_mesh(scenario, params, climbers, counts)
        support = SupportConstraints(at, t.spacing_top, t.spacing_bottom)
        ev = ElementEvaluator(at.elem_nodes, at.elem_prop, at.node_mass, mu, tether_offsets=at.tether_offsets)
    try:
        q, omega = relative_equilibrium(at, support, ev, *geometry)
    except EquilibriumError as exc:
        raise ScenarioError(f"no initial equilibrium for these parameters: {exc}") from None
    if at is not mesh:
        q = interpolated_state(mesh, at, q)
    return q, omega


def rigid_rotation(q: np.ndarray, rate: float, dt: float):
    """The velocities and accelerations (N, 4) of the nodes ``q`` rotating rigidly about
    Z at ``rate`` (rad/s), and their positions and velocities dt (s) earlier: the exact
    history a BDF2 start needs."""
    v = np.zeros_like(q)
    v[:, 0] = -rate * q[:, 1]
    v[:, 1] = rate * q[:, 0]
    acc = np.zeros_like(q)
    acc[:, :2] = -rate * rate * q[:, :2]
    c, s = math.cos(rate * dt), math.sin(rate * dt)
    back = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    q_prev, v_prev = q.copy(), v.copy()
    q_prev[:, :3] = q[:, :3] @ back.T
    v_prev[:, :3] = v[:, :3] @ back.T
    return v, acc, q_prev, v_prev
