"""The observables of one output row in one Taichi launch: centre of mass, energy,
angular momentum, the element tensions, and the libration angles of the lines in the
orbital frame that the centre of mass defines.

An output row needs the same element kinematics for the centre of mass (the orbital
frame), the energy, the angular momentum and the tensions.  Written with NumPy
(:mod:`pse_taichi.core.observables`, the reference this kernel is tested against) that
is ~100 array operations on arrays of a few dozen entries, whose dispatch, not their
arithmetic, costs more per row than a time step.  Here it is one bound launch of a
serial loop over the nodes and elements (the meshes are small; a parallel loop
would cost more to launch than it saves).  The same launch gathers the output values a
caller asks for (``slots``) into one array, so that a row is one launch and one
``tolist`` rather than a NumPy call per quantity; and a state evaluated twice (outputs,
then diagnostics of the same row) is launched once.

Units: m, m/s, kg, J, kg m^2/s, N, rad.
"""

import numpy as np

from .launch import BoundKernel
from .quadrature import GAUSS_W, GAUSS_XI
from .runtime import dot3, init_taichi, ti, vec3

_nd1 = ti.types.ndarray(dtype=ti.f64, ndim=1)

# layout of the result buffer; the element tensions follow, then alpha, beta of each line
TOTAL_MASS, R_CM, V_CM, KINETIC, ELASTIC, GRAVITY, H = 0, 1, 4, 7, 8, 9, 10
TENSIONS = 13

# kinds of the gathered values (``slots``: pairs of kind and index)
ALPHA, BETA, NODE_P, TENSION = 0, 1, 2, 3


@ti.func
def _node(buf: ti.template(), o, i):
    return vec3(buf[o + 4 * i], buf[o + 4 * i + 1], buf[o + 4 * i + 2])


# One array: a launch costs more with each ndarray argument, bound or not
# (benchmarks/bench.py section launch), and the indices are exact as floats.
@ti.kernel
def _row(buf: _nd1, n_nodes: ti.i32, n_el: ti.i32, n_lines: ti.i32, n_slots: ti.i32, mu: ti.f64, o_q: ti.i32,
         o_v: ti.i32, o_m: ti.i32, o_en: ti.i32, o_prop: ti.i32, o_lines: ti.i32, o_slots: ti.i32, o_out: ti.i32,
         o_vals: ti.i32):
    ti.loop_config(serialize=True)
    for _once in range(1):
        M = 0.0
        kin = 0.0
        ela = 0.0
        grav = 0.0
        r = vec3(0.0)
        vc = vec3(0.0)
        h = vec3(0.0)
        for i in range(n_nodes):
            m = buf[o_m + i]
            if m != 0.0:
                X = _node(buf, o_q, i)
                V = _node(buf, o_v, i)
                M += m
                r += m * X
                vc += m * V
                kin += 0.5 * m * dot3(V, V)
                grav += -mu * m / ti.sqrt(dot3(X, X))
                h += m * X.cross(V)
        for k in range(n_el):
            a = ti.cast(buf[o_en + 2 * k], ti.i32)
            b = ti.cast(buf[o_en + 2 * k + 1], ti.i32)
            Xa = _node(buf, o_q, a)
            Xb = _node(buf, o_q, b)
            l = buf[o_q + 4 * b + 3] - buf[o_q + 4 * a + 3]
            d = Xb - Xa
            e = d / l
            ua = _node(buf, o_v, a) - e * buf[o_v + 4 * a + 3]
            ub = _node(buf, o_v, b) - e * buf[o_v + 4 * b + 3]
            rhoA = buf[o_prop + 3 * k]
            EA = buf[o_prop + 3 * k + 1]
            me = rhoA * l
            M += me
            r += me * 0.5 * (Xa + Xb)
            vc += me * 0.5 * (ua + ub)
            kin += me / 6.0 * (dot3(ua, ua) + dot3(ua, ub) + dot3(ub, ub))
            eps = ti.max(ti.sqrt(dot3(d, d)) / l - 1.0, 0.0)
            ela += 0.5 * EA * l * eps * eps
            for g in ti.static(range(3)):
                rg = (1.0 - GAUSS_XI[g]) * Xa + GAUSS_XI[g] * Xb
                grav += me * GAUSS_W[g] * (-mu / ti.sqrt(dot3(rg, rg)))
            h += me * (Xa.cross(ua / 3.0 + ub / 6.0) + Xb.cross(ua / 6.0 + ub / 3.0))
            buf[o_out + TENSIONS + k] = EA * eps
        buf[o_out + TOTAL_MASS] = M
        for c in ti.static(range(3)):
            buf[o_out + R_CM + c] = r[c] / M
            buf[o_out + V_CM + c] = vc[c] / M
            buf[o_out + H + c] = h[c]
        buf[o_out + KINETIC] = kin
        buf[o_out + ELASTIC] = ela
        buf[o_out + GRAVITY] = grav
        # the orbital frame of the centre of mass (observables.orbital_frame) and paper
        # eq. (7) for each line (observables.libration_angles)
        rc = r / M
        z = rc / ti.sqrt(dot3(rc, rc))
        y = rc.cross(vc / M)
        y = y / ti.sqrt(dot3(y, y))
        x = y.cross(z)
        ang = TENSIONS + n_el
        for i in range(n_lines):
            d = (_node(buf, o_q, ti.cast(buf[o_lines + 2 * i + 1], ti.i32))
                 - _node(buf, o_q, ti.cast(buf[o_lines + 2 * i], ti.i32)))
            R0 = dot3(x, d)
            R1 = dot3(y, d)
            R2 = dot3(z, d)
            alpha = ti.atan2(R0 / R2, 1.0)
            buf[o_out + ang + 2 * i] = alpha
            buf[o_out + ang + 2 * i + 1] = ti.atan2(-R1 / (R2 * ti.cos(alpha) + R0 * ti.sin(alpha)), 1.0)
        for s in range(n_slots):
            kind = ti.cast(buf[o_slots + 2 * s], ti.i32)
            j = ti.cast(buf[o_slots + 2 * s + 1], ti.i32)
            val = 0.0
            if kind == ALPHA:
                val = buf[o_out + ang + 2 * j]
            elif kind == BETA:
                val = buf[o_out + ang + 2 * j + 1]
            elif kind == NODE_P:
                val = buf[o_q + 4 * j + 3]
            else:
                val = buf[o_out + TENSIONS + j]
            buf[o_vals + s] = val


