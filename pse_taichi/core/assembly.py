"""Sparse assembly of the constrained Newton system (paper eq. 6), pattern built once per mesh.

Unknowns z = [q (4N: X, Y, Z, p per node), h^2 lambda_p (N: C1 and C2), h^2 lambda_3 (C3)].
Rows:
    h^2 (M a + F_p - F_e - F_g) + B_p^T mu_p + G_3^T mu_3 = 0     (4N, N s^2 units of N s^2)
    p_i - p_i^target(t) = 0                                      (N, m)
    C_3(X) = 0                                                   (n3, m)
Every contribution to the Jacobian is a value in a fixed list of (row, col) entries;
``np.bincount`` maps the list onto the CSC data array of the fixed pattern.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .mesh import Mesh, SupportConstraints


class NewtonSystem:
    def __init__(self, mesh: Mesh, support: SupportConstraints):
        self.mesh = mesh
        self.support = support
        N = mesh.n_nodes
        E = mesh.elem_nodes.shape[0]
        self.N, self.E, self.n3 = N, E, support.n
        self.n = 5 * N + support.n
        self.p_row0 = 4 * N
        self.c3_row0 = 5 * N
        en = mesh.elem_nodes
        dof = np.concatenate([4 * en[:, :1] + np.arange(4), 4 * en[:, 1:] + np.arange(4)], axis=1)  # (E, 8)
        self.elem_dof = dof
        rows, cols = [], []
        # element blocks (E, 8, 8), row-major i, col k
        rows.append(np.repeat(dof, 8, axis=1).ravel())
        cols.append(np.tile(dof, (1, 8)).ravel())
        # lumped-mass blocks (N, 3, 3)
        nd = 4 * np.arange(N)[:, None] + np.arange(3)
        rows.append(np.repeat(nd, 3, axis=1).ravel())
        cols.append(np.tile(nd, (1, 3)).ravel())
        # B_p and B_p^T
        pi = np.arange(N)
        rows += [4 * pi + 3, self.p_row0 + pi]
        cols += [self.p_row0 + pi, 4 * pi + 3]
        # C3 Jacobian, its transpose and the multiplier Hessian
        gr, gc, hr, hc = support.pattern()
        self._g_row = np.asarray(gr, int)
        self._g_col = np.asarray(gc, int)
        gr = self._g_row + self.c3_row0
        gc = self._g_col
        rows += [gr, gc, np.asarray(hr, int)]
        cols += [gc, gr, np.asarray(hc, int)]
        rows = np.concatenate(rows).astype(np.int64)
        cols = np.concatenate(cols).astype(np.int64)
        key = cols * self.n + rows
        uniq, self.inverse = np.unique(key, return_inverse=True)
        indices = (uniq % self.n).astype(np.int32)
        colidx = uniq // self.n
        indptr = np.searchsorted(colidx, np.arange(self.n + 1)).astype(np.int32)
        self.nnz = uniq.shape[0]
        self.matrix = sp.csc_matrix((np.zeros(self.nnz), indices, indptr), shape=(self.n, self.n))
        self._n_elem = 64 * E
        self._n_node = 9 * N
        self._ones = np.ones(2 * N)
        self._vals = np.zeros(rows.shape[0])
        # residual scatter of element rows
        self._res_dof = dof.ravel()

    def assemble(self, ev, q: np.ndarray, mult: np.ndarray, p_target: np.ndarray, h2: float,
                 jacobian: bool = True):
        """Residual (n,) and CSC Jacobian (None unless ``jacobian``) from the evaluator's
        buffers at state q (N, 4).

        ``mult``: current multipliers [mu_p (N), mu_3 (n3)] (h^2 lambda, N s^2).
        ``h2``: the factor h^2 that scales the dynamic rows (1 for a static balance).
        """
        N = self.N
        mu_p = mult[:N]
        mu_3 = mult[N:]
        c3, gv, hv = self.support.evaluate(q[:, :3], mu_3)
        dyn = np.bincount(self._res_dof, weights=ev.elem_res.ravel(), minlength=4 * N)
        dyn.reshape(N, 4)[:, :3] += ev.node_res
        dyn *= h2
        dyn[3::4] += mu_p
        if self.n3:
            dyn += np.bincount(self._g_col, weights=gv * mu_3[self._g_row], minlength=4 * N)
        res = np.concatenate([dyn, q[:, 3] - p_target, c3])
        if not jacobian:
            return res, None
        v = self._vals
        a = self._n_elem
        b = a + self._n_node
        v[:a] = ev.elem_jac.ravel()
        v[a:b] = ev.node_jac.ravel()
        v[:b] *= h2
        v[b:b + 2 * N] = self._ones
        c = b + 2 * N
        ng = gv.shape[0]
        v[c:c + ng] = gv
        v[c + ng:c + 2 * ng] = gv
        v[c + 2 * ng:] = hv
        self.matrix.data[:] = np.bincount(self.inverse, weights=v, minlength=self.nnz)
        return res, self.matrix
