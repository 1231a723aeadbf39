"""Members of one scenario stepped together: K runs as one stacked system.

A member's step on the paper's small meshes is mostly fixed cost (the kernel launch, the
Python of the step, the bookkeeping; ``benchmarks/batch_solvers.py``).  Members of one
scenario on a fixed mesh share the mesh layout, the drives' breakpoints and so the plan
of steps, so :func:`run_batch` steps them as one *stacked* model: the K members' meshes
laid side by side (K x m tethers, nodes and elements renumbered), each member's support
constraints on its own end nodes, so that the Newton matrix is block diagonal.  One
:class:`~pse_taichi.core.stepper.Stepper` on the stacked mesh makes every step for all
of them: one kernel launch per Newton iteration over all members' elements, one SuperLU
factorization and solve of the block-diagonal matrix (of the solvers measured there the
fastest solve, which is what almost every iteration does: the matrix is reused), the
Python of the step and of the advance loop once.

What the members share is the Newton iteration's decisions: a step ends when the largest
update of *any* member is within the tolerance, and the factorized matrix is refreshed
for all where the iteration slows for one; and the block-diagonal factorization rounds
otherwise than a member's own.  A member therefore takes the same steps as its single
run, but its libration differs from the single run's at the level of the Newton
tolerance: case C, members nudged 1 mm, 1.6e-10 rad over 1000 s (4 members) and 4.3e-9
rad over the whole transfer (16 members), where halving the Newton tolerance moves one
single run by 3e-8 and 7e-7 rad.  A batch of one member is its single run bit for bit.
(tests/analysis/test_batch.py, ``benchmarks/batch_throughput.py``.)

Per member, from its own :class:`~pse_taichi.simulation.Simulation` (set up, prepared and
recorded as :func:`~pse_taichi.simulation.simulate` does): the output rows, the contact
checks (the stacked kernel computes the separations of every adjacent tether pair; each
member's monitor gets its own pairs; the along-track gaps, whose change of sign is a
pass-through, are taken in the stacked model's frame, the mean of all members' main
satellites, which differs from a member's own by its nudge: a pass-through within that
of zero gap could be seen a step apart), the events and the status.  A member that touches
with ``contact.stop`` stops there, its last row made as the single run makes it; it is
still carried by the stacked system (its rows are no longer recorded) until the batch
ends.  Not per member: the drives' work and power (the kernel sums them over the stacked
system; a member's ``climber_work`` diagnostics are NaN) and the statistics (steps,
iterations, wall time: the batch's).

Members that cannot share a batch run singly (:func:`simulate`): a remeshing scenario
(its meshes part at the first remeshing), reels, members whose drives differ (a prepare
that changed one: their steps would differ), and every member of a batch whose stacked
system needed a step halving or stopped (a Newton failure of one member would halve the
step of all, so the batch is rerun as single runs; its time is then spent twice).
Units SI (m, s).
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence

import numpy as np

from ..advance_loop import RowTimes
from ..core.assembly import NewtonSystem
from ..core.blocks import BlockNewton
from ..core.evaluators import ElementEvaluator
from ..core.mesh import Mesh, SupportConstraints
from ..core.stepper import StepState
from ..events import SimulationStopped
from ..scenario import Scenario
from ..simulation import Simulation, _result, run_span, simulate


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
    """What a member's contact monitor reads of "its stepper": the stacked stepper's time
    and the member's slice of its positions, on the member's own mesh."""

    def __init__(self, stepper, mesh: Mesh, index: int):
        self._st, self.mesh = stepper, mesh
        self._rows = slice(index * mesh.n_nodes, (index + 1) * mesh.n_nodes)

    @property
    def t(self) -> float:
        return self._st.t

    @property
    def q(self) -> np.ndarray:
        return self._st.q[self._rows]


class _ContactRouter:
    """The stacked run's contact monitor: each live member's monitor gets the separations
    and gaps of its own tether pairs (the pairs across two members are not looked at), and
    the last row of a member that stops at a contact is made.  It stops the stacked run
    only when no member is left.  (Member by member: at K = 16 the monitors' own check in
    Python costs a third of the same check vectorized in NumPy over the members.)"""

    def __init__(self, batch: "_Batch"):
        self.batch = batch
        self.due = False

    def _deliver(self, sep, gaps) -> bool:
        b = self.batch
        m = b.m
        pairs = m - 1
        if pairs < 1:                    # one tether per member: no pairs of its own
            return False
        for i in list(b.live):
            lo = i * m
            if b.members[i].contacts.apply(sep[lo:lo + pairs], gaps[lo:lo + pairs]):
                b.stop_member(i)
        return not b.live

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
        for i in list(b.live):
            if b.members[i].contacts.check():
                b.stop_member(i)
        return not b.live

    def take_geometry(self) -> None:
        pass


class _Batch:
    """The stacked run of :func:`run_batch`: the members' Simulations (their meshes, monitors
    and recorders) and the conductor (a Simulation of the first member's scenario whose
    advance loop, drives' breakpoints and stepper are rebound to the stacked model)."""

    def __init__(self, members: list[Simulation], scenario: Scenario):
        self.members = members
        m0 = members[0]
        self.n, self.m = m0.mesh.n_nodes, m0.mesh.n_tethers
        self.rows: list[list] = [[] for _ in members]
        self.times: list[list[float]] = [[] for _ in members]
        self.status = ["completed"] * len(members)
        self.live = list(range(len(members)))     # the members still running
        self.sim = sim = Simulation(scenario)
        mesh = stack_meshes([s.mesh for s in members])
        sup = StackedSupport([s.support for s in members], self.n)
        ev = ElementEvaluator(mesh.elem_nodes, mesh.elem_prop, mesh.node_mass, m0.mu,
                              tether_offsets=mesh.tether_offsets)
        newton = NewtonSystem(mesh, sup)
        sim.mesh, sim.support, sim.ev, sim.newton = mesh, sup, ev, newton
        sim.contacts = _ContactRouter(self)
        states = [s.stepper.state for s in members]
        sim.stepper.bind(mesh, sup, ev, newton, ())
        sim.stepper.blocks = BlockNewton(len(members), self.n, m0.mesh.elem_nodes.shape[0], len(m0.support.dist),
                                         len(m0.support.lin), newton.matrix,
                                         np.array([s.stepper.tol for s in members]))
        n = self.n
        sim._p_slots = [(node + i * n, drv) for i, s in enumerate(members) for node, drv in s._p_slots]

        def cat(name):
            arrays = [getattr(st, name) for st in states]
            return None if arrays[0] is None else np.concatenate(arrays)

        # multipliers: [mu_p of every node, then mu_3 of every support row], member by member in each
        mult = np.concatenate([st.mult[:n] for st in states] + [st.mult[n:] for st in states])
        s0 = states[0]
        sim.stepper.state = StepState(t=s0.t, q=cat("q"), v=cat("v"), acc=cat("acc"), acc_b=cat("acc_b"),
                                      acc_b_prev=cat("acc_b_prev"), q_prev=cat("q_prev"), v_prev=cat("v_prev"),
                                      h_prev=s0.h_prev, depth=s0.depth, mult=mult)
        # the plan and the climbers' meeting check are the members' (batchable: all alike)
        sim.drives, sim._breaks, sim._jumps = m0.drives, m0._breaks, m0._jumps
        sim.loop.kink_pending = m0.loop.kink_pending
        sim.loop.ramp = m0.loop.ramp
        for i, s in enumerate(members):
            s.contacts.stepper = _MemberView(sim.stepper, s.mesh, i)

    def record_member(self, i: int) -> None:
        s, st = self.members[i], self.sim.stepper
        rows = slice(i * self.n, (i + 1) * self.n)
        self.times[i].append(st.t)
        self.rows[i].append(s.recorder.record(st.q[rows], st.v[rows], s.mesh, math.nan, 0.0))

    def record(self) -> None:
        for i in self.live:
            self.record_member(i)

    def stop_member(self, i: int) -> None:
        """Member i touched with contact.stop: its last row (the state checked), then out."""
        self.record_member(i)
        self.status[i] = "contact"
        self.live.remove(i)


def batchable(members: Sequence[Simulation]) -> str | None:
    """Why these set-up members cannot be stepped as one batch, or None."""
    m0 = members[0]
    if m0.remesher is not None:
        return "the mesh is remeshed (members' meshes part)"
    if m0.reels:
        return "reels (their satellites' masses follow p in the kernel per mesh)"
    drives = _drive_signature(m0)
    layout = _layout_signature(m0)
    for s in members[1:]:
        if _layout_signature(s) != layout:
            return "the members' meshes, solver or contact settings differ"
        if _drive_signature(s) != drives:
            return "the members' drives differ (their steps would)"
        if (s.depth, s.loop.kink_pending, s.loop.ramp, s.t) != (m0.depth, m0.loop.kink_pending, m0.loop.ramp, m0.t):
            return "the members' integrator states differ"
    return None


def _layout_signature(sim: Simulation) -> tuple:
    """What the stacked run takes from its first member for all: the mesh's counts, the
    support's, the solver and contact settings (members may differ in masses, material and
    orbit: their meshes' values and states are their own)."""
    mesh, sup, sc = sim.mesh, sim.support, sim.scenario
    return (mesh.n_nodes, mesh.elem_nodes.shape[0], mesh.n_tethers, len(mesh.climber_node), len(sup.dist),
            len(sup.lin), sim.mu, sc.solver, sc.contact)


def _drive_signature(sim: Simulation) -> tuple:
    """The drives' breakpoints, speed jumps, and each drive's position and rate at every
    breakpoint and midway between them: what the plan of steps and the climbers' meeting
    check read (members whose prepare changed a drive differ here)."""
    b = sim._breaks
    ts = np.array(sorted(set(b) | {0.5 * (x + y) for x, y in zip(b, b[1:])}))
    return (tuple(b), tuple(sorted(sim._jumps)),
            tuple((tuple(drv.positions(ts)), tuple(drv.rate(t) for t in ts)) for _node, drv in sim._p_slots))


def run_batch(scenario: Scenario, prepares: Sequence[Callable | None], t_end: float | None = None,
              output_interval: float | None = None, scenarios: Sequence[Scenario] | None = None
              ) -> tuple[list, dict]:
    """Run ``len(prepares)`` members of ``scenario``, member i prepared by ``prepares[i](sim)``
    before its first output (e.g. ``sim.nudge_climber(0, d)``; None: as given), as one
    batch where they can share one (module doc), else each by :func:`simulate`.

    ``scenarios``: None, or member i's own scenario (sampled masses, material, orbit: what
    makes the members' meshes' values and states; their solver and contact sections and
    drives must be alike to batch).  ``t_end``, ``output_interval``: s (None: the first
    scenario's), as for :func:`simulate`.  Returns (results, info): one
    :class:`~pse_taichi.simulation.Result` per member, in order, and ``{"batched": bool,
    "reason": why not (None when batched)}``."""
    if not prepares:
        raise ValueError("run_batch needs at least one member")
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
    batch = _Batch(members, scenario)
    setup_wall = time.perf_counter() - wall0
    # simulate()'s output times: every dto, and t_end where it is not one of them
    n_out = int(math.floor(t_end / dto + 1e-9))
    count = n_out + (1 if n_out == 0 or t_end - dto * n_out > 1e-9 * dto else 0)
    batch.record()
    try:
        batch.sim.loop.advance_rows(RowTimes(lambda k: dto * (k + 1) if k < n_out else t_end, count, batch.record))
    except SimulationStopped as exc:
        return singly(f"the stacked run stopped ({exc}); its members were rerun singly")
    stats = batch.sim.stats
    if stats["rejected_steps"]:
        return singly(f"the stacked run halved {stats['rejected_steps']} steps; its members were rerun singly")
    names = members[0].output_names()
    results = []
    for i, s in enumerate(members):
        s.stats.update(stats)
        status = batch.status[i]
        message = (f"stopped at the first contact: {s.contacts.event}" if status == "contact"
                   else f"reached t = {t_end:g} s")
        r = _result(scenarios[i], s, names, batch.times[i], batch.rows[i], status, message, wall0, setup_wall)
        r.stats["batch_members"] = len(members)
        results.append(r)
    return results, {"batched": True, "reason": None}
