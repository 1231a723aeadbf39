"""Which members of a study share one worker task: ``pse study ensemble``, ``pse sweep``
and ``pse design`` send their members to the runner as *batches*.

A study's members form *groups* of those that can share one stacked run
(:func:`pse_taichi.analysis.batch.run_batch`): the same scenario up to per-member values
(an ensemble's members at one time step; a sweep point's nudged members; a design
candidate's members at one step and end time, nudged and with their sampled values).
Each group is split into batches; one task runs one batch and returns each member's
result as the member's own task would have (a batch of one member *is* that task).  A
group that cannot be stepped as one (a remeshing scenario, reels, members whose drives
differ) still runs as one task: ``run_batch`` runs its members one after another.

Batch size (:func:`plan`): given ``batch`` N, each group in near-equal batches of at most N
members (N = 1: one task per member).  Otherwise chosen so that every worker slot of the
runner gets work: at most ``ceil(members / slots)`` members a batch (all groups' members
together; ``slots`` the runner's worker threads, 1 in the calling process) and at most
:data:`MAX_BATCH`, and where the groups do not divide so evenly, the largest batches split
further until there are as many batches as slots (or one per member).
"""
from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence

MAX_BATCH = 16   # members: the largest batch that benchmarks/batch_throughput.py measures by default


def check_batch(batch: int | None) -> None:
    """Raise ValueError unless ``batch`` is None (automatic) or >= 1."""
    if batch is not None and batch < 1:
        raise ValueError(f"--batch {batch}: the members per task must be >= 1")


def slots(workers) -> int:
    """Task slots of ``workers``: a :class:`~pse_taichi.analysis.runner.Runner` (or its
    bound ``map``) its worker threads, any other map (the built-in ``map``) one."""
    owner = getattr(workers, "__self__", workers)
    count = getattr(owner, "nthreads", None)
    return max(1, int(count())) if callable(count) else 1


def split(items: Sequence, parts: int) -> list[list]:
    """``items`` in ``parts`` consecutive runs whose lengths differ by at most one."""
    q, r = divmod(len(items), parts)
    out, i = [], 0
    for k in range(parts):
        n = q + (k < r)
        out.append(list(items[i:i + n]))
        i += n
    return out


def plan(groups: Sequence[Sequence], n_slots: int, batch: int | None = None) -> list[list]:
    """The batches of ``groups`` (each a sequence of members, in order): every group split
    into consecutive batches by the rule of the module doc; the batches in group order."""
    check_batch(batch)
    sizes = [len(g) for g in groups]
    total = sum(sizes)
    if total == 0:
        return []
    size = batch if batch is not None else max(1, min(MAX_BATCH, math.ceil(total / max(1, n_slots))))
    parts = [math.ceil(n / size) if n else 0 for n in sizes]
    if batch is None:
        # groups that do not fill the batches evenly leave slots idle: split the largest further
        while sum(parts) < min(n_slots, total):
            i = max((k for k in range(len(groups)) if parts[k] < sizes[k]), key=lambda k: sizes[k] / parts[k])
            parts[i] += 1
    return [b for g, p in zip(groups, parts) if p for b in split(list(g), p)]


def batch_key(member_keys: Sequence[str], solver: str = "superlu") -> str:
    """A batch's task key: ``batch-`` and 16 hex digits of the SHA-256 of its members' keys
    and, for another solver than the default (whose members are their own runs bit for
    bit), the solver's name."""
    text = "\n".join(member_keys) + ("" if solver == "superlu" else f"\nsolver={solver}")
    return "batch-" + hashlib.sha256(text.encode()).hexdigest()[:16]
