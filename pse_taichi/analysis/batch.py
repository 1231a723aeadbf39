"""Members of one scenario stepped together: K runs as one stacked system.

A member's step on the paper's small meshes is mostly fixed cost (the kernel launch, the
Python of the step, the bookkeeping; ``benchmarks/batch_solvers.py``).  Members of one
scenario share the mesh layout, the drives' breakpoints and so the plan of steps, so
:func:`run_batch` steps them as one *stacked* model: the K members' meshes laid side by
side (K x m tethers, nodes and elements renumbered), each member's support constraints on
its own end nodes, so that the Newton matrix is block diagonal.  One
:class:`~pse_taichi.core.stepper.Stepper` on the stacked mesh makes every step for all
of them: one kernel launch per Newton iteration over all members' elements, one SuperLU
factorization and solve of the block-diagonal matrix, the Python of the step and of the
advance loop once.

**A member is its single run, bit for bit.**  Each member keeps its own Newton decisions
(:mod:`pse_taichi.core.blocks`: its convergence, the refresh and age of its part of the
factorized matrix, its slack/taut pattern), and the stacked factorization (``solver``
"superlu", the default) eliminates each member's block as the member's own factorization
does (its columns in the order SuperLU chooses for the member alone), so each member's
iterates, rows, events and status are those of :func:`~pse_taichi.simulation.simulate`
of it on the same machine (tests/analysis/test_batch.py).  That solve is no cheaper per
member than a single run's: a batch saves the launches and the Python, not the linear
algebra (``benchmarks/batch_throughput.py`` measures what that gives).  ``solver``
"dense" solves each member's block with its own dense inverse
(:class:`~pse_taichi.core.blocks.DenseBlockLU`): cheaper, and each member then follows
its single run to rounding, carried by the dynamics (docs/validation.md: ~1e-13 rad for
J over 1000 s, ~1e-9 rad for C over its whole transfer), its numbers independent of the
batch it is in.

Per member, from its own :class:`~pse_taichi.simulation.Simulation` (set up, prepared and
recorded as :func:`~pse_taichi.simulation.simulate` does): the output rows, the contact
checks (the stacked kernel computes the separations of each member's adjacent tether
pairs, not of the pairs across two members; each member's monitor gets its own pairs; the
along-track gaps, whose change of sign is a pass-through, are taken in the stacked
model's frame, the mean of all members' main satellites, which differs from a member's
own by its nudge: a pass-through within that of zero gap could be seen a step apart),
the events and the status.  A member that touches
with ``contact.stop`` stops there, its last row made as the single run makes it; it is
still carried by the stacked system (its rows are no longer recorded) until the batch
ends.  The drives' power and work are each member's (:mod:`pse_taichi.core.blocks`), so
its energy balance is its single run's; not per member are the Newton statistics
(iterations, factorizations, wall time: the batches').

**Remeshing.**  Each member's own remesher looks at its slice of the state after each
step.  Where a remeshing falls due for any member, the stacked run ends there: every
member's state goes back to its own Simulation, those due remesh as their single runs do,
and the live members form new batches, one per group whose meshes, clocks (time, step,
restart ramp) and drives are alike, each member carrying its part of the factorized
matrix into its new batch (a member alone is a batch of one).  Members nudged by a
rounding-level ``eps`` remesh together and stay one batch; members that part (other
sampled values) are regrouped where they meet again.  A regrouping costs a new stacked
model (its set-up and one factorization).

Members that cannot share a batch run singly (:func:`simulate`): reels (their satellites'
masses follow p in the kernel per mesh), members whose drives, solver or contact settings
differ, and every member of a batch whose stacked system needed a step halving or stopped
(a Newton failure of one member would halve the step of all, so the batch is rerun as
single runs; its time is then spent twice).  Units SI (m, s).
"""
from __future__ import annotations

import math
import operator
import time
import warnings
from collections.abc import Callable, Sequence

import numpy as np

from ..core import remesh
from ..core.assembly import NewtonSystem
from ..core.blocks import BlockNewton, check_solver
from ..core.evaluators import ElementEvaluator
from ..core.mesh import Mesh, SupportConstraints
from ..core.stepper import StepState
from ..events import SimulationStopped
from ..scenario import Scenario
from ..simulation import Simulation, _result, energy_warning, output_rows, run_span, simulate


