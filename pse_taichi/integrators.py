"""Time-integration formulas, all written as one implicit solve per stage of the form

    v = (c0 q + hist_q) / h,    a = (c0 v + hist_v) / h,

so the Newton system of every stage has the same structure (tangent scales sv = c0/h,
sa = c0^2/h^2) and :class:`pse_taichi.simulation.Simulation` has one stage solver.

- ``euler``: Backward Euler, c = (1, -1); first order.
- ``bdf2``: variable-step BDF2, ratio w = h/h_prev, c = ((1+2w)/(1+w), -(1+w), w^2/(1+w)).
- ``sdirk3``: the 3-stage singly diagonally implicit Runge-Kutta method of order 3 of
  Alexander (1977), L-stable and stiffly accurate (the last stage is the step's result,
  so it satisfies the constraints).  Stage i solves the BE-like equations
  Q_i = q_n + h sum_j a_ij V_j, V_i = v_n + h sum_j a_ij A_j with the known j < i parts in
  the history terms: c0 = 1/gamma, hist = -(known part)/gamma.  One-step methods need no
  history, so a climber kink or remeshing event does not restart them.

Not offered, measured: the 5-stage order-4 SDIRK of Hairer & Wanner (Table IV.6.5) —
its large coefficients (125/16, -85/12) amplify the Newton iteration error of the stage
derivatives, and at h = 0.0625 s it was further from the reference than at 0.125 s.
The higher-order BDF formulas: BDF3 and up amplify undamped oscillations
(|root| - 1 = y^4/4 per step at h*omega = y), and an undamped tether oscillates for ever.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Dirk:
    """Butcher tableau of a stiffly accurate SDIRK method (A lower triangular, diagonal gamma)."""
    name: str
    order: int
    A: np.ndarray
    c: np.ndarray

    @property
    def gamma(self) -> float:
        return float(self.A[0, 0])

    @property
    def stages(self) -> int:
        return self.A.shape[0]


def _alexander3() -> Dirk:
    # gamma: the root in (1/6, 1/2) of x^3 - 3x^2 + 3x/2 - 1/6 (L-stability)
    g = 0.43586652150845899942
    t2 = 0.5 * (1.0 + g)
    b1 = -(6.0 * g * g - 16.0 * g + 1.0) / 4.0
    b2 = (6.0 * g * g - 20.0 * g + 5.0) / 4.0
    A = np.array([[g, 0.0, 0.0], [t2 - g, g, 0.0], [b1, b2, g]])
    return Dirk("sdirk3", 3, A, A.sum(axis=1))


DIRK = {d.name: d for d in (_alexander3(),)}
INTEGRATORS = ("euler", "bdf2", *DIRK)
ORDER = {"euler": 1, "bdf2": 2, **{k: d.order for k, d in DIRK.items()}}


def bdf_coefficients(integrator: str, h: float, h_prev: float, depth: int) -> tuple[float, float, float]:
    """(c0, c1, c2) of v_{n+1} = (c0 q_{n+1} + c1 q_n + c2 q_{n-1}) / h.

    BDF2 needs two steps of history (``depth``) and a step ratio in [0.5, 2] (zero-stable
    and accurate); otherwise the step is Backward Euler.
    """
    if integrator == "bdf2" and depth >= 2:
        w = h / h_prev
        if 0.5 <= w <= 2.0:
            return (1 + 2 * w) / (1 + w), -(1 + w), w * w / (1 + w)
    return 1.0, -1.0, 0.0


def order_condition_residuals(d: Dirk) -> list[float]:
    """Residuals of the Runge-Kutta order conditions up to the method's order (for tests)."""
    b, A, c = d.A[-1], d.A, d.c
    conds = [b.sum() - 1.0, b @ c - 0.5]
    if d.order >= 3:
        conds += [b @ c ** 2 - 1 / 3, b @ A @ c - 1 / 6]
    if d.order >= 4:
        conds += [b @ c ** 3 - 1 / 4, (b * c) @ A @ c - 1 / 8, b @ A @ c ** 2 - 1 / 12, b @ A @ A @ c - 1 / 24]
    return [abs(float(x)) for x in conds]


def stability_function(d: Dirk, z: complex) -> complex:
    """R(z) = 1 + z b^T (I - z A)^{-1} 1 (for tests of the damping of oscillations)."""
    s = d.stages
    return complex(1.0 + z * d.A[-1] @ np.linalg.solve(np.eye(s) - z * d.A, np.ones(s)))

