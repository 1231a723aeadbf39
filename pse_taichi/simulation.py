"""Time integration of the constrained PSE equations: Backward Euler, BDF2 or generalized-alpha
+ Newton-Raphson.

A step from t_n to t_{n+1} = t_n + h solves, for z = [q_{n+1}, h^2 lambda],

    h^2 [M(q) a + F_p(q, v) - F_e(q, v) - F_g(q)] + C_q^T (h^2 lambda) = 0,   C(q, t_{n+1}) = 0,

with v = (cv / h) (q - Q) + V and a = (ca / h) (v - W) + A (:mod:`pse_taichi.core.integrators`).
Backward Euler: cv = ca = 1, Q = q_n, W = v_n, V = A = 0.  BDF2 (variable step, ratio
w = h/h_prev): cv = ca and c = ((1+2w)/(1+w), -(1+w), w^2/(1+w)) on q_{n+1}, q_n, q_{n-1}
and on v.  Newton iterates on the increment q - Q (see :meth:`pse_taichi.core.stepper.Stepper.step`).
Generalized-alpha: see the module.  A kink of a prescribed climber trajectory (start,
stop, a new FMU speed) is an impulse: :meth:`Simulation.velocity_jump` applies it exactly
and restarts the integrator with short steps (dt/64) doubling back to dt; BDF2 makes its
first two steps Backward Euler, there and after a failed step or a step-size jump (ratio
outside [0.5, 2]); generalized-alpha, a one-step method, starts from the consistent
acceleration.

Newton converges when the largest update of any position or material coordinate is at
most ``tolerance * L`` (L the longest tether; 1e-11 * 1000 km = 10 micrometres).
"""
from __future__ import annotations

import math
import time as _time
from operator import attrgetter
import warnings
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .core import observables as obs
from .core.assembly import NewtonSystem
from .core.drives import ScheduleDrive
from .core.constants import MU_EARTH
from .core.equilibrium import (EquilibriumError, interpolated_state, quasi_static_strain,
                               relative_equilibrium, straight_state)
from .core import row_kernel as rk
from .core.row_kernel import RowEvaluator
from .core.evaluators import ContactEvaluator, ElementEvaluator
from .core import remesh
from .core.mesh import MeshError, SupportConstraints, build_mesh
from .core.remesh import RemeshRule
from .core.stepper import NewtonFailure, StepState, Stepper
from . import outputs as outputs_table
from .scenario import DT_MIN, MIN_STEPS_PER_ORBIT, Scenario, ScenarioError


class SimulationStopped(RuntimeError):
    """The run cannot go on (retries exhausted); the state is the last good step."""


class _ContactStop(Exception):
    """The contact check of the last step, made in the next step's first launch, found the
    first contact and the run stops there (the next step is abandoned, the state kept)."""


@dataclass
class Event:
    time: float
    kind: str
    detail: dict = field(default_factory=dict)

    def __str__(self):
        extra = ", ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}" for k, v in self.detail.items())
        return f"t={self.time:.3f} s {self.kind}" + (f" ({extra})" if extra else "")


@dataclass
class Result:
    """Time series (one row per output time), state snapshots and run statistics."""
    scenario: Scenario
    names: list[str]
    time: np.ndarray
    series: dict[str, np.ndarray]
    diagnostics: dict[str, np.ndarray]
    snapshots: dict[str, np.ndarray]
    events: list[Event]
    status: str            # 'completed', 'contact' (stopped at contact), 'failed'; for a sink also 'running', 'interrupted'
    message: str
    stats: dict

    def __getitem__(self, name: str) -> np.ndarray:
        return self.series[name] if name in self.series else self.diagnostics[name]

    def first_contact(self) -> Event | None:
        return next((e for e in self.events if e.kind == "contact"), None)


class _OutputPlan(NamedTuple):
    """What outputs() needs of a mesh (:meth:`Simulation._output_plan`)."""
    row_names: list      # names of an output row's values, in their order: the gathered ones, separations, window, contact
    slots: np.ndarray    # (S, 2) (kind, index) of each value the row kernel gathers
    ends: np.ndarray     # (L, 2) end nodes of each libration line
    names: list          # the output names in the order of a result's columns


def _step_state(name: str) -> property:
    """The stepper's state attribute ``name`` (a field of its StepState), read and written."""
    return property(attrgetter("stepper." + name),   # (read at every step: attrgetter, not a lambda)
                    lambda self, value: setattr(self.stepper, name, value),
                    doc=f"StepState.{name} of the stepper")


