"""Repeated launches of a Taichi kernel on fixed arguments, without Taichi's per-call dispatch.

A call ``kernel(*args)`` makes Taichi re-derive the argument features, look the compiled
kernel up and build a launch context, every time: at the size of the paper's cases that
Python costs over ten times the launch itself (``benchmarks/bench.py`` section
*launch*), and a step launches its kernel once per Newton iteration, so the dispatch
would be a sizeable share of every step.

:class:`BoundKernel` makes its first call through Taichi (which compiles the kernel or
loads it from the offline cache), then keeps what Taichi built for it: the compiled
kernel and a launch context that holds the arguments (:func:`.taichi_private.direct_launch`).
Later calls only launch.  The arguments are bound once: NumPy arrays by address (the
owner keeps them alive and writes its inputs into them in place), scalars by value.
Under ``PSE_TAICHI_PRIVATE=0``, where Taichi's internals are missing, or for arguments of
a kind the binding does not handle, every call goes through Taichi; a ``ti.reset()`` /
new ``ti.init`` makes the binding rebuild itself.  tests/numerics/test_kernels.py
checks bound = plain, bit for bit.
"""
from __future__ import annotations

from . import taichi_private


def _unbound() -> bool:
    return False


class BoundKernel:
    """``kernel(*args)`` with the arguments fixed; call it with no arguments."""

    def __init__(self, kernel, *args):
        self._kernel = kernel
        self._args = args
        self._launch = _unbound   # () -> bool: False where it did not launch (bind first)
        self.bound = False        # True once calls bypass Taichi's dispatch

    def __call__(self) -> None:
        if self._launch():
            return
        self._plain()                # compiles the kernel or loads it from the offline cache
        direct = taichi_private.direct_launch(self._kernel, self._args)
        self.bound = direct is not None
        self._launch = direct or self._plain

    def _plain(self) -> bool:
        self._kernel(*self._args)
        return True