def stack_meshes(meshes: Sequence[Mesh]) -> Mesh:
    """The meshes of K members side by side: member i's nodes, elements, tethers and
    climbers follow those of members 0..i-1 (all meshes of one layout: same counts)."""
    n, c, m = meshes[0].n_nodes, len(meshes[0].climber_node), meshes[0].n_tethers
    cat = np.concatenate
    return Mesh(node_tether=cat([x.node_tether + i * m for i, x in enumerate(meshes)]),
                node_p=cat([x.node_p for x in meshes]),
                node_climber=cat([np.where(x.node_climber >= 0, x.node_climber + i * c, -1)
                                  for i, x in enumerate(meshes)]),
                node_mass=cat([x.node_mass for x in meshes]),
                tether_offsets=cat([[0]] + [x.tether_offsets[1:] + i * n for i, x in enumerate(meshes)]),
                elem_nodes=cat([x.elem_nodes + i * n for i, x in enumerate(meshes)]),
                elem_tether=cat([x.elem_tether + i * m for i, x in enumerate(meshes)]),
                elem_prop=cat([x.elem_prop for x in meshes]),
                climber_node=cat([x.climber_node + i * n for i, x in enumerate(meshes)]))


class StackedSupport(SupportConstraints):
    """Each member's support constraints on its own nodes of the stacked mesh (member i's
    rows after those of members 0..i-1), so the constraints couple only within a member."""

    def __init__(self, supports: Sequence[SupportConstraints], n_nodes: int):
        off = [i * n_nodes for i in range(len(supports))]
        self.dist = [(j + o, k + o, D) for o, s in zip(off, supports) for (j, k, D) in s.dist]
        self.lin = [(j + o, a + o, b + o, w) for o, s in zip(off, supports) for (j, a, b, w) in s.lin]
        self.n = len(self.dist) + 3 * len(self.lin)
        self._g_lin = [g for s in supports for g in s._g_lin]


class _MemberView:
    """What a member's contact monitor (``t``, ``q``, ``mesh``) and remesher (also
    ``rule``, ``_p_slots``, ``reel_nodes``: the member's own) read of "its" simulation
    while it is stepped in a batch: the stacked stepper's time and the member's slice of
    its positions, the rest the member's."""

    def __init__(self, sim: Simulation, stepper, index: int):
        self._sim, self._st = sim, stepper
        n = sim.mesh.n_nodes
        self._rows = slice(index * n, (index + 1) * n)

    @property
    def t(self) -> float:
        return self._st.t

    @property
    def q(self) -> np.ndarray:
        return self._st.q[self._rows]

    def __getattr__(self, name):
        return getattr(self._sim, name)


class _ContactRouter:
    """The stacked run's contact monitor: each live member's monitor gets the separations
    and gaps of its own tether pairs (the kernel skips the pairs across two members), and
    the last row of a member that stops at a contact is made.  It stops the stacked run
    only when no member is left.

    After most steps every member's pairs are apart and no gap changed its sign, and then
    no monitor would do more than keep the separations, the gaps and the least separation
    of its window: the router keeps them for all members at once (:class:`_Quiet`) and
    hands them to the monitors (:meth:`sync`) before anything reads one, or where a step
    is not quiet, whose check each monitor then makes itself."""

    def __init__(self, batch: "_Batch", due: bool):
        self.batch = batch
        self.due = due
        self.quiet: _Quiet | None = None

    def sync(self) -> None:
        """The monitors' state up to date (the quiet steps' separations, gaps and least
        separation handed over)."""
        if self.quiet is not None:
            self.quiet.hand_over()
            self.quiet = None

    def _deliver(self, sep, gaps) -> bool:
        b = self.batch
        if b.m < 2:                      # one tether per member: no pairs of its own
            return False
        quiet = self.quiet
        if quiet is None:
            quiet = self.quiet = _Quiet.of(b)
        if quiet is not None:
            if quiet.take(sep, gaps):
                for i in quiet.others:   # the members past a contact that goes on
                    self._apply(i, sep, gaps)
                return False
            self.sync()
        for i in list(b.live):
            if self._apply(i, sep, gaps):
                b.stop_member(i)
        return not b.live

    def _apply(self, i: int, sep, gaps) -> bool:
        lo = i * self.batch.m
        pairs = self.batch.m - 1
        return self.batch.members[i].contacts.apply(sep[lo:lo + pairs], gaps[lo:lo + pairs])

    def in_step(self, sep, gaps) -> None:
        from ..contact_monitor import ContactStop
        if self._deliver(sep, gaps):
            raise ContactStop

    def flush(self) -> bool:
        if not self.due:
            return False
        self.due = False
        b = self.batch
        st = b.sim.stepper
        if st.started and st.ev.n_tethers > 0:
            return self._deliver(*st.ev.contact_result())
        self.sync()
        for i in list(b.live):
            if b.members[i].contacts.check():
                b.stop_member(i)
        return not b.live

    def take_geometry(self) -> None:
        pass