class Simulation:
    """One PSE model and its state.  All quantities SI (m, s, kg, N, rad).

    A coordinator: the drives, remeshing, contact checks and outputs are here; the Newton
    step is :class:`pse_taichi.core.stepper.Stepper` (``self.stepper``), which holds t, q,
    v, acc and the integrator's history (the attributes of those names are the stepper's;
    get_state/set_state keep them as one :class:`~pse_taichi.core.stepper.StepState`).
    """

    RAMP = 64  # first step after a kink or remeshing is dt / RAMP

    t = _step_state("t")
    q = _step_state("q")
    v = _step_state("v")
    acc = _step_state("acc")
    acc_b = _step_state("acc_b")
    acc_b_prev = _step_state("acc_b_prev")
    q_prev = _step_state("q_prev")
    v_prev = _step_state("v_prev")
    h_prev = _step_state("h_prev")
    depth = _step_state("depth")
    mult = _step_state("mult")
    climber_work = _step_state("climber_work")
    power = _step_state("power")

    def __init__(self, scenario: Scenario, mu: float = MU_EARTH):
        """The run starts from the scenario's ``initial`` state (a key of
        :data:`pse_taichi.core.equilibrium.INITIAL_STATES`, each explained there)."""
        initial = scenario.data.get("initial", "equilibrium")
        self.scenario = scenario
        d = scenario.data
        self.mu = mu
        self.climbers = scenario.climbers()
        self.integrator = d["solver"]["integrator"]
        self.dt = d["solver"]["dt"]
        self.max_iter = d["solver"]["max_iterations"]
        self.max_retries = d["solver"]["max_retries"]
        self.length_ref = d["tether"]["length"]
        self.tol = d["solver"]["tolerance"] * self.length_ref
        self.contact_distance = scenario.contact_distance()
        self.stop_at_contact = d["contact"]["stop"]
        self.params = scenario.tether_params()
        try:
            self.mesh = build_mesh(self.params, [c.tether for c in self.climbers], [c.start for c in self.climbers],
                                   [c.mass for c in self.climbers], scenario.per_tether("tether", "elements"))
        except MeshError as exc:
            raise ScenarioError(str(exc)) from None
        self.rule = None
        if d["mesh"]["remesh"]:
            n_el = scenario.per_tether("tether", "elements")
            ls = scenario.per_tether("mesh", "standard_length")
            ls = tuple(p.length / n if x is None else x for p, n, x in zip(self.params, n_el, ls))
            self.rule = RemeshRule(ls, d["mesh"]["max_ratio"], d["mesh"]["min_ratio"], d["mesh"]["delta"])
        self.drives = self._make_drives()
        self.remesh_energy = 0.0         # energy changed by remeshing events (node removals), J
        # the Newton step; it holds t, q, v, acc, ... (the properties above)
        self.stepper = Stepper(self.integrator, self.tol, self.max_iter)
        # consecutive climbers on one tether (in order of p): they must not meet
        self._climber_pairs = []
        for j in range(len(self.params)):
            mine = sorted((c for c in self.climbers if c.tether == j), key=lambda c: c.start)
            self._climber_pairs += [(a.index, b.index) for a, b in zip(mine, mine[1:])]
        self._rebuild()
        q, omega = self._initial_state(initial)
        self.initial = initial
        self.omega0 = omega
        ecc = d["orbit"]["eccentricity"]
        rate = omega * math.sqrt(1.0 + ecc)  # perigee: rigid rotation at the orbital rate there
        v = np.zeros_like(q)
        v[:, 0] = -rate * q[:, 1]
        v[:, 1] = rate * q[:, 0]
        self.stepper.state = StepState(t=0.0, q=q, v=v)
        self.acc = np.zeros_like(q)
        self.acc[:, :2] = -rate * rate * q[:, :2]
        self.acc_b = self.acc                # pseudo-acceleration (generalized-alpha)
        self.acc_b_prev = None               # and that of the step before (the predictor)
        # Before t = 0 the PSE rotates rigidly, so BDF2 can start from the exact history
        # at t = -dt, unless a climber starts moving at t = 0 (a kink: start with BE).
        c, s = math.cos(rate * self.dt), math.sin(rate * self.dt)
        back = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        self.q_prev = q.copy()
        self.v_prev = v.copy()
        self.q_prev[:, :3] = q[:, :3] @ back.T
        self.v_prev[:, :3] = v[:, :3] @ back.T
        self.h_prev = self.dt
        moving_at_start = any(drv.rate(0.0) != 0.0 for drv in self.drives)
        # away from the equilibrium the rigid history is no solution: start like after a
        # kink (the consistent acceleration, Backward Euler steps of dt/64 first)
        restart = moving_at_start or initial != "equilibrium"
        self.depth = 2 if ecc == 0.0 and not restart else 0
        self._kink_pending = restart
        self._ramp = 1                   # steps are capped at dt / _ramp (restart after a kink)
        self.mult = np.zeros(self.newton.n - 4 * self.mesh.n_nodes)
        self.climber_work = 0.0          # int -lambda_c pdot_c dt, J
        self.power = 0.0                 # drive power at the current step, W
        self.contact_event: Event | None = None
        self.events: list[Event] = []
        self.stats = {"steps": 0, "newton_iterations": 0, "factorizations": 0, "lu_kept_at_switch": 0, "retries": 0,
                      "rejected_steps": 0}
        self.stepper.stats = self.stats  # the stepper counts steps, iterations, factorizations
        self._window_sep_min = math.inf
        self._sep_now, self._last_gap = self._contact_geometry()
        self._contact_due = False        # the last step's contact check is still to be made

    def _initial_state(self, initial: str) -> tuple[np.ndarray, float]:
        """Node array q (N, 4; m) and rotation rate Omega (rad/s) of the initial state
        ``initial`` (:data:`~pse_taichi.core.equilibrium.INITIAL_STATES`)."""
        d = self.scenario.data
        geometry = (d["orbit"]["radius"], self.mu, d["tether"]["spacing_top"], d["tether"]["spacing_bottom"])
        if initial.startswith("straight-"):
            strain = quasi_static_strain(self.mesh, *geometry[:2]) if initial == "straight-stretched" else 0.0
            return straight_state(self.mesh, *geometry, strain=strain)
        mesh, support, ev = self.mesh, self.support, self.ev
        if initial == "interpolated":
            # the coarsest mesh of these climbers: one element between consecutive anchors
            counts = [1 + sum(c.tether == j for c in self.climbers) for j in range(len(self.params))]
            mesh = build_mesh(self.params, [c.tether for c in self.climbers], [c.start for c in self.climbers],
                              [c.mass for c in self.climbers], counts)
            support = SupportConstraints(mesh, d["tether"]["spacing_top"], d["tether"]["spacing_bottom"])
            ev = ElementEvaluator(mesh.elem_nodes, mesh.elem_prop, mesh.node_mass, self.mu,
                                  tether_offsets=mesh.tether_offsets)
        try:
            q, omega = relative_equilibrium(mesh, support, ev, *geometry)
        except EquilibriumError as exc:
            raise ScenarioError(f"no initial equilibrium for these parameters: {exc}") from None
        if mesh is not self.mesh:
            q = interpolated_state(self.mesh, mesh, q)
        return q, omega

    def nudge_climber(self, index: int, displacement) -> None:
        """Move climber ``index``'s node by ``displacement`` (m, inertial 3-vector) before the
        first step, in its history too: the initial-state perturbation of sensitivity and
        ensemble studies."""
        if self.stats["steps"]:
            raise RuntimeError("nudge_climber: only before the first step")
        if not 0 <= index < len(self.climbers):
            raise ValueError(f"nudge_climber: climber {index} of {len(self.climbers)}")
        dx = np.asarray(displacement, float)
        if dx.shape != (3,) or not np.all(np.isfinite(dx)):
            raise ValueError(f"nudge_climber: displacement must be 3 finite numbers, got {displacement!r}")
        n = self.mesh.climber_node[index]
        self.q[n, :3] += dx
        self.q_prev[n, :3] += dx
        self._sep_now, self._last_gap = self._contact_geometry()

    # ----- set-up ------------------------------------------------------------
    def _make_drives(self) -> list[ScheduleDrive]:
        """One drive per climber, limited to stay inside its two fixed neighbouring nodes
        (fixed mesh) or half an L_min off the satellites (remeshing)."""
        mesh = self.mesh
        drives = []
        if self.rule is not None:
            for c in self.climbers:
                gap = 0.5 * self.rule.min_ratio * self.rule.standard[c.tether]
                L = self.params[c.tether].length
                drv = ScheduleDrive(c.start, c.stop, c.speed, c.delay, limits=(gap, L - gap), profile=c.profile)
                for p in drv.extent():
                    if not gap <= p <= L - gap:
                        raise ScenarioError(f"climber {c.index + 1} (tether {c.tether + 1}): {p} m is closer than "
                                            f"L_min/2 = {gap:.6g} m to a satellite")
                drives.append(drv)
            return drives
        for c in self.climbers:
            n = mesh.climber_node[c.index]
            lo, hi = mesh.node_p[n - 1], mesh.node_p[n + 1]
            gap = 1e-3 * (hi - lo)
            drv = ScheduleDrive(c.start, c.stop, c.speed, c.delay, limits=(lo + gap, hi - gap), profile=c.profile)
            for p in drv.extent():
                if not lo + gap <= p <= hi - gap:
                    raise ScenarioError(
                        f"climber {c.index + 1} (tether {c.tether + 1}) moves from {c.start} to {c.stop} m"
                        + (f" (reaching {p:.6g} m)" if p not in (c.start, c.stop) else "") + ", past "
                        f"its neighbouring mesh node ({lo:.6g} or {hi:.6g} m): on a fixed mesh a climber stays "
                        f"between its neighbours; use fewer elements or mesh.remesh")
            drives.append(drv)
        return drives

    def _rebuild(self) -> None:
        d = self.scenario.data["tether"]
        self.support = SupportConstraints(self.mesh, d["spacing_top"], d["spacing_bottom"])
        self.ev = ElementEvaluator(self.mesh.elem_nodes, self.mesh.elem_prop, self.mesh.node_mass, self.mu,
                                   tether_offsets=self.mesh.tether_offsets)
        self.newton = NewtonSystem(self.mesh, self.support)
        self.contact = ContactEvaluator(self.mesh.tether_offsets)
        self._plan = None                # index arrays and names of outputs() for this mesh
        plan = self._output_plan()
        self.row_ev = RowEvaluator(self.mesh.elem_nodes, self.mesh.elem_prop, self.mesh.node_mass, self.mu,
                                   lines=plan.ends, slots=plan.slots)
        self.stepper.bind(self.mesh, self.support, self.ev, self.newton)
        self._set_breaks()

    def _set_breaks(self) -> None:
        """The drives' breakpoints (steps land on each) and among them the speed jumps
        (impulses: :meth:`velocity_jump`); at the others only the acceleration jumps.
        Called wherever the drives or the mesh change: the material coordinates made
        ahead for the next step and the time before which no remeshing can fall due
        no longer hold."""
        self._p_ahead = None
        self._remesh_quiet_until = -math.inf
        self._remesh_waiting = []          # (a, b, node, L_min) of the merges waiting until then
        self._breaks = sorted({t for dr in self.drives for t in dr.breakpoints()})
        self._jumps = {t for dr in self.drives for t in dr.speed_jumps()}
        # (mesh node, drive) of each climber, in the climbers' order: for p_target and _run
        self._p_slots = [(int(self.mesh.climber_node[c.index]), drv) for c, drv in zip(self.climbers, self.drives)]

    # ----- prescribed material coordinates ---------------------------------
    def p_target(self, t: float) -> np.ndarray:
        """The material coordinates of the nodes at time t (m): the climbers' nodes where
        their drives put them, the others where they are."""
        p = self.mesh.node_p.copy()
        for node, drv in self._p_slots:
            p[node] = drv.position(t)
        return p

    def next_break(self, t: float) -> float:
        for b in self._breaks:
            if b > t + 1e-9 * self.dt:
                return b
        return math.inf

    def set_time_step(self, dt: float) -> None:
        """Use internal steps of at most ``dt`` seconds from now on (> 0, finite).

        Generalized-alpha is a one-step method; BDF2 takes the step ratio into its
        variable-step formula, and restarts with Backward Euler where the ratio leaves
        [0.5, 2]."""
        dt = float(dt)
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f"the time step must be > 0 s and finite, got {dt!r}")
        self.dt = dt

    def climber_limits(self, index: int) -> tuple[float, float]:
        """The track of climber ``index`` (scenario order, 0-based): the smallest and
        largest material coordinate p (m) its drive may reach."""
        return tuple(float(x) for x in self.drives[index].limits)

    def set_climber_limits(self, index: int, lo: float, hi: float) -> tuple[float, float]:
        """Narrow the track of climber ``index`` to [lo, hi] m (clipped to the mesh's own
        limits: its neighbouring nodes on a fixed mesh, L_min/2 off the satellites with
        remeshing).  Returns the track in force."""
        mlo, mhi = self.climber_limits(index)
        track = (max(mlo, float(lo)), min(mhi, float(hi)))
        if not track[0] < track[1]:
            raise ScenarioError(f"climber {index + 1}: the track [{lo}, {hi}] m leaves nothing of [{mlo}, {mhi}] m")
        self.drives[index].limits = track
        self._set_breaks()
        return track

    def set_climber_speed(self, index: int, speed: float) -> float | None:
        """Drive climber ``index`` (scenario order, 0-based) at ``speed`` m/s (up > 0) from now on.

        Returns the time it will reach its limit, or None.  Restarts the BDF2 history.
        """
        drv = self.drives[index]
        if drv.rate(self.t) == -speed:
            return None
        t_hit = drv.set_speed(self.t, speed)
        self._set_breaks()
        self._kink_pending = True
        return t_hit

    # ----- one step ----------------------------------------------------------
    def velocity_jump(self, remesh: bool = False) -> None:
        """Apply a kink of the climber schedules at the current time as an impulse.

        A climber that starts or stops instantly changes pdot by a finite amount; the
        nodal velocities jump so that the generalized momentum M(q) v changes only by
        constraint impulses: M v+ + B^T Lambda = M v-, B v+ = (new rates, 0 for C3).
        Left to the time stepper, the jump would be smeared over one step and would leave
        an O(h) momentum error (M(q) is evaluated at the step's end).  The drive's work in
        the jump, T+ - T-, is added to ``climber_work`` (to ``remesh_energy`` when the
        projection follows a remeshing event, ``remesh=True``).

        The integrator then restarts: two Backward Euler steps of dt/64 from the new
        velocities (L-stable, so the stiff transient a damped tether shows after the jump is
        harmless, and so short that Backward Euler's dissipation of the orbital motion,
        ~ (Omega h)^2 of the kinetic energy per step, stays ~1e2 J) and BDF2 with the step
        doubling back to dt (ratio 2, within BDF2's variable-step stability);
        generalized-alpha makes the same short steps, from the consistent acceleration.
        That acceleration (M a + B^T lambda = -r(q, v+, 0), the constraints at acceleration
        level) gives the predictor, the multipliers and the drive power at t+
        (:meth:`pse_taichi.core.stepper.Stepper.velocity_jump`).
        """
        rates = np.zeros(self.mesh.n_nodes)
        for c, drv in zip(self.climbers, self.drives):
            rates[self.mesh.climber_node[c.index]] = drv.rate(self.t)
        dT = self.stepper.velocity_jump(self.p_target(self.t), rates, self.dt / self.RAMP)
        if remesh:
            self.remesh_energy += dT
        else:
            self.climber_work += dT
        self._ramp = self.RAMP
        self._kink_pending = False

    def step(self, h: float) -> int:
        """Advance by h seconds.  Returns the Newton iteration count; raises NewtonFailure.

        The state is unchanged unless the step succeeds (:class:`pse_taichi.core.stepper.Stepper`).
        Its last launch also starts a next step of the same size, so that a loop of
        ``step(h)`` needs one launch per Newton iteration (the same numbers; a call of
        another size starts afresh).
        """
        return self._step(h, h)

    def _step(self, h: float, h_next: float | None) -> int:
        """step(h), telling the stepper the size of the step expected next (None: not
        known), which its last launch then starts (:meth:`Stepper.step`, ``following``)."""
        # the contact check of the state this step starts from rides on its first launch
        check = self._contact_due and self.ev.n_tethers > 0
        self._contact_due = False
        t1 = self.t + h
        ahead = self._p_ahead           # the material coordinates made for this time by the last step
        p = ahead[1] if ahead is not None and ahead[0] == t1 else self.p_target(t1)
        following = None
        if h_next is not None:
            t2 = t1 + h_next
            self._p_ahead = (t2, self.p_target(t2))
            following = (h_next, self._p_ahead[1])
        return self.stepper.step(h, p, self._contact_in_step if check else None, following)

    def _contact_in_step(self, sep: list[float], gaps: list[float]) -> None:
        if self._apply_contact(sep, gaps):
            raise _ContactStop

    # ----- driving the clock -----------------------------------------------
    def advance(self, t_target: float, then: float | None = None) -> bool:
        """Integrate to t_target with equal steps of at most dt, landing on climber kinks.

        Returns False if the run stopped early at a contact (stop_at_contact).  A failed
        step is retried with half the step up to ``max_retries`` times; then
        :class:`SimulationStopped` is raised and the state is that of the last good step.
        The contact check after a step is made by the next step's first kernel launch (no
        launch of its own), or at the end; a contact found there stops the run at the
        checked step, as if checked at once.  An internal step ``dt`` outside
        [DT_MIN, dt_max] or a target that is not finite is refused the same way, before
        any step (state unchanged; a corrected ``dt`` goes on from there); dt_max is the
        orbital period / MIN_STEPS_PER_ORBIT.

        ``then``: the target of the next call (s), where the caller knows it (output rows,
        communication steps): the last step then starts that call's first step, which
        begins with its first solve if nothing changes in between (the same numbers; the
        contact check of the state reached rides on that launch too).  A method of this
        class that changes the state, or an assignment to a state attribute (``sim.q = q``),
        voids the started step; an in-place write into a state array (``sim.q[0] += dx``)
        is not seen by it.
        """
        if then is not None and not (isinstance(then, (int, float)) and math.isfinite(then)):
            then = None                  # a hint only: no step can be started toward it
        return self._advance_to(t_target, then)

    def _advance_to(self, t_target: float, then: float | None, rows: "_Rows | None" = None) -> bool:
        """advance(t_target, then); ``rows``: the output rows of :meth:`_advance_rows`,
        which runs of steps may pass (the row of t_target itself is the caller's)."""
        self._check_clock(t_target)
        try:
            return self._advance(t_target, then, rows) and not self._flush_contact()
        except _ContactStop:
            return False

    def _advance_rows(self, rows: "_Rows") -> bool:
        """advance(t_k, t_{k+1}) and the row of t_k for each output time t_k of ``rows``
        in turn, the same steps and numbers, but with runs of steps that pass output times
        (:meth:`_run`): a row then costs its own work, not also a run's set-up.  Returns
        False where the run stopped at a contact (stop_at_contact), after that state's row."""
        while rows.k < rows.count:
            t_target, then = rows.goal()
            going = self._advance_to(t_target, then, rows)
            if rows.stopped:             # at an output time inside a run: its row is made
                return False
            rows.made(not going)
            if not going:
                return False
        return True

    def _check_clock(self, t_target: float) -> None:
        dt, dt_max = self.dt, 2.0 * math.pi / self.omega0 / MIN_STEPS_PER_ORBIT
        if not (isinstance(dt, (int, float)) and DT_MIN <= dt <= dt_max):
            raise SimulationStopped(f"the internal step dt = {dt!r} s is outside [{DT_MIN:g}, {dt_max:.4g}] s "
                                    f"(the orbital period / {MIN_STEPS_PER_ORBIT}); state unchanged at "
                                    f"t = {self.t:.6g} s")
        if not math.isfinite(t_target):
            raise SimulationStopped(f"advance: target time {t_target!r} s is not finite")

    def _advance(self, t_target: float, then: float | None, rows: "_Rows | None" = None) -> bool:
        eps_t = 1e-9 * self.dt
        while self.t < t_target - eps_t:
            if self._kink_pending:
                if self._flush_contact():  # the state at a contact stop is the step's, not the jump's
                    return False
                self.velocity_jump()
            brk = self.next_break(self.t)
            stop = min(t_target, brk)
            h = self._step_size(self.t, stop)
            # the step after this one, as this loop (or the next call) will size it: the
            # stepper starts it with this one's last launch
            t1 = self.t + h
            h_next = self._size_after(t1, stop, brk, t_target, then)
            # (with rows, a first step that lands on an output time may begin a run too)
            if (h_next is not None and (rows is not None or t1 < stop - eps_t)
                    and self._run(h, stop, brk, t_target, then, rows)):
                if rows is not None:     # the run may have passed output times and made their rows
                    if rows.stopped:
                        return False
                    t_target, then = rows.goal()
                continue
            self._take_step(h, h_next, self._lands_on_jump(t1, brk))
        return True

    # at most this many steps are planned and made as one run (:meth:`_run`)
    RUN_STEPS = 256

    def _lands_on_jump(self, t: float, brk: float) -> bool:
        """Whether a step ending at t (s) lands on the breakpoint ``brk`` and the speed
        jumps there (a kink: the velocity jump follows)."""
        return abs(t - brk) <= 1e-9 * self.dt and brk in self._jumps

    def _size_after(self, t1: float, stop: float, brk: float, t_target: float, then: float | None) -> float | None:
        """The size (s) of the step the advance loop makes after one that ends at ``t1``
        on its way to ``stop`` (``brk``: the next breakpoint), where it is known now:
        toward the same stop; past a stop that is a breakpoint without a speed jump,
        toward the next stop; past ``t_target``, the first step of the next call to
        ``then``.  None where the ramp after a restart is still on, a kink follows (its
        velocity jump restarts the integrator) or nothing follows that is known."""
        if self._ramp != 1:
            return None
        eps_t = 1e-9 * self.dt
        if t1 < stop - eps_t:
            return self._step_size(t1, stop)
        if self._lands_on_jump(t1, brk):
            return None
        target = t_target if t1 < t_target - eps_t else then
        if target is None or not t1 < target - eps_t:
            return None
        return self._step_size(t1, min(target, self.next_break(t1)))

    def _run(self, h: float, stop: float, brk: float, t_target: float, then: float | None,
             rows: "_Rows | None" = None) -> int:
        """Make the steps from now that the advance loop would make with nothing between
        them, as one run of the stepper (:meth:`Stepper.march`, bit for bit the same
        steps): steps of the sizes the loop would give them (``h`` first) while each ends
        before ``stop`` with the climbers apart (the ramp is done and no kink pending), and
        the step that lands on ``stop`` too where it is no speed jump's breakpoint (``brk``:
        the next breakpoint).  With ``rows`` (:meth:`_advance_rows`) the run goes on past
        such a stop as the next call would, and past an output time after its row is made
        there (the remeshing due first, then the contact check of that state, as at the end
        of a call).  The last step starts the one after the run (:meth:`_size_after`).  The
        remeshing rule is looked at after each step, as the loop does; a remeshing due ends
        the run there and is made.  Their material coordinates are made for the whole run
        at once.  Returns the number of steps made (0: no run of two steps or more, nothing
        done)."""
        dt, ramp, step_to = self.dt, self._ramp, _equal_step
        eps_t = 1e-9 * dt
        end = stop - eps_t
        hs, ts = [], []                # step j: hs[j] seconds, ending at ts[j]
        t2, nxt = self.t, h            # the end of the last step planned, the size of the next
        marks = []                     # the steps that land on an output time of rows
        kk = rows.k if rows is not None else 0       # the index of t_target in rows
        while len(hs) < self.RUN_STEPS:
            t2 += nxt
            if not t2 < end:
                if self._lands_on_jump(t2, brk):
                    break
                hs.append(nxt)         # the step that lands on stop
                ts.append(t2)
                nxt = self._size_after(t2, stop, brk, t_target, then)
                if rows is None or nxt is None:
                    break
                if not t2 < t_target - eps_t:          # an output time: its row, then on
                    marks.append(len(hs) - 1)
                    kk += 1
                    t_target, then = then, rows.target(kk + 1) if kk + 1 < rows.count else None
                brk = self.next_break(t2)
                stop = min(t_target, brk)
                end = stop - eps_t
                continue
            hs.append(nxt)
            ts.append(t2)
            nxt = step_to(t2, stop, dt, ramp)
        n = len(hs)
        if n < 2:
            return 0
        if nxt is not None:
            hs.append(nxt)
            ts.append(ts[-1] + nxt)    # the step after the run, which its last one starts
        t_arr = np.array(ts)
        pos = [drv.positions(t_arr) for drv in self.drives]
        for a, b in self._climber_pairs:          # _check_climber_gaps after each step
            close = np.flatnonzero(pos[b][:n] - pos[a][:n] < 1e-4 * self.length_ref)
            if close.size:
                n = int(close[0])                  # that step is the loop's: it stops the run there
        if n < 2:
            return 0
        P = np.empty((len(ts), self.mesh.n_nodes))
        P[:] = self.mesh.node_p
        for (node, _drv), col in zip(self._p_slots, pos):
            P[:, node] = col
        ps = list(P)
        ahead = self._p_ahead
        if ahead is not None and ahead[0] == ts[0]:
            ps[0] = ahead[1]                  # the array the last step started this one with
        check, self._contact_due = self._contact_due, False
        self._p_ahead = None
        contact = self._contact_in_step if self.ev.n_tethers > 0 else None
        following = (hs[n], ps[n]) if n < len(hs) else None
        due = []                               # the remeshing found due after a step
        rule = self.rule
        marks = [j for j in marks if j < n - 1]   # (the last step's row is the caller's)
        row_times = {ts[j] for j in marks}

        def go_on() -> bool:
            if rule is not None:
                due[:] = self._remesh_due()
                if due:
                    return False
            if self.t in row_times:
                self._contact_due = True
                stopped = self._flush_contact()
                rows.made(stopped)
                return not stopped
            return True

        try:
            self.stepper.march(hs[:n], ps[:n], contact, check, following,
                               go_on if rule is not None or row_times else None,
                               None if rule is not None else set(marks), {j + 1 for j in marks})
        except NewtonFailure as exc:
            j = ts.index(self.t) + 1 if self.t in ts else 0   # the step that failed
            self._take_step(hs[j], None, False, failure=exc)
            return j + 1
        if due:                                # the run ended there: the loop's remeshing
            self._remesh(due)
            self._contact_due = True
            return ts.index(self.t) + 1
        if rows is not None and rows.stopped:
            return ts.index(self.t) + 1
        self._contact_due = True
        if following is not None:
            self._p_ahead = (ts[n], ps[n])
        return n

    def _take_step(self, h: float, h_next: float | None, landing_on_break: bool,
                   failure: NewtonFailure | None = None) -> None:
        """One step of the advance loop with its retries at half the step and what follows
        it (the climbers' gaps, a kink due, remeshing, the contact check due).
        ``failure``: the NewtonFailure of a first try of this step made already."""
        attempt = 0
        while True:
            if failure is None:
                try:
                    self._step(h, h_next)
                    break
                except NewtonFailure as exc:
                    failure = exc
            self.stats["rejected_steps"] += 1
            if attempt == self.max_retries:
                self._flush_contact()
                self.events.append(Event(self.t, "newton_failure", {"message": str(failure)}))
                raise SimulationStopped(f"{failure}; gave up after {self.max_retries} step halvings "
                                        f"(last h = {h:.3g} s)") from None
            self.stats["retries"] += 1
            h *= 0.5
            h_next = None
            landing_on_break = False
            self.depth = 0
            attempt += 1
            failure = None
        if self._ramp > 1 and self.depth >= 2:
            self._ramp //= 2
        self._check_climber_gaps()
        if landing_on_break:
            self._kink_pending = True
        if self.rule is not None:
            self._remesh()
        self._contact_due = True     # checked by the next step's first launch, or below

    def _step_size(self, t: float, stop: float) -> float:
        """The step from t (s): equal steps of at most dt / ramp up to ``stop`` (an output
        time or a kink), without a short sliver step, which would break the BDF2 history."""
        return _equal_step(t, stop, self.dt, self._ramp)

    def _remesh_quiet_time(self, margin: float) -> float:
        """The time before which no remeshing can fall due (s): half the ``margin`` (m)
        covered at twice the climbers' largest speed over the next REMESH_HORIZON s."""
        t = self.t
        if margin <= 0.0:
            return t
        t_end = t + self.REMESH_HORIZON
        v = max((d.max_speed(t, t_end) for d in self.drives), default=0.0)
        return t_end if v == 0.0 else min(t_end, t + 0.25 * margin / v)

    def _check_climber_gaps(self) -> None:
        """Stop the run (last good state kept) when two climbers on one tether meet."""
        for a, b in self._climber_pairs:
            gap = self.drives[b].position(self.t) - self.drives[a].position(self.t)
            if gap < 1e-4 * self.length_ref:
                self.events.append(Event(self.t, "climber_collision", {"climbers": f"{a + 1}-{b + 1}", "gap": gap}))
                raise SimulationStopped(f"climbers {a + 1} and {b + 1} on tether {self.climbers[a].tether + 1} "
                                        f"meet at t = {self.t:.6g} s (gap {gap:.3g} m)")

    # how far ahead (s) _remesh looks for the climbers' largest speed
    REMESH_HORIZON = 1000.0

    def _remesh_due(self) -> list[tuple]:
        """The remeshing operations due now (:func:`pse_taichi.core.remesh.survey`).

        Not looked at again before a climber can have moved by half of the elements'
        margin to the rule's bounds: until then nothing can fall due (an empty list) but a
        merge that waits for its node to come near the chord, whose own test alone is made
        again after each step (:func:`pse_taichi.core.remesh.merge_falls_due`)."""
        if self.t < self._remesh_quiet_until and not (
                self._remesh_waiting and remesh.merge_falls_due(self.q, self._remesh_waiting, self.rule)):
            return []
        ops, margin, waiting = remesh.survey_waiting(self.mesh, self.q, self.rule)
        if not ops:
            self._remesh_quiet_until = self._remesh_quiet_time(margin)
            self._remesh_waiting = waiting
        return ops

    def _remesh(self, ops: list[tuple] | None = None) -> None:
        """Divide/merge elements next to the climbers if due (see :mod:`pse_taichi.core.remesh`).
        ``ops``: the operations found due already (by a run, after its last step)."""
        for _ in range(8):
            if ops is None:
                ops = self._remesh_due()
            if not ops:
                return
            e0 = obs.energy(self.mesh, self.q, self.v, self.mu)["total"]
            for op in ops:
                mesh, q, (v, acc), info = remesh.apply(
                    self.mesh, self.params, [c.mass for c in self.climbers], self.q, [self.v, self.acc], op)
                self.mesh, self.q, self.v, self.acc = mesh, q, v, acc
                j = info["tether"] - 1
                info["elements"] = int(np.sum(mesh.elem_tether == j))
                self.events.append(Event(self.t, op[0], info))
                self.stats["remesh_" + op[0]] = self.stats.get("remesh_" + op[0], 0) + 1
            self._rebuild()
            self.stepper.forget_lu()     # another mesh: another matrix
            self.remesh_energy += obs.energy(self.mesh, self.q, self.v, self.mu)["total"] - e0
            self.velocity_jump(remesh=True)  # also applies a kink due at this very time
            ops = None
        raise SimulationStopped(f"remeshing did not settle at t = {self.t:.6g} s")

    # ----- observables -------------------------------------------------------
    def _row_values(self) -> np.ndarray:
        """The row kernel's observables of the current state (:mod:`pse_taichi.core.row_kernel`):
        one launch, which diagnostics() after outputs() of the same state does not repeat
        (the evaluator compares the state bit for bit)."""
        return self.row_ev.evaluate(self.q, self.v)

    def _contact_geometry(self) -> tuple[list[float], list[float]]:
        """Separations and along-track gaps of adjacent tethers, m (one kernel launch).

        The gaps are taken in the frame the support defines (radial = the mean main-
        satellite direction, along-track = the support direction, which lies along X_o):
        only their sign matters, and this frame needs no centre of mass.
        """
        return self.contact.evaluate(self.q[:, :3])

    def _flush_contact(self) -> bool:
        """Make the last step's contact check now if no step made it; True: stop there.
        Where the last step started the next one, that launch has the geometry already."""
        if not self._contact_due:
            return False
        self._contact_due = False
        if self.stepper.started and self.ev.n_tethers > 0:
            return self._apply_contact(*self.ev.contact_result())
        return self._check_contact()

    def _check_contact(self) -> bool:
        """The contact check of the current state in a launch of its own."""
        if self.mesh.n_tethers < 2:
            return False
        return self._apply_contact(*self._contact_geometry())

    def _apply_contact(self, s_now: list[float], g_now: list[float]) -> bool:
        """Separation after a step; contact when closer than contact_distance or passed through.

        ``s_now``, ``g_now``: the separations and along-track gaps (m) of the tether pairs,
        as Python floats (a few pairs: NumPy calls on 1-3 values cost more).
        Returns True when the run is to stop here (the first contact, stop_at_contact)."""
        g_last = self._last_gap
        self._sep_now, self._last_gap = s_now, g_now
        least = min(s_now)
        if least < self._window_sep_min:
            self._window_sep_min = least
        if self.contact_event is not None:
            return False
        if least >= self.contact_distance:   # after most steps: every pair apart, no gap's sign changed
            for gap_j, gap_0 in zip(g_now, g_last):
                if not gap_j * gap_0 > 0.0:
                    break
            else:
                return False
        for j, (sep_j, gap_j, gap_0) in enumerate(zip(s_now, g_now, g_last)):
            # the sign changed (to or from zero included); False where either gap is NaN
            crossed = gap_j * gap_0 <= 0.0 and gap_j != gap_0
            if sep_j < self.contact_distance or crossed:
                break
        else:
            return False
        mesh = self.mesh
        X = self.q[:, :3]
        na, nb = mesh.tether_nodes(j), mesh.tether_nodes(j + 1)
        d, i, s, k, t = obs.polyline_separation(X[na], X[nb])
        pa = (1 - s) * self.q[na[i], 3] + s * self.q[na[i + 1], 3]
        pb = (1 - t) * self.q[nb[k], 3] + t * self.q[nb[k + 1], 3]
        if crossed:
            self._window_sep_min = 0.0
        self.contact_event = Event(self.t, "contact", {"tethers": f"{j + 1}-{j + 2}", "p_a": pa, "p_b": pb,
                                                        "distance": d, "passed_through": crossed})
        self.events.append(self.contact_event)
        return self.stop_at_contact

    def output_names(self) -> list[str]:
        """The names of :meth:`outputs`, in the order of a result's columns (:mod:`pse_taichi.outputs`)."""
        return self._output_plan().names

    def _output_plan(self) -> _OutputPlan:
        """Made once per mesh (:meth:`_rebuild`): outputs() runs at every output row."""
        if self._plan is None:
            mesh = self.mesh
            anchors = [mesh.climber_anchor_nodes(j) for j in range(mesh.n_tethers)]
            lines = [len(a) - 1 for a in anchors]
            per_tether = outputs_table.tether_names(lines)
            gathered, slots, ends = [], [], []
            for j, (anc, nl, names) in enumerate(zip(anchors, lines, per_tether)):
                els = np.flatnonzero(mesh.elem_tether == j)
                first = len(ends)
                # the lines, then the chord main satellite -> sub-satellite (pitch, roll)
                ends += list(zip(anc[:-1].tolist(), anc[1:].tolist())) + [(int(anc[0]), int(anc[-1]))]
                slots += [(rk.ALPHA, first + i) for i in range(nl)] + [(rk.BETA, first + i) for i in range(nl)]
                slots += [(rk.ALPHA, first + nl), (rk.BETA, first + nl)]
                slots += [(rk.NODE_P, c) for c in anc[1:-1].tolist()]
                slots += [(rk.TENSION, int(els[0])), (rk.TENSION, int(els[-1]))]
                gathered += names
            all_names = outputs_table.result_names(lines)
            row_names = gathered + outputs_table.of_kind(all_names, "separation") + ["separation_min", "contact"]
            self._plan = _OutputPlan(row_names, np.array(slots, int).reshape(-1, 2),
                                     np.array(ends, int).reshape(-1, 2), all_names)
        return self._plan

    def _separation_window(self, reset_window: bool) -> tuple[list[float], float]:
        """The separations now (m) and their minimum over every step since the last
        reset (NaN with one tether), which the reset starts again."""
        sep = self._sep_now
        wmin = min(self._window_sep_min, min(sep)) if sep else math.nan
        if reset_window:
            self._window_sep_min = math.inf
        return sep, wmin

    def outputs(self, reset_window: bool = True) -> dict[str, float]:
        """Current outputs by name (SPEC 5).  separation_min covers every step since the last reset."""
        self._row_values()
        sep, wmin = self._separation_window(reset_window)
        return dict(zip(self._output_plan().row_names,
                        self.row_ev.values.tolist() + sep + [wmin, self.contact_event is not None]))

    def _row_record(self) -> tuple:
        """The output row and the diagnostics of the current state as copies of the row
        kernel's buffers, for :func:`simulate`, which keeps one per output time and makes
        the columns of all of them at once (:func:`_columns`): a row costs one launch and
        a few copies, not two dicts of Python floats.  Resets the separation window as
        outputs() does."""
        ev = self.row_ev
        row = self._row_values()
        sep, wmin = self._separation_window(True)
        return (ev.values.copy(), list(sep), wmin, self.contact_event is not None, row[:rk.TENSIONS].copy(),
                self.climber_work, self.remesh_energy, self.mesh.n_nodes, self.q.copy(), self.v.copy(), self.mesh)

    def diagnostics(self) -> dict[str, float]:
        """Energy (J), angular momentum (kg m^2/s), centre of mass (m, m/s) of the current
        state, the climber work and remeshing energy so far (J), the node count."""
        d = _diagnostics(self._row_values()[:rk.TENSIONS], self.climber_work, self.remesh_energy,
                         float(self.mesh.n_nodes))
        return {k: float(v) for k, v in d.items()}

    def snapshot(self) -> dict[str, np.ndarray]:
        return _snapshots([self.q], [self.v], [self.mesh])

    # ----- state for restarts and FMU rollback ----------------------------
    # the integrator's state is the stepper's StepState; these are the coordinator's
    _STATE = ("mesh", "_ramp", "remesh_energy", "_kink_pending",
              "contact_event", "_window_sep_min", "_last_gap", "_sep_now", "_contact_due")

    def get_state(self) -> dict:
        """A deep copy of everything that determines the future of the run (picklable)."""
        import copy
        s = {k: copy.deepcopy(getattr(self, k)) for k in self._STATE}
        s["step"] = self.stepper.state.copy()
        s["drives"] = [d.state() for d in self.drives]
        s["events"] = copy.deepcopy(self.events)
        s["stats"] = dict(self.stats)
        return s

    def set_state(self, s: dict) -> None:
        import copy
        for k in self._STATE:
            setattr(self, k, copy.deepcopy(s[k]))
        self._sep_now, self._last_gap = [float(x) for x in s["_sep_now"]], [float(x) for x in s["_last_gap"]]
        self.stepper.state = s["step"].copy()
        self._rebuild()  # the mesh may differ (remeshing); the buffers follow it
        for d, ds in zip(self.drives, s["drives"]):
            d.restore(ds)
        self._set_breaks()
        self.events = copy.deepcopy(s["events"])
        self.stepper.stats = self.stats = dict(s["stats"])


