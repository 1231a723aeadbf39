"""The observables of one output row in one Taichi launch: centre of mass, energy,
angular momentum and the element tensions.

An output row needs the same element kinematics for the centre of mass (the orbital
frame), the energy, the angular momentum and the tensions.  Written with NumPy
(:mod:`pse_taichi.core.observables`, the reference this kernel is tested against) that
is ~100 array operations on arrays of a few dozen entries, whose dispatch, not their
arithmetic, costs ~0.5 ms per row: more than a time step.  Here it is one bound launch
of a serial loop over the nodes and elements (the meshes are small; a parallel loop
would cost more to launch than it saves).

Units: m, m/s, kg, J, kg m^2/s, N.
"""

import numpy as np

from .launch import BoundKernel
from .quadrature import GAUSS_W, GAUSS_XI
from .runtime import init_taichi, ti, vec3

_nd1 = ti.types.ndarray(dtype=ti.f64, ndim=1)
_nd1i = ti.types.ndarray(dtype=ti.i32, ndim=1)

# layout of the result buffer; the element tensions follow
TOTAL_MASS, R_CM, V_CM, KINETIC, ELASTIC, GRAVITY, H = 0, 1, 4, 7, 8, 9, 10
TENSIONS = 13


@ti.func
def _node(buf: ti.template(), i):
    return vec3(buf[4 * i], buf[4 * i + 1], buf[4 * i + 2])


@ti.kernel
def _row(q: _nd1, v: _nd1, en: _nd1i, prop: _nd1, mass: _nd1, n_nodes: ti.i32, n_el: ti.i32, mu: ti.f64,
         out: _nd1):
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


class RowEvaluator:
    """The row observables of states on one mesh (rebuild it when the mesh changes).

    ``evaluate(q, v)`` (q, v: (N, 4) node arrays [X, Y, Z, p], m and m/s) returns the
    result buffer: total mass, r_cm (3), v_cm (3), kinetic, elastic and gravitational
    energy, angular momentum about the Earth's centre (3), then the elastic tension
    EA<eps> of every element (the index constants above).
    """

    def __init__(self, elem_nodes: np.ndarray, elem_prop: np.ndarray, node_mass: np.ndarray, mu: float):
        init_taichi()
        n, ne = len(node_mass), len(elem_nodes)
        self._q = np.zeros(4 * n)
        self._v = np.zeros(4 * n)
        self._en = np.ascontiguousarray(elem_nodes, dtype=np.int32).ravel()
        self._prop = np.ascontiguousarray(elem_prop, dtype=np.float64).ravel()
        self._mass = np.ascontiguousarray(node_mass, dtype=np.float64).copy()
        self.out = np.zeros(TENSIONS + ne)
        self._q2, self._v2 = self._q.reshape(n, 4), self._v.reshape(n, 4)
        self._launch = BoundKernel(_row, self._q, self._v, self._en, self._prop, self._mass, n, ne, float(mu),
                                   self.out)

    def evaluate(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        self._q2[:] = q
        self._v2[:] = v
        self._launch()
        return self.out
