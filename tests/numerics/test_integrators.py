"""The integration formulas themselves."""
import numpy as np
import pytest

from pse_taichi.core.integrators import RHO_INF, bdf_coefficients, implicit_form, pseudo_acceleration


def test_bdf2_coefficients_reduce_to_constant_step_and_fall_back_to_euler():
    assert bdf_coefficients("bdf2", 1.0, 1.0, 5) == pytest.approx((1.5, -2.0, 0.5))
    assert bdf_coefficients("bdf2", 1.0, 1.0, 1) == (1.0, -1.0, 0.0)    # no history yet
    assert bdf_coefficients("bdf2", 3.0, 1.0, 5) == (1.0, -1.0, 0.0)    # ratio outside [0.5, 2]
    assert bdf_coefficients("euler", 1.0, 1.0, 5) == (1.0, -1.0, 0.0)
    c0, c1, c2 = bdf_coefficients("bdf2", 0.7, 1.0, 5)
    # exact for quadratics: q = t^2 at t = -1, 0, 0.7 (h = 0.7, h_prev = 1) gives qdot(0.7) = 1.4
    assert (c0 * 0.49 + c1 * 0.0 + c2 * 1.0) / 0.7 == pytest.approx(1.4)


def test_bdf3_would_amplify_an_undamped_oscillation():
    """Why the formulas stop at BDF2: BDF3's roots leave the unit circle on the imaginary axis."""
    for y in (0.05, 0.3, 1.0):
        z = 1j * y
        bdf2 = np.abs(np.roots([1.5 - z, -2.0, 0.5])).max()
        bdf3 = np.abs(np.roots([11 / 6 - z, -3.0, 1.5, -1 / 3])).max()
        assert bdf2 < 1.0 < bdf3


def test_generalized_alpha_is_exact_for_constant_acceleration():
    # q = t^2 (a = b = 2): from t = 0.3 a step of h = 0.5 must give v = 1.6, a = 2 exactly
    t, h = 0.3, 0.5
    q, v, a = np.array([t * t]), np.array([2 * t]), np.array([2.0])
    for rho in (1.0, RHO_INF, 0.5):
        cv, ca, Q, V, W, A = implicit_form("generalized_alpha", h, 7.0, 0, q, v, a, a, None, None, rho)
        v1 = (cv / h) * ((t + h) ** 2 - Q) + V
        assert v1 == pytest.approx([2 * (t + h)]) and (ca / h) * (v1 - W) + A == pytest.approx([2.0])
        assert pseudo_acceleration("generalized_alpha", h, v1, V, rho) == pytest.approx([2.0])


def one_step_matrix(integrator, y, rho=RHO_INF):
    """State map (q, v, a, b) -> (q1, v1, a1, b1) of q'' = -omega^2 q at h = 1, omega = y."""
    cols = []
    for e in np.eye(4):
        q, v, a, b = e[:1], e[1:2], e[2:3], e[3:]
        cv, ca, Q, V, W, A = implicit_form(integrator, 1.0, 1.0, 1, q, v, a, b, None, None, rho)
        # v1 = cv (q1 - Q) + V, a1 = ca (v1 - W) + A  and  a1 = -y^2 q1  (h = 1)
        q1 = (ca * cv * Q - ca * (V - W) - A) / (cv * ca + y * y)
        v1 = cv * (q1 - Q) + V
        b1 = pseudo_acceleration(integrator, 1.0, v1, V, rho)
        cols.append(np.concatenate([q1, v1, -y * y * q1, v1 * 0 if b1 is None else b1]))
    return np.array(cols).T


def spectral_radius(integrator, y, rho=RHO_INF):
    return np.abs(np.linalg.eigvals(one_step_matrix(integrator, y, rho))).max()