_positive = (0.0).__lt__


class _Quiet:
    """The contact state of a batch's live members without a contact, kept by the router
    while each step is quiet for all of them: every pair at least the contact distance
    apart and every gap of the sign it had (the steps after which
    :meth:`~pse_taichi.contact_monitor.ContactMonitor.apply` only keeps the separations,
    the gaps and the window's least separation).  Member by member, in Python floats as
    the monitors keep them, so that what :meth:`hand_over` gives each monitor is what its
    own checks would have left (the least of the separations is exact whatever the order)."""

    def __init__(self, batch: "_Batch", members: list[int], others: list[int]):
        self.batch, self.members, self.others = batch, members, others
        m = batch.m
        self.pairs = m - 1
        index = [i * m + j for i in members for j in range(m - 1)]
        # the members' own pairs of the stacked lists, as a tuple
        self.get = (operator.itemgetter(*index) if len(index) > 1
                    else (lambda x, k=tuple(index): tuple(x[j] for j in k)))
        self.kept: list[tuple] = []      # the separations of each quiet step
        mons = [batch.members[i].contacts for i in members]
        self.distance = float(mons[0].distance) if mons else math.inf
        self.gaps = tuple(g for mon in mons for g in mon.last_gap)

    @classmethod
    def of(cls, batch: "_Batch") -> "_Quiet | None":
        """The quiet state from the monitors' own, or None where a monitor has not yet
        made a check (its gaps are the first)."""
        members, others = [], []
        for i in batch.live:
            mon = batch.members[i].contacts
            if mon.event is not None:
                others.append(i)
            elif len(mon.last_gap) != batch.m - 1 or len(mon.sep_now) != batch.m - 1:
                return None
            else:
                members.append(i)
        return cls(batch, members, others)

    def take(self, sep, gaps) -> bool:
        """The check of one step's separations and gaps (the stacked run's lists): True,
        and kept, where it is quiet for every member; False (nothing kept) where not (a
        NaN is never quiet: the monitor's own check decides then)."""
        s, g = self.get(sep), self.get(gaps)
        if all(map(self.distance.__le__, s)) and all(map(_positive, map(operator.mul, g, self.gaps))):
            self.kept.append(s)
            self.gaps = g
            return True
        return False

    def hand_over(self) -> None:
        """Each member's monitor gets its separations and gaps of the last quiet step and
        the least separation of the quiet steps in its window."""
        if not self.kept:
            return
        p = self.pairs
        seps = self.kept[-1]
        least = [min(pair) for pair in zip(*self.kept)]     # each pair's, over the quiet steps
        for j, i in enumerate(self.members):
            mon = self.batch.members[i].contacts
            part = slice(j * p, (j + 1) * p)
            mon.sep_now, mon.last_gap = list(seps[part]), list(self.gaps[part])
            w = min(least[part])
            if w < mon.window_min:
                mon.window_min = w


class _Regroup(Exception):
    """A remeshing is due for some members after the last step: the stacked run ends there
    (``ops``: the batch's member index -> its operations)."""

    def __init__(self, ops: dict):
        super().__init__("remeshing due")
        self.ops = ops


