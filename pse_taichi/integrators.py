"""Time-integration formulas, written as one implicit solve per step of the form

    v = (c0 q + hist_q) / h,    a = (c0 v + hist_v) / h,

so every formula has the same Newton system (tangent scales sv = c0/h, sa = c0^2/h^2).

- ``euler``: Backward Euler, c = (1, -1); first order.
- ``bdf2``: variable-step BDF2, ratio w = h/h_prev, c = ((1+2w)/(1+w), -(1+w), w^2/(1+w)).

Tried and not offered (measured with this code):

- BDF3 and higher: they amplify undamped oscillations (|root| - 1 = y^4/4 per step at
  h*omega = y), and an undamped tether oscillates for ever.
- SDIRK3 (Alexander's 3-stage, L-stable, stiffly accurate, order 3), each stage a solve of
  this form: third order on a single tether and, with the steps ended at the slack/taut
  switches of the axial force, on a 300 s span of case C; but its stage order is 1 and the
  transverse support makes the equations index 3, and there it does not converge: the
  parallel-tether equilibrium drifted by 2.7e-4 rad of libration and 4 % of tension in one
  orbit at h = 20 s and the same at h = 10 s (BDF2: 5e-8), with or without projecting the
  velocities on the constraints.  SDIRK4 (Hairer & Wanner, 5 stages) also amplified the
  Newton error of its stage derivatives (125/16, -85/12 coefficients).
"""
from __future__ import annotations

INTEGRATORS = ("euler", "bdf2")
ORDER = {"euler": 1, "bdf2": 2}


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
