"""When a moving-mesh run remeshes, and the remeshing itself: elements next to the climbers
and the reeling ends divided or merged (:mod:`pse_taichi.core.remesh`), looked at after
each step but skipped while no climber or reel can have moved far enough for an operation
to fall due.  Units m, s, J.
"""
from __future__ import annotations

import math

import numpy as np

from .core import observables as obs
from .core import remesh
from .events import Event, SimulationStopped


class RemeshScheduler:
    """The remeshing of one :class:`~pse_taichi.simulation.Simulation` (``sim``) under its
    rule ``sim.rule``: :meth:`due` tells what is due now, :meth:`remesh` makes it."""

    # how far ahead (s) the climbers' largest speed is looked for
    HORIZON = 1000.0
    # at most this many rounds of operations at one time (each may make another due)
    ROUNDS = 8

    def __init__(self, sim):
        self.sim = sim
        self.forget()

    def forget(self) -> None:
        """Look again after the next step: the drives or the mesh changed, so the time
        before which nothing could fall due no longer holds."""
        self.quiet_until = -math.inf
        self.waiting = []                 # (a, b, node, L_min) of the merges waiting until then

    def quiet_time(self, margin: float) -> float:
        """The time before which no remeshing can fall due (s): half the ``margin`` (m)
        covered at twice the climbers' largest speed over the next HORIZON s."""
        t = self.sim.t
        if margin <= 0.0:
            return t
        t_end = t + self.HORIZON
        v = max((d.max_speed(t, t_end) for _node, d in self.sim._p_slots), default=0.0)
        return t_end if v == 0.0 else min(t_end, t + 0.25 * margin / v)

    def due(self) -> list[tuple]:
        """The remeshing operations due now (:func:`pse_taichi.core.remesh.survey`).

        Not looked at again before a climber can have moved by half of the elements'
        margin to the rule's bounds: until then nothing can fall due (an empty list) but a
        merge that waits for its node to come near the chord, whose own test alone is made
        again after each step (:func:`pse_taichi.core.remesh.merge_falls_due`)."""
        sim = self.sim
        if sim.t < self.quiet_until and not (
                self.waiting and remesh.merge_falls_due(sim.q, self.waiting, sim.rule)):
            return []
        ops, margin, waiting = remesh.survey_waiting(sim.mesh, sim.q, sim.rule, sim.reel_nodes())
        if not ops:
            self.quiet_until = self.quiet_time(margin)
            self.waiting = waiting
        return ops

    def remesh(self, ops: list[tuple] | None = None) -> None:
        """Divide/merge elements next to the climbers if due, until none is; the energy the
        operations change goes to ``sim.remesh_energy``, and the velocities are projected
        on the new mesh's constraints (:meth:`Simulation.velocity_jump`).  ``ops``: the
        operations found due already (by a run, after its last step)."""
        sim = self.sim
        for _ in range(self.ROUNDS):
            if ops is None:
                ops = self.due()
            if not ops:
                return
            sim.sync_reel_masses()
            e0 = obs.energy(sim.mesh, sim.q, sim.v, sim.mu)["total"]
            masses = [c.mass for c in sim.climbers]
            # the operations are in the surveyed mesh's node numbers, and each one renumbers
            # every node after its own: last tether first, each finds its nodes unmoved
            for op in sorted(ops, key=lambda op: op[1], reverse=True):
                mesh, q, (v, acc), info = remesh.apply(sim.mesh, sim.params, masses, sim.q, [sim.v, sim.acc], op)
                sim.mesh, sim.q, sim.v, sim.acc = mesh, q, v, acc
                j = info["tether"] - 1
                info["elements"] = int(np.sum(mesh.elem_tether == j))
                sim.events.append(Event(sim.t, op[0], info))
                sim.stats["remesh_" + op[0]] = sim.stats.get("remesh_" + op[0], 0) + 1
            sim._rebuild()
            sim.stepper.forget_lu()      # another mesh: another matrix
            sim.remesh_energy += obs.energy(sim.mesh, sim.q, sim.v, sim.mu)["total"] - e0
            sim.velocity_jump(remesh=True)  # also applies a kink due at this very time
            ops = None
        raise SimulationStopped(f"remeshing did not settle at t = {sim.t:.6g} s")