class _BatchRemesher:
    """The stacked run's remesher: each live member's own, on its slice of the state (its
    rule, its mesh); a remeshing due for any of them ends the stacked run (_Regroup).
    Before ``quiet``, no member's can fall due (each one's own quiet time, none waiting
    for a merge), and no member is asked."""

    def __init__(self, batch: "_Batch"):
        self.batch = batch
        self.quiet = -math.inf
        self.found: dict = {}
        self.waiting: _WaitingMerges | None = None

    def forget(self) -> None:
        self.quiet = -math.inf
        self.waiting = None

    def due(self) -> list:
        b = self.batch
        t = b.sim.stepper.t
        if t < self.quiet:
            return []
        w = self.waiting
        if w is not None and t < w.until and not w.fall_due(b.sim.stepper.q):
            return []          # what each member's due() would say: nothing
        found, quiet, until = {}, math.inf, math.inf
        for i in b.live:
            r = b.members[i].remesher
            ops = r.due()
            if ops:
                found[i] = ops
            quiet = min(quiet, -math.inf if r.waiting else r.quiet_until)
            until = min(until, r.quiet_until)
        self.quiet, self.found = quiet, found
        self.waiting = None if found or quiet > t else _WaitingMerges(b, until)
        return list(found.items())

    def remesh(self, ops=None) -> None:
        if ops is None and not self.due():
            return
        raise _Regroup(self.found)


class _WaitingMerges:
    """The merges the live members' remeshers wait for (each one's ``waiting``), in the
    stacked model's node numbers, tested for all members at once: before ``until`` (the
    least of the members' quiet times) a member's ``due()`` makes only these tests
    (:func:`~pse_taichi.core.remesh.merge_falls_due`), which
    :func:`~pse_taichi.core.remesh.merges_fall_due` makes for all at once."""

    def __init__(self, batch: "_Batch", until: float):
        self.until = until
        rows = [(i * batch.n, w, batch.members[i].rule) for i in batch.live
                for w in batch.members[i].remesher.waiting]
        self.a = np.array([o + w[0] for o, w, _r in rows], dtype=np.int64)
        self.b = np.array([o + w[1] for o, w, _r in rows], dtype=np.int64)
        self.node = np.array([o + w[2] for o, w, _r in rows], dtype=np.int64)
        self.lo = np.array([w[3] for _o, w, _r in rows])
        self.delta = np.array([r.delta for _o, _w, r in rows])

    def fall_due(self, q: np.ndarray) -> bool:
        """Whether any member's waiting merge falls due in the stacked state ``q`` (N, 4)."""
        return remesh.merges_fall_due(q, self.a, self.b, self.node, self.lo, self.delta)


