"""Initial relative equilibrium of the PSE in a circular orbit (SPEC section 3).

Solved, not guessed: all nodes lie in the orbit plane (Z = 0 of the inertial frame) and
the whole system rotates rigidly about +Z at a rate Omega.  In the rotating frame every
node is in static balance,

    F_e + F_g + Omega^2 M_XX P X - G_3^T lambda_3 = 0,       P = diag(1, 1, 0),

with the support constraints C3, the centre of mass at (R, 0, 0) and Omega unknown (it
is not exactly the Keplerian rate of an extended body).  The rotation about Z is a
symmetry of these equations: one more unknown nu along the rotation field t = Z x X
makes the system square and regular; nu = 0 at the solution since t^T (forces) = 0.
"""
from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .mesh import Mesh, SupportConstraints


_log = logging.getLogger(__name__)


class EquilibriumError(RuntimeError):
    """No relative equilibrium (or not the one with the tethers side by side) was found."""


# The solve's memory and time grow faster than the node count N (the centre-of-mass rows
# and the Omega/nu columns are dense, so the sparse LU fills in).  Peak memory above the
# process's own and wall time, as benchmarks/equilibrium_size.py measures them (case C,
# both climbers at rest at mid-tether, remeshing on, on a 2-core machine):
# N = 1002: 78 MB, 4.9 s; 2002: 225 MB, 4.6 s; 4002: 661 MB, 17 s; 8002: 892 MB, 26 s;
# 20002: 4754 MB, 267 s (the times include ~4.5 s of Taichi's start).  The memory estimate bounds these from above (by <= 2x), the time
# estimate is within 2x of them.
MEMORY_COEF, MEMORY_EXP = 1.432e4, 1.3   # bytes = MEMORY_COEF * N^MEMORY_EXP
TIME_COEF, TIME_EXP = 6.6e-7, 2.0        # s = TIME_COEF * N^TIME_EXP
MEMORY_LIMIT = 4 * 2 ** 30               # bytes: larger solves are refused
PROGRESS_NODES = 2000                    # above this many nodes the solve reports each iteration


def memory_estimate(n_nodes: int) -> float:
    """Peak memory of :func:`relative_equilibrium` for a mesh of ``n_nodes`` nodes, bytes."""
    return MEMORY_COEF * float(n_nodes) ** MEMORY_EXP


def time_estimate(n_nodes: int) -> float:
    """Wall time of :func:`relative_equilibrium` on the measuring machine, s."""
    return TIME_COEF * float(n_nodes) ** TIME_EXP


def _available_memory() -> float:
    """MemAvailable of /proc/meminfo, bytes (inf where there is none)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024
    except OSError:
        pass
    return float("inf")


def mesh_nodes(elements, climbers: int) -> int:
    """Nodes of a mesh of ``elements`` elements on each tether (one count per tether) and
    ``climbers`` climbers: elements + 1 per tether, one per climber."""
    return sum(n + 1 for n in elements) + climbers


def check_size(n_nodes: int) -> str | None:
    """Why the equilibrium of a mesh of ``n_nodes`` nodes is refused (None: it is not):
    its estimated memory exceeds MEMORY_LIMIT or the memory available now."""
    need = memory_estimate(n_nodes)
    limit = min(MEMORY_LIMIT, 0.8 * _available_memory())
    if need <= limit:
        return None
    return (f"{n_nodes} nodes: the initial equilibrium would need about {need / 2 ** 30:.3g} GiB and "
            f"{time_estimate(n_nodes) / 60:.2g} min; the limit is {limit / 2 ** 30:.3g} GiB "
            f"(the lesser of {MEMORY_LIMIT / 2 ** 30:g} GiB and 80 % of the memory available)")


def size_note(n_nodes: int) -> str | None:
    """One line on the equilibrium's expected cost, for meshes above PROGRESS_NODES."""
    if n_nodes <= PROGRESS_NODES:
        return None
    return (f"{n_nodes} nodes: the initial equilibrium needs about {memory_estimate(n_nodes) / 2 ** 20:.0f} MB "
            f"and {time_estimate(n_nodes):.0f} s on 2 cores")


