"""Taichi CPU funcs: per-element residuals and Jacobian blocks of the NPFEM-ALE tether.

Every element of every tether is evaluated in one loop and every lumped mass in a
second loop of the same launch, so one Newton iteration costs one kernel launch.  The
loops run in the one kernel of :mod:`pse_taichi.core.step_kernel`, in its step modes and
in its mode ``ELEMENTS`` for :class:`.evaluators.ElementEvaluator`: a process compiles
one kernel, not one per use (start-up, ``benchmarks/README.md``).

Element coordinates (per node: X (3, m, inertial), p (1, m, unstretched arc length)):
``q_e = [X_a, p_a, X_b, p_b]``.  The element residual is

    r_e = M_e(q) a + F_p(q, v) - F_e(q, v) - F_g(q)          (N)

(paper eq. 1 moved to one side; the derivation is in docs/derivation.md).  The Jacobian
block is the exact directional derivative of r_e along the tangent
``(dq, dv, da) = (sq e_k, sv_k e_k, sa_k e_k)`` for each of the 8 element coordinates k,
computed in tangent-linear (forward-mode) arithmetic written out below.  With
``sv = c0/h`` and ``sa = c0^2/h^2`` it is the Newton matrix of a BDF step; with
``sv = 0`` and ``sa = -Omega^2`` on the in-plane components it is the Jacobian of the
static balance in a frame rotating about Z (initial equilibrium); with ``sq = sv = 0``,
``sa = 1`` it is the mass matrix (velocity jumps at climber start/stop).

No data lives in module-level Taichi fields: all arrays are ndarray arguments, so any
number of models can share one process.
"""

from .quadrature import GAUSS_W, GAUSS_XI
from .runtime import dot3, ti, vec3, vec8



@ti.func
def _gravity(r, dr, mu):
    """g = -mu r/|r|^3, potential phi = -mu/|r|, and their tangents along dr."""
    rn2 = dot3(r, r)
    rn = ti.sqrt(rn2)
    inv3 = 1.0 / (rn2 * rn)
    g = -mu * r * inv3
    dg = -mu * (dr * inv3 - 3.0 * r * (dot3(r, dr)) * inv3 / rn2)
    phi = -mu / rn
    dphi = -dot3(g, dr)
    return g, dg, phi, dphi


