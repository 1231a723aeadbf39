"""The evaluators: per-model buffers and launches of the element loops and the contact
check, run by the step kernel's mode ``ELEMENTS`` (:func:`.step_kernel.element_launch`:
a process compiles one kernel).

- :class:`ElementEvaluator`: the residuals and Jacobian blocks of every element and lumped
  mass of a mesh (:func:`.kernels.eval_element`, :func:`.kernels.eval_node`), and the
  contact check of another state in the same launch;
- :class:`ContactEvaluator`: the contact check alone (:func:`.contact_kernel.contact_geometry`).

Rebuild them when the mesh changes.  Units: positions m, velocities m/s, accelerations
m/s^2, residuals N, Jacobian N/m (times the tangent scales), separations m.
"""

import numpy as np

from .contact_kernel import contact_result
from .kernels import E_IN, E_JAC, E_OUT, E_RES, E_TEN, N_JAC, N_OUT, N_RES, PARALLEL_MIN_ELEMENTS, buffer_layout
from .runtime import init_taichi
from .step_kernel import H_CONTACT, H_FRESH, element_launch


class ElementEvaluator:
    """Per-model buffers for the residual/Jacobian loops (the step kernel's mode ``ELEMENTS``).

    Holds the element and node arrays of one mesh; rebuild it when the mesh changes.
    Units: positions m, velocities m/s, accelerations m/s^2, residuals N,
    Jacobian N/m (times the tangent scales).
    """

    def __init__(self, elem_nodes: np.ndarray, elem_prop: np.ndarray, node_mass: np.ndarray, mu: float,
                 parallel: bool | None = None, tether_offsets: np.ndarray | None = None):
        init_taichi()
        elem_nodes = np.asarray(elem_nodes)
        ne, nn = elem_nodes.shape[0], len(node_mass)
        self.mu = float(mu)
        self.n_elements, self.n_nodes = ne, nn
        m = 0 if tether_offsets is None else len(tether_offsets) - 1
        self.n_tethers = m if m >= 2 else 0       # 0: no contact check in this evaluator
        lay = buffer_layout(ne, nn, m)
        self.buf = np.zeros(sum(n for _o, n in lay.values()))

        def section(name, shape):
            off, n = lay[name]
            return self.buf[off:off + n].reshape(shape)

        state = section("state", (12 * nn + 12,))
        self._q, self._v, self._a = (state[k * 4 * nn:(k + 1) * 4 * nn].reshape(nn, 4) for k in range(3))
        self.q_in, self.v_in, self.a_in = self._q, self._v, self._a   # the inputs of a launch (N, 4)
        self.scales = state[12 * nn:].reshape(3, 4)
        elem_in = section("elem_in", (ne, E_IN))
        elem_in[:, :2] = elem_nodes              # node indices < 2^53: exact as floats
        elem_in[:, 2:] = elem_prop
        section("node_mass", (nn,))[:] = node_mass
        elem_out = section("elem_out", (ne, E_OUT))
        node_out = section("node_out", (nn, N_OUT))
        if parallel is None:
            parallel = ne >= PARALLEL_MIN_ELEMENTS
        self.parallel = parallel
        # one kernel for the evaluators and the step (step_kernel.element_launch says why)
        self._header, self._kernel = element_launch(self.buf, lay, nn, ne, self.n_tethers, self.mu, not parallel)
        self._want_jac, self._want_contact = H_FRESH, H_CONTACT
        self._header[H_FRESH] = 1.0
        self.launch = self._kernel  # launch() on the buffer as it is (evaluate() writes the inputs first)
        # views of the outputs
        self.elem_res = elem_out[:, E_RES:E_RES + 8]
        self.elem_jac = elem_out[:, E_JAC:E_JAC + 64].reshape(ne, 8, 8)
        self.elem_tension = elem_out[:, E_TEN]
        self.node_res = node_out[:, N_RES:N_RES + 3]
        self.node_jac = node_out[:, N_JAC:N_JAC + 9].reshape(nn, 3, 3)
        assert np.shares_memory(self.elem_jac, self.buf) and np.shares_memory(self.node_jac, self.buf)
        if self.n_tethers:
            self._contact_q = section("contact_q", (nn, 4))
            section("contact_off", (m + 1,))[:] = tether_offsets
            self._contact_out = section("contact_out", (3 * (m - 1),))

    def evaluate(self, q: np.ndarray, v: np.ndarray, a: np.ndarray,
                 sv=0.0, sa=0.0, jacobian: bool = True, sq=1.0, contact_q: np.ndarray | None = None) -> None:
        """Fill elem_res, elem_jac, elem_tension, node_res, node_jac.

        q, v, a: (N, 4) arrays [X, Y, Z, p] of positions, velocities, accelerations.
        sq, sv, sa: tangent scales (scalar or 4 per-component values) for dq, dv and da.
        contact_q: (N, 4) positions of another state whose contact geometry the same launch
        computes (see :meth:`contact_result`; needs ``tether_offsets``).
        """
        self._q[:] = q
        self._v[:] = v
        self._a[:] = a
        sc = self.scales
        sc[0] = sq
        sc[1] = sv
        sc[2] = sa
        hd = self._header
        hd[self._want_jac] = 1.0 if jacobian else 0.0
        hd[self._want_contact] = 0.0
        if contact_q is not None and self.n_tethers:
            self._contact_q[:] = contact_q
            hd[self._want_contact] = 1.0
        self._kernel()

    def contact_result(self) -> tuple[list[float], list[float]]:
        """(separations, along-track gaps; NaN where undefined), m, of the last ``contact_q``."""
        return contact_result(self._contact_out, self.n_tethers)


class ContactEvaluator:
    """Separations and along-track gaps of adjacent tethers (m); rebuild when the mesh changes."""

    def __init__(self, tether_offsets: np.ndarray):
        init_taichi()
        off = np.asarray(tether_offsets)
        self.m = len(off) - 1
        self.n_nodes = int(off[-1])
        self._launch = None
        if self.m < 2:
            return
        lay = buffer_layout(0, self.n_nodes, self.m)
        self.buf = np.zeros(sum(n for _o, n in lay.values()))
        o, n = lay["contact_q"]
        self._X = self.buf[o:o + n].reshape(self.n_nodes, 4)[:, :3]
        o, n = lay["contact_off"]
        self.buf[o:o + n] = off
        o, n = lay["contact_out"]
        self._out = self.buf[o:o + n]
        # the variant the model's evaluator uses (one element fewer than nodes per tether)
        serial = self.n_nodes - self.m < PARALLEL_MIN_ELEMENTS
        header, self._launch = element_launch(self.buf, lay, self.n_nodes, 0, self.m, 0.0, serial, loops=False)
        header[H_CONTACT] = 1.0

    def evaluate(self, X: np.ndarray) -> tuple[list[float], list[float]]:
        """(separations, along-track gaps; NaN where undefined), m, for node positions X (N, 3)."""
        if self._launch is None:
            return [], []
        self._X[:] = X
        self._launch()
        return contact_result(self._out, self.m)
