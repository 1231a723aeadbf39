"""One implicit time step of the constrained PSE equations on arrays: the predictor,
Newton on the increment, the reuse of the factorized Newton matrix and the velocity
jump at a climber kink.

A step from t_n to t_{n+1} = t_n + h solves, for z = [q_{n+1}, h^2 lambda],

    h^2 [M(q) a + F_p(q, v) - F_e(q, v) - F_g(q)] + C_q^T (h^2 lambda) = 0,   C(q, t_{n+1}) = 0,

with v = (cv / h) (q - Q) + V and a = (ca / h) (v - W) + A (:mod:`.integrators`).
Newton iterates on the increment q - Q (see :meth:`Stepper.solve`) and converges when
the largest update of any position or material coordinate is at most ``tol`` (m).

:class:`Stepper` knows a mesh, its element evaluator, support constraints and Newton
system, and the prescribed material coordinates it is handed per step.  The arithmetic
between the sparse solves is the step kernel's (:mod:`.step_kernel`), whose buffer holds
the state arrays; what carries over from step to step is given and taken as one
:class:`StepState` (:attr:`Stepper.state`: picklable, a copy; a rollback restores it).
Units SI (m, s, kg, N).
"""
from __future__ import annotations

import math
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import scipy.sparse.linalg as spla

from .blocks import BlockNewton
from .integrators import form_coefficients, tangent_scales
from .reel import reel_residual
from .step_kernel import (EVAL_POINT, H_CONTACT, H_FRESH, H_H2, H_HASBP, H_MODE, H_NDIFF, H_NEXT, H_POWER, H_PRESTARTED,
                          H_SA, H_STATUS, H_SV, H_SWDONE, H_UPD, ST_CONVERGED, ST_NONFINITE, START, UPDATE,
                          StepKernel)


class NewtonFailure(RuntimeError):
    """A step's Newton iteration did not converge (the state is unchanged)."""


class LUPoint(NamedTuple):
    """Where the factorized Newton matrix in use was formed: enough to form it again."""
    key: tuple            # (h, cv, ca)
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    mult: np.ndarray
    p_target: np.ndarray
    taut: bytes           # slack/taut pattern of the elements (tension > 0) it last served


class March(NamedTuple):
    """A run of steps for :meth:`Stepper.march`: step j is ``hs[j]`` seconds to the
    material coordinates ``ps[j]`` (N,), m."""
    hs: Sequence[float]                  # s
    ps: Sequence[np.ndarray]             # m
    contact: Callable | None = None      # contact(separations, gaps): the check of a step's start state
    check_first: bool = True             # check the first step's start state
    unchecked: Collection[int] = ()      # the steps whose start state is not checked (``after`` did)
    following: tuple | None = None       # (h_next, p_next): the step the caller expects after the run
    after: Callable[[], bool] | None = None   # asked after each step whether the run goes on
    at: Collection[int] | None = None    # ask ``after`` after these steps only (None: after each)


@dataclass
class StepState:
    """Everything of the integrator that carries from one step to the next.

    q, v, acc: positions, velocities, accelerations (N, 4) [X, Y, Z, p] (m, m/s, m/s^2);
    acc_b, acc_b_prev: generalized-alpha pseudo-accelerations of this and the last step
    (acc_b_prev None: none yet, the predictor falls back to Taylor); q_prev, v_prev,
    h_prev: the step before (BDF2); depth: steps since the last restart; mult: the
    multipliers h^2 lambda (N s^2) of the last step; climber_work (J) and power (W) of
    the drives (climbers and reels); lu_point, lu_age: where the factorized Newton matrix
    in use was formed and how many steps it has served (so a restored state refactorizes
    it bit for bit).
    """
    t: float = 0.0
    q: np.ndarray | None = None
    v: np.ndarray | None = None
    acc: np.ndarray | None = None
    acc_b: np.ndarray | None = None
    acc_b_prev: np.ndarray | None = None
    q_prev: np.ndarray | None = None
    v_prev: np.ndarray | None = None
    h_prev: float = 0.0
    depth: int = 0
    mult: np.ndarray | None = None
    climber_work: float = 0.0
    power: float = 0.0
    lu_point: LUPoint | None = None
    lu_age: int = 0

    def copy(self) -> "StepState":
        """A deep copy (arrays copied; acc_b sharing acc's array stays shared)."""
        import copy
        return copy.deepcopy(self)



