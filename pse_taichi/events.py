"""What a run reports besides its time series: its events and the error that stops it."""
from __future__ import annotations

from dataclasses import dataclass, field


class SimulationStopped(RuntimeError):
    """The run cannot go on (retries exhausted); the state is the last good step."""


@dataclass
class Event:
    """Something that happened at ``time`` (s): a contact, a remeshing, a collision, a failure."""
    time: float
    kind: str
    detail: dict = field(default_factory=dict)

    def __str__(self):
        extra = ", ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}" for k, v in self.detail.items())
        return f"t={self.time:.3f} s {self.kind}" + (f" ({extra})" if extra else "")
