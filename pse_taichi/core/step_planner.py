"""The steps a run makes between its targets, planned from the clock alone.

Steps are equal, of at most ``dt / ramp``, toward the next stop (the next target time or
the next breakpoint of the climbers' drives, whichever comes first) without a short
sliver step at its end, which would break the BDF2 history.  A step lands on a stop when
it ends within ``EPS * dt`` of it; one that lands on a breakpoint where a speed jumps is a
kink: the velocity jump that follows restarts the integrator, so the plan ends there.
Pure functions of numbers: what the state does (a remeshing, a contact, a failed step)
is the caller's.  Times in s.
"""
from __future__ import annotations

import math
from typing import NamedTuple, Sequence

EPS = 1e-9        # two times closer than EPS * dt are the same time


class PlannedStep(NamedTuple):
    """One step of a plan: ``h`` seconds ending at ``t``."""
    h: float          # s
    t: float          # the step's end, s
    at_stop: bool     # it lands on a stop (a target or a breakpoint)
    kink: bool        # it lands on a breakpoint where a speed jumps (the plan ends with it)
    target: int       # the index of the target it lands on, -1 if none


def equal_step(t: float, stop: float, dt: float, ramp: int = 1) -> float:
    """The step from t toward ``stop`` (s): the span in equal steps of at most dt / ramp,
    the whole rest of it where the step would end within EPS * dt of ``stop``."""
    span = stop - t
    h = min(span / max(math.ceil(span / dt - 1e-9), 1), dt / ramp)
    return span if t + h > stop - EPS * dt else h


def next_break(t: float, breaks: Sequence[float], dt: float) -> float:
    """The first of the sorted ``breaks`` (s) after t by more than EPS * dt; inf if none."""
    for b in breaks:
        if b > t + EPS * dt:
            return b
    return math.inf


def plan_steps(t: float, targets: Sequence[float], dt: float, breaks: Sequence[float] = (),
               jumps=frozenset(), ramp: int = 1, limit: int | None = None) -> list[PlannedStep]:
    """The steps from t (s) to ``targets[0]``, then on to ``targets[1]``, ... (ascending, s)
    with nothing between them: equal steps of at most ``dt / ramp`` toward each stop (the
    next target or the next of the sorted ``breaks``, whichever is first).

    The plan ends with the step that lands on the last target, with one that lands on a
    breakpoint in ``jumps`` (a kink, flagged), where the next target is not after the one
    reached, after its first step where ``ramp`` != 1 (the ramp after a restart may change
    with the state; the size of the step after is not known), or at ``limit`` steps.
    Empty where t is not before ``targets[0]``.
    """
    eps = EPS * dt
    steps: list[PlannedStep] = []
    if not len(targets) or not t < targets[0] - eps:
        return steps
    k, target = 0, targets[0]
    brk = next_break(t, breaks, dt)
    stop = min(target, brk)
    while limit is None or len(steps) < limit:
        h = equal_step(t, stop, dt, ramp)
        t1 = t + h
        if t1 < stop - eps:
            steps.append(PlannedStep(h, t1, False, False, -1))
        else:
            kink = abs(t1 - brk) <= eps and brk in jumps
            on_target = not t1 < target - eps
            steps.append(PlannedStep(h, t1, True, kink, k if on_target else -1))
            if kink:
                break
            if on_target:
                k += 1
                if k == len(targets) or not t1 < targets[k] - eps:
                    break
                target = targets[k]
            brk = next_break(t1, breaks, dt)
            stop = min(target, brk)
        if ramp != 1:
            break
        t = t1
    return steps