def _state_array(name: str) -> property:
    """An array of the step state: a view of the step kernel's buffer while bound, a plain
    array in between (a remeshing sets the arrays of the new mesh before rebinding)."""

    def get(self):
        k = self._k
        if name == "acc_b_prev" and not self.has_b_prev:
            return None
        return k.views[name] if k is not None else self._arrays.get(name)

    def put(self, value):
        self._next = None                # the state changes: a started next step is void
        if name == "acc_b_prev":
            self.has_b_prev = value is not None
            if value is None:
                return
        value = np.asarray(value, dtype=float)
        k = self._k
        if k is not None and k.views[name].shape == value.shape:
            k.views[name][...] = value
            return
        self._unbind()
        self._arrays[name] = value.copy()

    return property(get, put, doc=f"StepState.{name}")


class Stepper:
    """Steps of one integrator on one mesh; the state it advances is its attributes t, q,
    v, acc, ... (those of :class:`StepState`; :attr:`state` gives and takes them as one).

    ``timer``: None, or an object with ``enter(category)`` / ``exit(category)`` called
    around the parts of a step (categories ``step``, ``kernel``, ``assembly``,
    ``factorize``, ``solve``, ``contact``, ``velocity_jump``; they nest: ``kernel``
    inside ``step``), for profiles; None costs nothing.
    """

    # A factorization is reused for at most this many steps: with the slack/taut pattern
    # unchanged the matrix drifts only with the slow libration and the orbit's rotation
    # (~1e-4 relative per step at dt = 0.5 s), and an accepted update of at most the
    # tolerance is then off by that fraction of it.  A slack/taut switch changes it more
    # (an element's EA/l, against the lumped masses' M/h^2 that dominate at the preset
    # steps); there the matrix is kept only if the next update shows the iteration still
    # contracting (by 4x), else it is refreshed.  That saves about three quarters of
    # case J's factorizations for a few per cent more Newton iterations.
    LU_MAX_AGE = 32

    q = _state_array("q")
    v = _state_array("v")
    acc = _state_array("acc")
    acc_b = _state_array("acc_b")
    acc_b_prev = _state_array("acc_b_prev")
    q_prev = _state_array("q_prev")
    v_prev = _state_array("v_prev")
    mult = _state_array("mult")
    _SCALARS = ("t", "h_prev", "depth", "climber_work", "power", "lu_point", "lu_age")

    def __init__(self, integrator: str, tol: float, max_iter: int, stats: dict | None = None):
        self.integrator = integrator
        self.tol = tol                    # m, largest accepted Newton update
        self.max_iter = max_iter
        self.stats = {} if stats is None else stats
        self.timer = None
        # None, or the Newton decisions of each block of a block-diagonal system (the
        # members of a batch, stacked): set after bind, :mod:`.blocks`
        self.blocks: BlockNewton | None = None
        self.mesh = self.support = self.ev = self.newton = None
        self.reels = ()
        self._k: StepKernel | None = None
        self._arrays: dict[str, np.ndarray] = {}
        self._has_b_prev = False
        self._lu = None
        self._form = None                # (h, h_prev, depth class) of the formula in the header
        self._coef_form = None           # and of the one computed last (_key, _header)
        self._next = None                # (h, p_target) of the next step started by the last launch
        self._ahead = None               # (t, p_target) of the step announced as following by the last call
        self.state = StepState()

    # ----- the state -----------------------------------------------------------
    @property
    def started(self) -> bool:
        """Whether the last launch also started the step announced as ``following`` (its
        START and the contact geometry of the current state are in the kernel's buffers)."""
        return self._next is not None

    def ahead(self, t: float) -> np.ndarray | None:
        """The material coordinates (N,) the last call of :meth:`step` or :meth:`march`
        was given for the step to follow it (``following``), where that step ends at t (s)
        and the call made all its steps; else None.  A caller that hands this same array
        back lets the step begin with the launch the last one started (:attr:`started`)."""
        a = self._ahead
        return a[1] if a is not None and a[0] == t else None

    def forget_ahead(self) -> None:
        """Forget the material coordinates announced for the next step: what the caller
        prescribes (its drives) changed, so :meth:`ahead` has none, and a step started
        with the old ones is not taken (the caller hands another array)."""
        self._ahead = None

    @property
    def has_b_prev(self) -> bool:
        return bool(self._k.hdr[H_HASBP]) if self._k is not None else self._has_b_prev

    @has_b_prev.setter
    def has_b_prev(self, flag: bool) -> None:
        self._next = None
        self._has_b_prev = bool(flag)
        if self._k is not None:
            self._k.hdr[H_HASBP] = float(flag)

    @property
    def state(self) -> StepState:
        """A copy of the step state (picklable; arrays copied)."""
        arrays = {}
        for name in StepKernel.STATE:
            a = getattr(self, name)
            arrays[name] = None if a is None else a.copy()
        return StepState(**arrays, **{k: getattr(self, k) for k in self._SCALARS})

    @state.setter
    def state(self, st: StepState) -> None:
        self._next = None
        for k in self._SCALARS:
            setattr(self, k, getattr(st, k))
        for name in StepKernel.STATE:
            a = getattr(st, name)
            if a is not None or name == "acc_b_prev":
                setattr(self, name, a)
        self._lu = None                  # formed again from lu_point when needed

    def _unbind(self) -> None:
        """Keep the state in plain arrays until the next bind (the mesh is changing)."""
        self._next = None
        if self._k is None:
            return
        self._has_b_prev = self.has_b_prev
        self._arrays = {name: a.copy() for name, a in self._k.views.items()}
        self._k = None
        self._lu = None

    def bind(self, mesh, support, ev, newton, reels=(), blocks: int = 0) -> None:
        """Work on this mesh (its support constraints, element evaluator and Newton
        system) from now on; the state arrays that fit it are kept, the factorized matrix
        is formed again from its point.  ``reels``: the :class:`.reel.Reel` of each
        reeling end (their end nodes' mass follows p, :mod:`.reel`); ``blocks``: 0, or the
        mesh is that many copies of one layout (:mod:`.blocks`, whose drive power the kernel
        then gives block by block)."""
        self._unbind()
        self.mesh, self.support, self.ev, self.newton = mesh, support, ev, newton
        self.reels = tuple(reels)
        self._ahead = None
        self._k = k = StepKernel(mesh, support, ev, newton, [r.coefficients(mesh) for r in self.reels], blocks)
        for name, a in self._arrays.items():
            if a is not None and a.shape == k.views[name].shape:
                k.views[name][...] = a
        k.hdr[H_HASBP] = float(self._has_b_prev)
        self._arrays = {}
        self._lu = None
        self._form = None                # the header's formula is written at the next step

    def forget_lu(self) -> None:
        """Drop the factorized matrix and its point (another mesh: another matrix)."""
        self._next = None
        self._lu = None
        self.lu_point = None

    def _factorize(self, A):
        """SuperLU of the Newton matrix ``A`` (CSC), or the blocks' of a stacked one
        (:meth:`.blocks.BlockNewton.factorize`, of its values)."""
        return spla.splu(A) if self.blocks is None else self.blocks.factorize(A.data)

    # ----- timed parts ---------------------------------------------------------
    def _timed(self, category: str, fn, *args, **kwargs):
        """``fn(*args, **kwargs)``, inside ``timer.enter/exit(category)`` when there is a timer."""
        tm = self.timer
        if tm is None:
            return fn(*args, **kwargs)
        tm.enter(category)
        try:
            return fn(*args, **kwargs)
        finally:
            tm.exit(category)

    # ----- a step ------------------------------------------------------------
    def step(self, h: float, p_target: np.ndarray, contact=None, following=None) -> int:
        """Advance by h seconds to the material coordinates ``p_target`` (N,) at t + h.

        Returns the Newton iteration count; raises NewtonFailure with the state
        unchanged.  ``contact``: None, or ``contact(separations, gaps)`` called with the
        contact geometry of the state this step starts from, computed by the step's first
        kernel launch (it may raise to abandon the step).  ``following``: None, or
        ``(h_next, p_next)``, the step the caller expects to take next (its size and
        material coordinates): where it has this step's formula and matrix, the launch
        that ends this step also starts that one, and a next call ``step(h_next, p_next)``
        with the same array object (and no change of the state in between) begins with
        its first solve; any other call starts afresh.

        Newton is for the implicit equations of the step (:func:`.integrators.implicit_form`),
        from the predictor (:func:`.integrators.predictor`), on the increment q_{n+1} - Q,
        not on the ~4e7 m inertial position: the velocity and acceleration follow from it
        without the position's rounding (whose spacing, 7.5e-9 m, would quantize the
        h^2-sized part of the increment that carries the acceleration: 1e-4 of it at dt =
        0.125 s, all of it below dt ~ 0.001 s).  The positions the kernel sees are Q + dq,
        rounded.  The iteration converges when the largest update of a position or
        material coordinate is at most ``tol``; after a slack/taut switch of an element
        under a reused matrix only once the iteration has also shown that it contracts
        (by 4x).  The factorized Newton matrix is reused across steps of the same size
        (:meth:`reusable_lu`) and refreshed when the convergence slows, so most
        iterations need the residual alone.  The point it was formed at is part of the
        state, so a step depends on the state only (FMU rollbacks redo it bit for bit).

        The arithmetic between the solves is the step kernel's (:mod:`.step_kernel`):
        one launch before the first solve and one after each.
        """
        return self.march(March((h,), (p_target,), contact, following=following))

    def march(self, run: March) -> int:
        """The steps of ``run`` (:class:`March`), one after the other: step j is
        ``step(hs[j], ps[j], contact, (hs[j + 1], ps[j + 1]))``, the last one's
        ``following`` is the run's.  Returns the last step's Newton iteration count.  The
        steps are those of :meth:`step`, bit for bit; a run of them saves the per-call work
        of the caller and of this method, which is a good part of a step of the paper's
        small meshes.  A NewtonFailure leaves the state of the last good step (``t`` tells
        which step failed); an exception of ``contact`` that of the step before.
        """
        hs, ps, contact, check_first, unchecked, following, after, at = run
        tm = self.timer
        if tm is not None:
            tm.enter("step")
        self._ahead = None
        try:
            k = self._k
            hdr = k.hdr
            stats = self.stats
            blocks = self.blocks
            check_any = contact is not None and self.ev.n_tethers > 0
            # without a timer, the launch and the solve are called directly
            launch = k.launch if tm is None else (lambda: self._timed("kernel", k.launch))
            item, dz, nres, p_next, contact_result = hdr.item, k.dz, k.nres, k.p_target_next, self.ev.contact_result
            iterations, max_age = range(1, self.max_iter + 1), self.LU_MAX_AGE
            n = len(hs)
            it = 0
            for j in range(n):
                h, p_target = hs[j], ps[j]
                nxt = (hs[j + 1], ps[j + 1]) if j + 1 < n else following
                check = check_any and (check_first or j > 0) and j not in unchecked
                t1 = self.t + h
                # the step's formula: the same for every step of a run at constant dt
                form = (h, self.h_prev, min(self.depth, 2))
                if form != self._coef_form:
                    code, cv, ca, coef = form_coefficients(self.integrator, h, self.h_prev, self.depth)
                    sv, sa = tangent_scales(h, cv, ca)
                    self._coef_form = form
                    self._key = (h, cv, ca)
                    self._header = (START, code, h, sv, sa, ca / h, h * h, _mult_scale(h, self.h_prev),
                                    self.tol) + coef
                key = self._key
                point = self.lu_point
                if blocks is not None:      # each block keeps its part of the matrix, or not
                    if blocks.start(point is not None and _same_key(point.key, key), max_age):
                        lu = None
                    else:
                        lu = self._lu
                        if lu is None:      # the blocks' parts carried into a new stack
                            lu = self._lu = self._timed("factorize", blocks.factorize, blocks.values)
                    self.lu_age = blocks.oldest
                elif (point is not None and point.key is key and self._lu is not None
                        and self.lu_age < max_age):   # the common case of reusable_lu
                    self.lu_age += 1
                    lu = self._lu
                else:
                    lu = self.reusable_lu(key)   # (its refactorization writes the header)
                fresh = lu is None
                started, self._next = self._next, None
                if (started is None or fresh or form != self._form or started[0] != h
                        or started[1] is not p_target):
                    if form != self._form:
                        hdr[:H_CONTACT] = self._header
                        self._form = form
                    hdr[H_MODE] = START
                    hdr[H_CONTACT:H_HASBP] = (1.0 if check else 0.0, 1.0 if fresh else 0.0, 0.0, math.inf)
                    k.p_target[:] = p_target
                    launch()
                if blocks is not None:
                    blocks.pattern(k.taut, k.lu_taut, hdr[H_NDIFF])
                # the next step is started with this one's end where it has the same formula
                # (same h, h_prev and depth class) and will reuse this matrix (one younger
                # than LU_MAX_AGE, or the one a refactorization below makes)
                same_form = nxt is not None and nxt[0] == h and form[1] == h and form[2] == 2
                if same_form:
                    p_next[:] = nxt[1]
                hdr[H_NEXT] = 1.0 if same_form and self.lu_age < max_age else 0.0
                if check:
                    if tm is None:
                        contact(*contact_result())
                    else:
                        self._timed("contact", lambda: contact(*contact_result()))
                for it in iterations:
                    if fresh:
                        if blocks is not None:
                            blocks.factorizing(k.data)
                        try:
                            lu = self._timed("factorize", self._factorize, k.matrix)
                        except RuntimeError as exc:  # singular factor
                            raise NewtonFailure(f"singular Newton matrix at t = {t1:.6g} s: {exc}") from None
                        stats["factorizations"] += 1
                        self._lu = lu
                        ev = self.ev
                        if blocks is None:
                            k.lu_taut[:] = k.taut
                            self.lu_age = 0
                        else:
                            blocks.factorized(k.data, k.taut, k.lu_taut)
                            self.lu_age = blocks.oldest
                        self.lu_point = LUPoint(key, ev.q_in.copy(), ev.v_in.copy(), ev.a_in.copy(),
                                                k.mult_it.copy(), p_target, (k.lu_taut > 0.5).tobytes())
                        if same_form and self.lu_age < max_age:
                            hdr[H_NEXT] = 1.0
                    dz[:] = lu.solve(nres) if tm is None else self._timed("solve", lu.solve, nres)
                    if blocks is not None:
                        blocks.update(dz, hdr)
                    hdr[H_MODE] = UPDATE
                    launch()
                    status = item(H_STATUS)
                    if status == ST_CONVERGED:
                        break
                    if status == ST_NONFINITE:
                        self._lu = self.lu_point = None
                        raise NewtonFailure(f"non-finite Newton update at t = {t1:.6g} s")
                    fresh = item(H_FRESH) != 0.0
                    if blocks is not None:
                        blocks.pattern(k.taut, k.lu_taut, hdr[H_NDIFF])
                else:
                    self._lu = self.lu_point = None
                    raise NewtonFailure(f"Newton did not converge in {self.max_iter} iterations at t = {t1:.6g} s "
                                        f"(last update {hdr[H_UPD]:.3g} m, tolerance {self.tol:.3g} m)")
                if blocks is not None:
                    blocks.end_step(k.lu_taut)
                if item(H_SWDONE) != 0.0:  # the old matrix served the new pattern: the kernel compares with that
                    self.lu_point = self.lu_point._replace(taut=(k.lu_taut > 0.5).tobytes())
                    stats["lu_kept_at_switch"] += 1
                if item(H_PRESTARTED) != 0.0:
                    self._next = nxt
                # drive power -lambda_c pdot_c (the kernel's); trapezoidal except across a
                # kink, where the impulsive start makes the power at t_n meaningless
                power = item(H_POWER)
                if blocks is not None:
                    blocks.step_power(h, self.depth, k.block_power)
                self.climber_work += h * (0.5 * (power + self.power) if self.depth >= 1 else power)
                self.power = power
                self.h_prev = h
                self.depth += 1
                self.t = t1
                stats["steps"] += 1
                stats["newton_iterations"] += it
                if after is not None and (at is None or j in at) and not after():
                    break
            else:
                if following is not None:
                    self._ahead = (self.t + following[0], following[1])
            return it
        finally:
            if tm is not None:
                tm.exit("step")

    def reusable_lu(self, key):
        """The factorized Newton matrix of an earlier step, if it may serve a step with
        ``key`` = (h, cv, ca): same step and formula (to 1e-9), younger than LU_MAX_AGE steps.
        Refactorized from its stored point after a state restore (same matrix, bit for bit).
        """
        point = self.lu_point
        # equal up to round-off: an output interval that is not a multiple of dt in binary
        # (10 s / (2/3 s)) gives steps that differ in the last bits
        if point is None or self.lu_age >= self.LU_MAX_AGE or not _same_key(point.key, key):
            return None
        if self._lu is None:
            h, cv, ca = point.key
            k, ev = self._k, self.ev
            ev.q_in[:] = point.q
            ev.v_in[:] = point.v
            ev.a_in[:] = point.a
            k.mult_it[:] = point.mult
            k.p_target[:] = point.p_target
            sv, sa = tangent_scales(h, cv, ca)
            k.hdr[[H_MODE, H_SV, H_SA, H_H2]] = (EVAL_POINT, sv, sa, h * h)
            self._form = None                # the step's own scales are written again
            self._timed("kernel", k.launch)
            self._lu = self._timed("factorize", spla.splu, k.matrix)
            k.lu_taut[:] = np.frombuffer(point.taut, dtype=bool)
        self.lu_age += 1
        return self._lu

    # ----- a kink of the prescribed motion ------------------------------------
    def velocity_jump(self, p_target: np.ndarray, rates: np.ndarray, h_next: float) -> float:
        """Apply a kink of the prescribed material coordinates at the current time as an
        impulse; returns the drive's work in the jump, T+ - T- (J).

        ``p_target``: the material coordinates now (N,), m; ``rates``: their rates just
        after the kink (N,; zero for the nodes that are not prescribed), m/s; ``h_next``:
        the first step after it, s (sizes the multipliers' h^2 scaling).

        The nodal velocities jump so that the generalized momentum M(q) v changes only by
        constraint impulses: M v+ + B^T Lambda = M v-, B v+ = (new rates, 0 for C3).  Then
        the consistent acceleration (M a + B^T lambda = -r(q, v+, 0), the constraints at
        acceleration level) gives the predictor, the multipliers and the drive power at
        t+, and the integrator restarts (depth 0; generalized-alpha from b = a).
        """
        tm = self.timer
        if tm is not None:
            tm.enter("velocity_jump")
        try:
            st = self
            N = self.mesh.n_nodes
            zero = np.zeros_like(st.q)
            no_mult = np.zeros(self.newton.n - 4 * N)
            k = self._k
            for node, m0, slope, p0 in k.reels:       # the reels' satellites hold m(p) now
                self.ev.buf[k.b_m + node] = m0 + slope * (p_target[node] - p0)
            self._timed("kernel", self.ev.evaluate, st.q, st.v, zero, sq=0.0, sv=0.0, sa=1.0)  # Jacobian blocks = M
            _res, J = self._timed("assembly", self.newton.assemble, self.ev, st.q, no_mult, p_target, 1.0)
            lu = self._timed("factorize", self._factorize, J.tocsc())
            M = J[:4 * N, :4 * N]
            v0 = st.v.ravel()
            v1 = self._timed("solve", lu.solve, np.concatenate([M @ v0, rates, np.zeros(self.support.n)]))[:4 * N]
            dT = 0.5 * (v1 @ (M @ v1) - v0 @ (M @ v0))
            if self.blocks is not None:
                self.blocks.kink_work(M, v0, v1)   # (v0 is the state's: the jump overwrites it below)
            st.v = v1.reshape(N, 4)
            self._timed("kernel", self.ev.evaluate, st.q, st.v, zero, jacobian=False)
            r0, _J = self._timed("assembly", self.newton.assemble, self.ev, st.q, no_mult, p_target, 1.0)
            if self.reels:
                r0[:4 * N] += reel_residual(self.reels, self.mesh, st.q, st.v, self.ev.mu).ravel()
            rhs = np.concatenate([-r0[:4 * N], np.zeros(N), self.support.acceleration_rhs(st.v[:, :3])])
            sol = self._timed("solve", lu.solve, rhs)
            acc = sol[:4 * N].reshape(N, 4)
            lam = sol[4 * N:]                    # multipliers of C1, C2, C3 just after the kink, N
            cn = np.concatenate([self.mesh.climber_node, [r[0] for r in k.reels]]).astype(int)
            st.power = -float(lam[cn] @ st.v[cn, 3])
            if self.blocks is not None:
                self.blocks.kink_power(lam, v1)
            st.mult = h_next * h_next * lam
            st.acc = acc
            st.acc_b = acc                       # generalized-alpha starts with b = a
            st.acc_b_prev = None
            st.h_prev = h_next
            st.q_prev, st.v_prev = st.q.copy(), st.v.copy()  # unused until depth 2; sized
            st.depth = 0
            return dT
        finally:
            if tm is not None:
                tm.exit("velocity_jump")


def _same_key(key0, key) -> bool:
    """Two steps' (h, cv, ca) equal to 1e-9: one factorized matrix serves both."""
    (h0, cv0, ca0), (h, cv, ca) = key0, key
    return not (abs(h - h0) > 1e-9 * h or abs(cv - cv0) > 1e-9 * abs(cv) or abs(ca - ca0) > 1e-9 * abs(ca))


def _mult_scale(h: float, h_prev: float) -> float:
    """(h / h_prev)^2, which scales the last step's h^2 lambda to Newton's first guess of
    the multipliers of a step of h.  After a step far shorter than h (a restart at dt /
    RAMP with an absurd dt, later corrected), h_prev^2 lambda has underflowed and the
    square would overflow: the guess is then zero (the scale 0), which Newton corrects."""
    r = h / h_prev
    if not r < 1e150:
        return 0.0
    return r ** 2
