"""Observables of a state: orbital frame, libration angles, climbers' offsets from the
chord, separation, tensions, invariants.

All functions take the mesh and the node arrays q, v (N, 4) = [X, Y, Z, p] (m, m/s).
Tether mass enters through the ALE velocity field v(p) = N_a u_a + N_b u_b with
u = Xdot - e pdot (SPEC 2), not through the nodal velocities.
"""
from __future__ import annotations

import math

import numpy as np

from .quadrature import GAUSS_W, GAUSS_XI
from .mesh import Mesh


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis (3); the same arithmetic as np.cross, whose per-call
    overhead dominates on a few vectors (it is called at every output)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def row_norms(x: np.ndarray) -> np.ndarray:
    """|x| of each row: np.linalg.norm(x, axis=1)'s arithmetic without its conj/real copies."""
    return np.sqrt(np.add.reduce(x * x, axis=1))


def element_kinematics(mesh: Mesh, q, v):
    """(a, b, l, e, u_a, u_b) of every element: node indices, unstretched length (m), dX/dp
    and the material velocities (m/s) at its ends.  The functions below take it as ``el``
    when one state feeds several of them (an output row)."""
    a, b = mesh.elem_nodes[:, 0], mesh.elem_nodes[:, 1]
    l = q[b, 3] - q[a, 3]
    e = (q[b, :3] - q[a, :3]) / l[:, None]
    ua = v[a, :3] - e * v[a, 3:4]
    ub = v[b, :3] - e * v[b, 3:4]
    return a, b, l, e, ua, ub


def centre_of_mass(mesh: Mesh, q, v, el=None):
    """Position (3,) m and velocity (3,) m/s of the centre of mass, and the total mass kg."""
    a, b, l, _e, ua, ub = element_kinematics(mesh, q, v) if el is None else el
    me = mesh.elem_prop[:, 0] * l
    M = mesh.node_mass.sum() + me.sum()
    r = (mesh.node_mass @ q[:, :3] + me @ (0.5 * (q[a, :3] + q[b, :3]))) / M
    vc = (mesh.node_mass @ v[:, :3] + me @ (0.5 * (ua + ub))) / M
    return r, vc, M


def _cross3(a, b) -> list:
    """a x b of two 3-sequences of floats (the arithmetic of :func:`cross`)."""
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def orbital_frame(r_cm, v_cm) -> np.ndarray:
    """Rows X_o (along-track), Y_o (orbit normal), Z_o (radial out) of the orbital frame."""
    # one frame per output row: Python floats; the norms as np.linalg.norm takes them
    # (the square root of the dot product)
    r, vc = np.asarray(r_cm, float), np.asarray(v_cm, float)
    z = (r / math.sqrt(r @ r)).tolist()
    y = np.array(_cross3(r.tolist(), vc.tolist()))
    y = (y / math.sqrt(y @ y)).tolist()
    return np.array([_cross3(y, z), y, z])


def libration_angles(R: np.ndarray):
    """Paper eq. (7) for line vectors R (..., 3) in the orbital frame: alpha, beta (rad)."""
    alpha = np.arctan(R[..., 0] / R[..., 2])
    beta = np.arctan(-R[..., 1] / (R[..., 2] * np.cos(alpha) + R[..., 0] * np.sin(alpha)))
    return alpha, beta


def line_distance(P: np.ndarray, A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Distance (m) of points P from the straight line through A and B (A != B), all
    (..., 3) in one frame, e.g. a climber from its tether's chord main satellite -
    sub-satellite: |(P - A) x (B - A)| / |B - A|."""
    d = B - A
    c = cross(P - A, d)
    return np.sqrt(np.sum(c * c, -1) / np.sum(d * d, -1))


def chord_offsets(node_tether: np.ndarray, node_r: np.ndarray, node_mass: np.ndarray) -> list[np.ndarray]:
    """Per tether, the distance (m) of each of its climbers (top first) from its chord,
    the line through its main satellite (first node) and sub-satellite (last node).

    Takes a state's node arrays as a snapshot keeps them (``node_tether``, ``node_r``
    (N, 3), ``node_mass``; nodes of a tether consecutive, top first): the climbers are
    the tether's inner nodes with a mass (a normal node has none)."""
    out = []
    for j in range(int(node_tether.max()) + 1 if len(node_tether) else 0):
        nodes = np.flatnonzero(node_tether == j)
        inner = nodes[1:-1]
        climbers = inner[node_mass[inner] > 0.0]
        out.append(line_distance(node_r[climbers], node_r[nodes[0]], node_r[nodes[-1]]))
    return out


