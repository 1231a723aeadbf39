"""Dividing and merging of the variable-length elements next to the climbers (paper II.B.6).

Rule, per tether j with standard length L_s,j, L_max = max_ratio L_s, L_min = min_ratio L_s
and the acceptance criterion delta_e (m):

- an element next to a climber that grows past L_max is divided: a normal node is
  inserted L_s from its other (non-climber) end, so the new fixed element has the
  standard length and the climber's element keeps l - L_s >= (max_ratio - 1) L_s;
- an element next to a climber that is shorter than L_min is merged with the element
  beyond it by removing its normal node (not a satellite, not a climber) once that node
  lies within delta_e of the straight line joining its neighbours: removing a node far off
  that chord would move tether material by as much and kick the mesh (the oscillation the
  paper's criterion suppresses).  The element may shrink on to FLOOR x L_min; there the
  merge is forced whatever the offset.  (The paper does not spell delta_e out; this is
  the interpretation here.)

State transfer.  A node inserted in a straight element takes the interpolated position and
the *material* velocity (1 - xi) u_a + xi u_b (u = Xdot - e pdot): the velocity field, and
with it mass, momentum, angular momentum and kinetic energy, is unchanged exactly.  A
removed node's element pair becomes one straight element, which cannot carry the same
field; the X-velocities of its two neighbours are corrected so that the total linear and
angular momentum are unchanged (least kinetic-energy correction).  The caller then
projects the velocities onto the constraints with momentum-conserving impulses and
restarts the integrator.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import observables as obs
from .mesh import Mesh, TetherParams, mesh_from_layout


@dataclass(frozen=True)
class RemeshRule:
    standard: tuple[float, ...]   # L_s per tether, m
    max_ratio: float
    min_ratio: float
    delta: float

    FLOOR = 0.1  # forced merge below FLOOR * L_min

    def bounds(self, j: int) -> tuple[float, float]:
        """(L_min, L_max) of tether j, m."""
        ls = self.standard[j]
        return self.min_ratio * ls, self.max_ratio * ls


def chord_offset(X: np.ndarray, a: int, i: int, b: int) -> float:
    """Distance of node i from the straight line through nodes a and b, m."""
    # Python floats: called at every step while an element waits for its merge
    (xa, ya, za), (xi, yi, zi), (xb, yb, zb) = X[a].tolist(), X[i].tolist(), X[b].tolist()
    dx, dy, dz = xb - xa, yb - ya, zb - za
    rx, ry, rz = xi - xa, yi - ya, zi - za
    n = math.sqrt(dx * dx + dy * dy + dz * dz)
    tx, ty, tz = dx / n, dy / n, dz / n
    s = rx * tx + ry * ty + rz * tz
    ox, oy, oz = rx - s * tx, ry - s * ty, rz - s * tz
    return math.sqrt(ox * ox + oy * oy + oz * oz)


def chord_offsets(X: np.ndarray, a: np.ndarray, i: np.ndarray, b: np.ndarray) -> np.ndarray:
    """:func:`chord_offset` of many node triples at once (index arrays), m: the same
    operations in the same order, so each value is chord_offset's to the bit."""
    xa, xi, xb = X[a].T, X[i].T, X[b].T
    dx, dy, dz = xb - xa
    rx, ry, rz = xi - xa
    n = np.sqrt(dx * dx + dy * dy + dz * dz)
    tx, ty, tz = dx / n, dy / n, dz / n
    s = rx * tx + ry * ty + rz * tz
    ox, oy, oz = rx - s * tx, ry - s * ty, rz - s * tz
    return np.sqrt(ox * ox + oy * oy + oz * oz)


