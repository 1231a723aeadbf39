"""Rigid limit (SPEC 7): a stiff, nearly massless single tether librates like a rigid dumbbell.

The FE model (``single`` preset: 2 elements, nodes main satellite / climber / sub-satellite,
climber from p = 900 km up to p = 100 km at 50 m/s, 16 000 s) with EA x 1e3 and rho x 1e-6
is compared over the whole transfer with the independent ODE of
:mod:`dumbbell_reference` (three point masses on two rigid massless rods of lengths p_c(t)
and L - p_c(t), Lagrange's equations, SciPy DOP853).

Why the tether is damped here (Kelvin-Voigt, eta = 10 s): the climber starts at 50 m/s
instantly.  A rigid rod absorbs that step in a perfectly plastic impulse, but an elastic
tether keeps it as an axial bounce of the climber whose energy, m_c v^2 / 2 = 1.9 MJ, does
not depend on EA; its amplitude v / omega (~150 m at EA x 1e3) dwarfs the static stretch
(~1 m), so an undamped stiff tether goes slack and snaps for the whole transfer (tension
zero at ~95 % of the output times) and its libration differs from the rigid one by 20-60 %
of the peak, worse as dt shrinks (less numerical damping) - stiffness alone has no rigid
limit for a step start.  With eta > 0 the damping force EA eta deps/dt makes the tether
rigid as EA -> infinity (and is negligible in the quasi-static transfer: eta dT/dt ~ 0.06 N
against ~170 N of tension).
"""
from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from dumbbell_reference import Dumbbell
from pse_taichi import Scenario, simulate

TRANSFER = 16000.0          # (900 km - 100 km) / 50 m/s
OUTPUT = 10.0
ETA = 10.0                  # Kelvin-Voigt time constant, s
TIMES = np.arange(0.0, TRANSFER + 0.5 * OUTPUT, OUTPUT)


@functools.lru_cache(maxsize=None)
def reference(speed: float = 50.0):
    db = Dumbbell(speed=speed)
    alpha, states = db.run(TIMES)
    return db, alpha, states


@functools.lru_cache(maxsize=None)
def fe_run(ea_factor: float, dt: float, eta: float = ETA, rho_factor: float = 1e-6):
    sc = Scenario.load("single").with_overrides({
        "tether.youngs_modulus": 72e9 * ea_factor,
        "tether.density": 1440.0 * rho_factor,
        "tether.damping": eta,
        "solver.t_end": TRANSFER,
        "solver.dt": dt,
        "solver.output_interval": OUTPUT,
    })
    res = simulate(sc)
    assert res.status == "completed", res.message
    assert np.allclose(res.time, TIMES)
    return res, np.stack([res["tether[1].alpha[1]"], res["tether[1].alpha[2]"]], axis=1)


def relative_error(fe_alpha, ref_alpha):
    """max |alpha_FE - alpha_DB| / max |alpha_DB|, per line."""
    return np.abs(fe_alpha - ref_alpha).max(axis=0) / np.abs(ref_alpha).max(axis=0)


# ----------------------------------------------------------------------------- the reference
def test_reference_equilibrium_one_orbit():
    """Climber at rest: the radial dumbbell stays in relative equilibrium for an orbit."""
    db = Dumbbell(speed=0.0)
    _r, omega = db.equilibrium()
    t = np.linspace(0.0, 2 * math.pi / omega, 401)
    alpha, states = db.run(t)
    assert np.abs(alpha).max() < 1e-9
    h = db.angular_momentum(states, t)
    assert np.abs(h / h[0] - 1).max() < 1e-10


def test_reference_angular_momentum_through_transfer():
    """The drive is internal: angular momentum about the Earth's centre is conserved,
    also across the start and stop kinks (velocity jumps with continuous momenta)."""
    db = Dumbbell()
    t = np.concatenate([TIMES, [TRANSFER + 500.0, TRANSFER + 2000.0]])
    _alpha, states = db.run(t)
    h = db.angular_momentum(states, t)
    assert np.abs(h / h[0] - 1).max() < 1e-10


def test_reference_rate_and_integrator():
    """Omega of the rigid equilibrium equals the FE model's (stretch 1e-6 apart), and the
    libration does not depend on the integrator (DOP853 vs Radau)."""
    db, alpha, _ = reference()
    _r, omega = db.equilibrium()
    res, _ = fe_run(1e3, 1.0)
    assert abs(res.stats["omega0"] / omega - 1) < 1e-9
    alt, _ = db.run(TIMES, rtol=1e-10, method="Radau")
    assert np.abs(alt - alpha).max() < 1e-6 * np.abs(alpha).max()


def test_reference_coriolis_direction():
    """An upward climber is pushed toward -X_o: line 1 (main -> climber) gets alpha > 0,
    line 2 (climber -> sub) alpha < 0 at first; a climber at rest gives nothing."""
    _db, alpha, _ = reference()
    early = TIMES <= 1000.0
    assert np.all(alpha[early][1:, 0] > 0) and np.all(alpha[early][1:, 1] < 0)
    peak = np.abs(alpha).max(axis=0)
    assert 0.05 < peak[0] < 0.5 and 0.02 < peak[1] < 0.5    # rad: a few degrees


# ----------------------------------------------------------------------------- FE vs rigid
def test_rigid_limit_single_tether():
    """EA x 1e3, rho x 1e-6, BDF2 at dt = 1 s, whole transfer: within 1 % of the peak."""
    _db, ref, _ = reference()
    _res, fe = fe_run(1e3, 1.0)
    err = relative_error(fe, ref)
    assert np.all(err <= 0.01), f"max |alpha_FE - alpha_DB| / peak = {err}"


@pytest.mark.slow
@pytest.mark.parametrize("ea_factor, dt", [(1e2, 1.0), (1e2, 0.5), (1e3, 0.5), (1e3, 2.0), (1e4, 1.0)])
def test_rigid_limit_other_stiffness_and_step(ea_factor, dt):
    """The agreement holds for a softer and a stiffer tether, and a smaller and a coarser
    step: a stiffer tether must converge to the rigid dumbbell as well."""
    _db, ref, _ = reference()
    _res, fe = fe_run(ea_factor, dt)
    err = relative_error(fe, ref)
    assert np.all(err <= 0.01), f"EA x {ea_factor:g}, dt = {dt}: error / peak = {err}"


@pytest.mark.slow
def test_real_tether_is_not_rigid():
    """Negative control: at the real stiffness (EA x 1) the same comparison fails the 1 %
    bound, so the agreement above comes from the stiffness, not from a loose bound."""
    _db, ref, _ = reference()
    _res, fe = fe_run(1.0, 1.0)
    err = relative_error(fe, ref)
    assert np.all(err > 0.02), f"EA x 1: error / peak = {err}"