class RowEvaluator:
    """The row observables of states on one mesh (rebuild it when the mesh changes).

    ``evaluate(q, v)`` (q, v: (N, 4) node arrays [X, Y, Z, p], m and m/s) returns the
    result buffer: total mass, r_cm (3), v_cm (3), kinetic, elastic and gravitational
    energy, angular momentum about the Earth's centre (3), the elastic tension EA<eps>
    of every element, then alpha and beta (rad) of every line (the index constants
    above; :meth:`angles`).  ``lines`` (L, 2): the end nodes of each libration line;
    ``slots`` (S, 2): the (kind, index) of each value :attr:`values` gathers (ALPHA or
    BETA of a line, NODE_P of a node, TENSION of an element).

    The buffers are the evaluator's own and are overwritten by the next evaluation of
    another state; evaluating the state just evaluated (bit for bit the same q and v)
    returns them without a launch.
    """

    def __init__(self, elem_nodes: np.ndarray, elem_prop: np.ndarray, node_mass: np.ndarray, mu: float,
                 lines: np.ndarray | None = None, slots: np.ndarray | None = None):
        init_taichi()
        n, ne = len(node_mass), len(elem_nodes)
        lines = np.zeros((0, 2)) if lines is None else np.asarray(lines)
        slots = np.zeros((0, 2)) if slots is None else np.asarray(slots)
        n_lines, n_slots = len(lines), len(slots)
        self._ang = TENSIONS + ne
        sizes = {"q": 4 * n, "v": 4 * n, "m": n, "en": 2 * ne, "prop": 3 * ne, "lines": 2 * n_lines,
                 "slots": 2 * n_slots, "out": self._ang + 2 * n_lines, "vals": n_slots}
        off = dict(zip(sizes, np.concatenate([[0], np.cumsum(list(sizes.values()))]).tolist()))
        self._buf = np.zeros(off["vals"] + n_slots)
        view = {k: self._buf[off[k]:off[k] + size] for k, size in sizes.items()}
        view["m"][:] = node_mass
        view["en"][:] = np.asarray(elem_nodes).ravel()
        view["prop"][:] = np.asarray(elem_prop, dtype=np.float64).ravel()
        view["lines"][:] = lines.ravel()
        view["slots"][:] = slots.ravel()
        self.out, self.values = view["out"], view["vals"]
        self._q2, self._v2 = view["q"].reshape(n, 4), view["v"].reshape(n, 4)
        self._m = view["m"]
        self._fresh = False       # the buffers hold the evaluation of (_q2, _v2)
        self._launch = BoundKernel(_row, self._buf, n, ne, n_lines, n_slots, float(mu),
                                   *(off[k] for k in ("q", "v", "m", "en", "prop", "lines", "slots", "out", "vals")))

    def evaluate(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        # compared as bytes: exact (a -0.0 or another NaN is another state), and cheaper
        # than the launch it saves
        if self._fresh and self._q2.tobytes() == q.tobytes() and self._v2.tobytes() == v.tobytes():
            return self.out
        self._q2[:] = q
        self._v2[:] = v
        self._launch()
        self._fresh = True
        return self.out

    def set_node_mass(self, node: int, mass: float) -> None:
        """The lumped mass (kg) of ``node`` in the evaluations from now on."""
        self._m[node] = mass
        self._fresh = False

    def angles(self) -> np.ndarray:
        """(L, 2) alpha, beta of each line (rad) of the last evaluation."""
        return self.out[self._ang:].reshape(-1, 2)