def survey(mesh: Mesh, q: np.ndarray, rule: RemeshRule, ends=()) -> tuple[list[tuple], float]:
    """The remeshing operations due now and, where there are none, the margin (m) of the
    elements next to the climbers to the bounds the rule acts on.

    Operations: ('divide', j, a, b, p_new) or ('merge', j, node, a, b), at most one per
    tether, in tether order, with the node numbers of ``mesh``; q (N, 4) the current
    state.  An operation renumbers the nodes after its own (those of the later tethers):
    several are applied last tether first (:func:`apply` refuses one whose nodes do not
    fit).  The margin is the least of L_max - l and, where a
    merge could remove a node, l - L_min over those elements, in p; 0 where a merge waits
    for its node to come near the chord.  While each climber has moved by less than half
    of it, no operation can fall due: the lengths in p change only with the climbers'
    material coordinates (those of the other nodes are fixed), an element between two
    climbers at most at the sum of their rates.  ``ends``: the reeling end nodes, whose p
    moves too (:mod:`.reel`): the elements next to them are divided and merged as the
    climbers' are (a satellite is never removed).
    """
    ops, rest, waiting = survey_waiting(mesh, q, rule, ends)
    return ops, (0.0 if ops or waiting else max(rest, 0.0))


def survey_waiting(mesh: Mesh, q: np.ndarray, rule: RemeshRule, ends=()) -> tuple[list[tuple], float, list[tuple]]:
    """:func:`survey` with the merges that wait for their node to come near the chord
    told apart: (ops, margin, waiting), the margin (m) that of the other bounds (inf where
    there is none), ``waiting`` the (a, b, node, L_min) of each waiting merge's element
    and node, whose test :func:`merge_falls_due` makes again.  While the climbers have
    moved by less than half of that margin, no operation but those merges can fall due."""
    # runs after many steps: Python scalars throughout (the same IEEE operations as NumPy's)
    p = q[:, 3].tolist()
    off = mesh.tether_offsets.tolist()
    climber_nodes = sorted(mesh.climber_node.tolist() + [int(n) for n in ends])
    moving = set(climber_nodes)            # the nodes whose p moves: climbers and reeling ends
    ops, waiting = [], []
    least = math.inf
    for j in range(mesh.n_tethers):
        first, last = off[j], off[j + 1] - 1
        lo, hi = rule.bounds(j)
        ls = rule.standard[j]
        for c in climber_nodes:
            if not first <= c <= last:
                continue
            op = None
            for a, b in ((c - 1, c), (c, c + 1)):
                if a < first or b > last:      # a reeling end has one element
                    continue
                length = p[b] - p[a]
                least = min(least, hi - length)
                if length > hi:
                    if a not in moving:
                        p_new = p[a] + ls
                    elif b not in moving:
                        p_new = p[b] - ls
                    else:
                        p_new = 0.5 * (p[a] + p[b])
                    op = ("divide", j, a, b, p_new)
                elif length < lo or length - lo < least:
                    other = a if b == c else b
                    if other not in moving and other not in (first, last):
                        if length < lo:
                            if _merge_test(q, length, other, lo, rule):
                                op = ("merge", j, other, other - 1, other + 1)
                            else:
                                waiting.append((a, b, other, lo))
                        else:
                            least = min(least, length - lo)
                if op:
                    break
            if op:
                ops.append(op)
                break
    return ops, least, waiting


def _merge_test(q: np.ndarray, length: float, node: int, lo: float, rule: RemeshRule) -> bool:
    """An element shorter than L_min (``length`` < ``lo``, m) merges where its removable
    ``node`` is near the chord of its neighbours, or at once below FLOOR x L_min."""
    return chord_offset(q[:, :3], node - 1, node, node + 1) <= rule.delta or length < rule.FLOOR * lo


def merge_falls_due(q: np.ndarray, waiting: list[tuple], rule: RemeshRule) -> bool:
    """Whether one of the ``waiting`` merges of :func:`survey_waiting` falls due in the
    state q (N, 4): the survey's own test of each."""
    for a, b, node, lo in waiting:
        length = q[b, 3] - q[a, 3]
        if length < lo and _merge_test(q, length, node, lo, rule):
            return True
    return False


