"""The Newton step of :class:`pse_taichi.core.stepper.Stepper` as Taichi launches around
SciPy's sparse LU.

A step of a few dozen elements costs little arithmetic; done as NumPy calls on (N, 4)
arrays (the integration formula, the predictor, the iterate, the scatter of element
residuals into the Newton residual, the support constraints, the update and the
convergence test, the history) it would be ~60 small NumPy calls, several times the
launch and the solve together (benchmarks/bench.py, section *floor*).  Here one launch
does all of that between two solves:

- ``START``: the step's implicit form (Q, V, W, A of :func:`.integrators.implicit_form`)
  and predictor (:func:`.integrators.predictor`), then ``EVAL`` at the predictor;
- ``UPDATE``: the Newton update dz (written by the caller from ``SuperLU.solve``), the
  finiteness and convergence tests, then either the step's end (the state and its
  history advanced, the drive power) or ``EVAL`` at the new iterate (with the Jacobian
  where the iteration stopped contracting).  At the step's end, where the caller asked
  for it (``H_NEXT``: the next step has the same formula and reuses the factorized
  matrix), the next step's ``START`` at the material coordinates ``x_ptn`` and its
  ``EVAL`` follow in the same launch, so that a step of one Newton iteration costs one
  launch and one solve, not two launches;
- ``EVAL``: the element and lumped-mass kernels (:func:`.kernels.eval_element`,
  :func:`.kernels.eval_node`) at the iterate, the slack/taut pattern against the one the
  factorized matrix was formed with, the support constraints (:class:`.mesh.SupportConstraints`),
  the negated residual ready for the solve and, with the Jacobian, the CSC values of the
  Newton matrix (:class:`.assembly.NewtonSystem`'s pattern); a reel's satellite
  (:mod:`.reel`) takes its mass m(p) at the step's prescribed p first, and its rows the
  stored material's terms (:func:`.reel.reel_residual`, whose derivatives the matrix leaves
  out);
- ``EVAL_POINT``: ``EVAL`` with the Jacobian at an iterate the caller wrote (a stored
  factorization point, after a state restore);
- ``ELEMENTS``: the element and node loops alone, and the contact check, on an
  evaluator's buffer (:func:`element_launch`: :class:`.evaluators.ElementEvaluator`,
  :class:`.evaluators.ContactEvaluator`), so that a process compiles this one kernel.

The sums are the NumPy code's, in its order: each residual entry and each CSC value is
summed from zero over its contributions in the order ``np.bincount`` adds them, so the
matrix and residual are those of :meth:`.assembly.NewtonSystem.assemble`.

Buffers: ``buf``, the element evaluator's (:func:`.kernels.buffer_layout`: the iterate's
q, v, a and tangent scales in, element and node outputs, the contact section); ``sb``
(f64), this module's: a header of scalars (the ``H_*`` slots), then the step state (q,
v, acc, b, b_prev, q_prev, v_prev, mult) and the scratch of a step (``SB_SECTIONS``);
``ix`` (i32): counts and section offsets (``IX``), then the index tables (``TABLES``).
The layout is defined once, by these tables: StepKernel computes the offsets from them
and the kernel reads each by its name.
"""

import itertools

import numpy as np
import scipy.sparse as sp

from .contact_kernel import contact_geometry as _contact_geometry
from .kernels import E_JAC, E_OUT, E_RES, E_TEN, N_JAC, N_OUT, N_RES, buffer_layout, eval_element, eval_node
from .launch import BoundKernel
from .runtime import dot3, ti, vec3

START, UPDATE, EVAL_POINT, NOOP, ELEMENTS = 0, 1, 2, 3, 4
BE, BDF2, GA = 0, 1, 2            # the integrator codes of the header
ST_CONTINUE, ST_CONVERGED, ST_NONFINITE = 0, 1, 2

# The header of sb (f64): one slot each, numbered in the order of these lines (the
# stepper writes the slots H_MODE..H_GH as one tuple and H_CONTACT..H_PREV as another).
_slot = itertools.count()
H_MODE = next(_slot)       # in: START, UPDATE, EVAL_POINT, NOOP or ELEMENTS
H_INTEG = next(_slot)      # in: BE, BDF2 or GA
H_H = next(_slot)          # in: the step, s
H_SV = next(_slot)         # in: tangent scales of the velocity and the acceleration
H_SA = next(_slot)
H_KA = next(_slot)         # in: ca / h
H_H2 = next(_slot)         # in: h^2
H_MS = next(_slot)         # in: the scale of the last step's multipliers (Stepper's _mult_scale)
H_TOL = next(_slot)        # in: the Newton tolerance, m
H_CQ = next(_slot)         # in: the formula's coefficients (integrators.form_coefficients), in its order
H_CV = next(_slot)
H_CA1 = next(_slot)
H_CA2 = next(_slot)
H_CP = next(_slot)
H_R1 = next(_slot)
H_R = next(_slot)
H_CT = next(_slot)
H_C1 = next(_slot)
H_C2 = next(_slot)
H_NC0 = next(_slot)
H_GH = next(_slot)
H_CONTACT = next(_slot)    # in: the contact check of the start state in START
H_FRESH = next(_slot)      # in and out: the Jacobian wanted (the matrix is refactorized)
H_SWITCHED = next(_slot)   # in and out: a slack/taut switch under the kept matrix
H_PREV = next(_slot)       # in and out: the last Newton update, m
H_HASBP = next(_slot)      # in and out: the generalized-alpha history b_prev exists
H_UPD = next(_slot)        # out: the Newton update, m
H_STATUS = next(_slot)     # out: ST_CONTINUE, ST_CONVERGED or ST_NONFINITE
H_POWER = next(_slot)      # out: the drives' power at the step's end, W
H_NDIFF = next(_slot)      # out: elements whose slack/taut state differs from the matrix's
H_DOEVAL = next(_slot)     # out: the launch evaluated the elements
H_NEXT = next(_slot)       # in: START the next step at the step's end
H_PRESTARTED = next(_slot)  # out: the next step was started
H_SWDONE = next(_slot)     # out: the ended step's H_SWITCHED
H_MU = next(_slot)         # in: the gravitational parameter, m^3/s^2
HEADER = next(_slot)       # the header's length
del _slot

