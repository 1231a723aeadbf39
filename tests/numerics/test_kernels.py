"""Taichi kernels against the NumPy oracle, the assembled Jacobian against finite differences,
and the transport force against Lagrange's equations (symbolic)."""
import numpy as np
import pytest

from pse_taichi import Scenario, Simulation
from pse_taichi.core.oracle import element as ref
from pse_taichi.core.constants import MU_EARTH
from pse_taichi.core.evaluators import ElementEvaluator

from arith import EPS, assert_within


def random_state(rng, E, slack_every=0):
    N = E + 1
    p = np.linspace(0.0, 1e6, N) + np.r_[0, rng.uniform(-2e4, 2e4, N - 2), 0]
    q = np.zeros((N, 4))
    q[:, 0] = 4.3e7 - p * (1 + 1e-3) + rng.normal(0, 50.0, N)
    q[:, 1] = rng.normal(0, 2e3, N)
    q[:, 2] = rng.normal(0, 5e2, N)
    q[:, 3] = p
    if slack_every:
        for i in range(0, E, slack_every):  # compress element i: slack
            q[i + 1, :3] = q[i, :3] + (q[i + 1, :3] - q[i, :3]) * 0.99
    v = rng.normal(0, 20.0, (N, 4))
    a = rng.normal(0, 0.05, (N, 4))
    en = np.c_[np.arange(E), np.arange(1, E + 1)].astype(np.int32)
    # damping up to 300 s: with these velocities some elements shorten fast enough that the
    # damped force would push, which the model clips to zero
    prop = np.c_[rng.uniform(1e-3, 5e-3, E), rng.uniform(1e5, 2e5, E), rng.uniform(0, 300.0, E)]
    mass = rng.uniform(0, 1e4, N)
    return q, v, a, en, prop, mass


@pytest.mark.parametrize("slack_every", [0, 3])
def test_kernel_matches_numpy_reference(slack_every):
    rng = np.random.default_rng(7 + slack_every)
    q, v, a, en, prop, mass = random_state(rng, 40, slack_every)
    ev = ElementEvaluator(en, prop, mass, MU_EARTH)
    sv, sa = 0.8, np.array([0.3, 0.45, 0.6, 0.7])
    ev.evaluate(q, v, a, sv, sa)
    qe, ve, ae = (np.c_[x[en[:, 0]], x[en[:, 1]]] for x in (q, v, a))
    r = ref.element_residual(qe, ve, ae, prop[:, 0], prop[:, 1], prop[:, 2], MU_EARTH)
    J = ref.element_jacobian(qe, ve, ae, prop[:, 0], prop[:, 1], prop[:, 2], MU_EARTH, sv, sa)
    scale_r = np.abs(r).max(axis=1, keepdims=True)
    assert np.max(np.abs(ev.elem_res - r) / scale_r) < 1e-12
    scale_J = np.abs(J).max(axis=(1, 2), keepdims=True)
    assert np.max(np.abs(ev.elem_jac - J) / scale_J) < 1e-12
    nr = ref.node_residual(q[:, :3], a[:, :3], mass, MU_EARTH)
    assert np.max(np.abs(ev.node_res - nr)) <= 1e-12 * np.abs(nr).max()
    t = ref.element_tension(qe, ve, prop[:, 1], prop[:, 2])
    assert np.max(np.abs(ev.elem_tension - t)) <= 1e-12 * np.abs(t).max()
    if slack_every:
        assert np.sum(ev.elem_tension == 0.0) >= 5  # slack elements carry nothing