class _Batch:
    """One stacked run of :func:`run_batch`: some members (their Simulations: meshes,
    monitors, remeshers and recorders; ``index``: their numbers in the run) and the
    conductor (a Simulation of the first one's scenario whose advance loop, drives'
    breakpoints and stepper are rebound to the stacked model), from the members' states
    now.  ``carried``: per member, None or its part of an earlier batch's factorized
    matrix (:meth:`carry`), which it goes on with as its single run does."""

    def __init__(self, run: "_Run", index: list[int], carried: list | None = None):
        self.run, self.index = run, index
        members = self.members = [run.members[g] for g in index]
        m0 = members[0]
        K = len(members)
        self.n, self.m = m0.mesh.n_nodes, m0.mesh.n_tethers
        self.live = [i for i, g in enumerate(index) if run.status[g] == "completed"]
        self.stopped_at: dict[int, dict] = {}
        self.sim = sim = Simulation(m0.scenario)
        mesh = stack_meshes([s.mesh for s in members])
        sup = StackedSupport([s.support for s in members], self.n)
        # the kernel variant of the members' own runs, not the one the stacked element
        # count would choose: the two round an element alike only to a few ulps, and at a
        # member's size waking the thread pool costs more than the serial loop
        ev = ElementEvaluator(mesh.elem_nodes, mesh.elem_prop, mesh.node_mass, m0.mu, parallel=m0.ev.parallel,
                              tether_offsets=mesh.tether_offsets)
        newton = NewtonSystem(mesh, sup)
        sim.mesh, sim.support, sim.ev, sim.newton = mesh, sup, ev, newton
        sim.contacts = _ContactRouter(self, any(s.contacts.due for s in members))
        sim.remesher = _BatchRemesher(self) if m0.remesher is not None else None
        states = [s.stepper.state for s in members]
        st = sim.stepper
        st.bind(mesh, sup, ev, newton, (), blocks=K)
        nd, nl = len(m0.support.dist), len(m0.support.lin)
        st.blocks = BlockNewton(K, self.n, m0.mesh.elem_nodes.shape[0], nd, nl, newton.matrix,
                                np.array([s.stepper.tol for s in members]), mesh.climber_node, run.solver)
        # the drives' work and power go on from each member's own
        st.blocks.work[:] = [s.climber_work for s in members]
        st.blocks.power[:] = [s.power for s in members]
        n = self.n
        sim._p_slots = [(node + i * n, drv) for i, s in enumerate(members) for node, drv in s._p_slots]

        def cat(name):
            arrays = [getattr(x, name) for x in states]
            return None if arrays[0] is None else np.concatenate(arrays)

        # multipliers: mu_p of every node, then the distance rows, then the linear rows
        # (StackedSupport's order), member by member in each
        self.mult_index = [np.r_[i * n:(i + 1) * n, K * n + i * nd:K * n + (i + 1) * nd,
                                 K * (n + nd) + 3 * i * nl:K * (n + nd) + 3 * (i + 1) * nl] for i in range(K)]
        mult = np.empty(K * len(states[0].mult))
        for idx, x in zip(self.mult_index, states):
            mult[idx] = x.mult
        s0 = states[0]
        st.state = StepState(t=s0.t, q=cat("q"), v=cat("v"), acc=cat("acc"), acc_b=cat("acc_b"),
                             acc_b_prev=cat("acc_b_prev"), q_prev=cat("q_prev"), v_prev=cat("v_prev"),
                             h_prev=s0.h_prev, depth=s0.depth, mult=mult, climber_work=math.nan,
                             power=s0.power)
        if carried is not None and any(c is not None for c in carried):
            self._take_carried(carried)
        # the plan and the climbers' meeting check are the members' (alike within a batch)
        sim.drives, sim._breaks, sim._jumps = m0.drives, m0._breaks, m0._jumps
        sim.loop.kink_pending = m0.loop.kink_pending
        sim.loop.ramp = m0.loop.ramp
        for i, s in enumerate(members):
            s.contacts.stepper = _MemberView(s, st, i)
            if s.remesher is not None:
                s.remesher.sim = _MemberView(s, st, i)

    # ----- the blocks' factorized matrices, carried across a regrouping ----------------
    def carry(self, i: int):
        """Member i's part of the factorized matrix now: (key, its values, age in steps,
        its slack/taut pattern), or None where it has none."""
        st = self.sim.stepper
        b = st.blocks
        if b.values is None or st.lu_point is None:
            return None
        E = self.members[i].mesh.elem_nodes.shape[0]
        return (st.lu_point, b.values[b.value_map[i]].copy(), b.clock - int(b.born[i]),
                st._k.lu_taut[i * E:(i + 1) * E].copy())

    def _take_carried(self, carried: list) -> None:
        st = self.sim.stepper
        b = st.blocks
        values = np.zeros(b.value_block.shape[0])
        E = self.members[0].mesh.elem_nodes.shape[0]
        stale = st.LU_MAX_AGE + 1
        for i, c in enumerate(carried):
            if c is None:                # remeshed: its single run refactorizes at its next step
                b.born[i] = -stale
                continue
            point, vals, age, taut = c
            values[b.value_map[i]] = vals
            b.born[i] = -age
            st._k.lu_taut[i * E:(i + 1) * E] = taut
            st.lu_point = point
        b.values = values
        b._born_min = int(b.born.min())

    # ----- rows and members ---------------------------------------------------
    def record_member(self, i: int) -> None:
        self.sim.contacts.sync()
        s, st = self.members[i], self.sim.stepper
        rows = slice(i * self.n, (i + 1) * self.n)
        g = self.index[i]
        self.run.times[g].append(st.t)
        self.run.rows[g].append(s.recorder.record(st.q[rows], st.v[rows], s.mesh, float(st.blocks.work[i]),
                                                  s.remesh_energy))

    def record(self) -> None:
        for i in self.live:
            self.record_member(i)

    def stop_member(self, i: int) -> None:
        """Member i touched with contact.stop: its last row (the state checked), then out."""
        self.record_member(i)
        self.run.status[self.index[i]] = "contact"
        self.live.remove(i)
        self.stopped_at[i] = dict(self.sim.stats)     # its single run's counts end here

    def hand_back(self) -> None:
        """The members' Simulations get their state, clock and counts from the stacked run
        (where it ended): each member goes on as its single run would from here."""
        sim, st = self.sim, self.sim.stepper
        sim.contacts.sync()
        s0 = st.state
        n = self.n
        for i, s in enumerate(self.members):
            rows = slice(i * n, (i + 1) * n)

            def part(a):
                return None if a is None else a[rows].copy()

            mult = s0.mult[self.mult_index[i]]
            s.stepper.state = StepState(t=s0.t, q=part(s0.q), v=part(s0.v), acc=part(s0.acc),
                                        acc_b=part(s0.acc_b), acc_b_prev=part(s0.acc_b_prev),
                                        q_prev=part(s0.q_prev), v_prev=part(s0.v_prev), h_prev=s0.h_prev,
                                        depth=s0.depth, mult=mult, climber_work=float(st.blocks.work[i]),
                                        power=float(st.blocks.power[i]))
            s.loop.ramp, s.loop.kink_pending = sim.loop.ramp, sim.loop.kink_pending
            counts = self.stopped_at.get(i, sim.stats)
            for key in ("steps", "newton_iterations", "factorizations", "lu_kept_at_switch", "retries",
                        "rejected_steps"):
                s.stats[key] += counts[key]
            s.contacts.stepper = s.stepper
            if s.remesher is not None:
                s.remesher.sim = s