def _initial_guess(mesh: Mesh, radius: float, mu: float, spacing_top: float, spacing_bottom: float):
    """Straight radial tethers stretched by the tension of a rigid PSE at the Kepler rate."""
    N = mesh.n_nodes
    m = mesh.n_tethers
    w2 = mu / radius ** 3
    p = mesh.node_p
    lumped = lumped_weights(mesh)
    x = np.full(N, radius)
    X = np.zeros((N, 3))
    for _ in range(3):
        s = np.zeros(N)
        for j in range(m):
            nodes = mesh.tether_nodes(j)
            xs = x[nodes]
            net_down = lumped[nodes] * (mu / xs ** 2 - w2 * xs)
            below = np.cumsum(net_down[::-1])[::-1]  # load carried by the element above each node
            EA = mesh.elem_prop[mesh.elem_tether == j, 1]
            eps = np.maximum(below[1:], 0.0) / EA
            s[nodes] = np.concatenate([[0.0], np.cumsum(np.diff(p[nodes]) * (1 + eps))])
        x_top = radius + lumped @ s / lumped.sum()
        x = x_top - s
    for j in range(m):
        nodes = mesh.tether_nodes(j)
        L = p[nodes[-1]]
        c = j - 0.5 * (m - 1)
        X[nodes, 0] = x[nodes]
        X[nodes, 1] = c * (spacing_top * (1 - p[nodes] / L) + spacing_bottom * p[nodes] / L)
    return X, np.sqrt(w2)


