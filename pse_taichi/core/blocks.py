"""Newton's decisions block by block, for a stepper whose system is K independent copies
of one layout side by side (the members of a batch, :mod:`pse_taichi.analysis.batch`).

The system of K blocks (each block's nodes, elements and support rows after those of the
blocks before it) is block diagonal; one factorization and one solve serve all blocks.
What :class:`~pse_taichi.core.stepper.Stepper` decides on the whole system in a single
run, :class:`BlockNewton` decides for each block from that block's own numbers, exactly
as the step kernel decides for a system of one block:

- **convergence**: a block has converged when its own largest update is at most the
  tolerance (after a slack/taut switch under a kept matrix, once its update has also
  fallen by 4x); from then on its updates are zeroed, so its iterate stays the one its
  single run ends the step with, and the step ends when every block has converged;
- **the matrix**: a block's part of the Newton matrix is refreshed where its own
  iteration stopped contracting, where its part grew older than the age limit, or for
  all blocks where the step's formula changed; the other blocks keep their part of the
  factorized matrix, value for value (the kernel writes every block's Jacobian; the kept
  blocks' values are put back before the factorization);
- **the slack/taut pattern** each block's part of the matrix was formed with, and its
  switches.

So a block takes its single run's iterations with its single run's matrices, and with the
"superlu" solver the one factorization of the block-diagonal matrix eliminates each block
as the block's own does (:meth:`BlockNewton.factorize`): a block's numbers are its single
run's.  With the "dense" solver (:class:`DenseBlockLU`) each block's solves are a dense
inverse's, cheaper than SuperLU's at ~100 unknowns a block, and a block's numbers are
its single run's to rounding, carried by the dynamics.  The decisions are
made here in NumPy between the kernel's launches; the kernel's own tests are steered by
the header (a tolerance that no update meets until every block has converged, a Jacobian
asked for or not).  Units: m (updates, tolerance).
"""
from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .step_kernel import H_FRESH, H_PREV, H_SWITCHED, H_TOL

# the stacked system's solvers (BlockNewton.factorize): each block's dense inverse, or
# one SuperLU of the block-diagonal matrix that is each block's single-run SuperLU
SOLVERS = ("dense", "superlu")


def check_solver(solver: str, what: str = "solver") -> None:
    """Raise ValueError unless ``solver`` is one of :data:`SOLVERS` (``what`` names the
    input in the message)."""
    if solver not in SOLVERS:
        raise ValueError(f"{what} {solver}: one of {', '.join(SOLVERS)}")


