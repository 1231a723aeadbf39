"""Time-integration formulas, written as one implicit solve per step of the form

    v = (cv / h) (q - Q) + V,    a = (ca / h) (v - W) + A,

so every formula has the same Newton system (tangent scales, :func:`tangent_scales`:
sv = cv/h, sa = cv ca/h^2; BDF: cv = ca = c0).

- ``euler``: Backward Euler, c0 = 1, Q = q_n, W = v_n, V = A = 0; first order, L-stable.
- ``bdf2``: variable-step BDF2, ratio w = h/h_prev, c = ((1+2w)/(1+w), -(1+w), w^2/(1+w))
  on (q_{n+1}, q_n, q_{n-1}) and likewise on v; second order, L-stable (it damps an
  undamped oscillation of frequency omega by ~ (omega h)^4 / 4 per step).
- ``generalized_alpha``: the generalized-alpha method of Chung & Hulbert (1993) in the
  form Arnold & Bruls (2007) proved convergent for constrained mechanical systems
  (equations and constraints at t_{n+1}, true acceleration a, pseudo-acceleration b):

      q_{n+1} = q_n + h v_n + h^2 ((1/2 - beta) b_n + beta b_{n+1})
      v_{n+1} = v_n + h ((1 - gamma) b_n + gamma b_{n+1})
      (1 - alpha_m) b_{n+1} + alpha_m b_n = (1 - alpha_f) a_{n+1} + alpha_f a_n,  b_0 = a_0

  with alpha_m = (2 rho - 1)/(rho + 1), alpha_f = rho/(rho + 1), gamma = 1/2 - alpha_m +
  alpha_f, beta = (1 - alpha_m + alpha_f)^2 / 4 and rho = RHO_INF, the amplification of
  the highest frequencies.  Second order; at rho = 1 it is the trapezoidal rule
  (Newmark's average acceleration), which on these index-3 equations keeps an
  alternating (-1)^n error in the accelerations and multipliers for ever (on case C the
  sub-satellite support multiplier swings by +-770 N s^2 every step, and every step
  needs a second Newton iteration); RHO_INF < 1 damps that mode by rho per step while
  the low frequencies keep the trapezoidal rule's small error (on case C it has BDF2's
  libration error at twice BDF2's step).  A one-step method: any step ratio.
  It starts from the consistent acceleration of the relative equilibrium or of a
  velocity jump, never from a Backward Euler step (whose a is O(h) off).

Not offered, and why (each on this model, in this form of the step):

- BDF3 and higher: they amplify undamped oscillations (|root| - 1 = y^4/4 per step at
  h*omega = y), and an undamped tether oscillates for ever.
- SDIRK3 (Alexander's 3-stage, L-stable, stiffly accurate, order 3), each stage a solve of
  this form: third order on a single tether and, with the steps ended at the slack/taut
  switches of the axial force, on a 300 s span of case C; but its stage order is 1 and the
  transverse support makes the equations index 3, and there it does not converge: the
  parallel-tether equilibrium drifts by 2.7e-4 rad of libration and 4 % of tension in one
  orbit at h = 20 s and the same at h = 10 s (BDF2: 5e-8), with or without projecting the
  velocities on the constraints.  SDIRK4 (Hairer & Wanner, 5 stages) also amplifies the
  Newton error of its stage derivatives (125/16, -85/12 coefficients).
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

INTEGRATORS = ("euler", "bdf2", "generalized_alpha")
ORDER = {"euler": 1, "bdf2": 2, "generalized_alpha": 2}
DESCRIPTION = ("'generalized_alpha' (second order, little numerical damping), 'bdf2' (second order, "
               "L-stable) or 'euler' (Backward Euler)")
RHO_INF = 0.9


@lru_cache(maxsize=8)  # three calls per step, always with the same rho
def alpha_parameters(rho: float = RHO_INF) -> tuple[float, float, float, float]:
    """(alpha_m, alpha_f, gamma, beta) of the generalized-alpha method for rho_infinity."""
    am = (2 * rho - 1) / (rho + 1)
    af = rho / (rho + 1)
    gamma = 0.5 - am + af
    return am, af, gamma, 0.25 * (1 - am + af) ** 2


def tangent_scales(h: float, cv: float, ca: float) -> tuple[float, float]:
    """(sv, sa) = (dv/dq, da/dq) of the form v = (cv/h) (q - Q) + V, a = (ca/h) (v - W) + A, 1/s and 1/s^2
    (``h`` in s).  A step of zero (one halved to nothing) or too small for finite scales is a
    ValueError that names it, not a ZeroDivisionError or an infinite Newton matrix."""
    if not h > 0:
        raise ValueError(f"time step h = {h!r} s: must be > 0 (the Newton matrix scales as 1/h^2)")
    sv = cv / h
    sa = sv * (ca / h)
    if not math.isfinite(sa):
        raise ValueError(f"time step h = {h!r} s: the Newton matrix, which scales as 1/h^2, overflows")
    return sv, sa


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


def implicit_form(integrator: str, h: float, h_prev: float, depth: int, q: np.ndarray, v: np.ndarray,
                  a: np.ndarray, b: np.ndarray, q_prev: np.ndarray, v_prev: np.ndarray,
                  rho: float = RHO_INF) -> tuple:
    """(cv, ca, Q, V, W, A) of a step of h seconds from (q, v, a, b) at t_n:

        v_{n+1} = (cv / h) (q_{n+1} - Q) + V,    a_{n+1} = (ca / h) (v_{n+1} - W) + A

    (tangent scales dv/dq = cv/h, da/dq = cv ca / h^2).  ``b``: the pseudo-acceleration
    (generalized-alpha only); ``q_prev``, ``v_prev``: the state at t_n - h_prev and
    ``depth``, the steps since the last restart (0 right after a kink or remeshing), for
    BDF2 only.

    Q and W are the positions and velocities the step extrapolates from its history, so
    the unknown enters as the small difference q_{n+1} - Q, which floating point takes
    exactly: written as cv q_{n+1} + (terms of q_n), the ~4e7 m inertial positions would
    leave a rounding error of ~1e-8 m / h in v and ~1e-8 m / h^2 in a at every step
    (generalized-alpha on 5 s of case C: dt = 0.001 s and 0.0005 s differ by 1.1e-9 rad
    written that way, by 5.7e-8 with its coefficients collected per array, and by
    1.5e-13 in this form, with Newton on q_{n+1} - Q, which tests/numerics/test_integrators.py
    checks).
    """
    if integrator == "generalized_alpha":
        am, af, gamma, beta = alpha_parameters(rho)
        Q = q + h * v + ((0.5 - beta) * h * h) * b
        V = v + ((1 - gamma) * h) * b
        A = (am / (1 - af)) * b - (af / (1 - af)) * a
        return gamma / beta, (1 - am) / (gamma * (1 - af)), Q, V, V, A
    c0, c1, c2 = bdf_coefficients(integrator, h, h_prev, depth)
    if c2 == 0.0:   # Backward Euler
        return c0, c0, q, 0.0, v, 0.0
    return c0, c0, (c1 * q + c2 * q_prev) / -c0, 0.0, (c1 * v + c2 * v_prev) / -c0, 0.0


def form_coefficients(integrator: str, h: float, h_prev: float, depth: int,
                      rho: float = RHO_INF) -> tuple[int, float, float, tuple]:
    """The scalars of :func:`implicit_form`, :func:`predictor` and
    :func:`pseudo_acceleration` for a step kernel that applies them per array entry
    (:mod:`.step_kernel`): (code, cv, ca, coefficients), code 0 Backward Euler, 1 BDF2,
    2 generalized-alpha, coefficients (cq, cV, cA1, cA2, cp, r1, r, ct, c1, c2, -c0, gh) in
    the kernel's order, each computed as those functions compute it, so the kernel's
    arithmetic is theirs:

    - generalized-alpha: Q = q + h v + cq b, V = W = v + cV b, A = cA1 b - cA2 a; the
      predictor cp (r1 b - r b_prev) (with a previous b), b_{n+1} = (v_{n+1} - V) / gh;
    - BDF2: Q = (c1 q + c2 q_prev) / -c0, W = (c1 v + c2 v_prev) / -c0, V = A = 0;
    - Backward Euler: Q = q, W = v, V = A = 0;
    - the Taylor predictor otherwise: (q - Q) + h v + ct a.
    """
    ct = 0.5 * h * h
    if integrator == "generalized_alpha":
        am, af, gamma, beta = alpha_parameters(rho)
        r = h / h_prev
        coef = ((0.5 - beta) * h * h, (1 - gamma) * h, am / (1 - af), af / (1 - af), beta * h * h, 1 + r, r, ct,
                0.0, 0.0, 0.0, gamma * h)
        return 2, gamma / beta, (1 - am) / (gamma * (1 - af)), coef
    c0, c1, c2 = bdf_coefficients(integrator, h, h_prev, depth)
    if c2 == 0.0:   # Backward Euler
        return 0, c0, c0, (0.0,) * 7 + (ct, 0.0, 0.0, 0.0, 0.0)
    return 1, c0, c0, (0.0,) * 7 + (ct, c1, c2, -c0, 0.0)


def pseudo_acceleration(integrator: str, h: float, v_new: np.ndarray, V: np.ndarray,
                        rho: float = RHO_INF) -> np.ndarray | None:
    """b_{n+1} of a generalized-alpha step, from v_{n+1} = V + gamma h b_{n+1} (``V`` of
    :func:`implicit_form`); None for the other integrators."""
    if integrator != "generalized_alpha":
        return None
    return (v_new - V) / (alpha_parameters(rho)[2] * h)


def predictor(integrator: str, h: float, h_prev: float, q: np.ndarray, v: np.ndarray, a: np.ndarray,
              b: np.ndarray, b_prev: np.ndarray | None, Q: np.ndarray, rho: float = RHO_INF) -> np.ndarray:
    """Newton's starting guess for q_{n+1} - Q (``Q`` of :func:`implicit_form`), m.

    Generalized-alpha with a previous pseudo-acceleration: its own position update
    q_{n+1} = Q + beta h^2 b_{n+1} with b_{n+1} extrapolated linearly from b_{n-1}, b_n
    (error O(h^4)), so that most steps converge in one iteration; otherwise the Taylor
    guess q + h v + h^2 a / 2 (O(h^3)).
    """
    if integrator == "generalized_alpha" and b_prev is not None:
        beta = alpha_parameters(rho)[3]
        r = h / h_prev
        return (beta * h * h) * ((1 + r) * b - r * b_prev)
    return (q - Q) + h * v + (0.5 * h * h) * a