def relative_equilibrium(mesh: Mesh, support: SupportConstraints, ev, radius: float, mu: float,
                         spacing_top: float, spacing_bottom: float, max_iter: int = 40):
    """Node array q (N, 4) of the equilibrium and the rotation rate Omega (rad/s)."""
    N = mesh.n_nodes
    X, omega = _initial_guess(mesh, radius, mu, spacing_top, spacing_bottom)
    n3 = support.n
    lam = np.zeros(n3)
    nu = 0.0
    p = mesh.node_p
    q = np.zeros((N, 4))
    q[:, 3] = p
    zero = np.zeros((N, 4))
    # centre-of-mass weights (p is fixed, so they are constant)
    wcm = lumped_weights(mesh)
    wcm /= wcm.sum()
    # X-dof bookkeeping: local element coordinates 0,1,2,4,5,6 are positions
    loc = np.array([0, 1, 2, 4, 5, 6])
    en = mesh.elem_nodes
    xdof = np.concatenate([3 * en[:, :1] + np.arange(3), 3 * en[:, 1:] + np.arange(3)], axis=1)  # (E, 6)
    gr, gc, hr, hc = support.pattern()
    gr, gc, hr, hc = (np.asarray(x, int) for x in (gr, gc, hr, hc))
    gc3 = 3 * (gc // 4) + gc % 4
    hr3 = 3 * (hr // 4) + hr % 4
    hc3 = 3 * (hc // 4) + hc % 4
    nX = 3 * N
    n = nX + n3 + 2          # unknowns X, lambda_3, Omega, nu; rows F, C3, CoM x and y
    iO, inu = nX + n3, nX + n3 + 1
    P = np.array([1.0, 1.0, 0.0])
    for it in range(max_iter):
        q[:, :3] = X
        acc = np.zeros((N, 4))
        acc[:, :3] = -omega ** 2 * X * P
        ev.evaluate(q, zero, acc, sv=0.0, sa=np.array([-omega ** 2, -omega ** 2, 0.0, 0.0]))
        er = ev.elem_res[:, loc]
        ej = ev.elem_jac[:, loc][:, :, loc]
        resid0 = np.bincount(xdof.ravel(), weights=er.ravel(), minlength=nX) + ev.node_res.ravel()
        F = resid0.copy()
        c3, gv, hv = support.evaluate(X, lam)
        np.add.at(F, gc3, gv * lam[gr])
        t = np.stack([-X[:, 1], X[:, 0], np.zeros(N)], axis=1).ravel()
        F += nu * t
        # dF/dOmega = M_XX (-2 Omega P X), from the residual's linearity in the acceleration
        acc2 = acc.copy()
        acc2[:, :3] = -(omega + 1.0) ** 2 * X * P
        ev.evaluate(q, zero, acc2, jacobian=False)
        r1 = np.bincount(xdof.ravel(), weights=ev.elem_res[:, loc].ravel(), minlength=nX) + ev.node_res.ravel()
        dF_dO = (r1 - resid0) * (2 * omega) / ((omega + 1.0) ** 2 - omega ** 2)
        rcm = wcm @ X
        rhs = np.concatenate([F, c3, [rcm[0] - radius, rcm[1]]])
        rows = [np.repeat(xdof, 6, axis=1).ravel(),
                np.repeat(3 * np.arange(N)[:, None] + np.arange(3), 3, axis=1).ravel(),
                hr3, nX + gr, gc3, np.arange(nX), np.arange(nX),
                np.full(N, nX + n3), np.full(N, nX + n3 + 1)]
        cols = [np.tile(xdof, (1, 6)).ravel(),
                np.tile(3 * np.arange(N)[:, None] + np.arange(3), (1, 3)).ravel(),
                hc3, gc3, nX + gr, np.full(nX, iO), np.full(nX, inu),
                3 * np.arange(N), 3 * np.arange(N) + 1]
        vals = [ej.ravel(), ev.node_jac.ravel(), hv, gv, gv, dF_dO, t, wcm, wcm]
        J = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
        du = spla.spsolve(J, -rhs)
        if not np.all(np.isfinite(du)):
            raise EquilibriumError("the equilibrium Newton matrix is singular")
        X = X + du[:nX].reshape(N, 3)
        lam = lam + du[nX:nX + n3]
        omega += du[iO]
        nu += du[inu]
        if N > PROGRESS_NODES:
            _log.info("equilibrium: Newton iteration %d, largest update %.3g m", it + 1, np.max(np.abs(du[:nX])))
        if np.max(np.abs(du[:nX])) < 1e-7 and it > 0:
            q[:, :3] = X
            _check_side_by_side(mesh, X)
            return q, omega
    raise EquilibriumError(f"no relative equilibrium found in {max_iter} Newton iterations "
                           f"(last update {np.max(np.abs(du[:nX])):.3g} m)")


# ----- initial states other than the relative equilibrium ------------------------------
# The paper's mesh study (its Table 5) compares runs of different meshes; a start that is
# the same geometry for every mesh but an equilibrium of none makes each mesh relax
# differently.  Each kind is one name; the scenario key ``initial`` picks it.
INITIAL_STATES = {
    "equilibrium": "the mesh's own relative equilibrium (solved): climbers at rest stay put",
    "straight-unstretched": "straight tethers on the local vertical at their unstretched length, rotating rigidly "
                            "at the Kepler rate of the orbit radius: tensions start at 0 and the tethers stretch",
    "straight-stretched": "the same straight tethers, every element at one axial strain, the mean of a rigid "
                          "radial PSE's quasi-static tension: the right length, the wrong strain profile",
    "interpolated": "the relative equilibrium of the coarsest mesh (one element between consecutive anchors), "
                    "interpolated linearly in p onto the mesh, rotating at that equilibrium's rate",
}
_STRAIN_POINTS = 4001  # quadrature points per tether of the quasi-static strain (the mesh's own nodes are not used)


def lumped_weights(mesh: Mesh) -> np.ndarray:
    """Point masses plus half of each adjacent element's mass at every node (kg): the
    centre of mass of straight, uniformly strained linear elements exactly."""
    p = mesh.node_p
    w = mesh.node_mass.copy()
    for (a, b), rhoA in zip(mesh.elem_nodes, mesh.elem_prop[:, 0]):
        half = 0.5 * rhoA * (p[b] - p[a])
        w[a] += half
        w[b] += half
    return w


def quasi_static_strain(mesh: Mesh, radius: float, mu: float) -> float:
    """Mean axial strain (-) of straight radial tethers hanging from a PSE that rotates
    rigidly at the Kepler rate sqrt(mu / radius^3), its centre of mass at ``radius`` (m).

    The tension at p carries the net radial load (gravity less centrifugal) of all below
    it: the point masses of the mesh (satellites, climbers) and the tether's own mass,
    integrated on a fine grid of its own so that the strain does not depend on the mesh.
    Averaged over the length of all tethers (one strain for all keeps the bottom ends
    level, as the support wants)."""
    w2 = mu / radius ** 3
    wts = lumped_weights(mesh)
    x_top = radius + wts @ mesh.node_p / wts.sum()       # unstretched: x = x_top - p
    strains = []
    for j in range(mesh.n_tethers):
        nodes = mesh.tether_nodes(j)
        rhoA, EA = mesh.elem_prop[mesh.elem_tether == j][0, :2]
        L = mesh.node_p[nodes[-1]]
        s = np.linspace(0.0, L, _STRAIN_POINTS)
        x = x_top - s
        load = rhoA * (mu / x ** 2 - w2 * x)                   # N/m, downward (towards the Earth)
        # tether mass below s: cumulative trapezoid from the bottom up
        seg = 0.5 * (load[1:] + load[:-1]) * np.diff(s)
        T = np.concatenate([np.cumsum(seg[::-1])[::-1], [0.0]])
        for n in nodes:                                          # point masses below s (those at s too)
            xn = x_top - mesh.node_p[n]
            T[s <= mesh.node_p[n]] += mesh.node_mass[n] * (mu / xn ** 2 - w2 * xn) * (mesh.node_p[n] > 0)
        strains.append(np.trapezoid(T, s) / (EA * L))
    return float(np.mean(strains))


def straight_state(mesh: Mesh, radius: float, mu: float, spacing_top: float, spacing_bottom: float,
                   strain: float = 0.0):
    """Node array q (N, 4) of straight tethers on the local vertical (the X axis, main
    satellites on top) at one axial ``strain`` (-) in every element, spaced along track
    (Y) as the support wants, the centre of mass at (radius, 0, 0) m; and the Kepler rate
    sqrt(mu / radius^3) (rad/s) at which it is to rotate.  An equilibrium of no mesh."""
    p = mesh.node_p
    wts = lumped_weights(mesh)
    s = (1.0 + strain) * p
    x_top = radius + wts @ s / wts.sum()
    q = np.zeros((mesh.n_nodes, 4))
    q[:, 0] = x_top - s
    q[:, 3] = p
    m = mesh.n_tethers
    for j in range(m):
        nodes = mesh.tether_nodes(j)
        L = p[nodes[-1]]
        c = j - 0.5 * (m - 1)
        q[nodes, 1] = c * (spacing_top * (1 - p[nodes] / L) + spacing_bottom * p[nodes] / L)
    return q, float(np.sqrt(mu / radius ** 3))


def interpolated_state(mesh: Mesh, coarse: Mesh, coarse_q: np.ndarray) -> np.ndarray:
    """Node array q (N, 4) of ``mesh`` with each node where the coarse mesh's state
    ``coarse_q`` (N_coarse, 4) puts material point p of its tether, linear in p between
    coarse nodes (the coarse nodes, climbers included, keep their positions exactly)."""
    q = np.zeros((mesh.n_nodes, 4))
    q[:, 3] = mesh.node_p
    for j in range(mesh.n_tethers):
        fine, crs = mesh.tether_nodes(j), coarse.tether_nodes(j)
        for i in range(3):
            q[fine, i] = np.interp(mesh.node_p[fine], coarse.node_p[crs], coarse_q[crs, i])
    return q


def _check_side_by_side(mesh: Mesh, X: np.ndarray) -> None:
    """The equilibrium sought has adjacent tethers side by side: their end satellites apart
    along track (Y), as in the initial guess.  A light main satellite lets Newton find
    another one, with the rigid support turned radial (satellites one above the other),
    from which the tethers touch at once."""
    for j in range(mesh.n_tethers - 1):
        a, b = mesh.tether_nodes(j), mesh.tether_nodes(j + 1)
        for end, name in ((0, "main satellites"), (-1, "sub-satellites")):
            d = X[b[end]] - X[a[end]]
            if not d[1] > abs(d[0]):
                raise EquilibriumError(
                    f"the only equilibrium found has the {name} of tethers {j + 1} and {j + 2} "
                    f"{abs(d[0]):.4g} m apart radially and {d[1]:.4g} m along track: the support is turned "
                    f"radial, not across the orbit (the main satellites are too light for what hangs below them)")