# ix (i32): its first I_COUNT values are the mesh's counts and the offsets of the
# sections of buf, of sb and of ix's own index tables, by the names below; the kernel
# reads them by name (IX), StepKernel writes them from these tables.
COUNTS = ("N", "E", "n", "nm", "n3", "nnz", "L", "ng", "nh", "nd", "nl", "nc", "m", "nr", "nr3", "nb")
BUF_SECTIONS = ("b_v", "b_a", "b_s", "b_ei", "b_m", "b_eo", "b_no", "b_cq", "b_coff", "b_cout")
# sb after the header: (name, factor, count): factor x count values (factor 4: an (N, 4)
# array of the nodes' [X, Y, Z, p]); the step state, then a step's scratch
SB_SECTIONS = (("s_q", 4, "N"), ("s_v", 4, "N"), ("s_acc", 4, "N"), ("s_b", 4, "N"), ("s_bp", 4, "N"),
               ("s_qp", 4, "N"), ("s_vp", 4, "N"), ("s_mult", 1, "nm"),
               ("x_Q", 4, "N"), ("x_V", 4, "N"), ("x_W", 4, "N"), ("x_A", 4, "N"), ("x_dq", 4, "N"),
               ("x_mult", 1, "nm"), ("x_pt", 1, "N"), ("x_ptn", 1, "N"), ("x_dz", 1, "n"), ("x_nres", 1, "n"),
               ("x_taut", 1, "E"), ("x_lutaut", 1, "E"), ("x_swtaut", 1, "E"), ("x_data", 1, "nnz"),
               ("x_vals", 1, "L"), ("x_c3", 1, "n3"), ("x_gv", 1, "ng"), ("x_hv", 1, "nh"),
               ("x_D", 1, "nd"), ("x_w2", 1, "nl"), ("x_1w2", 1, "nl"), ("x_reel", 1, "nr3"),
               ("x_bpow", 1, "nb"))
TABLES = ("t_rptr", "t_ridx", "t_gptr", "t_gidx", "t_grow", "t_cptr", "t_cidx", "t_climb",
          "t_dj", "t_dk", "t_lj", "t_la", "t_lb", "t_reel")
_IX_NAMES = COUNTS + BUF_SECTIONS + tuple(name for name, _f, _c in SB_SECTIONS) + TABLES
IX = {name: i for i, name in enumerate(_IX_NAMES)}
I_COUNT = len(_IX_NAMES)

_nd1 = ti.types.ndarray(dtype=ti.f64, ndim=1)
_ni1 = ti.types.ndarray(dtype=ti.i32, ndim=1)