class _Run:
    """The members of one :func:`run_batch` call and their rows, run as batches: one at
    first, and after each remeshing one per group of members whose meshes, clocks and
    drives are alike again (a member alone is a batch of one)."""

    def __init__(self, members: list[Simulation], t_end: float, dto: float, solver: str):
        self.members, self.solver = members, solver
        self.rows: list[list] = [[] for _ in members]
        self.times: list[list[float]] = [[] for _ in members]
        self.status = ["completed"] * len(members)
        self.t_end, self.dto = t_end, dto
        self.stats = {"batches": 0, "regroupings": 0}

    def go(self) -> None:
        todo = [(list(range(len(self.members))), None)]
        first = True
        while todo:
            index, carried = todo.pop(0)
            batch = _Batch(self, index, carried)
            self.stats["batches"] += 1
            if first:
                batch.record()
                first = False
            rows = output_rows(self.t_end, self.dto, batch.record)     # simulate()'s
            rows.k = len(self.times[index[0]]) - 1
            try:
                batch.sim.loop.advance_rows(rows)
            except _Regroup as rg:
                self.stats["regroupings"] += 1
                todo[:0] = self._regroup(batch, rg.ops)
                continue
            finally:
                self._check(batch)
            batch.hand_back()

    def _check(self, batch: _Batch) -> None:
        if batch.sim.stats["rejected_steps"]:
            raise _Singly(f"the stacked run halved {batch.sim.stats['rejected_steps']} steps")

    def _regroup(self, batch: _Batch, ops: dict) -> list:
        """After a stacked run that ended where some members' remeshing is due: each member
        goes on alone (its state handed back), those due remesh as their single runs do,
        and the live members make new batches, grouped by what a batch shares."""
        carried = {batch.index[i]: (None if i in ops else batch.carry(i)) for i in batch.live}
        batch.hand_back()
        for i, o in ops.items():
            batch.members[i].remesher.remesh(o)
        groups: dict = {}
        for i in batch.live:
            s = batch.members[i]
            s.contacts.due = True
            key = (_layout_signature(s), _drive_signature(s), _clock_signature(s))
            groups.setdefault(key, []).append(batch.index[i])
        return [(index, [carried[g] for g in index]) for index in groups.values()]


class _Singly(Exception):
    """The members cannot be batched after all (why): they run singly."""


def batchable(members: Sequence[Simulation]) -> str | None:
    """Why these set-up members cannot be stepped as one batch, or None."""
    m0 = members[0]
    if m0.reels:
        return "reels (their satellites' masses follow p in the kernel per mesh)"
    drives = _drive_signature(m0)
    layout = _layout_signature(m0)
    for s in members[1:]:
        if _layout_signature(s) != layout:
            return "the members' meshes, solver or contact settings differ"
        if _drive_signature(s) != drives:
            return "the members' drives differ (their steps would)"
        if _clock_signature(s) != _clock_signature(m0):
            return "the members' integrator states differ"
    return None


