"""Reels at the end satellites: tether material paid out of, or reeled into, a satellite.

A reel prescribes the material coordinate of its tether's end node (constraint C1, as
for a climber): at the bottom p_N(t) = L + s(t), at the top p_0(t) = -s(t), with s(t)
the unstretched length paid out so far (m; the integral of the reel's rate, positive
out).  Material coordinates stay attached to the material: the material paid out at
the top takes p < 0, and a climber's p still names the same material point.  The free
length is p_N - p_0.

The satellite stores the material that is not free: its lumped mass is

    m(p) = m_0 + dm/dp (p - p_start),   dm/dp = -rhoA at the bottom, +rhoA at the top,

so tether plus satellite mass is constant.  The stored material moves with the
satellite; with it the satellite's kinetic and potential energy, 1/2 m(p) |Xdot|^2 and
m(p) Phi(X), depend on the end node's p, and Lagrange's equations add to the end node's
rows (docs/derivation.md, "Reels")

    X-rows:  m(p) (a - g) + dm/dp pdot Xdot          (the mass term uses m(p))
    p-row:   dm/dp (Phi(X) - |Xdot|^2 / 2)           (only the reel's force, the multiplier)

The reel's force is the multiplier of its C1 row; its power -lambda pdot enters the
energy balance with the climbers' (``climber_work``).  Units SI (m, s, kg, N).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .drives import ScheduleDrive

ENDS = ("top", "bottom")


@dataclass
class Reel:
    """One reel: the end ``end`` ("top" or "bottom") of tether ``tether`` (0-based), its
    ``drive`` (the end node's p(t), m), the tether's ``rhoA`` (kg/m), the satellite's mass
    at t = 0 with its stored material ``mass0`` (kg) and the end's p at t = 0, ``p_start``
    (m: 0 at the top, L at the bottom)."""
    tether: int
    end: str
    drive: ScheduleDrive
    rhoA: float
    mass0: float
    p_start: float

    @property
    def slope(self) -> float:
        """dm/dp of the satellite's mass, kg/m (paying out lowers it)."""
        return -self.rhoA if self.end == "bottom" else self.rhoA

    def node(self, mesh) -> int:
        """The end node of the reel's tether in ``mesh``."""
        off = mesh.tether_offsets
        return int(off[self.tether] if self.end == "top" else off[self.tether + 1] - 1)

    def mass(self, p: float) -> float:
        """The satellite's mass with its stored material when the end node is at p (m), kg."""
        return self.mass0 + self.slope * (p - self.p_start)

    def coefficients(self, mesh) -> tuple[int, float, float, float]:
        """(node, mass0, slope, p_start): what the step kernel computes m(p) from."""
        return self.node(mesh), self.mass0, self.slope, self.p_start


def reel_residual(reels, mesh, q: np.ndarray, v: np.ndarray, mu: float) -> np.ndarray:
    """The rows (N, 4) the stored material adds to the residual besides m(p) (a - g):
    dm/dp pdot Xdot on the end node's X-rows, dm/dp (Phi - |Xdot|^2/2) on its p-row (N)."""
    r = np.zeros_like(q)
    for reel in reels:
        k = reel.node(mesh)
        V = v[k, :3]
        s = reel.slope
        r[k, :3] = s * v[k, 3] * V
        r[k, 3] = s * (-mu / np.linalg.norm(q[k, :3]) - 0.5 * (V @ V))
    return r
