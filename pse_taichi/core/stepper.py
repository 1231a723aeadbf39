"""One implicit time step of the constrained PSE equations on arrays: the predictor,
Newton on the increment, the reuse of the factorized Newton matrix and the velocity
jump at a climber kink.

A step from t_n to t_{n+1} = t_n + h solves, for z = [q_{n+1}, h^2 lambda],

    h^2 [M(q) a + F_p(q, v) - F_e(q, v) - F_g(q)] + C_q^T (h^2 lambda) = 0,   C(q, t_{n+1}) = 0,

with v = (cv / h) (q - Q) + V and a = (ca / h) (v - W) + A (:mod:`.integrators`).
Newton iterates on the increment q - Q (see :meth:`Stepper.solve`) and converges when
the largest update of any position or material coordinate is at most ``tol`` (m).

:class:`Stepper` knows a mesh, its element evaluator, support constraints and Newton
system, and the prescribed material coordinates it is handed per step; what carries over
from step to step is one :class:`StepState` (picklable; :meth:`StepState.copy` is the
deep copy a rollback keeps).  Units SI (m, s, kg, N).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import scipy.sparse.linalg as spla

from .integrators import implicit_form, predictor, pseudo_acceleration, tangent_scales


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


@dataclass
class StepState:
    """Everything of the integrator that carries from one step to the next.

    q, v, acc: positions, velocities, accelerations (N, 4) [X, Y, Z, p] (m, m/s, m/s^2);
    acc_b, acc_b_prev: generalized-alpha pseudo-accelerations of this and the last step
    (acc_b_prev None: none yet, the predictor falls back to Taylor); q_prev, v_prev,
    h_prev: the step before (BDF2); depth: steps since the last restart; mult: the
    multipliers h^2 lambda (N s^2) of the last step; climber_work (J) and power (W) of
    the drives; lu_point, lu_age: where the factorized Newton matrix in use was formed
    and how many steps it has served (so a restored state refactorizes it bit for bit).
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



