"""The output rows of a run: the outputs and diagnostics of a state by name (SPEC 5,
:mod:`pse_taichi.outputs`), from one launch of the row kernel
(:mod:`pse_taichi.core.row_kernel`), and the raw records :func:`pse_taichi.simulation.simulate`
keeps per output time and makes columns of at the end.  Units SI (m, s, kg, N, J, rad).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .core import row_kernel as rk
from .core.row_kernel import RowEvaluator
from . import outputs as outputs_table


class OutputPlan(NamedTuple):
    """What a row needs of a mesh, made once per mesh."""
    row_names: list      # names of an output row's values, in their order: the gathered ones, the reeled
    #                      tethers' free lengths, separations, window, contact
    slots: np.ndarray    # (S, 2) (kind, index) of each value the row kernel gathers
    ends: np.ndarray     # (L, 2) end nodes of each libration line
    names: list          # the output names in the order of a result's columns
    reeled: tuple = ()   # the tethers (0-based) with a reel: their free length p_N - p_0 follows the gathered values


class RowRecord(NamedTuple):
    """One output row and the diagnostics of its state, as copies (:meth:`OutputRecorder.record`)."""
    values: np.ndarray        # the row kernel's gathered outputs and the free lengths, in OutputPlan.row_names' order
    separations: list         # m, of each adjacent tether pair
    separation_min: float     # m, least separation since the last row (NaN with one tether)
    contact: bool             # a contact happened by this row
    energies: np.ndarray      # the row kernel's buffer up to rk.TENSIONS (energies, momenta, centre of mass)
    climber_work: float       # J, so far
    remesh_energy: float      # J, so far
    nodes: int                # mesh nodes
    q: np.ndarray             # (N, 4) positions and material coordinates, m
    v: np.ndarray             # (N, 4) their rates, m/s
    mesh: object              # the mesh of q and v
    row_names: list           # the names of values, separations, separation_min and contact (OutputPlan.row_names)


def output_plan(mesh, reeled=()) -> OutputPlan:
    """The row of ``mesh``: the libration lines between consecutive climber anchors and the
    chord of each tether, the values the row kernel gathers and the names; the tethers
    ``reeled`` (0-based) have their free length too."""
    reeled = tuple(sorted(reeled))
    anchors = [mesh.climber_anchor_nodes(j) for j in range(mesh.n_tethers)]
    lines = [len(a) - 1 for a in anchors]
    per_tether = outputs_table.tether_names(lines)
    gathered, slots, ends = [], [], []
    for j, (anc, nl, names) in enumerate(zip(anchors, lines, per_tether)):
        els = np.flatnonzero(mesh.elem_tether == j)
        first = len(ends)
        # the lines, then the chord main satellite -> sub-satellite (pitch, roll)
        ends += list(zip(anc[:-1].tolist(), anc[1:].tolist())) + [(int(anc[0]), int(anc[-1]))]
        slots += [(rk.ALPHA, first + i) for i in range(nl)] + [(rk.BETA, first + i) for i in range(nl)]
        slots += [(rk.ALPHA, first + nl), (rk.BETA, first + nl)]
        slots += [(rk.NODE_P, c) for c in anc[1:-1].tolist()]
        slots += [(rk.TENSION, int(els[0])), (rk.TENSION, int(els[-1]))]
        gathered += names
    all_names = outputs_table.result_names(lines, reeled)
    row_names = (gathered + [outputs_table.name("length", j + 1) for j in reeled]
                 + outputs_table.of_kind(all_names, "separation") + ["separation_min", "contact"])
    return OutputPlan(row_names, np.array(slots, int).reshape(-1, 2), np.array(ends, int).reshape(-1, 2), all_names,
                      reeled)


class OutputRecorder:
    """The rows of one run's states: ``contacts`` (its
    :class:`~pse_taichi.contact_monitor.ContactMonitor`) gives the separations, their
    window and the contact flag; :meth:`bind` follows the mesh."""

    def __init__(self, contacts, mu: float):
        self.contacts = contacts
        self.mu = mu
        self.plan: OutputPlan | None = None
        self.row_ev: RowEvaluator | None = None
        self._ends: list[tuple[int, int]] = []   # (top node, bottom node) of each reeled tether

    def bind(self, mesh, reeled=()) -> None:
        """Rows of this mesh from now on (``reeled``: the tethers with a reel, 0-based)."""
        self.plan = plan = output_plan(mesh, reeled)
        self._ends = [(int(mesh.tether_offsets[j]), int(mesh.tether_offsets[j + 1] - 1)) for j in plan.reeled]
        self.row_ev = RowEvaluator(mesh.elem_nodes, mesh.elem_prop, mesh.node_mass, self.mu,
                                   lines=plan.ends, slots=plan.slots)

    def set_node_mass(self, node: int, mass: float) -> None:
        """The lumped mass (kg) of ``node`` in the rows from now on (a reel's satellite,
        whose mass changes with the material it stores)."""
        self.row_ev.set_node_mass(node, mass)

    def row_values(self, q, v) -> np.ndarray:
        """The row kernel's observables of the state (q, v): one launch, which
        diagnostics after outputs of the same state does not repeat (the evaluator
        compares the state bit for bit)."""
        return self.row_ev.evaluate(q, v)

    def outputs(self, q, v, reset_window: bool = True) -> dict[str, float]:
        """The outputs of the state (q, v) by name; separation_min covers every step since
        the last reset."""
        self.row_values(q, v)
        sep, wmin = self.contacts.window(reset_window)
        return dict(zip(self.plan.row_names, self.row_ev.values.tolist() + self._lengths(q).tolist() + sep
                        + [wmin, self.contacts.event is not None]))

    def _lengths(self, q) -> np.ndarray:
        """The free (unstretched) lengths p_N - p_0 of the reeled tethers, m."""
        return np.array([q[b, 3] - q[a, 3] for a, b in self._ends])

    def record(self, q, v, mesh, climber_work: float, remesh_energy: float) -> RowRecord:
        """The output row and the diagnostics of the state (q, v) on ``mesh`` as copies of
        the row kernel's buffers: a row costs one launch and a few copies, not two dicts
        of Python floats.  Resets the separation window as outputs() does."""
        ev = self.row_ev
        row = self.row_values(q, v)
        sep, wmin = self.contacts.window(True)
        values = np.concatenate([ev.values, self._lengths(q)]) if self._ends else ev.values.copy()
        return RowRecord(values, list(sep), wmin, self.contacts.event is not None,
                         row[:rk.TENSIONS].copy(), climber_work, remesh_energy, mesh.n_nodes, q.copy(), v.copy(),
                         mesh, self.plan.row_names)

    def diagnostics(self, q, v, mesh, climber_work: float, remesh_energy: float) -> dict[str, float]:
        """Energy (J), angular momentum (kg m^2/s), centre of mass (m, m/s) of the state,
        the climber work and remeshing energy so far (J), the node count."""
        d = diagnostics_of(self.row_values(q, v)[:rk.TENSIONS], climber_work, remesh_energy, float(mesh.n_nodes))
        return {k: float(x) for k, x in d.items()}


def columns(row_names: list, names: list, times: list, records: list[RowRecord]):
    """The output series (of ``names``), diagnostics and snapshots of the row records, by
    name; the same numbers as outputs(), diagnostics() and snapshots() at each row.
    ``row_names``: the order of a record's values (:attr:`OutputPlan.row_names`), which
    every record must have: ValueError naming the first row of another layout (its
    columns would be other quantities)."""
    n = len(records)
    for t, r in zip(times, records):
        if r.row_names is not row_names and r.row_names != row_names:
            raise ValueError(f"the output row at t = {t:.6g} s has {len(r.row_names)} values "
                             f"({_layout_difference(r.row_names, row_names)}), the run's output plan "
                             f"{len(row_names)}: the mesh's climbers or reels changed during the run")
    order = {nm: i for i, nm in enumerate(row_names)}
    vals = np.array([np.concatenate([r.values, r.separations, (r.separation_min, float(r.contact))])
                     for r in records]).reshape(n, len(order))
    series = {nm: vals[:, order[nm]] for nm in names}
    diagnostics = diagnostics_of(np.array([r.energies for r in records]).reshape(n, rk.TENSIONS),
                                 np.array([r.climber_work for r in records], float),
                                 np.array([r.remesh_energy for r in records], float),
                                 np.array([r.nodes for r in records], float))
    snaps = {"snap_time": np.array(times),
             "snap_offsets": np.concatenate([[0], np.cumsum([len(r.q) for r in records])]),
             **snapshots([r.q for r in records], [r.v for r in records], [r.mesh for r in records])}
    return series, diagnostics, snaps


def _layout_difference(got: list, want: list) -> str:
    """The names of one row layout and not the other, for an error message."""
    extra = [nm for nm in got if nm not in want]
    missing = [nm for nm in want if nm not in got]
    return ", ".join(part for part in (f"extra {extra}" if extra else "", f"missing {missing}" if missing else "")
                     if part) or "the same names in another order"


def diagnostics_of(row, climber_work, remesh_energy, nodes) -> dict:
    """The diagnostics of row-kernel buffers ``row`` (..., TENSIONS): one state (a 1-D
    row and scalars) or one per output time (rows and arrays)."""
    kin, ela, grav = row[..., rk.KINETIC], row[..., rk.ELASTIC], row[..., rk.GRAVITY]
    h, r, vc = row[..., rk.H:rk.H + 3], row[..., rk.R_CM:rk.R_CM + 3], row[..., rk.V_CM:rk.V_CM + 3]
    return {"energy": kin + ela + grav, "energy_kinetic": kin, "energy_elastic": ela,
            "energy_gravity": grav, "climber_work": climber_work, "remesh_energy": remesh_energy, "nodes": nodes,
            "angular_momentum_x": h[..., 0], "angular_momentum_y": h[..., 1], "angular_momentum_z": h[..., 2],
            "cm_radius": np.sqrt(r[..., 0] * r[..., 0] + r[..., 1] * r[..., 1] + r[..., 2] * r[..., 2]),
            "cm_x": r[..., 0], "cm_y": r[..., 1], "cm_z": r[..., 2],
            "cm_vx": vc[..., 0], "cm_vy": vc[..., 1], "cm_vz": vc[..., 2]}


def snapshots(qs: list, vs: list, meshes: list) -> dict[str, np.ndarray]:
    """The node arrays of states (q, v (N, 4) and their meshes), one after the other (copies)."""
    def cat(parts, tail=()):
        return np.concatenate(parts) if parts else np.zeros((0, *tail))
    return {"node_tether": cat([m.node_tether for m in meshes]), "node_r": cat([q[:, :3] for q in qs], (3,)),
            "node_v": cat([v[:, :3] for v in vs], (3,)), "node_p": cat([q[:, 3] for q in qs]),
            "node_pdot": cat([v[:, 3] for v in vs]), "node_mass": cat([m.node_mass for m in meshes])}