def _csr(keys: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(ptr, positions) grouping the positions 0..len(keys)-1 by key, in increasing
    position within each group (the order np.bincount adds them in)."""
    order = np.argsort(keys, kind="stable")
    ptr = np.searchsorted(keys[order], np.arange(n + 1))
    return ptr, order


class StepKernel:
    """The buffers, index tables and bound launch of the step kernel for one mesh.

    ``q``, ``v``, ... (views of ``sb``) hold the step state; :attr:`matrix` is the Newton
    matrix whose CSC values the kernel writes (``EVAL`` with the Jacobian).
    """

    # the step state (StepState's arrays) and the section of sb that holds each
    STATE = {"q": "s_q", "v": "s_v", "acc": "s_acc", "acc_b": "s_b", "acc_b_prev": "s_bp",
             "q_prev": "s_qp", "v_prev": "s_vp", "mult": "s_mult"}

    def __init__(self, mesh, support, ev, newton, reels=(), blocks: int = 0):
        """``reels``: (node, mass0, slope, p_start) of each reel's end node
        (:meth:`.reel.Reel.coefficients`): its lumped mass is mass0 + slope (p - p_start) at
        the step's prescribed p, its rows get the stored material's terms and its power
        is the drives'.  ``blocks``: 0, or the system is that many copies of one layout, each
        with as many of the climbers (:mod:`.blocks`), and the step's end also gives each
        block's drive power (:attr:`block_power`, W)."""
        N, E, n, n3 = mesh.n_nodes, mesh.elem_nodes.shape[0], newton.n, support.n
        nd, nl = len(support.dist), len(support.lin)
        counts = {"N": N, "E": E, "n": n, "nm": n - 4 * N, "n3": n3, "nnz": newton.nnz,
                  "L": newton._vals.shape[0], "ng": 6 * nd + 9 * nl, "nh": 12 * nd, "nd": nd, "nl": nl,
                  "nc": len(mesh.climber_node) + len(reels), "m": ev.n_tethers, "nr": len(reels),
                  "nr3": 3 * len(reels), "nb": blocks}
        lay = buffer_layout(E, N, mesh.n_tethers)
        counts.update(_buffer_offsets(lay, N))
        o = HEADER
        shape = {}
        for name, factor, count in SB_SECTIONS:
            counts[name] = o
            shape[name] = (counts[count], 4) if factor == 4 else (counts[count],)
            o += factor * counts[count]
        self.sb = sb = np.zeros(o)
        self.hdr = sb[:HEADER]

        def view(name):
            k = int(np.prod(shape[name]))
            return sb[counts[name]:counts[name] + k].reshape(shape[name])

        self.views = {state: view(name) for state, name in self.STATE.items()}
        self.mult_it = view("x_mult")
        self.p_target = view("x_pt")
        self.p_target_next = view("x_ptn")
        self.dz = view("x_dz")
        self.nres = view("x_nres")
        self.taut = view("x_taut")
        self.lu_taut = view("x_lutaut")
        self.sw_taut = view("x_swtaut")
        self.data = view("x_data")
        self.block_power = view("x_bpow")
        # the support: distances D, linear weights, and the constant Jacobian of its linear rows
        view("x_D")[:] = [D for (_j, _k, D) in support.dist]
        view("x_w2")[:] = [w2 for (_j, _a, _b, w2) in support.lin]
        view("x_1w2")[:] = [1.0 - w2 for (_j, _a, _b, w2) in support.lin]
        view("x_gv")[6 * nd:] = support._g_lin
        view("x_reel")[:] = [x for r in reels for x in r[1:]]
        self.reels = tuple(reels)
        self.b_m = counts["b_m"]
        # index tables: residual rows from the element outputs, G^T mu_3, CSC values
        rptr, rpos = _csr(newton._res_dof, 4 * N)
        e, j = np.divmod(rpos, 8)
        gptr, gpos = _csr(newton._g_col, 4 * N)
        cptr, cpos = _csr(newton.inverse, counts["nnz"])
        tables = {"t_rptr": rptr, "t_ridx": lay["elem_out"][0] + E_OUT * e + E_RES + j,
                  "t_gptr": gptr, "t_gidx": gpos, "t_grow": newton._g_row, "t_cptr": cptr, "t_cidx": cpos,
                  "t_climb": np.concatenate([mesh.climber_node, [r[0] for r in reels]]).astype(int),
                  "t_dj": [d[0] for d in support.dist], "t_dk": [d[1] for d in support.dist],
                  "t_lj": [x[0] for x in support.lin], "t_la": [x[1] for x in support.lin],
                  "t_lb": [x[2] for x in support.lin], "t_reel": [r[0] for r in reels]}
        assert tables.keys() == set(TABLES)
        pos = I_COUNT
        for name in TABLES:
            counts[name] = pos
            pos += len(tables[name])
        self.ix = ix = np.zeros(pos, np.int32)
        ix[:I_COUNT] = [counts[name] for name in _IX_NAMES]
        for name in TABLES:
            ix[counts[name]:counts[name] + len(tables[name])] = tables[name]
        assert buf_ok(ev, lay)
        self.ev = ev
        self.matrix = sp.csc_matrix((np.zeros(counts["nnz"]), newton.matrix.indices, newton.matrix.indptr),
                                    shape=(n, n))
        self.matrix.data = self.data     # the kernel's values, in place
        assert np.shares_memory(self.matrix.data, sb)
        self.hdr[H_MU] = ev.mu
        self.launch = BoundKernel(_kernel_variant(not ev.parallel), ev.buf, sb, ix)
        # compiled (or loaded from the offline cache) and bound now, on the thread that
        # builds the model: an FMU master may step it from another thread, where a first
        # compilation deadlocks (fmu/slave.py)
        self.hdr[H_MODE] = NOOP
        self.launch()


def _buffer_offsets(lay, nn: int) -> dict[str, int]:
    """The ``b_*`` entries of ``ix`` (BUF_SECTIONS): the sections of an evaluator's buffer
    of layout ``lay`` (:func:`.kernels.buffer_layout`) for ``nn`` nodes."""
    out = {"b_v": 4 * nn, "b_a": 8 * nn, "b_s": 12 * nn, "b_ei": lay["elem_in"][0], "b_m": lay["node_mass"][0],
           "b_eo": lay["elem_out"][0], "b_no": lay["node_out"][0], "b_cq": lay["contact_q"][0],
           "b_coff": lay["contact_off"][0], "b_cout": lay["contact_out"][0]}
    assert tuple(out) == BUF_SECTIONS
    return out


def element_launch(buf: np.ndarray, lay, nn: int, ne: int, m: int, mu: float, serial: bool, loops: bool = True):
    """(header, launch) of this module's kernel in mode ``ELEMENTS`` on an evaluator's
    buffer ``buf`` (layout ``lay`` for ``ne`` elements and ``nn`` nodes; ``m`` tethers, 0
    without a contact section; ``mu`` m^3/s^2): the element and node loops (``loops``; off:
    the contact check alone), and the contact check of the buffer's contact positions
    where the header's ``H_CONTACT`` is set; ``H_FRESH`` asks for the Jacobian.

    The evaluators and the step share one compiled kernel per process: Taichi's front
    end and LLVM compile each kernel, and each ti.func in it, anew in every process, and
    that, not the arithmetic, is most of a model's start-up (benchmarks/README.md)."""
    hdr = np.zeros(HEADER)
    hdr[H_MODE] = ELEMENTS
    hdr[H_MU] = mu
    ix = np.zeros(I_COUNT, np.int32)
    counts = {"N": nn if loops else 0, "E": ne if loops else 0, "m": m, **_buffer_offsets(lay, nn)}
    for name, v in counts.items():
        ix[IX[name]] = v
    return hdr, BoundKernel(_kernel_variant(serial), buf, hdr, ix)


def buf_ok(ev, lay) -> bool:
    """The evaluator's buffer has the layout this module reads (a guard on a rebuild)."""
    return ev.buf.shape[0] == sum(k for _o, k in lay.values())


@ti.func
def _square_add(x, s):
    """x * x + s rounded once, as a fused multiply-add does (NumPy's 3-vector dot, which
    SupportConstraints.evaluate uses, is such a chain in OpenBLAS): the exact square by
    Dekker's product (Veltkamp's split), the exact sum by Knuth's TwoSum, then one
    rounding (double rounding possible only within ~2^-50 of a tie)."""
    p = x * x
    c = 134217729.0 * x
    xh = c - (c - x)
    xl = x - xh
    e = ((xh * xh - p) + 2.0 * xh * xl) + xl * xl
    hi = p + s
    bb = hi - p
    lo = (p - (hi - bb)) + (s - bb)
    return hi + (lo + e)


# The phases of a launch, one ti.func each, and the kernel a dispatch over them (Taichi
# inlines a ti.func at its call site: one kernel, the same operations in the same order).
# Each phase reads the offsets it uses from ix by name.  Only _elements's loops reach the
# kernel's top level, where Taichi runs a loop in parallel; the other phases run inside
# the kernel's serialized one-pass loops.

@ti.func
def _start(buf: ti.template(), sb: ti.template(), ix: ti.template()):
    """START: the step's implicit form and predictor from the state and the header's
    formula, and the material coordinates x_pt."""
    N = ix[ti.static(IX['N'])]
    nm = ix[ti.static(IX['nm'])]
    s_q = ix[ti.static(IX['s_q'])]
    s_v = ix[ti.static(IX['s_v'])]
    s_acc = ix[ti.static(IX['s_acc'])]
    s_b = ix[ti.static(IX['s_b'])]
    s_bp = ix[ti.static(IX['s_bp'])]
    s_qp = ix[ti.static(IX['s_qp'])]
    s_vp = ix[ti.static(IX['s_vp'])]
    s_mult = ix[ti.static(IX['s_mult'])]
    x_Q = ix[ti.static(IX['x_Q'])]
    x_V = ix[ti.static(IX['x_V'])]
    x_W = ix[ti.static(IX['x_W'])]
    x_A = ix[ti.static(IX['x_A'])]
    x_dq = ix[ti.static(IX['x_dq'])]
    x_mult = ix[ti.static(IX['x_mult'])]
    x_pt = ix[ti.static(IX['x_pt'])]
    integ = ti.cast(sb[H_INTEG], ti.i32)
    ms = sb[H_MS]
    for i in range(nm):
        sb[x_mult + i] = sb[s_mult + i] * ms
    h = sb[H_H]
    for i in range(4 * N):
        q = sb[s_q + i]
        v = sb[s_v + i]
        a = sb[s_acc + i]
        b = sb[s_b + i]
        Q = q
        V = 0.0
        W = v
        A = 0.0
        if integ == GA:
            Q = q + h * v + sb[H_CQ] * b
            V = v + sb[H_CV] * b
            W = V
            A = sb[H_CA1] * b - sb[H_CA2] * a
        elif integ == BDF2:
            Q = (sb[H_C1] * q + sb[H_C2] * sb[s_qp + i]) / sb[H_NC0]
            W = (sb[H_C1] * v + sb[H_C2] * sb[s_vp + i]) / sb[H_NC0]
        sb[x_Q + i] = Q
        sb[x_V + i] = V
        sb[x_W + i] = W
        sb[x_A + i] = A
        dq = 0.0
        if integ == GA and sb[H_HASBP] != 0.0:
            dq = sb[H_CP] * (sb[H_R1] * b - sb[H_R] * sb[s_bp + i])
        else:
            dq = (q - Q) + h * v + sb[H_CT] * a
        if i % 4 == 3:
            dq = sb[x_pt + i // 4] - Q
        sb[x_dq + i] = dq
    sb[H_SWITCHED] = 0.0
    sb[H_STATUS] = 0.0


@ti.func
def _update(sb: ti.template(), ix: ti.template()):
    """UPDATE: the Newton update dz applied to the iterate, the finiteness and convergence
    tests and the next Jacobian wanted; at convergence the step's end (:func:`_end_step`).
    Returns 0: no EVAL (converged or not finite), 1: EVAL at the new iterate, 2: the next
    step's START and EVAL."""
    N = ix[ti.static(IX['N'])]
    n = ix[ti.static(IX['n'])]
    nm = ix[ti.static(IX['nm'])]
    x_dz = ix[ti.static(IX['x_dz'])]
    x_dq = ix[ti.static(IX['x_dq'])]
    x_mult = ix[ti.static(IX['x_mult'])]
    after = 1
    finite = 1
    for i in range(n):
        z = sb[x_dz + i]
        if not (z - z == 0.0):       # NaN or +-inf
            finite = 0
    if finite == 0:
        sb[H_STATUS] = 2.0
        after = 0
    else:
        upd = 0.0
        for i in range(4 * N):
            z = sb[x_dz + i]
            sb[x_dq + i] = sb[x_dq + i] + z
            upd = ti.max(upd, ti.abs(z))
        for i in range(nm):
            sb[x_mult + i] = sb[x_mult + i] + sb[x_dz + 4 * N + i]
        sb[H_UPD] = upd
        prev = sb[H_PREV]
        fresh = sb[H_FRESH]
        if upd <= sb[H_TOL] and (sb[H_SWITCHED] == 0.0 or upd <= 0.25 * prev):
            after = 0
            sb[H_STATUS] = 1.0
            if _end_step(sb, ix) != 0:
                after = 2
        else:
            sb[H_FRESH] = 0.0
            if fresh == 0.0 and upd > 0.25 * prev:
                sb[H_FRESH] = 1.0
            sb[H_PREV] = upd
            sb[H_STATUS] = 0.0
    return after


@ti.func
def _drive_power(sb: ti.template(), ix: ti.template(), first, count, h2):
    """The drive power -lambda_c pdot_c of the climbers first..first+count-1 of the
    climber table (``sb`` holding the step's end: h^2 lambda and the velocities), W,
    summed in order as np.sum does below 8 climbers (from 8 on, NumPy sums pairwise: may
    differ in the last bit)."""
    s_mult = ix[ti.static(IX['s_mult'])]
    s_v = ix[ti.static(IX['s_v'])]
    t_climb = ix[ti.static(IX['t_climb'])]
    pw = 0.0
    for c in range(count):
        k = ix[t_climb + first + c]
        x = sb[s_mult + k] / h2 * sb[s_v + 4 * k + 3]
        if c == 0:
            pw = x
        else:
            pw += x
    return -pw


@ti.func
def _end_step(sb: ti.template(), ix: ti.template()):
    """The step's end: the state and its history (C1/C2 exactly), the drive power, the
    slack/taut pattern the kept matrix serves; where H_NEXT asks for it, the header of the
    next step's START.  Returns 1 where the next step starts in this launch."""
    N = ix[ti.static(IX['N'])]
    E = ix[ti.static(IX['E'])]
    nm = ix[ti.static(IX['nm'])]
    nc = ix[ti.static(IX['nc'])]
    m = ix[ti.static(IX['m'])]
    s_q = ix[ti.static(IX['s_q'])]
    s_v = ix[ti.static(IX['s_v'])]
    s_acc = ix[ti.static(IX['s_acc'])]
    s_b = ix[ti.static(IX['s_b'])]
    s_bp = ix[ti.static(IX['s_bp'])]
    s_qp = ix[ti.static(IX['s_qp'])]
    s_vp = ix[ti.static(IX['s_vp'])]
    s_mult = ix[ti.static(IX['s_mult'])]
    x_Q = ix[ti.static(IX['x_Q'])]
    x_V = ix[ti.static(IX['x_V'])]
    x_W = ix[ti.static(IX['x_W'])]
    x_A = ix[ti.static(IX['x_A'])]
    x_dq = ix[ti.static(IX['x_dq'])]
    x_mult = ix[ti.static(IX['x_mult'])]
    x_pt = ix[ti.static(IX['x_pt'])]
    x_ptn = ix[ti.static(IX['x_ptn'])]
    x_lutaut = ix[ti.static(IX['x_lutaut'])]
    x_swtaut = ix[ti.static(IX['x_swtaut'])]
    integ = ti.cast(sb[H_INTEG], ti.i32)
    sv = sb[H_SV]
    ka = sb[H_KA]
    h2 = sb[H_H2]
    gh = sb[H_GH]
    for i in range(4 * N):
        Q = sb[x_Q + i]
        dq = sb[x_dq + i]
        qn = 0.0
        if i % 4 == 3:
            dq = sb[x_pt + i // 4] - Q
            qn = sb[x_pt + i // 4]
        else:
            qn = Q + dq
        V = sb[x_V + i]
        vn = sv * dq + V
        an = ka * (vn - sb[x_W + i]) + sb[x_A + i]
        sb[s_qp + i] = sb[s_q + i]
        sb[s_vp + i] = sb[s_v + i]
        sb[s_q + i] = qn
        sb[s_v + i] = vn
        sb[s_acc + i] = an
        if integ == GA:
            sb[s_bp + i] = sb[s_b + i]
            sb[s_b + i] = (vn - V) / gh
        else:
            sb[s_b + i] = an
    sb[H_HASBP] = 0.0
    if integ == GA:
        sb[H_HASBP] = 1.0
    for i in range(nm):
        sb[s_mult + i] = sb[x_mult + i]
    sb[H_POWER] = _drive_power(sb, ix, 0, nc, h2)
    # each block's, the same sum over its own climbers (a single run's H_POWER)
    nb = ix[ti.static(IX['nb'])]
    if nb > 0:
        x_bpow = ix[ti.static(IX['x_bpow'])]
        per = nc // nb
        for b in range(nb):
            sb[x_bpow + b] = _drive_power(sb, ix, b * per, per, h2)
    # the slack/taut pattern the kept matrix now serves (the caller's LUPoint.taut),
    # before the next step's EVAL compares with it
    sw = sb[H_SWITCHED]
    sb[H_SWDONE] = sw
    if sw != 0.0:
        for e in range(E):
            sb[x_lutaut + e] = sb[x_swtaut + e]
    sb[H_PRESTARTED] = 0.0
    nxt = 0
    if sb[H_NEXT] != 0.0:      # the next step's START and EVAL, in this launch
        for i in range(N):
            sb[x_pt + i] = sb[x_ptn + i]
        sb[H_FRESH] = 0.0
        sb[H_PREV] = ti.math.inf
        sb[H_CONTACT] = 0.0
        if m > 0:
            sb[H_CONTACT] = 1.0
        nxt = 1
    return nxt


@ti.func
def _contact(buf: ti.template(), sb: ti.template(), ix: ti.template(), mode, start):
    """The contact check (H_CONTACT): of the state the step starts from (``start``), or
    of the positions an ELEMENTS caller wrote to buf."""
    N = ix[ti.static(IX['N'])]
    m = ix[ti.static(IX['m'])]
    s_q = ix[ti.static(IX['s_q'])]
    b_cq = ix[ti.static(IX['b_cq'])]
    b_coff = ix[ti.static(IX['b_coff'])]
    b_cout = ix[ti.static(IX['b_cout'])]
    contact = 0
    if sb[H_CONTACT] != 0.0:
        if start != 0:         # the state the step starts from
            for i in range(4 * N):
                buf[b_cq + i] = sb[s_q + i]
            contact = 1
        elif mode == ELEMENTS:  # the caller's positions, in buf already
            contact = 1
    if contact != 0:
        nb = ix[ti.static(IX['nb'])]
        per = m
        if nb > 0:             # a batch's members: the pairs within each member
            per = m // nb
        _contact_geometry(buf, b_cq, 4, b_coff, b_cout, m, per)


@ti.func
def _iterate(buf: ti.template(), sb: ti.template(), ix: ti.template(), mode):
    """The iterate of START/UPDATE (q, v, a), a reel satellite's mass at the prescribed p
    and the tangent scales, into buf for the element loops (not for ELEMENTS)."""
    N = ix[ti.static(IX['N'])]
    nr = ix[ti.static(IX['nr'])]
    b_v = ix[ti.static(IX['b_v'])]
    b_a = ix[ti.static(IX['b_a'])]
    b_s = ix[ti.static(IX['b_s'])]
    b_m = ix[ti.static(IX['b_m'])]
    x_Q = ix[ti.static(IX['x_Q'])]
    x_V = ix[ti.static(IX['x_V'])]
    x_W = ix[ti.static(IX['x_W'])]
    x_A = ix[ti.static(IX['x_A'])]
    x_dq = ix[ti.static(IX['x_dq'])]
    x_pt = ix[ti.static(IX['x_pt'])]
    x_reel = ix[ti.static(IX['x_reel'])]
    t_reel = ix[ti.static(IX['t_reel'])]
    sv = sb[H_SV]
    ka = sb[H_KA]
    if mode < EVAL_POINT:
        for i in range(4 * N):
            dq = sb[x_dq + i]
            v = sv * dq + sb[x_V + i]
            buf[i] = sb[x_Q + i] + dq
            buf[b_v + i] = v
            buf[b_a + i] = ka * (v - sb[x_W + i]) + sb[x_A + i]
    if mode != ELEMENTS:
        # a reel's satellite holds the stored material: its mass at the prescribed p
        for r in range(nr):
            k = ix[t_reel + r]
            buf[b_m + k] = sb[x_reel + 3 * r] + sb[x_reel + 3 * r + 1] * (sb[x_pt + k] - sb[x_reel + 3 * r + 2])
        for c in range(4):
            buf[b_s + c] = 1.0
            buf[b_s + 4 + c] = sv
            buf[b_s + 8 + c] = sb[H_SA]


@ti.func
def _head(buf: ti.template(), sb: ti.template(), ix: ti.template()):
    """START / UPDATE / EVAL_POINT / NOOP / ELEMENTS before the element loops: the form and
    predictor, the update and the step's end, the contact check, the iterate; H_DOEVAL
    says whether the element loops run."""
    mode = ti.cast(sb[H_MODE], ti.i32)
    do_eval = 1
    start = 0          # 1: START this step; 2: START the next one after this step's end
    if mode == START:
        start = 1
    elif mode == UPDATE:
        after = _update(sb, ix)
        if after == 0:
            do_eval = 0
        elif after == 2:
            start = 2
    elif mode == EVAL_POINT:    # the iterate is in buf already
        sb[H_FRESH] = 1.0
    elif mode != ELEMENTS:      # NOOP (ELEMENTS: the iterate and its scales are in buf already)
        do_eval = 0
    # one call site of each: a ti.func is compiled anew at every call site
    if start != 0:
        _start(buf, sb, ix)
        if start == 2:
            sb[H_STATUS] = 1.0
            sb[H_PRESTARTED] = 1.0
    _contact(buf, sb, ix, mode, start)
    sb[H_DOEVAL] = do_eval * 1.0
    if do_eval != 0:
        _iterate(buf, sb, ix, mode)


@ti.func
def _elements(buf: ti.template(), sb: ti.template(), ix: ti.template(), serial: ti.template()):
    """EVAL: the element and lumped-mass kernels at the iterate where H_DOEVAL is set; at
    the kernel's top level, so that Taichi runs these loops in parallel (not ``serial``)."""
    N = ix[ti.static(IX['N'])]
    E = ix[ti.static(IX['E'])]
    b_v = ix[ti.static(IX['b_v'])]
    b_a = ix[ti.static(IX['b_a'])]
    b_s = ix[ti.static(IX['b_s'])]
    b_ei = ix[ti.static(IX['b_ei'])]
    b_m = ix[ti.static(IX['b_m'])]
    b_eo = ix[ti.static(IX['b_eo'])]
    b_no = ix[ti.static(IX['b_no'])]
    mu = sb[H_MU]
    do = ti.cast(sb[H_DOEVAL], ti.i32)
    ne_run = do * E
    nn_run = do * N
    want_jac = ti.cast(sb[H_FRESH], ti.i32)
    ti.loop_config(serialize=serial)
    for el in range(ne_run):
        eval_element(buf, el, b_v, b_a, b_s, b_ei, b_eo, mu, want_jac)
    ti.loop_config(serialize=serial)
    for k in range(nn_run):
        eval_node(buf, k, b_a, b_s, b_m, b_no, mu, want_jac)


@ti.func
def _pattern(buf: ti.template(), sb: ti.template(), ix: ti.template()):
    """EVAL: the slack/taut pattern of the elements against the factorized matrix's
    (H_NDIFF, H_SWITCHED)."""
    E = ix[ti.static(IX['E'])]
    b_eo = ix[ti.static(IX['b_eo'])]
    x_taut = ix[ti.static(IX['x_taut'])]
    x_lutaut = ix[ti.static(IX['x_lutaut'])]
    x_swtaut = ix[ti.static(IX['x_swtaut'])]
    ndiff = 0
    for e in range(E):
        t = 0.0
        if buf[b_eo + E_OUT * e + E_TEN] > 0.0:
            t = 1.0
        sb[x_taut + e] = t
        if t != sb[x_lutaut + e]:
            ndiff += 1
    if sb[H_FRESH] != 0.0:     # the caller writes the new matrix's pattern to lu_taut
        sb[H_SWITCHED] = 0.0
    elif ndiff > 0:
        sb[H_SWITCHED] = 1.0
        for e in range(E):
            sb[x_swtaut + e] = sb[x_taut + e]
    sb[H_NDIFF] = ndiff * 1.0


@ti.func
def _support(buf: ti.template(), sb: ti.template(), ix: ti.template()):
    """EVAL: the support constraints at the iterate (SupportConstraints.evaluate): their
    values c3, the Jacobian G's values and the multipliers' Hessian H."""
    N = ix[ti.static(IX['N'])]
    nd = ix[ti.static(IX['nd'])]
    nl = ix[ti.static(IX['nl'])]
    x_mult = ix[ti.static(IX['x_mult'])]
    x_c3 = ix[ti.static(IX['x_c3'])]
    x_gv = ix[ti.static(IX['x_gv'])]
    x_hv = ix[ti.static(IX['x_hv'])]
    x_D = ix[ti.static(IX['x_D'])]
    x_w2 = ix[ti.static(IX['x_w2'])]
    x_1w2 = ix[ti.static(IX['x_1w2'])]
    t_dj = ix[ti.static(IX['t_dj'])]
    t_dk = ix[ti.static(IX['t_dk'])]
    t_lj = ix[ti.static(IX['t_lj'])]
    t_la = ix[ti.static(IX['t_la'])]
    t_lb = ix[ti.static(IX['t_lb'])]
    for r in range(nd):
        j = ix[t_dj + r]
        k = ix[t_dk + r]
        D = sb[x_D + r]
        dX = vec3(buf[4 * j] - buf[4 * k], buf[4 * j + 1] - buf[4 * k + 1], buf[4 * j + 2] - buf[4 * k + 2])
        sb[x_c3 + r] = (D * D - _square_add(dX[2], _square_add(dX[1], dX[0] * dX[0]))) / (2 * D)
        g = dX / D
        for i in ti.static(range(3)):
            sb[x_gv + 6 * r + 2 * i] = -g[i]
            sb[x_gv + 6 * r + 2 * i + 1] = g[i]
        lam = sb[x_mult + N + r] / D
        for i in ti.static(range(12)):
            if ti.static(i < 3 or i >= 9):
                sb[x_hv + 12 * r + i] = -lam
            else:
                sb[x_hv + 12 * r + i] = lam
    for r in range(nl):
        j = ix[t_lj + r]
        a = ix[t_la + r]
        b = ix[t_lb + r]
        w1 = sb[x_1w2 + r]
        w2 = sb[x_w2 + r]
        for i in ti.static(range(3)):
            sb[x_c3 + nd + 3 * r + i] = buf[4 * j + i] - w1 * buf[4 * a + i] - w2 * buf[4 * b + i]


@ti.func
def _residual(buf: ti.template(), sb: ti.template(), ix: ti.template()):
    """EVAL: the Newton residual (NewtonSystem.assemble), negated for the solve, with a
    reel's stored material's rows (reel.reel_residual)."""
    N = ix[ti.static(IX['N'])]
    n3 = ix[ti.static(IX['n3'])]
    nr = ix[ti.static(IX['nr'])]
    b_v = ix[ti.static(IX['b_v'])]
    b_no = ix[ti.static(IX['b_no'])]
    x_mult = ix[ti.static(IX['x_mult'])]
    x_pt = ix[ti.static(IX['x_pt'])]
    x_nres = ix[ti.static(IX['x_nres'])]
    x_c3 = ix[ti.static(IX['x_c3'])]
    x_gv = ix[ti.static(IX['x_gv'])]
    x_reel = ix[ti.static(IX['x_reel'])]
    t_rptr = ix[ti.static(IX['t_rptr'])]
    t_ridx = ix[ti.static(IX['t_ridx'])]
    t_gptr = ix[ti.static(IX['t_gptr'])]
    t_gidx = ix[ti.static(IX['t_gidx'])]
    t_grow = ix[ti.static(IX['t_grow'])]
    t_reel = ix[ti.static(IX['t_reel'])]
    mu = sb[H_MU]
    h2 = sb[H_H2]
    for d in range(4 * N):
        s = 0.0
        for k in range(ix[t_rptr + d], ix[t_rptr + d + 1]):
            s += buf[ix[t_ridx + k]]
        node = d // 4
        c = d % 4
        if c < 3:
            s += buf[b_no + N_OUT * node + N_RES + c]
        s *= h2
        if c == 3:
            s += sb[x_mult + node]
        if n3 > 0:
            gs = 0.0
            for k in range(ix[t_gptr + d], ix[t_gptr + d + 1]):
                kk = ix[t_gidx + k]
                gs += sb[x_gv + kk] * sb[x_mult + N + ix[t_grow + kk]]
            s += gs
        sb[x_nres + d] = -s
    # the stored material's rows of a reel's end node (reel.reel_residual)
    for r in range(nr):
        k = ix[t_reel + r]
        sl = sb[x_reel + 3 * r + 1]
        V = vec3(buf[b_v + 4 * k], buf[b_v + 4 * k + 1], buf[b_v + 4 * k + 2])
        X = vec3(buf[4 * k], buf[4 * k + 1], buf[4 * k + 2])
        pd = buf[b_v + 4 * k + 3]
        for i in ti.static(range(3)):
            sb[x_nres + 4 * k + i] -= h2 * (sl * pd * V[i])
        sb[x_nres + 4 * k + 3] -= h2 * (sl * (-mu / X.norm() - 0.5 * dot3(V, V)))
    for i in range(N):
        sb[x_nres + 4 * N + i] = -(buf[4 * i + 3] - sb[x_pt + i])
    for r in range(n3):
        sb[x_nres + 5 * N + r] = -sb[x_c3 + r]


@ti.func
def _matrix(buf: ti.template(), sb: ti.template(), ix: ti.template()):
    """EVAL with the Jacobian: the value list of NewtonSystem.assemble, then each CSC
    value of the Newton matrix summed over it."""
    N = ix[ti.static(IX['N'])]
    E = ix[ti.static(IX['E'])]
    nnz = ix[ti.static(IX['nnz'])]
    ng = ix[ti.static(IX['ng'])]
    nh = ix[ti.static(IX['nh'])]
    b_eo = ix[ti.static(IX['b_eo'])]
    b_no = ix[ti.static(IX['b_no'])]
    x_data = ix[ti.static(IX['x_data'])]
    x_vals = ix[ti.static(IX['x_vals'])]
    x_gv = ix[ti.static(IX['x_gv'])]
    x_hv = ix[ti.static(IX['x_hv'])]
    t_cptr = ix[ti.static(IX['t_cptr'])]
    t_cidx = ix[ti.static(IX['t_cidx'])]
    h2 = sb[H_H2]
    a0 = 64 * E
    b0 = a0 + 9 * N
    for e in range(E):
        for i in range(64):
            sb[x_vals + 64 * e + i] = buf[b_eo + E_OUT * e + E_JAC + i] * h2
    for k in range(N):
        for i in range(9):
            sb[x_vals + a0 + 9 * k + i] = buf[b_no + N_OUT * k + N_JAC + i] * h2
    for i in range(2 * N):
        sb[x_vals + b0 + i] = 1.0
    c0 = b0 + 2 * N
    for i in range(ng):
        sb[x_vals + c0 + i] = sb[x_gv + i]
        sb[x_vals + c0 + ng + i] = sb[x_gv + i]
    for i in range(nh):
        sb[x_vals + c0 + 2 * ng + i] = sb[x_hv + i]
    for jj in range(nnz):
        s = 0.0
        for k in range(ix[t_cptr + jj], ix[t_cptr + jj + 1]):
            s += sb[x_vals + ix[t_cidx + k]]
        sb[x_data + jj] = s


def _make_kernel(serial: bool):
    """The kernel, its element and node loops run in parallel unless ``serial``: a
    dispatch over the phases of a launch (the module docstring)."""
    @ti.kernel
    def kernel(buf: _nd1, sb: _nd1, ix: _ni1):
        ti.loop_config(serialize=True)
        for _once in range(1):
            _head(buf, sb, ix)
        _elements(buf, sb, ix, serial)
        post = ti.cast(sb[H_DOEVAL], ti.i32)        # the rest of EVAL (not for ELEMENTS)
        if ti.cast(sb[H_MODE], ti.i32) == ELEMENTS:
            post = 0
        ti.loop_config(serialize=True)
        for _once in range(post):
            _pattern(buf, sb, ix)
            _support(buf, sb, ix)
            _residual(buf, sb, ix)
            if sb[H_FRESH] != 0.0:
                _matrix(buf, sb, ix)

    return kernel


_KERNEL: dict[bool, object] = {}


def _kernel_variant(serial: bool):
    if serial not in _KERNEL:
        _KERNEL[serial] = _make_kernel(serial)
    return _KERNEL[serial]
