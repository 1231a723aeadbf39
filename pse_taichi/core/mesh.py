"""The finite-element mesh of all tethers: nodes, elements, lumped masses, support constraints.

Nodes of one tether are contiguous and ordered by p (main satellite first); the node
count may change between steps (remeshing), so everything that depends on it is
rebuilt from a :class:`Mesh`.  Units: m, kg.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np



@dataclass
class TetherParams:
    """Material and end masses of one tether (SI)."""
    length: float
    rhoA: float      # kg/m
    EA: float        # N
    eta: float       # s
    main_mass: float
    sub_mass: float


@dataclass
class Mesh:
    node_tether: np.ndarray      # (N,) tether index of each node
    node_p: np.ndarray           # (N,) material coordinate of each node when the mesh was made, m
    node_climber: np.ndarray     # (N,) global climber index, -1 for a normal node
    node_mass: np.ndarray        # (N,) lumped mass, kg
    tether_offsets: np.ndarray   # (m+1,) node ranges of the tethers
    elem_nodes: np.ndarray       # (E, 2)
    elem_tether: np.ndarray      # (E,)
    elem_prop: np.ndarray        # (E, 3): rhoA kg/m, EA N, eta s
    climber_node: np.ndarray = field(default_factory=lambda: np.zeros(0, int))  # (C,)

    @property
    def n_nodes(self) -> int:
        return self.node_tether.shape[0]

    @property
    def n_tethers(self) -> int:
        return self.tether_offsets.shape[0] - 1

    def tether_nodes(self, j: int) -> np.ndarray:
        return np.arange(self.tether_offsets[j], self.tether_offsets[j + 1])

    def top_nodes(self) -> np.ndarray:
        return self.tether_offsets[:-1].copy()

    def bottom_nodes(self) -> np.ndarray:
        return self.tether_offsets[1:] - 1

    def climber_anchor_nodes(self, j: int) -> np.ndarray:
        """Nodes that bound the libration lines of tether j: main satellite, climbers, sub-satellite."""
        nodes = self.tether_nodes(j)
        inner = nodes[self.node_climber[nodes] >= 0]
        return np.concatenate([[nodes[0]], inner, [nodes[-1]]])


class MeshError(ValueError):
    """A mesh cannot be made from the given layout (too few elements for the climbers)."""


def split_elements(segments: np.ndarray, n: int) -> np.ndarray:
    """Distribute n elements over segments in proportion to their length, at least one each."""
    k = len(segments)
    if n < k:
        raise MeshError(f"{n} elements per tether cannot hold {k - 1} climber(s): need at least {k}")
    share = segments / segments.sum() * n
    counts = np.maximum(np.floor(share).astype(int), 1)
    while counts.sum() > n:
        i = np.argmax(np.where(counts > 1, counts - share, -np.inf))
        counts[i] -= 1
    while counts.sum() < n:
        i = np.argmax(share - counts)
        counts[i] += 1
    return counts


def build_mesh(params: list[TetherParams], climber_tether, climber_start, climber_mass,
               elements: list[int]) -> Mesh:
    """Initial mesh: climbers are nodes; each segment between anchors gets uniform elements.

    ``climber_tether`` (0-based), ``climber_start`` (m) and ``climber_mass`` (kg) have one
    entry per climber, in the order that numbers them; ``elements`` one count per tether.
    """
    layout = []
    for j, tp in enumerate(params):
        mine = sorted((i for i, tj in enumerate(climber_tether) if tj == j), key=lambda i: climber_start[i])
        anchors = np.array([0.0] + [climber_start[i] for i in mine] + [tp.length])
        counts = split_elements(np.diff(anchors), elements[j])
        ps = [0.0]
        kinds = [-1]
        for s, cnt in enumerate(counts):
            ps += list(np.linspace(anchors[s], anchors[s + 1], cnt + 1)[1:])
            kinds += [-1] * (cnt - 1) + ([mine[s]] if s < len(mine) else [-1])
        layout.append((np.array(ps), np.array(kinds, int)))
    return mesh_from_layout(params, list(climber_mass), layout)


def mesh_from_layout(params: list[TetherParams], climber_mass: list[float], layout) -> Mesh:
    """A mesh from, per tether, the node material coordinates (ordered, 0 ... L) and the
    climber index of each node (-1 for a normal node).  Used at set-up and by remeshing."""
    node_tether, node_p, node_climber, node_mass = [], [], [], []
    offsets = [0]
    elem_nodes, elem_tether, elem_prop = [], [], []
    for j, (tp, (ps, kinds)) in enumerate(zip(params, layout)):
        base = offsets[-1]
        n = len(ps)
        for i, (p, cl) in enumerate(zip(ps, kinds)):
            node_tether.append(j)
            node_p.append(float(p))
            node_climber.append(int(cl))
            mass = climber_mass[cl] if cl >= 0 else 0.0
            if i == 0:
                mass += tp.main_mass
            if i == n - 1:
                mass += tp.sub_mass
            node_mass.append(mass)
        for i in range(n - 1):
            elem_nodes.append((base + i, base + i + 1))
            elem_tether.append(j)
            elem_prop.append((tp.rhoA, tp.EA, tp.eta))
        offsets.append(base + n)
    node_climber = np.array(node_climber, int)
    climber_node = np.full(len(climber_mass), -1, int)
    for n, c in enumerate(node_climber):
        if c >= 0:
            climber_node[c] = n
    return Mesh(np.array(node_tether, int), np.array(node_p, float), node_climber,
                np.array(node_mass, float), np.array(offsets, int),
                np.array(elem_nodes, np.int32).reshape(-1, 2), np.array(elem_tether, int),
                np.array(elem_prop, float).reshape(-1, 3), climber_node)


class SupportConstraints:
    """C3: the rigid transverse support between the end satellites (paper eq. 5).

    For two tethers it is the paper's constant distance D at each end.  For m >= 3 the
    support is a rigid straight beam: the outer satellites keep distance (m-1) D and the
    inner ones stay on the line between them at equal spacing (distance constraints alone
    would leave the chain hinged).  Distance rows are written as (D^2 - |dX|^2)/(2D), m,
    which is the paper's form scaled to metres.
    """

    def __init__(self, mesh: Mesh, spacing_top: float, spacing_bottom: float):
        m = mesh.n_tethers
        self.dist: list[tuple[int, int, float]] = []     # (node j, node k, D)
        self.lin: list[tuple[int, int, int, float]] = []  # X_j - w1 X_a - w2 X_b = 0
        if m >= 2:
            for ends, D in ((mesh.top_nodes(), spacing_top), (mesh.bottom_nodes(), spacing_bottom)):
                self.dist.append((int(ends[0]), int(ends[-1]), (m - 1) * D))
                for i in range(1, m - 1):
                    w2 = i / (m - 1)
                    self.lin.append((int(ends[i]), int(ends[0]), int(ends[-1]), w2))
        self.n = len(self.dist) + 3 * len(self.lin)
        self._g_lin = [g for (_j, _a, _b, w2) in self.lin for g in (1.0, -(1.0 - w2), -w2) * 3]

    def pattern(self) -> tuple[list, list, list, list]:
        """(rows, cols) of the constraint Jacobian G (n x 4N) and of the Hessian blocks."""
        gr, gc, hr, hc = [], [], [], []
        row = 0
        for (j, k, _D) in self.dist:
            for i in range(3):
                gr += [row, row]
                gc += [4 * j + i, 4 * k + i]
            for a in (j, k):
                for b in (j, k):
                    for i in range(3):
                        hr.append(4 * a + i)
                        hc.append(4 * b + i)
            row += 1
        for (j, a, b, _w) in self.lin:
            for i in range(3):
                gr += [row, row, row]
                gc += [4 * j + i, 4 * a + i, 4 * b + i]
                row += 1
        return gr, gc, hr, hc

    def acceleration_rhs(self, V: np.ndarray) -> np.ndarray:
        """G a = rhs makes the constraints hold at acceleration level (C3 does not depend on t).

        For a distance row c = (D^2 - |dX|^2)/(2D): c'' = G a - |dV|^2/D, so rhs = |dV|^2/D.
        """
        rhs = np.zeros(self.n)
        for row, (j, k, D) in enumerate(self.dist):
            dV = V[j] - V[k]
            rhs[row] = dV @ dV / D
        return rhs

    def evaluate(self, X: np.ndarray, mult: np.ndarray):
        """Constraint values c (n,), Jacobian values (pattern order) and Hessian values mult.c''."""
        # a handful of rows: Python floats from one array call per row are cheaper than
        # NumPy calls per value (same arithmetic: dX @ dX, dX / D, mult / D)
        c = np.zeros(self.n)
        gv, hv = [], []
        row = 0
        for (j, k, D) in self.dist:
            dX = X[j] - X[k]
            c[row] = (D * D - dX @ dX) / (2 * D)
            g0, g1, g2 = (dX / D).tolist()
            gv += [-g0, g0, -g1, g1, -g2, g2]
            lam = float(mult[row] / D)
            hv += [-lam, -lam, -lam, lam, lam, lam, lam, lam, lam, -lam, -lam, -lam]
            row += 1
        for (j, a, b, w2) in self.lin:
            c[row:row + 3] = X[j] - (1.0 - w2) * X[a] - w2 * X[b]
            row += 3
        return c, np.array(gv + self._g_lin), np.array(hv)

