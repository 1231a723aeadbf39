"""The advance loop: how a :class:`~pse_taichi.simulation.Simulation` goes from its time
to a target.  It plans the steps (:func:`pse_taichi.core.step_planner.plan_steps`), has
the stepper make them (one by one, or as runs: :meth:`pse_taichi.core.stepper.Stepper.march`),
retries a failed step at half its size, applies a kink's velocity jump, stops where two
climbers meet and asks the remesher and the contact monitor after each step.  Times in s.
"""
from __future__ import annotations

import math

import numpy as np

from .contact_monitor import ContactStop
from .core.step_planner import plan_steps
from .core.stepper import March, NewtonFailure
from .events import Event, SimulationStopped
from .model_setup import climber_pairs
from .scenario import DT_MIN, MIN_STEPS_PER_ORBIT


class AdvanceLoop:
    """The clock of one :class:`~pse_taichi.simulation.Simulation` (``sim``): its steps,
    the ramp after a restart and the kink due (``kink_pending``: the last step landed on
    a speed jump, whose velocity jump the next advance applies first)."""

    # at most this many steps are planned and made as one run (:meth:`run`)
    RUN_STEPS = 256

    def __init__(self, sim):
        self.sim = sim
        self.pairs = climber_pairs(sim.climbers, len(sim.params))   # (a, b): climbers that must not meet
        self.ramp = 1                    # steps are capped at dt / ramp (restart after a kink)
        self.kink_pending = False

    def step(self, h: float, h_next: float | None) -> int:
        """One step of h seconds (:meth:`Simulation.step`), telling the stepper the size of
        the step expected next (None: not known), which its last launch then starts
        (:meth:`Stepper.step`, ``following``)."""
        sim = self.sim
        # the contact check of the state this step starts from rides on its first launch
        contacts = sim.contacts
        check = contacts.due and sim.ev.n_tethers > 0
        contacts.due = False
        t1 = sim.t + h
        p = sim.stepper.ahead(t1)        # the material coordinates the last step was told of for this time
        if p is None:
            p = sim.p_target(t1)
        following = None if h_next is None else (h_next, sim.p_target(t1 + h_next))
        return sim.stepper.step(h, p, contacts.in_step if check else None, following)

    def advance_to(self, t_target: float, then: float | None, rows: "RowTimes | None" = None) -> bool:
        """:meth:`Simulation.advance` (t_target, then); ``rows``: the output rows of :meth:`advance_rows`,
        which runs of steps may pass (the row of t_target itself is the caller's)."""
        self._check_clock(t_target)
        sim = self.sim
        try:
            return self._advance(t_target, then, rows) and not sim.contacts.flush()
        except ContactStop:
            return False

    def advance_rows(self, rows: "RowTimes") -> bool:
        """advance(t_k, t_{k+1}) and the row of t_k for each output time t_k of ``rows``
        in turn, the same steps and numbers, but with runs of steps that pass output times
        (:meth:`run`): a row then costs its own work, not also a run's set-up.  Returns
        False where the run stopped at a contact (stop_at_contact), after that state's row."""
        while rows.k < rows.count:
            t_target, then = rows.goal()
            going = self.advance_to(t_target, then, rows)
            if rows.stopped:             # at an output time inside a run: its row is made
                return False
            rows.made(not going)
            if not going:
                return False
        return True

    def _check_clock(self, t_target: float) -> None:
        sim = self.sim
        dt, dt_max = sim.dt, 2.0 * math.pi / sim.omega0 / MIN_STEPS_PER_ORBIT
        if not (isinstance(dt, (int, float)) and DT_MIN <= dt <= dt_max):
            raise SimulationStopped(f"the internal step dt = {dt!r} s is outside [{DT_MIN:g}, {dt_max:.4g}] s "
                                    f"(the orbital period / {MIN_STEPS_PER_ORBIT}); state unchanged at "
                                    f"t = {sim.t:.6g} s")
        if not math.isfinite(t_target):
            raise SimulationStopped(f"advance: target time {t_target!r} s is not finite")

    def _advance(self, t_target: float, then: float | None, rows: "RowTimes | None" = None) -> bool:
        """The steps to t_target: the plan's first step, or a run of the plan's steps
        (:meth:`run`), until there; a kink's velocity jump where one is due."""
        sim = self.sim
        eps_t = 1e-9 * sim.dt
        while sim.t < t_target - eps_t:
            if self.kink_pending:
                if sim.contacts.flush():  # the state at a contact stop is the step's, not the jump's
                    return False
                sim.velocity_jump()
            if sim.controls:
                sim.control_now()
            targets = rows.ahead() if rows is not None else (t_target,) if then is None else (t_target, then)
            plan = plan_steps(sim.t, targets, sim.dt, sim._breaks, sim._jumps, self.ramp, self.RUN_STEPS + 1)
            first = plan[0]
            # the step after this one, where it is known: the stepper starts it with this
            # one's last launch
            h_next = plan[1].h if len(plan) > 1 else None
            # (with rows, a first step that lands on an output time may begin a run too)
            if h_next is not None and (rows is not None or not first.at_stop) and self.run(plan, rows):
                if rows is not None:     # the run may have passed output times and made their rows
                    if rows.stopped:
                        return False
                    t_target, then = rows.goal()
                continue
            self.take_step(first.h, h_next, first.kink)
        return True

    def run(self, plan: list, rows: "RowTimes | None" = None) -> int:
        """Make the first steps of ``plan`` (:func:`~pse_taichi.core.step_planner.plan_steps`
        from now) that the advance loop would make one by one with nothing between them,
        as one run of the stepper (:meth:`Stepper.march`, bit for bit the same steps):
        up to RUN_STEPS of them, while the climbers stay apart, up to the first kink, and
        without ``rows`` up to the first stop.  With ``rows`` (:meth:`advance_rows`) the
        run goes on past a stop as the next call would, and past an output time after its
        row is made there (the remeshing due first, then the contact check of that state,
        as at the end of a call).  The last step starts the plan's next one.  The
        remeshing rule is looked at after each step, as the loop does; a remeshing due
        ends the run there and is made.  Their material coordinates are made for the
        whole run at once.  Returns the number of steps made (0: no run of two steps or
        more, nothing done)."""
        sim = self.sim
        n = 0
        t_control = sim.next_control - 1e-9 * sim.dt   # a control instant ends a run: it changes a drive
        for s in plan[:self.RUN_STEPS]:
            if s.kink:
                break
            n += 1
            if (s.at_stop and rows is None) or s.t >= t_control:
                break
        if n < 2:
            return 0
        hs = [s.h for s in plan[:n + 1]]       # step j: hs[j] seconds, ending at ts[j]; the
        ts = [s.t for s in plan[:n + 1]]       # one after the run (which its last one starts)
        marks = [j for j in range(n) if plan[j].target >= 0] if rows is not None else []
        t_arr = np.array(ts)
        pos = [drv.positions(t_arr) for _node, drv in sim._p_slots]   # climbers first, then reels
        for a, b in self.pairs:          # _check_climber_gaps after each step, for the whole run
            close = np.flatnonzero(pos[b][:n] - pos[a][:n] < 1e-4 * sim.length_ref)
            if close.size:
                n = int(close[0])                  # that step is the loop's: it stops the run there
        if n < 2:
            return 0
        P = np.empty((len(ts), sim.mesh.n_nodes))
        P[:] = sim.mesh.node_p
        for (node, _drv), col in zip(sim._p_slots, pos):
            P[:, node] = col
        ps = list(P)
        ahead = sim.stepper.ahead(ts[0])
        if ahead is not None:
            ps[0] = ahead                     # the array the last step started this one with
        contacts = sim.contacts
        check, contacts.due = contacts.due, False
        contact = contacts.in_step if sim.ev.n_tethers > 0 else None
        following = (hs[n], ps[n]) if n < len(hs) else None
        due = []                               # the remeshing found due after a step
        remesher = sim.remesher
        marks = [j for j in marks if j < n - 1]   # (the last step's row is the caller's)
        row_times = {ts[j] for j in marks}

        def go_on() -> bool:
            if remesher is not None:
                due[:] = remesher.due()
                if due:
                    return False
            if sim.t in row_times:
                contacts.due = True
                stopped = contacts.flush()
                rows.made(stopped)
                return not stopped
            return True

        try:
            sim.stepper.march(March(hs[:n], ps[:n], contact, check_first=check, unchecked={j + 1 for j in marks},
                                    following=following, after=go_on if remesher is not None or row_times else None,
                                    at=None if remesher is not None else set(marks)))
        except NewtonFailure as exc:
            j = ts.index(sim.t) + 1 if sim.t in ts else 0   # the step that failed
            self.take_step(hs[j], None, False, failure=exc)
            return j + 1
        if due:                                # the run ended there: the loop's remeshing
            remesher.remesh(due)
            contacts.due = True
            return ts.index(sim.t) + 1
        if rows is not None and rows.stopped:
            return ts.index(sim.t) + 1
        contacts.due = True
        return n

    def take_step(self, h: float, h_next: float | None, landing_on_break: bool,
                  failure: NewtonFailure | None = None) -> None:
        """One step of the advance loop with its retries at half the step and what follows
        it (the climbers' gaps, a kink due, remeshing, the contact check due).
        ``failure``: the NewtonFailure of a first try of this step made already."""
        sim = self.sim
        attempt = 0
        while True:
            if failure is None:
                try:
                    self.step(h, h_next)
                    break
                except NewtonFailure as exc:
                    failure = exc
            sim.stats["rejected_steps"] += 1
            if attempt == sim.max_retries:
                sim.contacts.flush()
                sim.events.append(Event(sim.t, "newton_failure", {"message": str(failure)}))
                raise SimulationStopped(f"{failure}; gave up after {sim.max_retries} step halvings "
                                        f"(last h = {h:.3g} s)") from None
            sim.stats["retries"] += 1
            h *= 0.5
            h_next = None
            landing_on_break = False
            sim.depth = 0
            attempt += 1
            failure = None
        if self.ramp > 1 and sim.depth >= 2:
            self.ramp //= 2
        self._check_climber_gaps()
        if landing_on_break:
            self.kink_pending = True
        if sim.remesher is not None:
            sim.remesher.remesh()
        sim.contacts.due = True     # checked by the next step's first launch, or below

    def _check_climber_gaps(self) -> None:
        """Stop the run (last good state kept) when two climbers on one tether meet."""
        sim = self.sim
        for a, b in self.pairs:
            gap = sim.drives[b].position(sim.t) - sim.drives[a].position(sim.t)
            if gap < 1e-4 * sim.length_ref:
                sim.events.append(Event(sim.t, "climber_collision", {"climbers": f"{a + 1}-{b + 1}", "gap": gap}))
                raise SimulationStopped(f"climbers {a + 1} and {b + 1} on tether {sim.climbers[a].tether + 1} "
                                        f"meet at t = {sim.t:.6g} s (gap {gap:.3g} m)")


class RowTimes:
    """simulate()'s output times and the making of their rows, for
    :meth:`AdvanceLoop.advance_rows`: ``target(k)`` is the k-th output time (s),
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

    def ahead(self) -> "_Targets":
        """The output times from the next row's on (s), as a sequence for plan_steps."""
        return _Targets(self.target, self.k, self.count)

    def made(self, stopped: bool = False) -> None:
        """Make the row of the current state (``stopped``: a contact stops the run there)."""
        self.record()
        self.k += 1
        self.stopped = stopped


class _Targets:
    """``target(k)`` for k from ``k0`` to ``count - 1`` as a sequence (made on demand)."""
    __slots__ = ("target", "k0", "count")

    def __init__(self, target, k0: int, count: int):
        self.target, self.k0, self.count = target, k0, count

    def __len__(self) -> int:
        return self.count - self.k0

    def __getitem__(self, i: int) -> float:
        return self.target(self.k0 + i)
