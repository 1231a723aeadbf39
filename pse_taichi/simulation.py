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
from dataclasses import dataclass, replace

import numpy as np

from .core.assembly import NewtonSystem
from .core.constants import MU_EARTH
from .core.evaluators import ElementEvaluator
from .core.mesh import SupportConstraints
from .core.step_planner import next_break
from .core.stepper import StepState, Stepper
from .advance_loop import AdvanceLoop, RowTimes
from .contact_monitor import ContactMonitor
from .events import Event, SimulationStopped
from .output_recorder import OutputRecorder, RowRecord, columns, snapshots
from .remesh_scheduler import RemeshScheduler
from . import model_setup as setup
from . import reel_control
from .scenario import CLIMBER_SPEED_SHARE, Scenario, ScenarioError, axial_wave_speed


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


def _step_state(name: str) -> property:
    """The stepper's state attribute ``name`` (a field of its StepState), read and written."""
    return property(attrgetter("stepper." + name),   # (read at every step: attrgetter, not a lambda)
                    lambda self, value: setattr(self.stepper, name, value),
                    doc=f"StepState.{name} of the stepper")


class Simulation:
    """One PSE model and its state.  All quantities SI (m, s, kg, N, rad).

    The conductor of a run: it is set up from the scenario (:mod:`pse_taichi.model_setup`),
    holds the climbers' drives and the state, and has its parts do the work:

    - ``stepper`` (:class:`~pse_taichi.core.stepper.Stepper`): the Newton step; it holds t,
      q, v, acc and the integrator's history (the attributes of those names are the
      stepper's; get_state/set_state keep them as one :class:`~pse_taichi.core.stepper.StepState`);
    - ``loop`` (:class:`~pse_taichi.advance_loop.AdvanceLoop`): the steps to a target,
      planned (:func:`~pse_taichi.core.step_planner.plan_steps`) and made by the stepper;
    - ``remesher`` (:class:`~pse_taichi.remesh_scheduler.RemeshScheduler`, None on a fixed
      mesh) and ``contacts`` (:class:`~pse_taichi.contact_monitor.ContactMonitor`): asked
      after each step;
    - ``recorder`` (:class:`~pse_taichi.output_recorder.OutputRecorder`): the output rows.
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
        initial = scenario.initial
        self.scenario = scenario
        solver = scenario.solver
        self.mu = mu
        self.climbers = scenario.climbers()
        self.integrator = solver.integrator
        self.dt = solver.dt
        self.max_iter = solver.max_iterations
        self.max_retries = solver.max_retries
        self.length_ref = scenario.tether.length
        self.tol = solver.tolerance * self.length_ref
        self.params = scenario.tether_params()
        self.mesh = setup.scenario_mesh(scenario, self.params, self.climbers)
        self.rule = setup.remesh_rule(scenario, self.params)
        self.drives = setup.climber_drives(self.climbers, self.mesh, self.params, self.rule)
        # the reeling ends (core/reel.py): their end node's p is prescribed as a climber's
        self.reels = setup.reels(scenario, self.params, self.mesh, self.rule, self.climbers, self.drives)
        self.remesh_energy = 0.0         # energy changed by remeshing events (node removals), J
        self.events: list[Event] = []
        # the Newton step; it holds t, q, v, acc, ... (the properties above)
        self.stepper = Stepper(self.integrator, self.tol, self.max_iter)
        self.contacts = ContactMonitor(self.stepper, scenario.contact_distance(), scenario.contact.stop, self.events)
        self.recorder = OutputRecorder(self.contacts, mu)
        self.remesher = RemeshScheduler(self) if self.rule is not None else None
        self.loop = AdvanceLoop(self)    # the clock: the steps to a target
        self.controls: list[reel_control.ReelController] = []
        self._rebuild()
        q, omega = setup.initial_state(scenario, initial, self.mesh, self.support, self.ev, self.climbers,
                                       self.params, mu)
        self.initial = initial
        self.omega0 = omega
        # the reels whose rate is fed back from the libration (reel_control.py)
        self.controls = reel_control.controllers(scenario, self.reels, omega)
        self._set_breaks()
        ecc = scenario.orbit.eccentricity
        rate = omega * math.sqrt(1.0 + ecc)  # perigee: rigid rotation at the orbital rate there
        # Before t = 0 the PSE rotates rigidly, so BDF2 can start from the exact history
        # at t = -dt, unless a climber starts moving at t = 0 (a kink: start with BE).
        v, acc, q_prev, v_prev = setup.rigid_rotation(q, rate, self.dt)
        self.stepper.state = StepState(t=0.0, q=q, v=v, acc=acc, acc_b=acc, q_prev=q_prev, v_prev=v_prev,
                                       h_prev=self.dt)
        moving_at_start = any(drv.rate(0.0) != 0.0 for _node, drv in self._p_slots)
        # away from the equilibrium the rigid history is no solution: start like after a
        # kink (the consistent acceleration, Backward Euler steps of dt/64 first)
        restart = moving_at_start or initial != "equilibrium"
        self.depth = 2 if ecc == 0.0 and not restart else 0
        self.loop.kink_pending = restart
        self.mult = np.zeros(self.newton.n - 4 * self.mesh.n_nodes)
        self.climber_work = 0.0          # the drives' work, int -lambda pdot dt over climbers and reels, J
        self.power = 0.0                 # drive power at the current step, W
        self.stats = {"steps": 0, "newton_iterations": 0, "factorizations": 0, "lu_kept_at_switch": 0, "retries": 0,
                      "rejected_steps": 0}
        self.stepper.stats = self.stats  # the stepper counts steps, iterations, factorizations
        self.contacts.take_geometry()

    @property
    def contact_event(self) -> Event | None:
        """The first contact of the run (:class:`~pse_taichi.contact_monitor.ContactMonitor`), or None."""
        return self.contacts.event

    @property
    def stop_at_contact(self) -> bool:
        """Whether the first contact stops the run (the scenario's ``contact.stop``)."""
        return self.contacts.stop

    @property
    def row_ev(self):
        """The row kernel's evaluator of the current mesh (:class:`~pse_taichi.core.row_kernel.RowEvaluator`)."""
        return self.recorder.row_ev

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
        self.contacts.take_geometry()

    def _rebuild(self) -> None:
        """The evaluators, constraints and Newton system of the current mesh."""
        t = self.scenario.tether
        for reel in self.reels:   # a new mesh has the satellites' masses at t = 0
            self.mesh.node_mass[reel.node(self.mesh)] = reel.mass(reel.drive.position(self.t))
        self.support = SupportConstraints(self.mesh, t.spacing_top, t.spacing_bottom)
        self.ev = ElementEvaluator(self.mesh.elem_nodes, self.mesh.elem_prop, self.mesh.node_mass, self.mu,
                                   tether_offsets=self.mesh.tether_offsets)
        self.newton = NewtonSystem(self.mesh, self.support)
        self.contacts.bind(self.mesh)
        self.recorder.bind(self.mesh, [reel.tether for reel in self.reels])
        self.stepper.bind(self.mesh, self.support, self.ev, self.newton, self.reels)
        self._set_breaks()

    def _set_breaks(self) -> None:
        """The drives' breakpoints (steps land on each) and among them the speed jumps
        (impulses: :meth:`velocity_jump`); at the others only the acceleration jumps.
        Called wherever the drives or the mesh change: the step the stepper started for
        the old ones and the time before which no remeshing can fall due no longer hold."""
        self.stepper.forget_ahead()
        if self.remesher is not None:
            self.remesher.forget()
        # (mesh node, drive) of each climber, in the climbers' order, then of each reeling
        # end: for p_target and the loop's runs
        self._p_slots = [(int(self.mesh.climber_node[c.index]), drv) for c, drv in zip(self.climbers, self.drives)]
        self._p_slots += [(reel.node(self.mesh), reel.drive) for reel in self.reels]
        # the control instants are breakpoints too: each changes its reel's drive from there
        self._breaks = sorted({t for _n, dr in self._p_slots for t in dr.breakpoints()}
                              | {c.t_next for c in self.controls if math.isfinite(c.t_next)})
        self._jumps = {t for _n, dr in self._p_slots for t in dr.speed_jumps()}

    # ----- prescribed material coordinates ---------------------------------
    def p_target(self, t: float) -> np.ndarray:
        """The material coordinates of the nodes at time t (m): the climbers' nodes where
        their drives put them, the others where they are."""
        p = self.mesh.node_p.copy()
        for node, drv in self._p_slots:
            p[node] = drv.position(t)
        return p

    def reel_nodes(self) -> list[int]:
        """The end nodes of the reels, in the order of the ``[[reel]]`` tables."""
        return [reel.node(self.mesh) for reel in self.reels]

    def reel_lengths(self) -> list[float]:
        """The free (unstretched) length p_N - p_0 of each reel's tether now, m."""
        off = self.mesh.tether_offsets
        return [float(self.q[off[r.tether + 1] - 1, 3] - self.q[off[r.tether], 3]) for r in self.reels]

    def sync_reel_masses(self) -> None:
        """Give the mesh and the output rows the reels' satellites' masses of the current
        state, m(p) (the step kernel computes them at each step; observables read the mesh)."""
        for reel in self.reels:
            node = reel.node(self.mesh)
            m = reel.mass(float(self.q[node, 3]))
            self.mesh.node_mass[node] = m
            self.recorder.set_node_mass(node, m)

    def next_break(self, t: float) -> float:
        """The first breakpoint of the drives after t (s); inf if none."""
        return next_break(t, self._breaks, self.dt)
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
        return self._set_drive_speed(self.drives[index], speed)

    def _set_drive_speed(self, drv, speed: float, limits: tuple[float, float] | None = None) -> float | None:
        """``drv`` at ``speed`` (m/s, up > 0) from now on, stopping at ``limits`` (m; None:
        the drive's own): a kink of the schedule (:meth:`velocity_jump` at the next step)."""
        if drv.rate(self.t) == -speed:
            return None
        t_hit = drv.set_speed(self.t, speed, limits)
        self._set_breaks()
        self.loop.kink_pending = True
        return t_hit

    def reel(self, tether: int, end: str):
        """The :class:`~pse_taichi.core.reel.Reel` at the ``end`` ("top" or "bottom") of
        tether ``tether`` (0-based); ValueError where that end has no ``[[reel]]``."""
        for reel in self.reels:
            if reel.tether == tether and reel.end == end:
                return reel
        have = ", ".join(f"the {r.end} of tether {r.tether}" for r in self.reels) or "none"
        raise ValueError(f"no reel at the {end!r} end of tether {tether!r} (0-based); the reels: {have}")

    def reel_limits(self, reel, planned: bool = False) -> tuple[float, float]:
        """The material coordinates (m, lo and hi) of the end node of ``reel`` between which a
        run-time rate moves it: the drive's free-length limits, narrowed so that the end
        element keeps a length as the scenario's check of a profile requires
        (:func:`pse_taichi.model_setup.reels`): on a fixed mesh a tenth of its initial length
        off the neighbouring node and the tracks of its tether's climbers, with remeshing
        L_min/2 off those tracks (:meth:`climber_limits`; :meth:`set_climber_limits`
        narrows them).  ``planned``: off the climbers' planned trajectories (their drives'
        extent) instead of their limits: a controlled reel, whose climbers follow their
        schedules or inputs, each change of which the next control instant sees."""
        lo, hi = reel.drive.limits
        bottom = reel.end == "bottom"
        if self.rule is None:
            nb = reel.node(self.mesh) + (-1 if bottom else 1)
            p_nb = float(self.mesh.node_p[nb])      # a fixed mesh's node_p is the initial one
            # a climber's node as the neighbour moves: its track stands for it below
            stops = [] if nb in set(self.mesh.climber_node.tolist()) else [p_nb]
            keep = 0.1 * abs(reel.p_start - p_nb)
        else:
            keep, stops = 0.5 * self.rule.min_ratio * self.rule.standard[reel.tether], []
        reach = (lambda d: d.extent()) if planned else (lambda d: d.limits)
        stops += [reach(d)[1] if bottom else reach(d)[0] for c, d in zip(self.climbers, self.drives)
                  if c.tether == reel.tether]
        if bottom:
            return max([lo] + [x + keep for x in stops]), hi
        return lo, min([hi] + [x - keep for x in stops])

    def set_reel_rate(self, tether: int, end: str, rate: float) -> float | None:
        """Pay tether ``tether`` (0-based) out at its ``end`` ("top" or "bottom", an end with a
        ``[[reel]]``) at ``rate`` m/s of unstretched length from now on (negative: reel in),
        as :meth:`set_climber_speed` drives a climber: the reel's profile is cut here, a jump
        of the rate is an impulse, and the reel stops where the end node reaches
        :meth:`reel_limits` (the free-length limits).

        Returns the time it will reach a limit, or None.  ValueError (nothing changed) for an
        end without a reel, or a rate that is not finite or not below the tether's axial wave
        speed sqrt(E/rho) (m/s).
        """
        reel = self.reel(tether, end)
        if any(c.reel is reel for c in self.controls):
            raise ValueError(f"the reel at the {end} of tether {tether} is driven by its libration control "
                             "(control = 'libration'); its rate cannot be set")
        rate = float(rate)
        c_ax = CLIMBER_SPEED_SHARE * axial_wave_speed(self.scenario.data)
        if not (math.isfinite(rate) and abs(rate) < c_ax):
            raise ValueError(f"reel rate at the {end} of tether {tether}: {rate!r} m/s must be finite and below "
                             f"the tether's axial wave speed sqrt(E/rho) = {c_ax:.6g} m/s in magnitude")
        # the drive's speed is positive upward (pdot = -speed): paying out moves the bottom
        # end down (pdot = +rate) and the top end up (pdot = -rate), as scenario.reel_drive
        speed = -rate if end == "bottom" else rate
        return self._set_drive_speed(reel.drive, speed, self.reel_limits(reel))

    def ramp_reel(self, reel, rate: float, duration: float) -> None:
        """Take ``reel``'s rate (m/s of unstretched length paid out, negative in) linearly from
        its rate now to ``rate`` over ``duration`` s and hold it, stopping at
        :meth:`reel_limits`: a continuous rate, so no impulse (the libration control's
        command, :mod:`pse_taichi.reel_control`)."""
        speed = -rate if reel.end == "bottom" else rate
        reel.drive.ramp_to(self.t, duration, speed, self.reel_limits(reel, planned=True))
        self._set_breaks()

    @property
    def next_control(self) -> float:
        """The next instant of a reel's libration control, s (inf: none)."""
        return min((c.t_next for c in self.controls), default=math.inf)

    def control_now(self) -> None:
        """Make the libration controls' updates due at the current time."""
        for c in reel_control.due(self.controls, self.t, 1e-9 * self.dt):
            c.update(self)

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
        for node, drv in self._p_slots:
            rates[node] = drv.rate(self.t)
        dT = self.stepper.velocity_jump(self.p_target(self.t), rates, self.dt / self.RAMP)
        if remesh:
            self.remesh_energy += dT
        else:
            self.climber_work += dT
        self.loop.ramp = self.RAMP
        self.loop.kink_pending = False

    # ----- driving the clock (:class:`~pse_taichi.advance_loop.AdvanceLoop`) --------
    def step(self, h: float) -> int:
        """Advance by h seconds.  Returns the Newton iteration count; raises NewtonFailure.

        The state is unchanged unless the step succeeds (:class:`pse_taichi.core.stepper.Stepper`).
        Its last launch also starts a next step of the same size, so that a loop of
        ``step(h)`` needs one launch per Newton iteration (the same numbers; a call of
        another size starts afresh).
        """
        return self.loop.step(h, h)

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
        return self.loop.advance_to(t_target, then)

    # ----- output rows -------------------------------------------------------
    def output_names(self) -> list[str]:
        """The names of :meth:`outputs`, in the order of a result's columns (:mod:`pse_taichi.outputs`)."""
        return self.recorder.plan.names

    def outputs(self, reset_window: bool = True) -> dict[str, float]:
        """Current outputs by name (SPEC 5).  separation_min covers every step since the last reset."""
        self.sync_reel_masses()
        return self.recorder.outputs(self.q, self.v, reset_window)

    def _row_record(self) -> RowRecord:
        """The output row and diagnostics of the current state, for :func:`simulate`
        (:meth:`OutputRecorder.record`); resets the separation window as outputs() does."""
        self.sync_reel_masses()
        # a reel changes the mesh's masses in place: the row keeps those of its time
        mesh = replace(self.mesh, node_mass=self.mesh.node_mass.copy()) if self.reels else self.mesh
        return self.recorder.record(self.q, self.v, mesh, self.climber_work, self.remesh_energy)

    def diagnostics(self) -> dict[str, float]:
        """Energy (J), angular momentum (kg m^2/s), centre of mass (m, m/s) of the current
        state, the climber work and remeshing energy so far (J), the node count."""
        self.sync_reel_masses()
        return self.recorder.diagnostics(self.q, self.v, self.mesh, self.climber_work, self.remesh_energy)

    def snapshot(self) -> dict[str, np.ndarray]:
        return snapshots([self.q], [self.v], [self.mesh])

    # ----- state for restarts and FMU rollback ----------------------------
    # the integrator's state is the stepper's StepState, the contact checks' the
    # ContactMonitor's (under its STATE keys); these are the conductor's and its clock's
    def get_state(self) -> dict:
        """A deep copy of everything that determines the future of the run (picklable)."""
        import copy
        s = {"mesh": copy.deepcopy(self.mesh), "_ramp": self.loop.ramp, "remesh_energy": self.remesh_energy,
             "_kink_pending": self.loop.kink_pending, **self.contacts.state()}
        s["step"] = self.stepper.state.copy()
        s["drives"] = [d.state() for d in self.drives]
        s["reels"] = [r.drive.state() for r in self.reels]
        s["controls"] = [c.state() for c in self.controls]
        s["events"] = copy.deepcopy(self.events)
        s["stats"] = dict(self.stats)
        return s

    def set_state(self, s: dict) -> None:
        import copy
        self.mesh, self.remesh_energy = copy.deepcopy(s["mesh"]), s["remesh_energy"]
        self.loop.ramp, self.loop.kink_pending = s["_ramp"], s["_kink_pending"]
        self.contacts.restore(s)
        self.stepper.state = s["step"].copy()
        self._rebuild()  # the mesh may differ (remeshing); the buffers follow it
        for d, ds in zip(self.drives, s["drives"]):
            d.restore(ds)
        for r, ds in zip(self.reels, s.get("reels", ())):
            r.drive.restore(ds)
        for c, cs in zip(self.controls, s.get("controls", ())):
            c.restore(cs)
        self._set_breaks()
        self.events = self.contacts.events = copy.deepcopy(s["events"])
        self.stepper.stats = self.stats = dict(s["stats"])


# The presets balance their energy to <= 0.13 % of the energy change (the moving-mesh cases,
# stopping at contact; 0.16 % for J through contact; <= 0.004 % for A-G); J at 128 elements
# per tether and dt = 0.5 s is off by 13 %, BDF2 at 0.5 s on J by 1.5 % (its damping).
ENERGY_BALANCE_WARNING = 0.01


def energy_residual(diagnostics: dict) -> np.ndarray:
    """(E - E0) - W - E_remesh at each output row, J (W the climber work, the reels' included): zero for a run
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


def run_span(scenario: Scenario, t_end: float | None = None,
             output_interval: float | None = None) -> tuple[float, float]:
    """The end time and the output interval (s) of a run: those given, else the
    scenario's; :class:`ScenarioError` unless both are finite and > 0."""
    t_end = scenario.solver.t_end if t_end is None else t_end
    dto = scenario.solver.output_interval if output_interval is None else output_interval
    if not (t_end > 0 and math.isfinite(t_end)):
        raise ScenarioError(f"t_end must be > 0, got {t_end}")
    if not (dto > 0 and math.isfinite(dto)):
        raise ScenarioError(f"output_interval must be > 0, got {dto}")
    return t_end, dto

def output_rows(t_end: float, dto: float, record) -> RowTimes:
    """simulate()'s output rows after t = 0: every ``dto`` s, and ``t_end`` where it is not
    one of them (s); ``record()`` makes a row."""
    n_out = int(math.floor(t_end / dto + 1e-9))
    count = n_out + (1 if n_out == 0 or t_end - dto * n_out > 1e-9 * dto else 0)

    def target(k: int) -> float:     # the k-th output time after t = 0, s
        return dto * (k + 1) if k < n_out else t_end

    return RowTimes(target, count, record)


def energy_warning(result: Result) -> str | None:
    """The warning an undamped run's energy balance calls for (its share of the energy
    change above ENERGY_BALANCE_WARNING), or None."""
    share, sc = result.stats["energy_imbalance"], result.scenario
    if not (share > ENERGY_BALANCE_WARNING and sc.tether.damping == 0.0):
        return None
    return (f"{sc.name}: the energy balance is off by {share:.1%} of the energy change (E - E0 against the "
            f"climber work and the remeshing): {sc.solver.integrator} at dt = {sc.solver.dt:g} s does not resolve "
            "this run; compare with a smaller step")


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
    t_end, dto = run_span(scenario, t_end, output_interval)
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
        try:
            going = sim.loop.advance_rows(output_rows(t_end, dto, record))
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
    if (text := energy_warning(result)) is not None:
        warnings.warn(text, RuntimeWarning, stacklevel=2)
    return result


def _result(scenario, sim, names, times, records, status, message, wall0, setup_wall) -> Result:
    """A Result of the output rows recorded so far (the first n of each list: an
    interruption may have left one list a row longer than the other)."""
    n = min(len(times), len(records))
    times, records = times[:n], records[:n]
    wall = _time.perf_counter() - wall0
    stats = dict(sim.stats, wall_time=wall, setup_time=setup_wall, omega0=sim.omega0, mu=sim.mu,
                 simulated_time=times[-1] if n else 0.0)
    # the layout of the first row, whose plan gave ``names``: columns() refuses a row of another
    row_names = records[0].row_names if records else sim.recorder.plan.row_names
    series, diagnostics, snaps = columns(row_names, names, times, records)
    stats["energy_imbalance"] = energy_imbalance(diagnostics)
    return Result(scenario, names, np.array(times), series, diagnostics, snaps, list(sim.events),
                  status, message, stats)
