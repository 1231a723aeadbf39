"""Plain NumPy reference of the element residual (the oracle for the Taichi kernels).

Written independently of :mod:`pse_taichi.core.kernels`, straight from SPEC section 2.1:
the explicit 8x8 mass matrix M_e, the transport force F_p, the elastic force F_e and
the gravity force F_g by Gauss quadrature.  Jacobian blocks are obtained by the
complex-step derivative of the residual (exact to round-off, no subtractive
cancellation), so they check the kernels' hand-written tangent-linear code.

Units: m, s, kg, N.  Arrays are vectorised over elements.
"""
from __future__ import annotations

import numpy as np

from ..quadrature import GAUSS_W, GAUSS_XI


def _dot(a, b):
    # analytic continuation (no conjugation) so that the complex step works
    return np.sum(a * b, axis=-1)


def mass_matrix(qe: np.ndarray, rhoA: np.ndarray) -> np.ndarray:
    """Element mass matrix M_e (E, 8, 8) for element coordinates qe (E, 8), kg."""
    Xa, pa, Xb, pb = qe[:, 0:3], qe[:, 3], qe[:, 4:7], qe[:, 7]
    l = pb - pa
    e = (Xb - Xa) / l[:, None]
    E = qe.shape[0]
    M = np.zeros((E, 8, 8), dtype=qe.dtype)
    I3 = np.eye(3)
    ee = _dot(e, e)
    M[:, 0:3, 0:3] = 2 * I3
    M[:, 0:3, 4:7] = I3
    M[:, 4:7, 0:3] = I3
    M[:, 4:7, 4:7] = 2 * I3
    # X-p couplings: -2e, -e / -e, -2e ; p-p: 2|e|^2, |e|^2
    M[:, 0:3, 3] = -2 * e
    M[:, 0:3, 7] = -e
    M[:, 4:7, 3] = -e
    M[:, 4:7, 7] = -2 * e
    M[:, 3, 0:3] = -2 * e
    M[:, 7, 0:3] = -e
    M[:, 3, 4:7] = -e
    M[:, 7, 4:7] = -2 * e
    M[:, 3, 3] = 2 * ee
    M[:, 3, 7] = ee
    M[:, 7, 3] = ee
    M[:, 7, 7] = 2 * ee
    return M * (rhoA * l / 6.0)[:, None, None]


def transport_force(qe, ve, rhoA):
    """ALE transport force F_p (E, 8), N (SPEC 2.1)."""
    Xa, pa, Xb, pb = qe[:, 0:3], qe[:, 3], qe[:, 4:7], qe[:, 7]
    l = pb - pa
    e = (Xb - Xa) / l[:, None]
    pda, pdb = ve[:, 3], ve[:, 7]
    ua = ve[:, 0:3] - e * pda[:, None]
    ub = ve[:, 4:7] - e * pdb[:, None]
    k = (rhoA / 3.0)[:, None]
    FXa = k * ((pdb - pda)[:, None] * ua - (2 * pda + pdb)[:, None] * ub)
    FXb = k * ((pda + 2 * pdb)[:, None] * ua + (pdb - pda)[:, None] * ub)
    Fpa = -_dot(e, FXa) + rhoA / 2 * _dot(ua, ua)
    Fpb = -_dot(e, FXb) - rhoA / 2 * _dot(ub, ub)
    return np.concatenate([FXa, Fpa[:, None], FXb, Fpb[:, None]], axis=1)


def elastic_force(qe, ve, EA, eta):
    """Elastic + Kelvin-Voigt force F_e (E, 8), N; zero where the element is slack.

    The axial force is N = EA eps + N_d with N_d = EA eta epsdot limited to N >= 0.
    """
    Xa, pa, Xb, pb = qe[:, 0:3], qe[:, 3], qe[:, 4:7], qe[:, 7]
    l = pb - pa
    d = Xb - Xa
    s = np.sqrt(_dot(d, d))
    eps = s / l - 1.0
    t = d / s[:, None]
    e = d / l[:, None]
    ua = ve[:, 0:3] - e * ve[:, 3:4]
    ub = ve[:, 4:7] - e * ve[:, 7:8]
    epsdot = _dot(t, ub - ua) / l
    taut = (np.real(eps) > 0).astype(float)
    Nd = EA * eta * epsdot * taut
    # the total axial force EA eps + Nd never goes negative (a tether cannot push)
    Nd = np.where(np.real(Nd) < -np.real(EA * eps * taut), -EA * eps * taut, Nd)
    N = EA * eps * taut + Nd
    FXa = N[:, None] * t
    Fpa = -(EA * eps * (1 + eps / 2)) * taut - Nd * (1 + eps)
    return np.concatenate([FXa, Fpa[:, None], -FXa, -Fpa[:, None]], axis=1)


def gravity_force(qe, rhoA, mu):
    """Gravity force F_g (E, 8), N: -dV/dq of V = rhoA l int_0^1 phi(r(xi)) dxi."""
    Xa, pa, Xb, pb = qe[:, 0:3], qe[:, 3], qe[:, 4:7], qe[:, 7]
    l = pb - pa
    out = np.zeros(qe.shape, dtype=qe.dtype)
    for xi, w in zip(GAUSS_XI, GAUSS_W):
        r = (1 - xi) * Xa + xi * Xb
        rn = np.sqrt(_dot(r, r))
        g = -mu * r / (rn ** 3)[:, None]
        phi = -mu / rn
        out[:, 0:3] += (rhoA * l * w * (1 - xi))[:, None] * g
        out[:, 4:7] += (rhoA * l * w * xi)[:, None] * g
        out[:, 3] += rhoA * w * phi
        out[:, 7] -= rhoA * w * phi
    return out


def element_residual(qe, ve, ae, rhoA, EA, eta, mu):
    """r_e = M_e a + F_p - F_e - F_g, (E, 8) N."""
    M = mass_matrix(qe, rhoA)
    return (np.einsum("eij,ej->ei", M, ae) + transport_force(qe, ve, rhoA)
            - elastic_force(qe, ve, EA, eta) - gravity_force(qe, rhoA, mu))


def element_jacobian(qe, ve, ae, rhoA, EA, eta, mu, sv, sa, step=1e-30):
    """d r_e / d q_e along (dq, dv, da) = (e_k, sv e_k, sa e_k), by complex step, (E, 8, 8)."""
    sv = np.broadcast_to(np.asarray(sv, float), (4,))
    sa = np.broadcast_to(np.asarray(sa, float), (4,))
    E = qe.shape[0]
    J = np.zeros((E, 8, 8))
    for k in range(8):
        dq = np.zeros(8)
        dq[k] = 1.0
        c = k % 4
        h = 1j * step
        r = element_residual(qe + h * dq, ve + h * sv[c] * dq, ae + h * sa[c] * dq,
                             rhoA, EA, eta, mu)
        J[:, :, k] = np.imag(r) / step
    return J


def element_tension(qe, ve, EA, eta):
    """Axial force (E,), N."""
    f = elastic_force(qe, ve, EA, eta)
    d = qe[:, 4:7] - qe[:, 0:3]
    t = d / np.linalg.norm(d, axis=1)[:, None]
    return np.sum(f[:, 0:3] * t, axis=1)


def node_residual(X, A, mass, mu):
    """Lumped masses: m (A - g(X)), (N, 3) N."""
    rn = np.linalg.norm(X, axis=1)
    g = -mu * X / rn[:, None] ** 3
    return mass[:, None] * (A - g)