class Stepper:
    """Steps of one integrator on one mesh; ``state`` is the :class:`StepState` it advances.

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
    # contracting (by 4x), else it is refreshed.  Case J: 1053 -> 274 factorizations over
    # 4000 s at 3 % more iterations.
    LU_MAX_AGE = 32

    def __init__(self, integrator: str, tol: float, max_iter: int, stats: dict | None = None):
        self.integrator = integrator
        self.tol = tol                    # m, largest accepted Newton update
        self.max_iter = max_iter
        self.state = StepState()
        self.stats = {} if stats is None else stats
        self.timer = None
        self.mesh = self.support = self.ev = self.newton = None
        self._lu = None

    def bind(self, mesh, support, ev, newton) -> None:
        """Work on this mesh (its support constraints, element evaluator and Newton
        system) from now on; the factorized matrix is formed again from its point."""
        self.mesh, self.support, self.ev, self.newton = mesh, support, ev, newton
        self._lu = None

    def forget_lu(self) -> None:
        """Drop the factorized matrix and its point (another mesh: another matrix)."""
        self._lu = None
        self.state.lu_point = None

    # ----- a step ------------------------------------------------------------
    def step(self, h: float, p_target: np.ndarray, contact=None) -> int:
        """Advance by h seconds to the material coordinates ``p_target`` (N,) at t + h.

        Returns the Newton iteration count; raises NewtonFailure with the state
        unchanged.  ``contact``: None, or ``contact(separations, gaps)`` called with the
        contact geometry of the state this step starts from, computed by the step's first
        kernel launch (it may raise to abandon the step).
        """
        tm = self.timer
        if tm is not None:
            tm.enter("step")
        try:
            st = self.state
            t1 = st.t + h
            mult = _mult_guess(st.mult, h, st.h_prev)
            form = implicit_form(self.integrator, h, st.h_prev, st.depth, st.q, st.v, st.acc, st.acc_b,
                                 st.q_prev, st.v_prev)
            dq = predictor(self.integrator, h, st.h_prev, st.q, st.v, st.acc, st.acc_b, st.acc_b_prev, form[2])
            q, v, a, mult, its = self.solve(t1, h, form, dq, mult, p_target, contact)
            b = pseudo_acceleration(self.integrator, h, v, form[3])
            h2 = h * h
            # drive power -lambda_c pdot_c; trapezoidal except across a kink, where the
            # impulsive start makes the power at t_n meaningless
            cn = self.mesh.climber_node
            power = -float(np.sum(mult[cn] / h2 * v[cn, 3]))
            st.climber_work += h * (0.5 * (power + st.power) if st.depth >= 1 else power)
            st.power = power
            st.q_prev, st.v_prev = st.q, st.v
            st.q, st.v, st.acc = q, v, a
            st.acc_b_prev = st.acc_b if b is not None else None
            st.acc_b = a if b is None else b
            st.mult = mult
            st.h_prev = h
            st.depth += 1
            st.t = t1
            self.stats["steps"] += 1
            self.stats["newton_iterations"] += its
            return its
        finally:
            if tm is not None:
                tm.exit("step")

    def _evaluate(self, *args, **kwargs):
        tm = self.timer
        if tm is None:
            return self.ev.evaluate(*args, **kwargs)
        tm.enter("kernel")
        try:
            return self.ev.evaluate(*args, **kwargs)
        finally:
            tm.exit("kernel")

    def _assemble(self, *args, **kwargs):
        tm = self.timer
        if tm is None:
            return self.newton.assemble(*args, **kwargs)
        tm.enter("assembly")
        try:
            return self.newton.assemble(*args, **kwargs)
        finally:
            tm.exit("assembly")

    def _factorize(self, J):
        tm = self.timer
        if tm is None:
            return spla.splu(J)
        tm.enter("factorize")
        try:
            return spla.splu(J)
        finally:
            tm.exit("factorize")

    def _lu_solve(self, lu, rhs):
        tm = self.timer
        if tm is None:
            return lu.solve(rhs)
        tm.enter("solve")
        try:
            return lu.solve(rhs)
        finally:
            tm.exit("solve")

    def _contact(self, contact):
        tm = self.timer
        if tm is None:
            return contact(*self.ev.contact_result())
        tm.enter("contact")
        try:
            return contact(*self.ev.contact_result())
        finally:
            tm.exit("contact")

    def solve(self, t1, h, form, dq, mult, p_tgt, contact=None):
        """Newton for the implicit equations of a step ending at t1, from the predictor
        ``dq`` = q_{n+1} - Q (the :func:`implicit_form` of the step, ``form``).

        The unknown is that increment, not the ~4e7 m inertial position: the velocity and
        acceleration follow from it without the position's rounding (whose spacing, 7.5e-9
        m, would quantize the h^2-sized part of the increment that carries the
        acceleration: 1e-4 of it at dt = 0.125 s, all of it below dt ~ 0.001 s).  The
        positions the kernel sees are Q + dq, rounded.

        Returns (q, v, a, mult, iterations); ``dq`` is overwritten.  The factorized Newton
        matrix is reused across steps of the same size (see :meth:`reusable_lu`) and
        refreshed when the convergence slows, so most iterations need the residual alone.
        The point it was formed at is part of the state, so a step still depends on the
        state only (FMU rollbacks redo it bit for bit).
        """
        st = self.state
        N = self.mesh.n_nodes
        cv, ca, Q, V, W, A = form
        dq[:, 3] = p_tgt - Q[:, 3]
        (sv, sa), h2 = tangent_scales(h, cv, ca), h * h
        ka = ca / h
        ns = self.newton
        key = (h, cv, ca)
        lu = self.reusable_lu(key)
        prev = math.inf
        switched = None  # the slack/taut pattern, where it differs from the matrix's
        # the contact check of the state this step starts from rides on the first launch
        check = contact is not None and self.ev.n_tethers > 0
        for it in range(1, self.max_iter + 1):
            q = Q + dq
            v = sv * dq + V
            a = ka * (v - W) + A
            fresh = lu is None
            self._evaluate(q, v, a, sv, sa, jacobian=fresh, contact_q=st.q if check else None)
            if check:
                check = False
                self._contact(contact)
            taut = (self.ev.elem_tension > 0.0).tobytes()
            if not fresh and taut != st.lu_point.taut:
                # an element went slack or taut: the matrix lacks that stiffness jump.
                # It is kept while the iteration still contracts (see below)
                switched = taut
            res, J = self._assemble(self.ev, q, mult, p_tgt, h2, jacobian=fresh)
            if fresh:
                try:
                    lu = self._factorize(J)
                except RuntimeError as exc:  # singular factor
                    raise NewtonFailure(f"singular Newton matrix at t = {t1:.6g} s: {exc}") from None
                self.stats["factorizations"] += 1
                self._lu = lu
                st.lu_point = LUPoint(key, q.copy(), v, a, mult.copy(), p_tgt, taut)
                st.lu_age = 0
                switched = None
            dz = self._lu_solve(lu, -res)
            if not np.isfinite(dz).all():
                self._lu = st.lu_point = None
                raise NewtonFailure(f"non-finite Newton update at t = {t1:.6g} s")
            dq = dq + dz[:4 * N].reshape(N, 4)
            mult = mult + dz[4 * N:]
            upd = np.abs(dz[:4 * N]).max()
            # after a slack/taut switch an update is accepted only once the iteration has
            # shown that it contracts with the old matrix (its update then bounds the error)
            if upd <= self.tol and (switched is None or upd <= 0.25 * prev):
                break
            if not fresh and upd > 0.25 * prev:
                lu = None
            prev = upd
        else:
            self._lu = st.lu_point = None
            raise NewtonFailure(f"Newton did not converge in {self.max_iter} iterations at t = {t1:.6g} s "
                                f"(last update {upd:.3g} m, tolerance {self.tol:.3g} m)")
        if switched is not None:  # the old matrix served the new pattern: compare with that
            st.lu_point = st.lu_point._replace(taut=switched)
            self.stats["lu_kept_at_switch"] += 1
        dq[:, 3] = p_tgt - Q[:, 3]  # C1/C2 are linear: satisfied exactly, not to round-off
        q = Q + dq
        q[:, 3] = p_tgt
        v = sv * dq + V
        a = ka * (v - W) + A
        return q, v, a, mult, it

    def reusable_lu(self, key):
        """The factorized Newton matrix of an earlier step, if it may serve a step with
        ``key`` = (h, cv, ca): same step and formula (to 1e-9), younger than LU_MAX_AGE steps.
        Refactorized from its stored point after a state restore (same matrix, bit for bit).
        """
        st = self.state
        point = st.lu_point
        # equal up to round-off: an output interval that is not a multiple of dt in binary
        # (10 s / (2/3 s)) gives steps that differ in the last bits
        if point is None or st.lu_age >= self.LU_MAX_AGE:
            return None
        (h0, cv0, ca0), (h, cv, ca) = point.key, key
        if abs(h - h0) > 1e-9 * h or abs(cv - cv0) > 1e-9 * abs(cv) or abs(ca - ca0) > 1e-9 * abs(ca):
            return None
        if self._lu is None:
            h, cv, ca = point.key
            self._evaluate(point.q, point.v, point.a, *tangent_scales(h, cv, ca), jacobian=True)
            _res, J = self._assemble(self.ev, point.q, point.mult, point.p_target, h * h)
            self._lu = self._factorize(J)
        st.lu_age += 1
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
            st = self.state
            N = self.mesh.n_nodes
            zero = np.zeros_like(st.q)
            no_mult = np.zeros(self.newton.n - 4 * N)
            self._evaluate(st.q, st.v, zero, sq=0.0, sv=0.0, sa=1.0)  # Jacobian blocks = M
            _res, J = self._assemble(self.ev, st.q, no_mult, p_target, 1.0)
            lu = self._factorize(J.tocsc())
            M = J[:4 * N, :4 * N]
            v0 = st.v.ravel()
            v1 = self._lu_solve(lu, np.concatenate([M @ v0, rates, np.zeros(self.support.n)]))[:4 * N]
            dT = 0.5 * (v1 @ (M @ v1) - v0 @ (M @ v0))
            st.v = v1.reshape(N, 4)
            self._evaluate(st.q, st.v, zero, jacobian=False)
            r0, _J = self._assemble(self.ev, st.q, no_mult, p_target, 1.0)
            rhs = np.concatenate([-r0[:4 * N], np.zeros(N), self.support.acceleration_rhs(st.v[:, :3])])
            sol = self._lu_solve(lu, rhs)
            acc = sol[:4 * N].reshape(N, 4)
            lam = sol[4 * N:]                    # multipliers of C1, C2, C3 just after the kink, N
            cn = self.mesh.climber_node
            st.power = -float(lam[cn] @ st.v[cn, 3])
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


def _mult_guess(mult: np.ndarray, h: float, h_prev: float) -> np.ndarray:
    """The last step's h^2 lambda scaled to a step of h: Newton's first guess of the
    multipliers.  After a step far shorter than h (a restart at dt / RAMP with an absurd
    dt, later corrected), h_prev^2 lambda has underflowed and (h / h_prev)^2 would
    overflow: the guess is then zero, which Newton corrects."""
    r = h / h_prev
    if not r < 1e150:
        return np.zeros_like(mult)
    return mult * r ** 2