# The presets balance their energy to <= 0.13 % of the energy change (the moving-mesh cases,
# stopping at contact; 0.16 % for J through contact; <= 0.004 % for A-G); J at 128 elements
# per tether and dt = 0.5 s is off by 13 %, BDF2 at 0.5 s on J by 1.5 % (its damping).
ENERGY_BALANCE_WARNING = 0.01


def _equal_step(t: float, stop: float, dt: float, ramp: int) -> float:
    """Simulation._step_size (s) from t to ``stop`` at internal step ``dt`` and ramp
    divisor ``ramp`` (a function: a run's plan calls it once per step)."""
    span = stop - t
    h = min(span / max(math.ceil(span / dt - 1e-9), 1), dt / ramp)
    return span if t + h > stop - 1e-9 * dt else h


class _Rows:
    """simulate()'s output times and the making of their rows, for
    :meth:`Simulation._advance_rows`: ``target(k)`` is the k-th output time (s),
    ``count`` how many there are, ``record()`` makes the row of the current state; ``k``
    counts the rows made, ``stopped`` tells that the last one ended the run (a contact)."""
    __slots__ = ("target", "count", "record", "k", "stopped")

    def __init__(self, target, count: int, record):
        self.target, self.count, self.record = target, count, record
        self.k, self.stopped = 0, False

    def goal(self) -> tuple[float, float | None]:
        """(t_target, then) of the next row's advance."""
        k = self.k
        return self.target(k), (self.target(k + 1) if k + 1 < self.count else None)

    def made(self, stopped: bool = False) -> None:
        """Make the row of the current state (``stopped``: a contact stops the run there)."""
        self.record()
        self.k += 1
        self.stopped = stopped