def _layout_signature(sim: Simulation) -> tuple:
    """What the stacked run takes from its first member for all: the mesh's counts, the
    support's, the solver and contact settings (members may differ in masses, material and
    orbit: their meshes' values and states are their own)."""
    mesh, sup, sc = sim.mesh, sim.support, sim.scenario
    return (mesh.n_nodes, mesh.elem_nodes.shape[0], mesh.n_tethers, len(mesh.climber_node), len(sup.dist),
            len(sup.lin), sim.mu, sc.solver, sc.contact)


def _clock_signature(sim: Simulation) -> tuple:
    """What the stacked run's clock takes from its first member: the time, the steps since
    the restart and the last step, the restart ramp, a kink due, the generalized-alpha
    history's presence."""
    return sim.t, sim.depth, sim.h_prev, sim.loop.ramp, sim.loop.kink_pending, sim.acc_b_prev is None


def _drive_signature(sim: Simulation) -> tuple:
    """The drives' breakpoints, speed jumps, and each drive's position and rate at every
    breakpoint and midway between them: what the plan of steps and the climbers' meeting
    check read (members whose prepare changed a drive differ here)."""
    b = sim._breaks
    ts = np.array(sorted(set(b) | {0.5 * (x + y) for x, y in zip(b, b[1:])}))
    return (tuple(b), tuple(sorted(sim._jumps)),
            tuple((tuple(drv.positions(ts)), tuple(drv.rate(t) for t in ts)) for _node, drv in sim._p_slots))


def run_batch(scenario: Scenario, prepares: Sequence[Callable | None], t_end: float | None = None,
              output_interval: float | None = None, scenarios: Sequence[Scenario] | None = None,
              solver: str = "superlu") -> tuple[list, dict]:
    """Run ``len(prepares)`` members of ``scenario``, member i prepared by ``prepares[i](sim)``
    before its first output (e.g. ``sim.nudge_climber(0, d)``; None: as given), as one
    batch where they can share one (module doc), else each by :func:`simulate`.

    ``scenarios``: None, or member i's own scenario (sampled masses, material, orbit: what
    makes the members' meshes' values and states; their solver and contact sections and
    drives must be alike to batch).  ``t_end``, ``output_interval``: s (None: the first
    scenario's), as for :func:`simulate`.  ``solver``: the stacked system's linear
    solver (:data:`~pse_taichi.core.blocks.SOLVERS`): "superlu", each member its single
    run bit for bit; "dense", each member's own dense inverse, each member its single run
    to rounding (module doc).  Returns
    (results, info): one :class:`~pse_taichi.simulation.Result` per member, in order, and
    ``{"batched": bool, "reason": why not (None when batched)}``."""
    if not prepares:
        raise ValueError("run_batch needs at least one member")
    check_solver(solver, "run_batch: solver")
    scenarios = [scenario] * len(prepares) if scenarios is None else list(scenarios)
    if len(scenarios) != len(prepares):
        raise ValueError(f"run_batch: {len(scenarios)} scenarios for {len(prepares)} members")
    scenario = scenarios[0]
    t_end, dto = run_span(scenario, t_end, output_interval)

    def singly(reason: str):
        return ([simulate(sc, t_end, dto, prepare=p) for sc, p in zip(scenarios, prepares)],
                {"batched": False, "reason": reason})

    wall0 = time.perf_counter()
    members = []
    for sc, p in zip(scenarios, prepares):
        s = Simulation(sc)
        if p is not None:
            p(s)
        members.append(s)
    if (why := batchable(members)) is not None:
        return singly(why)
    run = _Run(members, t_end, dto, solver)
    names = members[0].output_names()
    setup_wall = time.perf_counter() - wall0
    try:
        run.go()
    except SimulationStopped as exc:
        return singly(f"the stacked run stopped ({exc}); its members were rerun singly")
    except _Singly as exc:
        return singly(f"{exc}; its members were rerun singly")
    results = []
    for i, s in enumerate(members):
        status = run.status[i]
        message = (f"stopped at the first contact: {s.contacts.event}" if status == "contact"
                   else f"reached t = {t_end:g} s")
        r = _result(scenarios[i], s, names, run.times[i], run.rows[i], status, message, wall0, setup_wall)
        r.stats["batch_members"] = len(members)
        r.stats.update(run.stats)
        if (text := energy_warning(r)) is not None:    # as simulate() warns, member by member
            warnings.warn(text, RuntimeWarning, stacklevel=2)
        results.append(r)
    return results, {"batched": True, "reason": None}
