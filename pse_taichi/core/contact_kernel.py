"""The contact check after every step, as Taichi funcs: separations and along-track gaps.

For every pair of adjacent tethers (j, j+1), in one launch:

- the minimum distance between the two polylines (segment to segment, all pairs but
  those whose bounding spheres are farther apart than the least distance found), m;
- the smallest along-track gap x_{j+1} - x_j at equal radial height, m, in the frame the
  support defines (radial z = the mean main-satellite direction, along-track x = the
  support direction); its sign changes when the tethers pass through each other.

The same quantities, with the closest points, are computed in NumPy by
:func:`pse_taichi.core.observables.polyline_separation` and
:func:`pse_taichi.core.observables.along_track_gap` (the reference the tests compare with, and
what reports a contact event).  Done with NumPy every step, the check would cost about a
third of a case C step (~40 array operations on 3-node polylines, each mostly dispatch).
The funcs run in the step kernel (:mod:`pse_taichi.core.step_kernel`): in the launch that
starts a step, for the state it starts from (so the check costs no launch of its own),
and alone for :class:`ContactEvaluator`.
"""

import math

import numpy as np

from .runtime import dot3, ti, vec3


@ti.func
def _point(buf: ti.template(), o, stride, i):
    """Position of node i, m: node rows of ``stride`` values from buf[o], X, Y, Z first."""
    k = o + stride * i
    return vec3(buf[k], buf[k + 1], buf[k + 2])


@ti.func
def _segment_distance(P0, P1, Q0, Q1):
    """Minimum distance between segments P0P1 and Q0Q1 (as observables.segment_distance)."""
    d1 = P1 - P0
    d2 = Q1 - Q0
    r = P0 - Q0
    a = dot3(d1, d1)
    e = dot3(d2, d2)
    f = dot3(d2, r)
    c = dot3(d1, r)
    b = dot3(d1, d2)
    denom = a * e - b * b
    s = 0.0
    if denom > 1e-14 * a * e:
        s = ti.min(ti.max((b * f - c * e) / denom, 0.0), 1.0)
    t = (b * s + f) / e
    if t < 0.0:
        s = ti.min(ti.max(-c / a, 0.0), 1.0)
        t = 0.0
    elif t > 1.0:
        s = ti.min(ti.max((b - c) / a, 0.0), 1.0)
        t = 1.0
    diff = (P0 + s * d1) - (Q0 + t * d2)
    return ti.sqrt(dot3(diff, diff))


@ti.func
def _segment_at(buf: ti.template(), o, stride, start, i1, z, zq):
    """The last node from ``start`` on of polyline nodes ..i1-1 (z strictly decreasing)
    at height zq or above: the pointer of :func:`_x_at`, which a run of decreasing zq
    only moves down the polyline (each node passed once)."""
    i = start
    while i + 1 < i1 and dot3(_point(buf, o, stride, i + 1), z) >= zq:
        i += 1
    return i


@ti.func
def _x_at(buf: ti.template(), o, stride, i, i1, x, z, zq):
    """Along-track coordinate at height zq of polyline nodes ..i1-1 (z strictly
    decreasing, zq within their heights) on the segment from node ``i`` (the last at or
    above zq, :func:`_segment_at`; the last segment where zq is the lowest node's
    height): the last segment whose heights hold zq, interpolated."""
    k = ti.min(i, i1 - 2)
    Pa = _point(buf, o, stride, k)
    Pb = _point(buf, o, stride, k + 1)
    za = dot3(Pa, z)
    zb = dot3(Pb, z)
    w = (zq - zb) / (za - zb)
    return dot3(Pb, x) + w * (dot3(Pa, x) - dot3(Pb, x))