def energy_residual(diagnostics: dict) -> np.ndarray:
    """(E - E0) - W - E_remesh at each output row, J (W the climber work): zero for a run
    whose energy balances.  Kelvin-Voigt damping dissipates energy that this does not count."""
    e = diagnostics["energy"]
    return (e - e[0]) - diagnostics["climber_work"] - diagnostics["remesh_energy"]


def energy_imbalance(diagnostics: dict) -> float:
    """max |:func:`energy_residual`| as a share of the larger of max |E - E0| and max |W|;
    NaN when the climbers do no work (then the balance only restates the integrator's
    drift)."""
    e, w = diagnostics["energy"], diagnostics["climber_work"]
    if not np.any(w):
        return math.nan
    scale = max(float(np.max(np.abs(e - e[0]))), float(np.max(np.abs(w))))
    return float(np.max(np.abs(energy_residual(diagnostics)))) / scale


def simulate(scenario: Scenario, t_end: float | None = None, output_interval: float | None = None,
             callback=None, prepare=None, sink=None, sink_interval: float = 5.0) -> Result:
    """Run a scenario from its ``initial`` state (by default its relative equilibrium);
    ``prepare(sim)`` is called once before
    the first output (e.g. :meth:`Simulation.nudge_climber`), ``callback(sim)`` at each
    output, to look at the state (progress, probes): it may be called between two steps of
    a run whose next step is started already, so it must not change the state, the drives
    or the time step (drive a run step by step with :meth:`Simulation.advance` for that).
    A callback that changes the drives (``set_climber_speed``, ``set_climber_limits``), the
    state (``set_state``) or the time step (``set_time_step``) stops the run with a
    RuntimeError, since the steps planned and started already would not follow the change.

    ``sink(result)`` (e.g. an :class:`pse_taichi.io.ResultWriter`) receives the rows so far
    as a :class:`Result` with status ``running`` every ``sink_interval`` wall seconds (or
    ten times as long as its last call took, whichever is longer, so that streaming costs
    at most ~10 % of the run), and the final result once.  When the run is broken off by
    an exception (KeyboardInterrupt, a SIGTERM handler's exception, an error) the sink
    receives the rows simulated with status ``interrupted`` (KeyboardInterrupt and its
    subclasses) or ``failed`` (anything else) and the exception propagates.
    """
    wall0 = _time.perf_counter()
    sim = Simulation(scenario)
    if prepare is not None:
        prepare(sim)
    d = scenario.data["solver"]
    t_end = d["t_end"] if t_end is None else t_end
    dto = d["output_interval"] if output_interval is None else output_interval
    if not (t_end > 0 and math.isfinite(t_end)):
        raise ScenarioError(f"t_end must be > 0, got {t_end}")
    if not (dto > 0 and math.isfinite(dto)):
        raise ScenarioError(f"output_interval must be > 0, got {dto}")
    names = sim.output_names()
    records, times = [], []
    setup_wall = _time.perf_counter() - wall0
    next_sink = [wall0 + sink_interval]

    def record():
        rec = sim._row_record()
        times.append(sim.t)          # the two lists grow together (see assemble)
        records.append(rec)
        if callback is not None:
            # every change of the drives or the state goes through _set_breaks, which makes a new list
            breaks, dt = sim._breaks, sim.dt
            callback(sim)
            if sim._breaks is not breaks or sim.dt != dt:
                raise RuntimeError(
                    f"simulate: the callback changed the drives, the state or the time step at t = {times[-1]:g} s; "
                    "it is called between two steps of a run whose next step has started, so it may only look at "
                    "the state (drive a run step by step with Simulation.advance to change it)")
        if sink is not None and _time.perf_counter() >= next_sink[0]:
            w0 = _time.perf_counter()
            sink(assemble("running", f"running: t = {sim.t:g} s of {t_end:g} s"))
            w1 = _time.perf_counter()
            next_sink[0] = w1 + max(sink_interval, 10.0 * (w1 - w0))

    def assemble(status, message):
        return _result(scenario, sim, names, times, records, status, message, wall0, setup_wall)

    status, message = "completed", f"reached t = {t_end:g} s"
    try:
        record()
        n_out = int(math.floor(t_end / dto + 1e-9))
        last = dto * n_out
        count = n_out + (1 if n_out == 0 or t_end - last > 1e-9 * dto else 0)

        def target(k: int) -> float:     # the k-th output time after t = 0, s
            return dto * (k + 1) if k < n_out else t_end

        try:
            going = sim._advance_rows(_Rows(target, count, record))
        except SimulationStopped as exc:
            status, message = "failed", str(exc)
            record()
        else:
            if not going:
                status, message = "contact", f"stopped at the first contact: {sim.contact_event}"
        result = assemble(status, message)
        if sink is not None:
            sink(result)
    except BaseException as exc:
        # also once the last row is made: a signal while the final result is assembled
        # or handed over must not cost the rows simulated since the last snapshot
        if sink is not None and times:
            broke = "interrupted" if isinstance(exc, KeyboardInterrupt) else "failed"
            why = str(exc) or type(exc).__name__
            sink(assemble(broke, f"{broke} at t = {times[-1]:g} s of {t_end:g} s ({why})"))
        raise
    share = result.stats["energy_imbalance"]
    if share > ENERGY_BALANCE_WARNING and scenario.data["tether"]["damping"] == 0.0:
        warnings.warn(f"{scenario.name}: the energy balance is off by {share:.1%} of the energy change "
                      f"(E - E0 against the climber work and the remeshing): {sim.integrator} at dt = {sim.dt:g} s "
                      "does not resolve this run; compare with a smaller step", RuntimeWarning, stacklevel=2)
    return result


