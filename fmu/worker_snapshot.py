"""The values snapshot a worker sends with the replies that change variables.

The replies of doStep, exitInitializationMode and setFMUstate carry every Real, Integer
and Boolean value and the table of quiet inputs, for the FMU's binary to answer the gets
until the next call (the layout is described in ``fmu/worker.py``).  :class:`Snapshots`
packs them; the parameter values are packed again only after a call that may change them
(:data:`KEEPS_FIXED`).
"""
from __future__ import annotations

import struct

from .worker_protocol import (CANCEL_STEP, DO_STEP, FREE_FMU_STATE, GET_BOOLEAN, GET_FMU_STATE, GET_INTEGER,
                              GET_REAL, GET_STATUS, GET_STRING, SERIALIZE, SET_BOOLEAN, SET_DEBUG_LOGGING,
                              SET_INTEGER, SET_REAL, SET_STRING, SETS_FIRST, STEPPING)

# variables whose values change only through calls other than doStep and the sets of
# inputs (FMI 2.0, 2.2.7); the inputs, which a master sets before each doStep, are packed
# with the outputs
_FIXED = ("parameter", "calculatedParameter", "constant")
# calls after which the snapshot's packed parameter values still hold (a set, after
# which they hold where it set inputs only: Worker._set)
KEEPS_FIXED = frozenset((DO_STEP, DO_STEP | SETS_FIRST, GET_REAL, GET_INTEGER, GET_BOOLEAN, GET_STRING, GET_STATUS,
                         CANCEL_STEP, SET_REAL, SET_INTEGER, SET_BOOLEAN, SET_STRING,
                         SET_DEBUG_LOGGING, GET_FMU_STATE, FREE_FMU_STATE, SERIALIZE))


class Snapshots:
    """The snapshot of one worker's slave (a mixin of :class:`worker.Worker`: it reads
    ``self.slave`` and ``self.mode``)."""

    def __init__(self):
        self._plan = None          # (slave, the getters per type) of _snapshot
        self._fixed_values = None  # the packed parameter and input values of _snapshot, per type

    def _snapshot(self) -> bytes:
        """Every Real, Integer and Boolean value, for the binary to answer gets from
        (a getter that fails is left out: its get goes to the worker and reports the error),
        then the quiet inputs (:meth:`_quiet`).

        Parameters change only through calls that are not doStep (a set of parameters,
        reset, FMU state, initialization), so their values are packed again only after
        such a call (:meth:`worker.Worker.dispatch` and ``_set`` drop them); a doStep packs
        the inputs, outputs and locals."""
        if self._plan is None or self._plan[0] is not self.slave:
            self._plan = (self.slave, self._snapshot_plan())
            self._fixed_values = None
        fixed_values = self._fixed_values
        parts = []
        try:
            if fixed_values is None:
                fixed_values = [fix.pack(*[conv(g()) for _vr, g in fixed])
                                for code, conv, items, head, fixed, fix, moving, mov in self._plan[1]]
                fixed_values.append(self._quiet())
            for (code, conv, items, head, fixed, fix, moving, mov), packed in zip(self._plan[1], fixed_values):
                parts.append(head + packed + mov.pack(*moving()))
            self._fixed_values = fixed_values
            return b"".join(parts) + fixed_values[-1]
        except Exception:
            return self._snapshot_each()

    def _snapshot_plan(self) -> list[tuple]:
        """Per type (Real, Integer, Boolean): its code and conversion, its (vr, getter)
        pairs, the packed count and value references, the parameters' pairs and packer,
        the call returning the other values and their packer."""
        plan = []
        for kind, code, conv in (("Real", "d", float), ("Integer", "i", int), ("Boolean", "i", _as_int_bool)):
            fixed, moving = [], []
            for vr, var in self.slave.vars.items():
                if type(var).__name__ == kind:
                    (fixed if var.causality.name in _FIXED else moving).append((vr, var.getter))
            items = fixed + moving
            head = struct.pack(f"=I{len(items)}I", len(items), *[vr for vr, _ in items])
            plan.append((code, conv, items, head, fixed, struct.Struct(f"={len(fixed)}{code}"),
                         self._values_of(kind, conv, moving), struct.Struct(f"={len(moving)}{code}")))
        return plan

    def _snapshot_each(self) -> bytes:
        """The snapshot where some getter fails: the values of the others, no quiet inputs."""
        parts = []
        for code, conv, items, *_ in self._plan[1]:
            vrs, vals = [], []
            for vr, getter in items:
                try:
                    vals.append(conv(getter()))
                except Exception:
                    continue
                vrs.append(vr)
            parts.append(struct.pack(f"=I{len(vrs)}I{len(vrs)}{code}", len(vrs), *vrs, *vals))
        return b"".join(parts) + struct.pack("=I", 0)

    def _values_of(self, kind: str, conv, items: list[tuple[int, object]]):
        """A call that returns the values of ``items`` ((vr, getter) pairs) in order: the
        slave's ``values_getter(names)`` for Reals where it has one (one call instead of a
        getter each: the snapshot of every doStep packs them), else the getters."""
        bulk = getattr(self.slave, "values_getter", None) if kind == "Real" else None
        fast = bulk([self.slave.vars[vr].name for vr, _ in items]) if bulk is not None and items else None
        if fast is not None:
            return fast
        getters = [g for _vr, g in items]
        return lambda: [conv(g()) for g in getters]

    def _quiet(self) -> bytes:
        """The snapshot's last section: the Real inputs whose fmi2SetReal in (lo, hi) only
        stores the value (the slave's ``quiet_inputs()``), which the binary then keeps and
        sends with the next doStep (SETS_FIRST), as ``uint32 k``, k value references and k
        pairs (lo, hi); none outside the stepping mode, where a set may be refused."""
        table = getattr(self.slave, "quiet_inputs", None)
        if table is None or self.mode != STEPPING:
            return struct.pack("=I", 0)
        vr_of = {var.name: vr for vr, var in self.slave.vars.items()}
        quiet = [(vr_of[name], float(lo), float(hi)) for name, (lo, hi) in table().items()]
        return struct.pack(f"=I{len(quiet)}I{2 * len(quiet)}d", len(quiet), *[q[0] for q in quiet],
                           *[x for q in quiet for x in q[1:]])


def _as_int_bool(v) -> int:
    return int(bool(v))