@ti.func
def _element(Xa, pa, Xb, pb, VXa, vpa, VXb, vpb, AXa, apa, AXb, apb,
             dXa, dpa, dXb, dpb, dVXa, dvpa, dVXb, dvpb, dAXa, dapa, dAXb, dapb,
             rhoA, EA, eta, mu):
    """Residual of one element and its tangent.  Returns (r, dr, tension) with r, dr 8-vectors."""
    l = pb - pa
    dl = dpb - dpa
    inv_l = 1.0 / l
    d = Xb - Xa
    dd = dXb - dXa
    e = d * inv_l
    de = (dd - e * dl) * inv_l
    # material (ALE) velocities and accelerations of the end points: u = Xdot - e pdot
    ua = VXa - e * vpa
    dua = dVXa - de * vpa - e * dvpa
    ub = VXb - e * vpb
    dub = dVXb - de * vpb - e * dvpb
    wa = AXa - e * apa
    dwa = dAXa - de * apa - e * dapa
    wb = AXb - e * apb
    dwb = dAXb - de * apb - e * dapb
    # M_e a, written through the X-rows G: the p-rows of M_e a are -e.G
    c = rhoA * l / 6.0
    dc = rhoA * dl / 6.0
    Ga = c * (2.0 * wa + wb)
    dGa = dc * (2.0 * wa + wb) + c * (2.0 * dwa + dwb)
    Gb = c * (wa + 2.0 * wb)
    dGb = dc * (wa + 2.0 * wb) + c * (dwa + 2.0 * dwb)
    # ALE transport force F_p (SPEC 2.1)
    k = rhoA / 3.0
    s1 = vpb - vpa
    ds1 = dvpb - dvpa
    s2 = 2.0 * vpa + vpb
    ds2 = 2.0 * dvpa + dvpb
    s3 = vpa + 2.0 * vpb
    ds3 = dvpa + 2.0 * dvpb
    Pa = k * (s1 * ua - s2 * ub)
    dPa = k * (ds1 * ua + s1 * dua - ds2 * ub - s2 * dub)
    Pb = k * (s3 * ua + s1 * ub)
    dPb = k * (ds3 * ua + s3 * dua + ds1 * ub + s1 * dub)
    Ha = Ga + Pa
    dHa = dGa + dPa
    Hb = Gb + Pb
    dHb = dGb + dPb
    Ipa = -dot3(e, Ha) + 0.5 * rhoA * dot3(ua, ua)
    dIpa = -dot3(de, Ha) - dot3(e, dHa) + rhoA * dot3(ua, dua)
    Ipb = -dot3(e, Hb) - 0.5 * rhoA * dot3(ub, ub)
    dIpb = -dot3(de, Hb) - dot3(e, dHb) - rhoA * dot3(ub, dub)
    # elastic (+ Kelvin-Voigt) axial force N = EA (eps + eta epsdot) >= 0; a slack tether
    # carries none
    s = ti.sqrt(dot3(d, d))
    ds = dot3(d, dd) / s
    eps = s * inv_l - 1.0
    deps = (ds - (1.0 + eps) * dl) * inv_l
    FeXa = vec3(0.0, 0.0, 0.0)
    dFeXa = vec3(0.0, 0.0, 0.0)
    Fepa = 0.0
    dFepa = 0.0
    tension = 0.0
    if eps > 0.0:
        t = d / s
        dt = (dd - t * ds) / s
        du = ub - ua
        ddu = dub - dua
        epsdot = dot3(t, du) * inv_l
        depsdot = (dot3(dt, du) + dot3(t, ddu) - epsdot * dl) * inv_l
        Nd = EA * eta * epsdot
        dNd = EA * eta * depsdot
        if Nd < -EA * eps:  # a fast-shortening damped tether goes slack, it does not push
            Nd = -EA * eps
            dNd = -EA * deps
        N = EA * eps + Nd
        dN = EA * deps + dNd
        tension = N
        FeXa = N * t
        dFeXa = dN * t + N * dt
        Fepa = -EA * eps * (1.0 + 0.5 * eps) - Nd * (1.0 + eps)
        dFepa = -EA * deps * (1.0 + eps) - dNd * (1.0 + eps) - Nd * deps
    # gravity by Gauss quadrature of the virtual work of g over the element
    sga = vec3(0.0, 0.0, 0.0)
    dsga = vec3(0.0, 0.0, 0.0)
    sgb = vec3(0.0, 0.0, 0.0)
    dsgb = vec3(0.0, 0.0, 0.0)
    sphi = 0.0
    dsphi = 0.0
    for gq in ti.static(range(3)):
        xi = GAUSS_XI[gq]
        w = GAUSS_W[gq]
        r = (1.0 - xi) * Xa + xi * Xb
        dr = (1.0 - xi) * dXa + xi * dXb
        g, dg, phi, dphi = _gravity(r, dr, mu)
        sga += w * (1.0 - xi) * g
        dsga += w * (1.0 - xi) * dg
        sgb += w * xi * g
        dsgb += w * xi * dg
        sphi += w * phi
        dsphi += w * dphi
    FgXa = rhoA * l * sga
    dFgXa = rhoA * (dl * sga + l * dsga)
    FgXb = rhoA * l * sgb
    dFgXb = rhoA * (dl * sgb + l * dsgb)
    Fgpa = rhoA * sphi
    dFgpa = rhoA * dsphi
    ra = Ha - FeXa - FgXa
    dra = dHa - dFeXa - dFgXa
    rb = Hb + FeXa - FgXb
    drb = dHb + dFeXa - dFgXb
    rpa = Ipa - Fepa - Fgpa
    drpa = dIpa - dFepa - dFgpa
    rpb = Ipb + Fepa + Fgpa
    drpb = dIpb + dFepa + dFgpa
    res = vec8(ra[0], ra[1], ra[2], rpa, rb[0], rb[1], rb[2], rpb)
    dres = vec8(dra[0], dra[1], dra[2], drpa, drb[0], drb[1], drb[2], drpb)
    return res, dres, tension



# One flat f64 buffer per model holds everything a launch reads and writes, scalars
# included: a launch costs more with each array argument (benchmarks/bench.py section
# launch), and the bound launch (launch.py) binds one address, written in place.
# Sections, in this order (nn nodes, ne elements, row-major):
#   q, v, a (nn x 4 each), tangent scales sq, sv, sa (3 x 4)          written per call
#   element inputs (ne x E_IN): node a, node b (exact as floats), rhoA, EA, eta
#   lumped node masses (nn)
#   element outputs (ne x E_OUT): residual (8), Jacobian block row-major (64), tension
#   node outputs (nn x N_OUT): residual (3), Jacobian 3 x 3
#   contact (with m >= 2 tethers): positions of the state to check (nn x 4, as q), tether
#   node offsets (m + 1), out (3 (m - 1): see contact_kernel.contact_geometry)
E_IN = 5
E_RES, E_JAC, E_TEN, E_OUT = 0, 8, 72, 73
N_RES, N_JAC, N_OUT = 0, 3, 12


def buffer_layout(ne: int, nn: int, m: int = 0) -> dict[str, tuple[int, int]]:
    """(offset, length) of each section of the flat buffer (m: tethers, for the contact check)."""
    mc = m if m >= 2 else 0
    sizes = (("state", 12 * nn + 12), ("elem_in", E_IN * ne), ("node_mass", nn),
             ("elem_out", E_OUT * ne), ("node_out", N_OUT * nn),
             ("contact_q", 4 * nn if mc else 0), ("contact_off", mc + 1 if mc else 0),
             ("contact_out", 3 * (mc - 1) if mc else 0))
    out, off = {}, 0
    for name, n in sizes:
        out[name] = (off, n)
        off += n
    return out