def _result(scenario, sim, names, times, records, status, message, wall0, setup_wall) -> Result:
    """A Result of the output rows recorded so far (the first n of each list: an
    interruption may have left one list a row longer than the other)."""
    n = min(len(times), len(records))
    times, records = times[:n], records[:n]
    wall = _time.perf_counter() - wall0
    stats = dict(sim.stats, wall_time=wall, setup_time=setup_wall, omega0=sim.omega0, mu=sim.mu,
                 simulated_time=times[-1] if n else 0.0)
    series, diagnostics, snapshots = _columns(sim, names, times, records)
    stats["energy_imbalance"] = energy_imbalance(diagnostics)
    return Result(scenario, names, np.array(times), series, diagnostics, snapshots, list(sim.events),
                  status, message, stats)


def _columns(sim, names, times, records):
    """The output series, diagnostics and snapshots of the row records
    (:meth:`Simulation._row_record`), by name; the same numbers as outputs(),
    diagnostics() and snapshot() at each row."""
    n = len(records)
    order = {nm: i for i, nm in enumerate(sim._output_plan().row_names)}
    vals = np.array([np.concatenate([r[0], r[1], (r[2], float(r[3]))]) for r in records]).reshape(n, len(order))
    series = {nm: vals[:, order[nm]] for nm in names}
    diagnostics = _diagnostics(np.array([r[4] for r in records]).reshape(n, rk.TENSIONS),
                               *(np.array([r[k] for r in records], float) for k in (5, 6, 7)))
    snapshots = {"snap_time": np.array(times),
                 "snap_offsets": np.concatenate([[0], np.cumsum([len(r[8]) for r in records])]),
                 **_snapshots([r[8] for r in records], [r[9] for r in records], [r[10] for r in records])}
    return series, diagnostics, snapshots


