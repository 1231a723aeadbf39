"""The observables of one output row in one Taichi launch: centre of mass, energy,
angular momentum, the element tensions, and the libration angles of the lines in the
orbital frame that the centre of mass defines.

An output row needs the same element kinematics for the centre of mass (the orbital
frame), the energy, the angular momentum and the tensions.  Written with NumPy
(:mod:`pse_taichi.core.observables`, the reference this kernel is tested against) that
is ~100 array operations on arrays of a few dozen entries, whose dispatch, not their
arithmetic, costs ~0.5 ms per row: more than a time step.  Here it is one bound launch
of a serial loop over the nodes and elements (the meshes are small; a parallel loop
would cost more to launch than it saves).  The same launch gathers the output values a
caller asks for (``slots``) into one array, so that a row is one launch and one
``tolist`` rather than a NumPy call per quantity; and a state evaluated twice (outputs,
then diagnostics of the same row) is launched once.

Units: m, m/s, kg, J, kg m^2/s, N, rad.
"""

import numpy as np

from .launch import BoundKernel
from .quadrature import GAUSS_W, GAUSS_XI
from .runtime import init_taichi, ti, vec3

_nd1 = ti.types.ndarray(dtype=ti.f64, ndim=1)
_nd1i = ti.types.ndarray(dtype=ti.i32, ndim=1)

# layout of the result buffer; the element tensions follow, then alpha, beta of each line
TOTAL_MASS, R_CM, V_CM, KINETIC, ELASTIC, GRAVITY, H = 0, 1, 4, 7, 8, 9, 10
TENSIONS = 13

# kinds of the gathered values (``slots``: pairs of kind and index)
ALPHA, BETA, NODE_P, TENSION = 0, 1, 2, 3


@ti.func
def _node(buf: ti.template(), i):
    return vec3(buf[4 * i], buf[4 * i + 1], buf[4 * i + 2])


@ti.kernel
def _row(q: _nd1, v: _nd1, en: _nd1i, prop: _nd1, mass: _nd1, n_nodes: ti.i32, n_el: ti.i32, mu: ti.f64,
         lines: _nd1i, n_lines: ti.i32, slots: _nd1i, n_slots: ti.i32, out: _nd1, vals: _nd1):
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
            m = mass[i]
            if m != 0.0:
                X = _node(q, i)
                V = _node(v, i)
                M += m
                r += m * X
                vc += m * V
                kin += 0.5 * m * V.dot(V)
                grav += -mu * m / ti.sqrt(X.dot(X))
                h += m * X.cross(V)
        for k in range(n_el):
            a = en[2 * k]
            b = en[2 * k + 1]
            Xa = _node(q, a)
            Xb = _node(q, b)
            l = q[4 * b + 3] - q[4 * a + 3]
            d = Xb - Xa
            e = d / l
            ua = _node(v, a) - e * v[4 * a + 3]
            ub = _node(v, b) - e * v[4 * b + 3]
            rhoA = prop[3 * k]
            EA = prop[3 * k + 1]
            me = rhoA * l
            M += me
            r += me * 0.5 * (Xa + Xb)
            vc += me * 0.5 * (ua + ub)
            kin += me / 6.0 * (ua.dot(ua) + ua.dot(ub) + ub.dot(ub))
            eps = ti.max(ti.sqrt(d.dot(d)) / l - 1.0, 0.0)
            ela += 0.5 * EA * l * eps * eps
            for g in ti.static(range(3)):
                rg = (1.0 - GAUSS_XI[g]) * Xa + GAUSS_XI[g] * Xb
                grav += me * GAUSS_W[g] * (-mu / ti.sqrt(rg.dot(rg)))
            h += me * (Xa.cross(ua / 3.0 + ub / 6.0) + Xb.cross(ua / 6.0 + ub / 3.0))
            out[TENSIONS + k] = EA * eps
        out[TOTAL_MASS] = M
        for c in ti.static(range(3)):
            out[R_CM + c] = r[c] / M
            out[V_CM + c] = vc[c] / M
            out[H + c] = h[c]
        out[KINETIC] = kin
        out[ELASTIC] = ela
        out[GRAVITY] = grav
        # the orbital frame of the centre of mass (observables.orbital_frame) and paper
        # eq. (7) for each line (observables.libration_angles)
        rc = r / M
        z = rc / ti.sqrt(rc.dot(rc))
        y = rc.cross(vc / M)
        y = y / ti.sqrt(y.dot(y))
        x = y.cross(z)
        ang = TENSIONS + n_el
        for i in range(n_lines):
            d = _node(q, lines[2 * i + 1]) - _node(q, lines[2 * i])
            R0 = x.dot(d)
            R1 = y.dot(d)
            R2 = z.dot(d)
            alpha = ti.atan2(R0 / R2, 1.0)
            out[ang + 2 * i] = alpha
            out[ang + 2 * i + 1] = ti.atan2(-R1 / (R2 * ti.cos(alpha) + R0 * ti.sin(alpha)), 1.0)
        for s in range(n_slots):
            kind = slots[2 * s]
            j = slots[2 * s + 1]
            val = 0.0
            if kind == ALPHA:
                val = out[ang + 2 * j]
            elif kind == BETA:
                val = out[ang + 2 * j + 1]
            elif kind == NODE_P:
                val = q[4 * j + 3]
            else:
                val = out[TENSIONS + j]
            vals[s] = val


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
        self._q = np.zeros(4 * n)
        self._v = np.zeros(4 * n)
        self._en = np.ascontiguousarray(elem_nodes, dtype=np.int32).ravel()
        self._prop = np.ascontiguousarray(elem_prop, dtype=np.float64).ravel()
        self._mass = np.ascontiguousarray(node_mass, dtype=np.float64).copy()
        lines = np.zeros((0, 2)) if lines is None else np.asarray(lines)
        slots = np.zeros((0, 2)) if slots is None else np.asarray(slots)
        n_lines, n_slots = len(lines), len(slots)
        # (a Taichi ndarray argument cannot be empty: one unused pair where there is nothing)
        self._lines = np.zeros(2 * max(n_lines, 1), np.int32)
        self._lines[:2 * n_lines] = lines.ravel()
        self._slots = np.zeros(2 * max(n_slots, 1), np.int32)
        self._slots[:2 * n_slots] = slots.ravel()
        self._vals = np.zeros(max(n_slots, 1))
        self.values = self._vals[:n_slots]
        self._ang = TENSIONS + ne
        self.out = np.zeros(self._ang + 2 * n_lines)
        self._q2, self._v2 = self._q.reshape(n, 4), self._v.reshape(n, 4)
        self._fresh = False       # the buffers hold the evaluation of (_q, _v)
        self._launch = BoundKernel(_row, self._q, self._v, self._en, self._prop, self._mass, n, ne, float(mu),
                                   self._lines, n_lines, self._slots, n_slots, self.out, self._vals)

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

    def angles(self) -> np.ndarray:
        """(L, 2) alpha, beta of each line (rad) of the last evaluation."""
        return self.out[self._ang:].reshape(-1, 2)