@ti.func
def eval_element(buf: ti.template(), el, o_v, o_a, o_s, o_ei, o_eo, mu, want_jac):
    """Element ``el``: its residual, tension and (want_jac != 0) Jacobian block, from the
    state sections of ``buf`` (positions at 0, velocities at o_v, accelerations at o_a,
    tangent scales at o_s) into its output row at o_eo (layout of buffer_layout)."""
    ei = o_ei + E_IN * el
    ia = 4 * ti.cast(buf[ei], ti.i32)
    ib = 4 * ti.cast(buf[ei + 1], ti.i32)
    Xa = vec3(buf[ia], buf[ia + 1], buf[ia + 2])
    Xb = vec3(buf[ib], buf[ib + 1], buf[ib + 2])
    VXa = vec3(buf[o_v + ia], buf[o_v + ia + 1], buf[o_v + ia + 2])
    VXb = vec3(buf[o_v + ib], buf[o_v + ib + 1], buf[o_v + ib + 2])
    AXa = vec3(buf[o_a + ia], buf[o_a + ia + 1], buf[o_a + ia + 2])
    AXb = vec3(buf[o_a + ib], buf[o_a + ib + 1], buf[o_a + ib + 2])
    pa = buf[ia + 3]
    pb = buf[ib + 3]
    vpa = buf[o_v + ia + 3]
    vpb = buf[o_v + ib + 3]
    apa = buf[o_a + ia + 3]
    apb = buf[o_a + ib + 3]
    rhoA = buf[ei + 2]
    EA = buf[ei + 3]
    eta = buf[ei + 4]
    eo = o_eo + E_OUT * el
    # one loop at run time, not unrolled, and one inlined copy of the element: the
    # residual at kk = -1 (its value does not depend on the tangent), then the tangent
    # on each element coordinate kk; start-up is mostly Taichi compiling the kernel (its
    # front end and LLVM, also when loaded from the offline cache), which grows with
    # every copy
    for it in range(1 + 8 * ti.cast(want_jac != 0, ti.i32)):
        kk = it - 1
        # unit tangent on element coordinate kk (node kk // 4, component kk % 4)
        comp = ti.max(kk, 0) % 4
        sq = buf[o_s + comp]
        sv = buf[o_s + 4 + comp]
        sa = buf[o_s + 8 + comp]
        if kk < 0:
            sq = 0.0
            sv = 0.0
            sa = 0.0
        dXa = vec3(ti.cast(kk == 0, ti.f64), ti.cast(kk == 1, ti.f64), ti.cast(kk == 2, ti.f64))
        dXb = vec3(ti.cast(kk == 4, ti.f64), ti.cast(kk == 5, ti.f64), ti.cast(kk == 6, ti.f64))
        dpa = ti.cast(kk == 3, ti.f64)
        dpb = ti.cast(kk == 7, ti.f64)
        res, dres, tension = _element(
            Xa, pa, Xb, pb, VXa, vpa, VXb, vpb, AXa, apa, AXb, apb,
            sq * dXa, sq * dpa, sq * dXb, sq * dpb,
            sv * dXa, sv * dpa, sv * dXb, sv * dpb,
            sa * dXa, sa * dpa, sa * dXb, sa * dpb,
            rhoA, EA, eta, mu)
        if kk < 0:
            for i in ti.static(range(8)):
                buf[eo + E_RES + i] = res[i]
            buf[eo + E_TEN] = tension
        else:
            for i in ti.static(range(8)):
                buf[eo + E_JAC + 8 * i + kk] = dres[i]


@ti.func
def eval_node(buf: ti.template(), n, o_a, o_s, o_m, o_no, mu, want_jac):
    """Lumped mass ``n``: its residual m (a - g) and (want_jac != 0) Jacobian 3 x 3."""
    m = buf[o_m + n]
    X = vec3(buf[4 * n], buf[4 * n + 1], buf[4 * n + 2])
    A = vec3(buf[o_a + 4 * n], buf[o_a + 4 * n + 1], buf[o_a + 4 * n + 2])
    no = o_no + N_OUT * n
    g, _dg, _phi, _dphi = _gravity(X, vec3(0.0, 0.0, 0.0), mu)
    for i in ti.static(range(3)):
        buf[no + N_RES + i] = m * (A[i] - g[i])
    if want_jac != 0:
        for kk in ti.static(range(3)):
            dX = vec3(0.0, 0.0, 0.0)
            dX[kk] = 1.0
            _g, dg, _p, _dp = _gravity(X, dX, mu)
            for i in ti.static(range(3)):
                val = -m * dg[i] * buf[o_s + kk]
                if ti.static(i == kk):
                    val += m * buf[o_s + 8 + kk]
                buf[no + N_JAC + 3 * i + kk] = val


# Below this many elements the serial loops are faster: waking the thread pool for a
# parallel launch costs as much as evaluating dozens of elements with their Jacobians
# (benchmarks/bench.py sections launch and scaling).
PARALLEL_MIN_ELEMENTS = 256