class BlockNewton:
    """The per-block Newton state of a stepper on K blocks of one layout.

    ``blocks``: K; ``nodes``, ``elements``, ``dist``, ``lin``: one block's counts of
    nodes, elements, distance and linear support constraints; ``pattern``: the whole
    Newton matrix (CSC; its pattern gives each value's block); ``tol``: the Newton
    tolerance, m (one, or one per block); ``climbers``: the stacked system's climber nodes,
    block by block (the same number in each), whose drives' power and work (:meth:`step_power`,
    :meth:`kink_work`, :meth:`kink_power`) are each block's own.
    """

    def __init__(self, blocks: int, nodes: int, elements: int, dist: int, lin: int, pattern: sp.csc_matrix,
                 tol, climbers: np.ndarray, solver: str = "superlu"):
        check_solver(solver)
        self.solver = solver
        K = self.K = blocks
        self.tol = np.broadcast_to(np.asarray(tol, dtype=float), (blocks,))
        self._tol_min = float(self.tol.min())
        ids = np.arange(K)
        # the unknowns: [X, Y, Z, p] of every node, mu_p of every node, the distance rows,
        # the linear rows (3 each); within each, block after block
        ub = self.unknown_block = np.concatenate([np.repeat(ids, 4 * nodes), np.repeat(ids, nodes),
                                                  np.repeat(ids, dist), np.repeat(ids, 3 * lin)])
        indptr, indices = pattern.indptr, pattern.indices
        self.value_block = vb = np.repeat(ub, np.diff(indptr))
        # each block's own system: its unknowns in the order of the stacked system's (which
        # is a single run's order), its CSC values (``value_map`` into the stacked values)
        nb = self.block_size = ub.shape[0] // K
        self.order = np.argsort(ub, kind="stable")
        local = np.empty_like(self.order)
        local[self.order] = np.arange(ub.shape[0]) % nb
        cols = np.repeat(np.arange(ub.shape[0]), np.diff(indptr))
        maps = []
        for b in range(K):
            at = np.flatnonzero(vb == b)
            lc, lr = local[cols[at]], local[indices[at]]
            o = np.argsort(lc * nb + lr, kind="stable")
            maps.append(at[o])
            if b == 0:
                self.block_indices = lr[o].astype(indices.dtype)
                self.block_indptr = np.searchsorted(lc[o], np.arange(nb + 1)).astype(indptr.dtype)
        self.value_map = np.array(maps)
        # each value's place in its block's dense matrix, row-major (the pattern has no
        # duplicates: NewtonSystem sums them)
        if solver == "dense":
            bcols = np.repeat(np.arange(nb), np.diff(self.block_indptr))
            self.reduction, local, self.dense_index = dense_layout(nodes, nb, self.block_indices.astype(np.int64),
                                                                   bcols)
            self.dense_order = self.order.reshape(K, nb)[:, local].ravel()
        self.nodes4, self.elements = 4 * nodes, elements
        # a block's part of the matrix is (clock - born) steps old: the clock counts the
        # steps begun, ``born`` is the clock where the part was formed
        self.clock = 0
        self.born = np.zeros(K, dtype=np.int64)
        self._born_min = 0
        self.fresh = np.ones(K, dtype=bool)     # the block's part of the matrix of this iteration is new
        self.done = np.zeros(K, dtype=bool)     # converged in this step
        self.switched = np.zeros(K, dtype=bool)
        self.prev = np.full(K, math.inf)        # the block's last update, m
        self.sw_taut = np.zeros(K * elements)   # the pattern a block switched to under its kept matrix
        self.values: np.ndarray | None = None   # the factorized matrix's values
        self._dest = None                       # factorize's layout (_prepare)
        # the arrays' any(), kept as Python flags: most iterations need no NumPy call of them
        self._any_fresh, self._any_done, self._any_switched = True, False, False
        self._lu_taut_moved = False    # end_step changed lu_taut after the kernel's last comparison
        self._prev_set = False         # prev holds an update of this step
        self.climbers = np.asarray(climbers, dtype=np.int64)
        self.power = np.zeros(K)                # W, each block's drive power now
        self.work = np.zeros(K)                 # J, each block's drive work so far

    # ----- a step's start -----------------------------------------------------
    def start(self, reuse: bool, max_age: int) -> bool:
        """A step begins; ``reuse``: the factorized matrix's formula is this step's.
        Each block keeps its part (one step older) unless it is ``max_age`` steps old.
        Returns whether any block's part is to be refreshed."""
        self.clock += 1
        if self._any_done:
            self.done.fill(False)
            self._any_done = False
        if self._any_switched:
            self.switched.fill(False)
            self._any_switched = False
        if self._prev_set:
            self.prev.fill(math.inf)
            self._prev_set = False
        if not reuse or self.values is None:
            self.fresh.fill(True)
        elif self.clock - self._born_min <= max_age:    # every block's part is young enough
            if self._any_fresh:
                self.fresh.fill(False)
                self._any_fresh = False
            return False
        else:
            np.greater(self.clock - self.born, max_age, out=self.fresh)
        self._any_fresh = bool(self.fresh.any())
        return self._any_fresh

    @property
    def oldest(self) -> int:
        """The age of the oldest block's part of the matrix, steps."""
        return self.clock - self._born_min

    # ----- the matrix ---------------------------------------------------------
    def factorize(self, data: np.ndarray) -> "BlockLU":
        """The factorization of the stacked matrix of values ``data`` (the Newton matrix's
        pattern) whose solves are, block by block, those of each block's own system as a
        single run factorizes it (SuperLU, its COLAMD column order), bit for bit: one
        SuperLU of the block-diagonal matrix, each block's columns in the order SuperLU
        chooses for the block alone and no ordering of its own ("NATURAL"), eliminates each
        block as the block's own factorization does (SuperLU's supernodes and pivots stay
        within a block).  With the "dense" solver: each block's inverse
        (:class:`DenseBlockLU`)."""
        if self.solver == "dense":
            return DenseBlockLU.of(data[self.value_map], self.dense_index, self.dense_order, self.reduction)
        if self._dest is None:
            self._prepare(data)
        A = sp.csc_matrix((data[self._perm_map], self._perm_indices, self._perm_indptr), shape=self._perm_shape)
        return BlockLU(spla.splu(A, permc_spec="NATURAL"), self.order, self._dest)

    def _prepare(self, data: np.ndarray) -> None:
        """The stacked matrix's layout for :meth:`factorize`: rows block after block, each
        block's columns in its own SuperLU column order (of the pattern: one block's
        factorization tells it)."""
        nb, K = self.block_size, self.K
        ptr, idx = self.block_indptr, self.block_indices
        own = spla.splu(sp.csc_matrix((data[self.value_map[0]], idx, ptr), shape=(nb, nb)))
        q = np.empty_like(own.perm_c)
        q[own.perm_c] = np.arange(nb)             # column j of the ordered block is column q[j]
        counts = np.diff(ptr)[q]
        lp = np.concatenate([np.arange(ptr[c], ptr[c + 1]) for c in q])
        nnz = lp.shape[0]
        self._perm_map = self.value_map[:, lp].ravel()
        self._perm_indices = (idx[lp][None, :] + nb * np.arange(K)[:, None]).ravel().astype(idx.dtype)
        block_ptr = np.concatenate([[0], np.cumsum(counts)])
        self._perm_indptr = np.concatenate([block_ptr[:-1] + b * nnz for b in range(K)] + [[K * nnz]]).astype(ptr.dtype)
        self._perm_shape = (K * nb, K * nb)
        # the stacked unknown of each ordered column
        self._dest = self.order[(q[None, :] + nb * np.arange(K)[:, None]).ravel()]

    def factorizing(self, data: np.ndarray) -> None:
        """Before the factorization of the kernel's new values ``data`` (in place): the
        blocks that keep their part get its old values back."""
        if self.values is not None and not self.fresh.all():
            keep = ~self.fresh[self.value_block]
            data[keep] = self.values[keep]

    def factorized(self, data: np.ndarray, taut: np.ndarray, lu_taut: np.ndarray) -> None:
        """After the factorization of ``data``: the refreshed blocks' patterns (``lu_taut``
        from ``taut``, in place) and ages."""
        self.values = data.copy()
        rows = np.repeat(self.fresh, self.elements)
        lu_taut[rows] = taut[rows]
        self.born[self.fresh] = self.clock
        self._born_min = int(self.born.min())

    def pattern(self, taut: np.ndarray, lu_taut: np.ndarray, differing: float) -> None:
        """After an evaluation at a new iterate: each block still iterating compares its
        slack/taut pattern with its part of the matrix (the kernel's ``_pattern``);
        ``differing``: the kernel's count of the elements that differ, all blocks'."""
        if self._any_switched and self._any_fresh:
            self.switched[~self.done & self.fresh] = False
            self._any_switched = bool(self.switched.any())
        if differing == 0.0 and not self._lu_taut_moved:
            return
        self._lu_taut_moved = False
        E = self.elements
        differs = (taut.reshape(self.K, E) != lu_taut.reshape(self.K, E)).any(axis=1)
        sw = ~self.done & ~self.fresh & differs
        if sw.any():
            self.switched |= sw
            self._any_switched = True
            rows = np.repeat(sw, E)
            self.sw_taut[rows] = taut[rows]

    # ----- an update ----------------------------------------------------------
    def update(self, dz: np.ndarray, hdr: np.ndarray) -> None:
        """Before the kernel applies the update ``dz`` (in place): the converged blocks'
        part is zeroed, each iterating block's convergence and next matrix are decided,
        and the header steers the kernel's tests to these decisions (the step ends where
        every block has converged; else the Jacobian is evaluated where a block wants it)."""
        done = self.done
        x = dz[:self.nodes4 * self.K]
        if not self._any_done and not self._any_switched and max(x.max(), -x.min()) <= self._tol_min:
            done.fill(True)               # the common case: every block converges at once
            self._any_done = True
            hdr[H_TOL] = math.inf
            hdr[H_SWITCHED] = 0.0
            return
        if self._any_done:
            dz[done[self.unknown_block]] = 0.0
        upd = np.abs(x.reshape(self.K, self.nodes4)).max(axis=1)
        live = ~done
        self._prev_set = True
        conv = live & (upd <= self.tol) & (~self.switched | (upd <= 0.25 * self.prev))
        going = live & ~conv
        refresh = going & ~self.fresh & (upd > 0.25 * self.prev)
        self.prev[going] = upd[going]
        done |= conv
        self._any_done = bool(done.any())
        self.fresh = refresh
        self._any_fresh = bool(refresh.any())
        if done.all():
            hdr[H_TOL] = math.inf
            hdr[H_SWITCHED] = 0.0         # the blocks' switched patterns are taken by end_step
        else:
            hdr[H_TOL] = -1.0
            if self._any_fresh:
                hdr[H_FRESH] = 0.0
                hdr[H_PREV] = -math.inf   # the kernel's own test then asks for the Jacobian
            else:
                hdr[H_FRESH] = 1.0        # and here it does not

    # ----- the drives' power and work, block by block ---------------------------
    def step_power(self, h: float, depth: int, power: np.ndarray) -> None:
        """After a step of ``h`` s (``depth``: steps since the restart, before it): each
        block's drive power at its end, -lambda pdot over its climbers (``power``, W: the
        step kernel's, as it sums a single run's), and its work, trapezoidal as the
        stepper sums it."""
        if self.climbers.size == 0:
            return
        power = power.copy()
        self.work += h * (0.5 * (power + self.power)) if depth >= 1 else h * power
        self.power = power

    def kink_work(self, M, v0: np.ndarray, v1: np.ndarray) -> None:
        """A kink's velocity jump from ``v0`` to ``v1`` (flat, the stacked system's): each
        block's drive work in it, T+ - T- of its own part of the mass matrix ``M`` (the
        stacked one, block diagonal), J."""
        n4 = self.nodes4
        for b in range(self.K):
            rows = slice(b * n4, (b + 1) * n4)
            Mb, a, c = M[rows, rows], v0[rows], v1[rows]
            self.work[b] += 0.5 * (c @ (Mb @ c) - a @ (Mb @ a))

    def kink_power(self, lam: np.ndarray, v1: np.ndarray) -> None:
        """Each block's drive power just after a kink (``lam``: the multipliers, ``v1`` the
        velocities after it, flat), W."""
        if self.climbers.size:
            pdot = v1.reshape(-1, 4)[:, 3]
            self.power = np.array([-float(lam[nodes] @ pdot[nodes]) for nodes in self.climbers.reshape(self.K, -1)])

    def end_step(self, lu_taut: np.ndarray) -> None:
        """The step ended: a block that switched its pattern under its kept matrix now has
        that pattern as its part's (the kernel's ``_end_step``)."""
        if self._any_switched:
            rows = np.repeat(self.switched, self.elements)
            lu_taut[rows] = self.sw_taut[rows]
            # a launch that started the next step compared with the patterns before
            self._lu_taut_moved = True


