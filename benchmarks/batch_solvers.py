"""The linear solves of K members of one scenario, separately and as one batch, on the
Newton matrices of the real stepper; and where one member's step time goes today.

    python benchmarks/batch_solvers.py                # cases C and J, K = 4 and 16
    python benchmarks/batch_solvers.py --cases C --k 4,16,64 --rounds 7

Each member's matrix is its case's assembled Newton matrix (``Stepper``'s CSC values,
after 10 s of the preset run) with its values scaled by 1 + 1e-6 * member index, so the
K matrices differ as nudged members' do and share the sparsity pattern.  Variants, each
timed as "factor + solve" (a refactorization: the first iteration of a step with a fresh
matrix) and "solve" (the common iteration, the factorization reused), per batch of K:

splu        K separate ``scipy.sparse.linalg.splu`` / ``SuperLU.solve`` (today's stepper)
blockdiag   one ``splu`` of the block-diagonal matrix of the K members, one solve
banded      K ``scipy.linalg.solve_banded`` after a reverse Cuthill-McKee ordering (a
            banded solve has no separate factorization: both columns are the same call)
dense       one stacked ``numpy.linalg.solve`` of the (K, n, n) matrices (LAPACK gesv
            per member inside one NumPy call; no reusable factorization either)
lu_batch    K ``scipy.linalg.lu_factor`` / ``lu_solve`` (dense LU, reusable)
inverse     the batch's "dense" solver (``pse_taichi.core.blocks.DenseBlockLU``): each
            member's equilibrated inverse, formed from that of its positions' and support
            rows, in one batched inversion; a solve is one batched product with the
            inverse's core (the positions', support and mu_p rows and columns)
inverse (whole)  the same solver without that reduction (``DenseBlockLU.of`` without a
            ``Reduction``): the whole matrix inverted, a solve the whole inverse's product

The variants alternate in rounds (``--rounds``; each a block of ``--reps`` batches per
variant); the table gives each variant's minimum over the rounds, per member, and its
ratio to ``splu``.  The step-time breakdown is ``bench.py``'s *floor* parts (one bound
launch of the step kernel on C's mesh, one ``SuperLU.solve``, the floor loop of both) and
``Simulation.step`` alone, in the same rounds; then the same for K members of C stacked as
one batch (:mod:`pse_taichi.analysis.batch`: one launch and one block-diagonal solve per
Newton iteration for all): the floor of a batched step.  Times in microseconds.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")
HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

import numpy as np  # noqa: E402
import scipy.linalg as sla  # noqa: E402
import scipy.sparse as sp  # noqa: E402
import scipy.sparse.linalg as spla  # noqa: E402
from scipy.sparse.csgraph import reverse_cuthill_mckee  # noqa: E402

perf = time.perf_counter


def member_matrices(case: str, k: int):
    """(matrices, rhs, sim): K CSC Newton matrices of ``case`` (after 10 s of its preset run,
    member i's values scaled by 1 + 1e-6 i) and the K negated residuals the stepper solves."""
    from pse_taichi import Scenario
    from pse_taichi.simulation import Simulation
    sim = Simulation(Scenario.load(case))
    sim.advance(10.0)
    a = sim.stepper._k.matrix.tocsc().copy()
    rhs = sim.stepper._k.nres.copy()
    mats = []
    for i in range(k):
        m = a.copy()
        m.data = m.data * (1.0 + 1e-6 * i)
        mats.append(m)
    return mats, np.array([rhs * (1.0 + 1e-7 * i) for i in range(k)]), sim


def banded_form(mats):
    """(perm, l, u, ab): the reverse Cuthill-McKee ordering of the common pattern, its lower
    and upper bandwidths and each member's matrix in solve_banded's (l + u + 1, n) storage."""
    pat = (abs(mats[0]) + abs(mats[0]).T).tocsr()
    perm = reverse_cuthill_mckee(pat, symmetric_mode=True)
    coos = [m[perm][:, perm].tocoo() for m in mats]
    l = int(max(0, np.max(coos[0].row - coos[0].col)))
    u = int(max(0, np.max(coos[0].col - coos[0].row)))
    n = mats[0].shape[0]
    abs_ = []
    for c in coos:
        ab = np.zeros((l + u + 1, n))
        ab[u + c.row - c.col, c.col] = c.data
        abs_.append(ab)
    return perm, l, u, abs_


def variants(mats, rhs, nodes: int):
    """{name: (factor_and_solve, solve_only)}: callables that solve all K members once
    (``nodes``: a member's node count, for the dense solver's reduction)."""
    from pse_taichi.core.blocks import DenseBlockLU, dense_layout

    k = len(mats)
    lus = [spla.splu(m) for m in mats]
    big = sp.block_diag(mats, format="csc")
    big_lu = spla.splu(big)
    flat = rhs.ravel()
    perm, l, u, abs_ = banded_form(mats)
    rp = rhs[:, perm]
    dense = np.array([m.toarray() for m in mats])
    dlu = [sla.lu_factor(d) for d in dense]
    n = mats[0].shape[0]
    cols = np.repeat(np.arange(n), np.diff(mats[0].indptr))
    rows = mats[0].indices.astype(np.int64)
    red, local, index = dense_layout(nodes, n, rows, cols)
    order = (np.arange(k)[:, None] * n + local[None, :]).ravel()
    values = np.array([m.data for m in mats])
    inv = DenseBlockLU.of(values, index, order, red)
    _none, local_w, index_w = dense_layout(nodes, n, rows, cols, reduce=False)
    order_w = (np.arange(k)[:, None] * n + local_w[None, :]).ravel()
    inv_w = DenseBlockLU.of(values, index_w, order_w)
    out = {}

    def splu_fs():
        for m, b in zip(mats, rhs):
            spla.splu(m).solve(b)

    def splu_s():
        for lu, b in zip(lus, rhs):
            lu.solve(b)

    def blk_fs():
        spla.splu(sp.block_diag(mats, format="csc")).solve(flat)

    def blk_fs_pattern():     # the block matrix's values written into a kept pattern, then splu
        big.data[:] = np.concatenate([m.data for m in mats])
        spla.splu(big).solve(flat)

    def blk_s():
        big_lu.solve(flat)

    def banded():
        for ab, b in zip(abs_, rp):
            sla.solve_banded((l, u), ab, b, check_finite=False)

    def dense_stack():
        np.linalg.solve(dense, rhs[..., None])

    def lu_fs():
        for d, b in zip(dense, rhs):
            sla.lu_solve(sla.lu_factor(d, check_finite=False), b, check_finite=False)

    def lu_s():
        for f, b in zip(dlu, rhs):
            sla.lu_solve(f, b, check_finite=False)

    out["splu"] = (splu_fs, splu_s)
    out["blockdiag"] = (blk_fs_pattern, blk_s)
    out["blockdiag (block_diag built)"] = (blk_fs, None)
    out["banded"] = (banded, banded)
    out["dense"] = (dense_stack, dense_stack)
    out["lu_batch"] = (lu_fs, lu_s)
    out["inverse"] = (lambda: DenseBlockLU.of(values, index, order, red).solve(flat), lambda: inv.solve(flat))
    out["inverse (whole)"] = (lambda: DenseBlockLU.of(values, index_w, order_w).solve(flat),
                              lambda: inv_w.solve(flat))
    # the answers agree (to round-off) before anything is timed
    ref = np.array([lu.solve(b) for lu, b in zip(lus, rhs)])
    x_bd = big_lu.solve(flat).reshape(k, -1)
    x_bn = np.empty_like(ref)
    for i, (ab, b) in enumerate(zip(abs_, rp)):
        x_bn[i, perm] = sla.solve_banded((l, u), ab, b)
    x_dn = np.linalg.solve(dense, rhs[..., None])[..., 0]
    scale = np.abs(ref).max()
    x_in = inv.solve(flat).reshape(k, -1)
    x_iw = inv_w.solve(flat).reshape(k, -1)
    for name, x in (("blockdiag", x_bd), ("banded", x_bn), ("dense", x_dn), ("inverse", x_in),
                    ("inverse (whole)", x_iw)):
        err = np.abs(x - ref).max() / scale
        assert err < 1e-8, f"{name} disagrees with splu: {err:.3g}"
    return out, (l, u)


def time_block(fn, reps: int) -> float:
    t0 = perf()
    for _ in range(reps):
        fn()
    return (perf() - t0) / reps


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", default="C,J")
    ap.add_argument("--k", default="4,16", help="batch sizes, comma-separated")
    ap.add_argument("--rounds", type=int, default=5, help="alternating rounds (minimum taken)")
    ap.add_argument("--reps", type=int, default=200, help="batches per variant per round")
    args = ap.parse_args(argv)
    cases = [c for c in args.cases.split(",") if c]
    ks = [int(x) for x in args.k.split(",")]
    if not cases or any(k < 1 for k in ks):
        print("batch_solvers.py: --cases needs at least one case and --k sizes >= 1", file=sys.stderr)
        return 2

    print("Linear solves per member (us), minimum over alternating rounds; x: ratio to splu (lower is faster)")
    for case in cases:
        for k in ks:
            mats, rhs, sim = member_matrices(case, k)
            vs, (l, u) = variants(mats, rhs, sim.mesh.n_nodes)
            n = mats[0].shape[0]
            best = {(name, col): math.inf for name, pair in vs.items() for col in (0, 1) if pair[col] is not None}
            for _ in range(args.rounds):
                for (name, col) in best:
                    best[name, col] = min(best[name, col], time_block(vs[name][col], args.reps) / k)
            print(f"\ncase {case}: n = {n} unknowns, nnz = {mats[0].nnz}, RCM bandwidths l = {l}, u = {u}; K = {k}")
            print(f"  {'variant':30s} {'factor+solve':>12s} {'x':>6s} {'solve':>9s} {'x':>6s}")
            f0, s0 = best["splu", 0], best["splu", 1]
            for name in vs:
                fs = best.get((name, 0), math.nan)
                so = best.get((name, 1), math.nan)
                print(f"  {name:30s} {1e6 * fs:12.2f} {fs / f0:6.2f} {1e6 * so:9.2f} {so / s0:6.2f}")

    # where a member's step time goes today: bench.py's floor parts and Simulation.step alone
    from bench import FLOOR_ITERATIONS, floor_parts
    from pse_taichi import Scenario
    from pse_taichi.simulation import Simulation
    loop, launches, solves = floor_parts("C")
    sim = Simulation(Scenario.load("C"))
    sim.advance(10.0)
    n_steps = 1000
    its0 = sim.stats["newton_iterations"]

    def steps():
        for _ in range(n_steps):
            sim.step(sim.dt)

    parts = {"launch": (launches, FLOOR_ITERATIONS), "solve": (solves, FLOOR_ITERATIONS),
             "floor": (loop, FLOOR_ITERATIONS), "step": (steps, n_steps)}
    # the same for K members stacked as one batch (pse_taichi.analysis.batch): per member
    from pse_taichi.analysis.batch import _Batch, _Run
    from pse_taichi.analysis.ensemble import nudges
    stacked = {}
    for k in ks:
        sc = Scenario.load("C")
        members = []
        for d in nudges(k, 1e-3):
            m = Simulation(sc)
            m.nudge_climber(0, d)
            members.append(m)
        run = _Run(members, math.inf, sc.solver.output_interval, "superlu")
        b = _Batch(run, list(range(k))).sim
        b.advance(10.0)
        # the launch and the solve alone on a second stacked model (as floor_parts does: the
        # evaluator's launch, residual only; the step kernel's own launch would step the state);
        # the solve the stacked stepper makes (each member's block in its own column order)
        e = _Batch(run, list(range(k))).sim
        e.advance(10.0)
        lu = e.stepper.blocks.factorize(e.stepper._k.data)
        nres = e.stepper._k.nres.copy()
        e.ev.evaluate(e.q, e.v, e.acc, jacobian=False)
        kl = e.ev.launch
        stacked[k] = (b, b.stats["newton_iterations"])

        def b_steps(b=b):
            for _ in range(n_steps):
                b.step(b.dt)

        def b_launch(kl=kl):
            for _ in range(FLOOR_ITERATIONS):
                kl()

        def b_solve(lu=lu, nres=nres):
            for _ in range(FLOOR_ITERATIONS):
                lu.solve(nres)

        parts.update({f"step K={k}": (b_steps, n_steps), f"launch K={k}": (b_launch, FLOOR_ITERATIONS),
                      f"solve K={k}": (b_solve, FLOOR_ITERATIONS)})
    best = {p: math.inf for p in parts}
    for _ in range(args.rounds):
        for p, (fn, count) in parts.items():
            t0 = perf()
            fn()
            best[p] = min(best[p], (perf() - t0) / count)
    newton = (sim.stats["newton_iterations"] - its0) / (args.rounds * n_steps)
    st = best["step"]
    launch, solve = best["launch"] * newton, best["solve"] * newton
    print(f"\nCase C, one member's step (us; Simulation.step alone from t = 10 s, {newton:.3f} Newton iterations "
          "per step; launch and solve from bench.py's floor parts times the iterations)")
    print(f"  step {1e6 * st:.1f} = launch {1e6 * launch:.1f} ({launch / st:.0%}) + solve {1e6 * solve:.1f} "
          f"({solve / st:.0%}) + Python and the rest {1e6 * (st - launch - solve):.1f} "
          f"({(st - launch - solve) / st:.0%}); floor loop {1e6 * best['floor']:.1f} per iteration")
    for k, (b, its) in stacked.items():
        nb = (b.stats["newton_iterations"] - its) / (args.rounds * n_steps)
        st, la, so = best[f"step K={k}"], best[f"launch K={k}"] * nb, best[f"solve K={k}"] * nb
        print(f"  {k:2d} members stacked: step {1e6 * st:.1f} ({1e6 * st / k:.1f} per member, "
              f"{best['step'] * k / st:.2f}x the member steps per second of one by one) = launch {1e6 * la:.1f} "
              f"+ solve {1e6 * so:.1f} + the rest (the step kernel beyond the element loops, Python) "
              f"{1e6 * (st - la - so):.1f}; {nb:.3f} Newton iterations per step")
    return 0


if __name__ == "__main__":
    sys.exit(main())