@ti.func
def contact_geometry(buf: ti.template(), o, stride, o_off, o_out, m, per):
    """Separations, along-track gaps and gap flags of the m - 1 adjacent tether pairs.

    Node positions: rows of ``stride`` values from buf[o]; tether node offsets (m + 1,
    exact as floats) at buf[o_off]; out at buf[o_out]: sep (m - 1), gap (m - 1), gap
    defined (m - 1; 0: the tethers fold over or do not overlap in height).  ``per``: the
    tethers of one model (m; a batch's stacked models, m / its members): a pair across two
    models is not looked at (sep 1e300, gap undefined).  Call it from a serialized loop.
    """
    z = vec3(0.0, 0.0, 0.0)
    for j in range(m):
        n = ti.cast(buf[o_off + j], ti.i32)
        z += _point(buf, o, stride, n)
    z = z / ti.sqrt(dot3(z, z))
    n0 = ti.cast(buf[o_off], ti.i32)
    n1 = ti.cast(buf[o_off + m - 1], ti.i32)
    x = _point(buf, o, stride, n1) - _point(buf, o, stride, n0)
    x -= dot3(x, z) * z
    x = x / ti.sqrt(dot3(x, x))
    for j in range(m - 1):
        if (j + 1) % per == 0:          # the last tether of one model and the first of the next
            buf[o_out + j] = 1e300
            buf[o_out + m - 1 + j] = 1e300
            buf[o_out + 2 * (m - 1) + j] = 0.0
            continue
        a0 = ti.cast(buf[o_off + j], ti.i32)
        a1 = ti.cast(buf[o_off + j + 1], ti.i32)
        b1 = ti.cast(buf[o_off + j + 2], ti.i32)
        # a segment pair is skipped where its bounding spheres (about the midpoints, of
        # radius half the L1 length, at least the segment's half length) are farther apart
        # than the least distance so far plus ``slack``: its computed distance is at least
        # that gap less rounding (~1e-16 of the positions), so the least distance is the
        # one of all pairs, exactly; slack, 1e-9 of the positions, is far above rounding.
        # Doubled: 2 x midpoint = P0 + P1, 2 x radius = L1
        P = _point(buf, o, stride, a0)
        slack = 1e-9 * ti.max(ti.abs(P[0]), ti.abs(P[1]), ti.abs(P[2]))
        dmin = 1e300
        for i in range(a0, a1 - 1):
            P0 = _point(buf, o, stride, i)
            P1 = _point(buf, o, stride, i + 1)
            cp = P0 + P1
            dp = P1 - P0
            lp = ti.abs(dp[0]) + ti.abs(dp[1]) + ti.abs(dp[2])
            for k in range(a1, b1 - 1):
                Q0 = _point(buf, o, stride, k)
                Q1 = _point(buf, o, stride, k + 1)
                dq = Q1 - Q0
                g = cp - (Q0 + Q1)
                # capped below overflow (a larger reach only computes more pairs)
                reach = ti.min(2.0 * (dmin + slack) + lp + ti.abs(dq[0]) + ti.abs(dq[1]) + ti.abs(dq[2]), 1e150)
                if not (dot3(g, g) > reach * reach):
                    dmin = ti.min(dmin, _segment_distance(P0, P1, Q0, Q1))
        buf[o_out + j] = dmin
        # along-track gap at the heights of both node sets inside their common range
        ok = 1
        for i in range(a0, b1 - 1):
            if i != a1 - 1:  # not across the two tethers
                if dot3(_point(buf, o, stride, i + 1), z) >= dot3(_point(buf, o, stride, i), z):
                    ok = 0
        lo = ti.max(dot3(_point(buf, o, stride, a1 - 1), z), dot3(_point(buf, o, stride, b1 - 1), z))  # higher bottom
        hi = ti.min(dot3(_point(buf, o, stride, a0), z), dot3(_point(buf, o, stride, a1), z))          # lower top
        if lo >= hi:
            ok = 0
        gmin = 1e300
        if ok == 1:
            # the heights of both node sets, each set top to bottom: the segment pointers
            # of both tethers only move down within a set
            ia = a0
            ib = a1
            for i in range(a0, b1):
                if i == a1:
                    ia = a0
                    ib = a1
                zq = dot3(_point(buf, o, stride, i), z)
                if lo <= zq and zq <= hi:
                    ia = _segment_at(buf, o, stride, ia, a1, z, zq)
                    ib = _segment_at(buf, o, stride, ib, b1, z, zq)
                    g = _x_at(buf, o, stride, ib, b1, x, z, zq) - _x_at(buf, o, stride, ia, a1, x, z, zq)
                    gmin = ti.min(gmin, g)
        buf[o_out + m - 1 + j] = gmin
        buf[o_out + 2 * (m - 1) + j] = ok


def contact_result(out: np.ndarray, m: int) -> tuple[list[float], list[float]]:
    """(separations, along-track gaps; NaN where undefined), m, from an output section,
    as Python floats: read once per step, by code that compares a few of them."""
    k = m - 1
    v = out.tolist()
    if k == 1:                            # two tethers, one pair: the paper's cases
        return v[:1], [v[1] if v[2] > 0.0 else math.nan]
    return v[:k], [g if ok > 0.0 else math.nan for g, ok in zip(v[k:2 * k], v[2 * k:3 * k])]