class BlockLU:
    """The stacked SuperLU of :meth:`BlockNewton.factorize`, solved as SuperLU's ``solve``
    of the stacked system in its own order."""

    def __init__(self, lu, order: np.ndarray, dest: np.ndarray):
        self.lu, self.order, self.dest = lu, order, dest

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        y = self.lu.solve(rhs[self.order])
        x = np.empty_like(y)
        x[self.dest] = y
        return x


class DenseBlockLU:
    """Each block's inverse, dense, from one batched LAPACK call (``numpy.linalg.inv``),
    solved as one batched product: the solve of a block is then one matrix-vector
    product.  Where the blocks' p rows are the prescribed material coordinates
    (:class:`Reduction`), the product is with the inverse's core alone (its rows and
    columns of the positions, the support rows and the multipliers mu_p; the rest of the
    inverse is identity and zeros): 74 of the designed J's 92 unknowns, 0.65 of the full
    product's operations and 0.65 of its memory.  Most Newton iterations reuse the
    factorization, so the solve is what counts (``benchmarks/batch_solvers.py``).  A
    block's solution differs from its SuperLU one by rounding (both solve the same
    matrix): a member of a batch follows its single run to rounding, not bit for bit.
    Each block's arithmetic is its own whatever the other blocks are, so a member's
    numbers do not depend on which batch it is in."""

    def __init__(self, inverse: np.ndarray, order: np.ndarray, core: int | None = None):
        # core: None, ``inverse`` the blocks' whole inverses; else their cores
        # (Reduction.factor), the first ``core`` unknowns of ``order``'s layout
        self.inverse, self.order, self.core = inverse, order, core
        K = inverse.shape[0]
        self._x = np.empty((K, order.shape[0] // K))

    @classmethod
    def of(cls, values: np.ndarray, index: np.ndarray, order: np.ndarray,
           reduction: "Reduction | None" = None) -> "DenseBlockLU":
        """From the blocks' CSC values (K, nnz of a block) and their places ``index`` in a
        block's dense matrix; ``order``: the stacked unknowns block by block (with a
        ``reduction``, in its layout, :attr:`Reduction.order`); ``reduction``: where the
        blocks' p rows are the prescribed material coordinates, the core of the inverse
        from the inverse of the rest (:meth:`Reduction.factor`).  Raises RuntimeError
        where a block's matrix is singular, as SuperLU does."""
        K, nb = values.shape[0], order.shape[0] // values.shape[0]
        dense = np.zeros((K, nb * nb))
        dense[:, index] = values
        dense = dense.reshape(K, nb, nb)
        core = None if reduction is None else reduction.factor(dense)
        if core is None:
            return cls(_inverse(dense), order)
        return cls(core, order, reduction.nR + reduction.N)

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """The solution of the stacked system for the right-hand side ``rhs`` (flat)."""
        b = rhs[self.order].reshape(self._x.shape)
        c = self.core
        if c is None:
            z = np.matmul(self.inverse, b[:, :, None])
        else:
            # Reduction's layout: [R, m, p] of rows and of unknowns; the core maps the
            # rows [R, m] to [x_R, x_m - b_p], and x_p = b_m
            N = b.shape[1] - c
            z = self._x
            np.matmul(self.inverse, b[:, :c, None], out=z[:, :c, None])
            z[:, c - N:c] += b[:, c:]
            z[:, c:] = b[:, c - N:c]
        x = np.empty_like(rhs)
        x[self.order] = z.ravel()
        return x


def dense_layout(nodes: int, nb: int, rows: np.ndarray, cols: np.ndarray, reduce: bool = True) -> tuple:
    """The dense blocks' layout of a block of ``nodes`` nodes and ``nb`` unknowns whose CSC
    values sit at (``rows``, ``cols``): (its :class:`Reduction`, or None where its pattern
    has none or ``reduce`` is False; the block's unknowns in the dense blocks' order, the
    reduction's or the single run's; each value's place in the dense matrix, row-major),
    what :meth:`DenseBlockLU.of` takes."""
    reduction = Reduction.of(nodes, nb, rows, cols) if reduce else None
    local = np.arange(nb) if reduction is None else reduction.order
    at = np.empty(nb, dtype=np.int64)
    at[local] = np.arange(nb)
    return reduction, local, at[rows] * nb + at[cols]


def _inverse(dense: np.ndarray) -> np.ndarray:
    """The inverses of the matrices ``dense`` (K, n, n; scaled in place), equilibrated
    (rows, then columns, to largest entries of 1): the Newton matrix's entries span ~1e-8
    to ~1e8 (cond ~1e15), the scaled one's condition is ~10, and an inverse of the
    unscaled matrix would lose the multipliers' digits.  RuntimeError where singular."""
    singular = RuntimeError("a block's Newton matrix is singular: a row or a column of zeros (or not finite)")
    with np.errstate(divide="ignore"):
        r = 1.0 / np.abs(dense).max(axis=2)
        if not np.isfinite(r).all():
            raise singular
        dense *= r[:, :, None]
        c = 1.0 / np.abs(dense).max(axis=1)
        if not np.isfinite(c).all():
            raise singular
    dense *= c[:, None, :]
    try:
        inverse = np.linalg.inv(dense)
    except np.linalg.LinAlgError as exc:
        raise RuntimeError(f"a block's Newton matrix is singular ({exc})") from None
    inverse *= c[:, :, None]
    inverse *= r[:, None, :]
    if not np.isfinite(inverse).all():
        raise RuntimeError("a block's Newton matrix is singular to working precision")
    return inverse


class Reduction:
    """A block's unknowns split as R (the nodes' X, Y, Z and the support multipliers), p
    (the nodes' material coordinates) and m (their multipliers mu_p), where the p
    constraints are p = p_t: the m rows are the identity on p, the p rows the identity on
    m, and R and m do not touch.  Then x_p = b_m, x_R = S (b_R - A_Rp b_m) with S = A_RR^-1,
    and x_m = b_p - A_pR x_R - A_pp b_m: the block's inverse is formed from the inverse of
    A_RR alone (3N + support rows of 5N + support rows), and a solve needs only the
    inverse's core, from the rows [R, m] to [x_R, x_m - b_p].  The dense blocks are laid
    out in ``order`` (R, then m, then p), so that the core is the leading part and each
    part a slice."""

    def __init__(self, R: np.ndarray, P: np.ndarray, M: np.ndarray):
        self.nR, self.N = len(R), len(P)
        self.order = np.concatenate([R, M, P])

    @classmethod
    def of(cls, nodes: int, nb: int, rows: np.ndarray, cols: np.ndarray) -> "Reduction | None":
        """The split of a block of ``nodes`` nodes and ``nb`` unknowns (the single run's
        order: [X, Y, Z, p] of each node, mu_p of each, the support rows) if its pattern
        (``rows``, ``cols`` of each value) has that structure, else None."""
        N = nodes
        P = 4 * np.arange(N) + 3
        M = 4 * N + np.arange(N)
        R = np.setdiff1d(np.arange(nb), np.concatenate([P, M]))
        kind = np.zeros(nb, dtype=np.int8)
        kind[P], kind[M] = 1, 2
        kr, kc = kind[rows], kind[cols]
        if ((kr == 2) & (kc != 1)).any() or ((kc == 2) & (kr != 1)).any():
            return None                 # an m row or column off the p-m pairs
        node_of = np.full(nb, -1)
        node_of[P], node_of[M] = np.arange(N), np.arange(N)
        pairs = (kr + kc == 3)
        if pairs.sum() != 2 * N or (node_of[rows[pairs]] != node_of[cols[pairs]]).any():
            return None
        return cls(R, P, M)

    def factor(self, dense: np.ndarray) -> np.ndarray | None:
        """The cores of the blocks' inverses (K, nR + N, nR + N) from the blocks ``dense``
        (K, nb, nb, in ``order``; A_RR scaled in place): [[S, -S A_Rp], [-A_pR S,
        A_pR S A_Rp - A_pp]]; None where a p-m pair is not 1 (the constraints' own scaling,
        which the inverse's identity blocks take)."""
        r, N = self.nR, self.N
        m, p = slice(r, r + N), slice(r + N, r + 2 * N)
        if not ((np.diagonal(dense[:, m, p], axis1=1, axis2=2) == 1.0).all()
                and (np.diagonal(dense[:, p, m], axis1=1, axis2=2) == 1.0).all()):
            return None
        A_Rp, A_pR, A_pp = dense[:, :r, p], dense[:, p, :r], dense[:, p, p]
        S = _inverse(dense[:, :r, :r])
        C1 = S @ A_Rp
        core = np.empty((dense.shape[0], r + N, r + N))
        core[:, :r, :r] = S
        np.negative(C1, out=core[:, :r, r:])
        np.negative(A_pR @ S, out=core[:, r:, :r])
        np.subtract(A_pR @ C1, A_pp, out=core[:, r:, r:])
        return core