def merges_fall_due(q: np.ndarray, a: np.ndarray, b: np.ndarray, node: np.ndarray, lo: np.ndarray,
                    delta: np.ndarray) -> bool:
    """:func:`merge_falls_due` of many waiting merges at once (index arrays a, b, node of
    their elements and removable nodes, their L_min ``lo`` and their rules' ``delta``, m),
    with the same arithmetic (:func:`chord_offsets`): the same answer."""
    length = q[b, 3] - q[a, 3]
    short = length < lo
    if not short.any():
        return False
    at = np.flatnonzero(short)
    off = chord_offsets(q[:, :3], node[at] - 1, node[at], node[at] + 1)
    return bool(((off <= delta[at]) | (length[at] < RemeshRule.FLOOR * lo[at])).any())


# Singular values of the merge correction (columns mass-scaled, rows in momentum units)
# below RCOND x the largest are dropped: the sixth, a velocity of both neighbours along
# their line, carries no momentum about it (1e-18 of the largest; the five others are
# above 0.1 of it, measured at 128 elements per tether with merges 350 m off the chord).
RCOND = 1e-6


def _material(q, v, a, b):
    """Material (ALE) velocities u_a, u_b of element (a, b) for a velocity-like array v."""
    e = (q[b, :3] - q[a, :3]) / (q[b, 3] - q[a, 3])
    return v[a, :3] - e * v[a, 3], v[b, :3] - e * v[b, 3]


def apply(mesh: Mesh, params: list[TetherParams], climber_mass: list[float], q: np.ndarray,
          rates: list[np.ndarray], op: tuple):
    """Carry out one operation.  ``rates``: velocity-like (N, 4) arrays (v, accelerations);
    the first is the velocity.  Returns (new mesh, q, rates, info dict).  ValueError
    where the operation's nodes are not those it names in this mesh (one surveyed on
    another numbering): it would remove a climber or put a node out of p order."""
    _check_op(mesh, q, op)
    kind, j = op[0], op[1]
    layout = []
    for t in range(mesh.n_tethers):
        nodes = mesh.tether_nodes(t)
        layout.append((q[nodes, 3].copy(), mesh.node_climber[nodes].copy()))
    ps, kinds = layout[j]
    base = mesh.tether_offsets[j]
    if kind == "divide":
        _k, _j, a, b, p_new = op
        xi = (p_new - q[a, 3]) / (q[b, 3] - q[a, 3])
        row_q = np.empty(4)
        row_q[:3] = (1 - xi) * q[a, :3] + xi * q[b, :3]
        row_q[3] = p_new
        new_rates = []
        for r in rates:
            ua, ub = _material(q, r, a, b)
            row = np.zeros(4)
            row[:3] = (1 - xi) * ua + xi * ub  # a normal node: pdot = 0, so V = u
            new_rates.append(np.insert(r, b, row, axis=0))
        q_new = np.insert(q, b, row_q, axis=0)
        i = b - base
        layout[j] = (np.insert(ps, i, p_new), np.insert(kinds, i, -1))
        info = {"tether": j + 1, "p": p_new, "lengths_before": [float(q[b, 3] - q[a, 3])],
                "lengths_after": [float(p_new - q[a, 3]), float(q[b, 3] - p_new)]}
    else:
        _k, _j, node, a, b = op
        q_new = np.delete(q, node, axis=0)
        new_rates = [np.delete(r, node, axis=0) for r in rates]
        i = node - base
        layout[j] = (np.delete(ps, i), np.delete(kinds, i))
        info = {"tether": j + 1, "p": float(q[node, 3]), "chord_offset": chord_offset(q[:, :3], a, node, b),
                "lengths_before": [float(q[node, 3] - q[a, 3]), float(q[b, 3] - q[node, 3])],
                "lengths_after": [float(q[b, 3] - q[a, 3])]}
    new_mesh = mesh_from_layout(params, climber_mass, layout)
    # the satellites keep their masses (a reel's satellite holds its stored material, :mod:`.reel`)
    for ends in ((mesh.top_nodes(), new_mesh.top_nodes()), (mesh.bottom_nodes(), new_mesh.bottom_nodes())):
        new_mesh.node_mass[ends[1]] = mesh.node_mass[ends[0]]
    if kind == "merge":
        # keep linear and angular momentum: correct the X-velocities of the two neighbours
        # by the smallest kinetic-energy change (mass-weighted minimum norm).  Angular
        # momentum is taken about the pair's midpoint (equivalent, P being kept) and its
        # rows divided by the half-distance of the pair, so that all rows are momenta of
        # comparable size; the system has rank 5 (a velocity along the line a-b carries
        # no angular momentum about that line).  Unscaled, the angular-momentum rows
        # (~4e3 x the others) would leave a direction at 6e-5 of the largest singular
        # value, giving merges 10-30 m off the chord corrections of hundreds of m/s along
        # it (128 elements per tether: tests/physics/test_remesh.py).
        aa, bb = a, b - 1  # their indices after the deletion
        origin = 0.5 * (q_new[aa, :3] + q_new[bb, :3])
        target = _momenta(mesh, q, rates[0], origin)
        v = new_rates[0]
        base_m = _momenta(new_mesh, q_new, v, origin)
        # the momenta are linear in the velocities: a column is the momenta of the unit
        # velocity alone (a difference with the whole PSE's, ~1e16 kg m^2/s, would keep
        # only ~1e-5 of the ~1e5 a neighbour contributes, noise that lstsq amplified into
        # km/s corrections)
        A = np.zeros((6, 6))
        dofs = [(aa, 0), (aa, 1), (aa, 2), (bb, 0), (bb, 1), (bb, 2)]
        for col, (n, comp) in enumerate(dofs):
            dv = np.zeros_like(v)
            dv[n, comp] = 1.0
            A[:, col] = _momenta(new_mesh, q_new, dv, origin)
        w = 1.0 / np.sqrt(np.array([A[c % 3, c] for c in range(6)]))  # 1/sqrt(mass) of each dof
        # angular momentum over the neighbours' lever arm: momentum units in every row
        rows = np.r_[np.ones(3), np.full(3, 2.0 / np.linalg.norm(q_new[bb, :3] - q_new[aa, :3]))]
        y = np.linalg.lstsq(rows[:, None] * A * w, rows * (target - base_m), rcond=RCOND)[0]
        corr = w * y
        v[aa, :3] += corr[:3]
        v[bb, :3] += corr[3:]
        info["velocity_correction"] = float(np.abs(corr).max())
    return new_mesh, q_new, new_rates, info