def test_serial_and_parallel_kernels_agree():
    """Small meshes use the serial variant, large ones the parallel one: the same numbers
    to a few ulps of each element's largest entry (two compiled loops, which fast math may
    vectorize and reassociate differently: 1.5 ulps of the residual with it, none without)."""
    rng = np.random.default_rng(11)
    q, v, a, en, prop, mass = random_state(rng, 300, 4)
    out = []
    for parallel in (False, True):
        ev = ElementEvaluator(en, prop, mass, MU_EARTH, parallel=parallel)
        ev.evaluate(q, v, a, 0.8, np.array([0.3, 0.45, 0.6, 0.7]))
        out.append({"elem_res": ev.elem_res.copy(), "elem_jac": ev.elem_jac.copy(),
                    "node_res": ev.node_res.copy(), "elem_tension": ev.elem_tension.copy()})
    for name, x in out[0].items():
        y = out[1][name]
        scale = np.abs(x).reshape(len(x), -1).max(axis=1).reshape((-1,) + (1,) * (x.ndim - 1))
        scale = np.where(scale > 0, scale, 1.0)
        assert_within(f"{name} / the element's largest entry", y / scale, x / scale, 4 * EPS)
    assert np.any(ev.elem_jac != 0.0) and np.any(ev.node_res != 0.0)


@pytest.mark.parametrize("parallel", [False, True])
def test_bound_launch_matches_taichi_call_bit_for_bit(parallel):
    """The direct launch (pse_taichi.core.launch) computes what Taichi's own call does, on new
    inputs each time (the buffer is bound by address, so in-place writes reach it)."""
    rng = np.random.default_rng(5)
    q, v, a, en, prop, mass = random_state(rng, 300, 4)
    ev = ElementEvaluator(en, prop, mass, MU_EARTH, parallel=parallel)
    for k in range(3):
        qk, vk = q + k * 10.0, v * (1 + 0.1 * k)
        ev.evaluate(qk, vk, a, 0.8, 0.3, jacobian=k != 1)
        assert ev._kernel.bound
        direct = ev.buf.copy()
        outs = [ev.elem_res, ev.elem_tension, ev.node_res] + ([ev.elem_jac, ev.node_jac] if k != 1 else [])
        for x in outs:
            x[...] = np.nan                    # outputs scribbled over...
        ev.evaluate(qk, vk, a, 0.8, 0.3, jacobian=k != 1)
        assert np.array_equal(ev.buf, direct)  # ...and recomputed
        ev._kernel._plain()                    # Taichi's own dispatch
        assert np.array_equal(ev.buf, direct)


def test_mass_matrix_rank_and_kinetic_energy():
    rng = np.random.default_rng(3)
    q, v, _a, en, prop, _m = random_state(rng, 5)
    qe, ve = (np.c_[x[en[:, 0]], x[en[:, 1]]] for x in (q, v))
    M = ref.mass_matrix(qe, prop[:, 0])
    assert all(np.linalg.matrix_rank(Mi, tol=1e-9 * np.abs(Mi).max()) == 6 for Mi in M)
    # 1/2 qdot^T M qdot equals the ALE kinetic energy integral (Gauss, 3 points, exact for quadratics)
    l = qe[:, 7] - qe[:, 3]
    e = (qe[:, 4:7] - qe[:, 0:3]) / l[:, None]
    ua, ub = ve[:, 0:3] - e * ve[:, 3:4], ve[:, 4:7] - e * ve[:, 7:8]
    T = np.zeros(len(l))
    for xi, w in zip((0.5 - 0.5 * np.sqrt(0.6), 0.5, 0.5 + 0.5 * np.sqrt(0.6)), (5 / 18, 8 / 18, 5 / 18)):
        u = (1 - xi) * ua + xi * ub
        T += 0.5 * prop[:, 0] * l * w * np.sum(u * u, 1)
    np.testing.assert_allclose(0.5 * np.einsum("ei,eij,ej->e", ve, M, ve), T, rtol=1e-12)