@pytest.mark.parametrize("y", [0.03, 0.3, 3.0])
def test_generalized_alpha_damps_as_designed(y):
    """rho = 1 (the trapezoidal rule) keeps an undamped oscillation; rho < 1 damps it
    little at low frequency (much less than BDF2) and by rho at the highest."""
    assert spectral_radius("generalized_alpha", y, 1.0) == pytest.approx(1.0, abs=1e-12)
    r = spectral_radius("generalized_alpha", y)
    assert r < 1.0
    bdf2 = np.abs(np.roots([1.5 - 1j * y, -2.0, 0.5])).max()    # BDF2 on the same oscillation
    if y < 1:
        assert 1 - r < 0.01 * (1 - bdf2), (r, bdf2)
    assert spectral_radius("generalized_alpha", 1e6) == pytest.approx(RHO_INF, rel=1e-3)
    assert spectral_radius("euler", y) < 1.0


@pytest.mark.parametrize("dt", [None, 2 / 3])
def test_preset_needs_about_one_newton_iteration_and_few_factorizations_per_step(dt):
    """The predictor extrapolates the pseudo-acceleration (O(h^4)): on case C at the preset
    step most steps converge in one iteration (the Taylor guess needs 1.86 per step); the
    factorized matrix is reused across steps (refreshed after LU_MAX_AGE steps and when
    the convergence slows, also after a slack/taut switch); dt = 2/3 s: steps that differ in the
    last bits (10 s / 15) share it too."""
    from pse_taichi import Scenario, simulate

    over = {} if dt is None else {"solver.dt": dt}
    r = simulate(Scenario.load("C").with_overrides({"solver.t_end": 1000.0, "solver.output_interval": 10.0, **over}))
    assert r.scenario.data["solver"]["integrator"] == "generalized_alpha"
    assert r.stats["newton_iterations"] / r.stats["steps"] < (1.15 if dt is None else 1.4), r.stats
    assert r.stats["factorizations"] < 0.1 * r.stats["steps"], r.stats


def test_matrix_kept_across_slack_taut_switches_gives_the_fresh_matrix_solution(monkeypatch):
    """Case J (elements go slack and taut at ~10 % of the steps): the factorized matrix is
    kept across a switch when the iteration still contracts, and the run stays within
    round-off-growth distance of one that factorizes afresh at every step."""
    from pse_taichi import Scenario, simulate
    from pse_taichi.core.stepper import Stepper

    sc = Scenario.load("J").with_overrides({"solver.t_end": 600.0})
    kept = simulate(sc)
    with monkeypatch.context() as m:
        m.setattr(Stepper, "LU_MAX_AGE", 0)   # a new factorization at every step
        fresh = simulate(sc)
    assert kept.stats["lu_kept_at_switch"] > 50, kept.stats
    assert fresh.stats["factorizations"] == fresh.stats["steps"]
    assert kept.stats["factorizations"] < 0.1 * kept.stats["steps"], kept.stats
    names = [n for n in kept.names if ".alpha[" in n]
    assert max(np.max(np.abs(kept[n] - fresh[n])) for n in names) < 1e-8


def test_small_steps_converge_to_round_off():
    """Newton on the increment q_{n+1} - Q: at dt = 0.001 s the h^2-sized part of a step
    (~1e-10 m) is far below the 7.5e-9 m spacing of the inertial positions, and the
    velocities and accelerations must not see that spacing.  Written on q_{n+1} itself,
    dt = 0.001 and 0.0005 s differ by 1.1e-9 rad after 5 s of case C (second order
    gives ~1e-13)."""
    from pse_taichi import Scenario, simulate

    runs = [simulate(Scenario.load("C").with_overrides({"solver.t_end": 2.0, "solver.output_interval": 0.1,
                                                        "solver.dt": dt})) for dt in (0.001, 0.0005)]
    names = [n for n in runs[0].names if ".alpha[" in n]
    peak = max(np.max(np.abs(runs[1][n])) for n in names)
    assert peak > 1e-7                                  # the climbers have moved the lines
    assert max(np.max(np.abs(runs[0][n] - runs[1][n])) for n in names) < 1e-11