def _check_op(mesh: Mesh, q: np.ndarray, op: tuple) -> None:
    """ValueError unless ``op`` (:func:`survey`) fits this mesh and state: a divide's
    (a, b) an element of tether j with p_new inside it, a merge's node a normal inner
    node of tether j between a and b."""
    kind, j = op[0], op[1]
    first, last = int(mesh.tether_offsets[j]), int(mesh.tether_offsets[j + 1]) - 1
    if kind == "divide":
        _k, _j, a, b, p_new = op
        fits = first <= a and b == a + 1 and b <= last and q[a, 3] < p_new < q[b, 3]
    elif kind == "merge":
        _k, _j, node, a, b = op
        fits = first < node < last and (a, b) == (node - 1, node + 1) and mesh.node_climber[node] < 0
    else:
        raise ValueError(f"remesh.apply: unknown operation {op!r}")
    if not fits:
        raise ValueError(f"remesh.apply: {op!r} does not fit tether {j + 1} (nodes {first}..{last}) of this mesh: "
                         "surveyed on another node numbering?")


def _momenta(mesh: Mesh, q, v, origin) -> np.ndarray:
    """[linear momentum (3), angular momentum about ``origin`` (3)], SI.

    The positions are taken relative to ``origin`` before the cross products: taken about
    the Earth's centre (r ~ 4e7 m, H ~ 1e18 kg m^2/s) and shifted by origin x P, H would
    lose ~1e2 to cancellation, noise in the rows of the merge system.
    """
    _r, vc, M = obs.centre_of_mass(mesh, q, v)
    rel = q.copy()
    rel[:, :3] -= origin
    return np.concatenate([M * vc, obs.angular_momentum(mesh, rel, v)])