def test_assembled_jacobian_matches_finite_differences():
    sc = Scenario.load("C").with_overrides({"solver.t_end": 10.0})
    sim = Simulation(sc)
    sim.advance(5.0)  # moving climbers, a state off the equilibrium
    rng = np.random.default_rng(11)
    h = 0.7
    c0 = 1.0
    N = sim.mesh.n_nodes
    hist_q, hist_v = -sim.q, -sim.v
    q0 = sim.q + h * sim.v
    q0[:, :3] += rng.normal(0, 1.0, (N, 3))
    mult = rng.normal(0, 1e2, sim.newton.n - 4 * N)
    p_tgt = sim.p_target(sim.t + h)

    def residual(z):
        q = z[:4 * N].reshape(N, 4)
        v = (c0 * q + hist_q) / h
        a = (c0 * v + hist_v) / h
        sim.ev.evaluate(q, v, a, c0 / h, (c0 / h) ** 2)
        r, J = sim.newton.assemble(sim.ev, q, z[4 * N:], p_tgt, h * h)
        return r.copy(), J.toarray()

    z0 = np.concatenate([q0.ravel(), mult])
    r0, J = residual(z0)
    Jfd = np.zeros_like(J)
    for k in range(z0.size):
        step = 0.1 if k < 4 * N else 1.0  # m; smaller steps drown in the round-off of m*X ~ 4e14
        zp, zm = z0.copy(), z0.copy()
        zp[k] += step
        zm[k] -= step
        Jfd[:, k] = (residual(zp)[0] - residual(zm)[0]) / (2 * step)
    scale = np.abs(J).max()
    assert np.max(np.abs(J - Jfd)) <= 1e-6 * scale
    # columnwise too, so that small blocks are checked, not hidden by the satellites' mass
    colscale = np.maximum(np.abs(J).max(axis=0), 1e-30)
    assert np.max(np.abs(J - Jfd).max(axis=0) / colscale) < 1e-6


def test_transport_force_follows_from_lagrange():
    """F_p = d/dt dT/dqdot - dT/dq - M qddot for T_e of SPEC 2 (symbolic), and the oracle implements it."""
    sp = pytest.importorskip("sympy")
    rho = sp.symbols("rho", positive=True)
    Q, V = sp.symbols("q0:8"), sp.symbols("v0:8")
    Xa, Xb, pa, pb = sp.Matrix(Q[:3]), sp.Matrix(Q[4:7]), Q[3], Q[7]
    l = pb - pa
    e = (Xb - Xa) / l
    ua = sp.Matrix(V[:3]) - e * V[3]
    ub = sp.Matrix(V[4:7]) - e * V[7]
    T = rho * l / 6 * (ua.dot(ua) + ua.dot(ub) + ub.dot(ub))
    # d/dt dT/dv_i = sum_j (d2T/dv_i dq_j v_j + d2T/dv_i dv_j a_j): M the second sum's
    # coefficients, F_p what is left of Lagrange's equation at a = 0
    dT_dv = [sp.diff(T, V[i]) for i in range(8)]
    M = sp.Matrix(8, 8, lambda i, j: sp.diff(dT_dv[i], V[j]))
    Fp = [sum(sp.diff(dT_dv[i], Q[j]) * V[j] for j in range(8)) - sp.diff(T, Q[i]) for i in range(8)]
    f_M = sp.lambdify([Q, rho], M, "numpy")
    f_Fp = sp.lambdify([Q, V, rho], Fp, "numpy")
    rng = np.random.default_rng(5)
    for _ in range(3):
        qn = np.r_[rng.normal(0, 1e3, 3), 0.0, rng.normal(0, 1e3, 3) + [1e5, 0, 0], 1e5 * (1 + rng.uniform(-0.1, 0.1))]
        vn = rng.normal(0, 10, 8)
        rhoA = 2.88e-3
        np.testing.assert_allclose(ref.mass_matrix(qn[None], np.array([rhoA]))[0], np.array(f_M(qn, rhoA), float),
                                   rtol=1e-12, atol=1e-12 * rhoA * 1e5)
        Fp_ref = ref.transport_force(qn[None], vn[None], np.array([rhoA]))[0]
        np.testing.assert_allclose(Fp_ref, np.array(f_Fp(qn, vn, rhoA), float), rtol=1e-10, atol=1e-12)