def segment_distance(P0, P1, Q0, Q1):
    """Minimum distance between segments P0P1 and Q0Q1, vectorised over leading axes.

    Returns (distance, s, t) with s, t in [0, 1] the parameters of the closest points.
    """
    d1 = P1 - P0
    d2 = Q1 - Q0
    r = P0 - Q0
    a = np.sum(d1 * d1, -1)
    e = np.sum(d2 * d2, -1)
    f = np.sum(d2 * r, -1)
    c = np.sum(d1 * r, -1)
    b = np.sum(d1 * d2, -1)
    denom = a * e - b * b
    # (nearly) parallel segments: s = 0, as the division is skipped there (no warning)
    s = np.clip(np.divide(b * f - c * e, denom, out=np.zeros_like(denom), where=denom > 1e-14 * a * e), 0, 1)
    t = (b * s + f) / e
    s = np.where(t < 0, np.clip(-c / a, 0, 1), np.where(t > 1, np.clip((b - c) / a, 0, 1), s))
    t = np.clip(t, 0, 1)
    diff = (P0 + s[..., None] * d1) - (Q0 + t[..., None] * d2)
    return np.sqrt(np.sum(diff * diff, -1)), s, t


def polyline_separation(A: np.ndarray, B: np.ndarray):
    """Minimum distance between two polylines (n_a, 3), (n_b, 3): (d, i, s, k, t)."""
    P0, P1 = A[:-1, None, :], A[1:, None, :]
    Q0, Q1 = B[None, :-1, :], B[None, 1:, :]
    d, s, t = segment_distance(P0, P1, Q0, Q1)
    i, k = np.unravel_index(np.argmin(d), d.shape)
    return float(d[i, k]), int(i), float(s[i, k]), int(k), float(t[i, k])


def along_track_gap(xa: np.ndarray, za: np.ndarray, xb: np.ndarray, zb: np.ndarray) -> float:
    """Smallest along-track gap x_B - x_A at equal radial height, over both node sets, m.

    (x, z): along-track and radial coordinates of the nodes of tethers A and B in an
    orbit-plane frame, ordered top (largest z) to bottom.  It changes sign when the
    tethers pass through each other in the orbit plane; NaN if the tethers do not overlap
    in height or fold over.
    """
    return along_track_gap_range(xa, za, xb, zb)[0]


def along_track_gap_range(xa: np.ndarray, za: np.ndarray, xb: np.ndarray,
                          zb: np.ndarray) -> tuple[float, float]:
    """Smallest and largest along-track gap x_B - x_A at equal radial height (as
    :func:`along_track_gap`), m: the largest shows how far the tethers bow apart.  NaN,
    NaN where the gap is undefined."""
    za, xa, zb, xb = za[::-1], xa[::-1], zb[::-1], xb[::-1]
    lo, hi = max(za[0], zb[0]), min(za[-1], zb[-1])
    if lo >= hi or not ((za[1:] > za[:-1]).all() and (zb[1:] > zb[:-1]).all()):
        return np.nan, np.nan
    zs = np.concatenate([za, zb])
    zs = zs[(zs >= lo) & (zs <= hi)]
    g = np.interp(zs, zb, xb) - np.interp(zs, za, xa)
    return float(np.min(g)), float(np.max(g))


def tensions(mesh: Mesh, q) -> np.ndarray:
    """Elastic axial force EA<eps> per element, N (Kelvin-Voigt part not included)."""
    a, b = mesh.elem_nodes[:, 0], mesh.elem_nodes[:, 1]
    l = q[b, 3] - q[a, 3]
    eps = row_norms(q[b, :3] - q[a, :3]) / l - 1.0
    return mesh.elem_prop[:, 1] * np.maximum(eps, 0.0)


def energy(mesh: Mesh, q, v, mu: float, el=None) -> dict:
    """Kinetic, elastic and gravitational energy, J."""
    a, b, l, _e, ua, ub = element_kinematics(mesh, q, v) if el is None else el
    rhoA, EA = mesh.elem_prop[:, 0], mesh.elem_prop[:, 1]
    kin = np.sum(rhoA * l / 6 * (np.sum(ua * ua, 1) + np.sum(ua * ub, 1) + np.sum(ub * ub, 1)))
    kin += 0.5 * np.sum(mesh.node_mass * np.sum(v[:, :3] ** 2, 1))
    eps = row_norms(q[b, :3] - q[a, :3]) / l - 1.0
    el = np.sum(0.5 * EA * l * np.maximum(eps, 0.0) ** 2)
    grav = -mu * np.sum(mesh.node_mass / row_norms(q[:, :3]))
    for xi, w in zip(GAUSS_XI, GAUSS_W):
        r = (1 - xi) * q[a, :3] + xi * q[b, :3]
        grav += np.sum(rhoA * l * w * (-mu / row_norms(r)))
    return {"kinetic": kin, "elastic": el, "gravity": grav, "total": kin + el + grav}


def angular_momentum(mesh: Mesh, q, v, el=None) -> np.ndarray:
    """Total angular momentum about the Earth's centre (3,), kg m^2/s."""
    a, b, l, _e, ua, ub = element_kinematics(mesh, q, v) if el is None else el
    me = mesh.elem_prop[:, 0] * l
    Xa, Xb = q[a, :3], q[b, :3]
    h = cross(q[:, :3], v[:, :3]).T @ mesh.node_mass
    h += (me[:, None] * (cross(Xa, ua / 3 + ub / 6) + cross(Xb, ua / 6 + ub / 3))).sum(0)
    return h