def _diagnostics(row, climber_work, remesh_energy, nodes) -> dict:
    """The diagnostics of row-kernel buffers ``row`` (..., TENSIONS): one state (a 1-D
    row and scalars) or one per output time (rows and arrays)."""
    kin, ela, grav = row[..., rk.KINETIC], row[..., rk.ELASTIC], row[..., rk.GRAVITY]
    h, r, vc = row[..., rk.H:rk.H + 3], row[..., rk.R_CM:rk.R_CM + 3], row[..., rk.V_CM:rk.V_CM + 3]
    return {"energy": kin + ela + grav, "energy_kinetic": kin, "energy_elastic": ela,
            "energy_gravity": grav, "climber_work": climber_work, "remesh_energy": remesh_energy, "nodes": nodes,
            "angular_momentum_x": h[..., 0], "angular_momentum_y": h[..., 1], "angular_momentum_z": h[..., 2],
            "cm_radius": np.sqrt(r[..., 0] * r[..., 0] + r[..., 1] * r[..., 1] + r[..., 2] * r[..., 2]),
            "cm_x": r[..., 0], "cm_y": r[..., 1], "cm_z": r[..., 2],
            "cm_vx": vc[..., 0], "cm_vy": vc[..., 1], "cm_vz": vc[..., 2]}


def _snapshots(qs: list, vs: list, meshes: list) -> dict[str, np.ndarray]:
    """The node arrays of states (q, v (N, 4) and their meshes), one after the other (copies)."""
    def cat(parts, tail=()):
        return np.concatenate(parts) if parts else np.zeros((0, *tail))
    return {"node_tether": cat([m.node_tether for m in meshes]), "node_r": cat([q[:, :3] for q in qs], (3,)),
            "node_v": cat([v[:, :3] for v in vs], (3,)), "node_p": cat([q[:, 3] for q in qs]),
            "node_pdot": cat([v[:, 3] for v in vs]), "node_mass": cat([m.node_mass for m in meshes])}
