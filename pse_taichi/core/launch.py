"""Repeated launches of a Taichi kernel on fixed arguments, without Taichi's per-call dispatch.

A call ``kernel(*args)`` makes Taichi re-derive the argument features, look the compiled
kernel up and build a launch context, every time: ~33 us of Python against ~2 us for
the launch itself at the size of the paper's cases (``benchmarks/bench.py`` section
*launch*, 2-core VM).  A step of case C launches the element kernel once, so that
dispatch was ~15 % of a step (C ran in 0.65 of the time without it, benchmarks/ab.py).

:class:`BoundKernel` makes its first call through Taichi (which compiles the kernel or
loads it from the offline cache), then keeps what Taichi built for it: the compiled
kernel and a launch context that holds the arguments.  Later calls only launch.  The
arguments are bound once: NumPy arrays by address (the owner keeps them alive and
writes its inputs into them in place), scalars by value.

This uses internals of Taichi 1.7 (``Kernel.ensure_compiled``, ``compiled_kernels``,
``make_launch_context``, ``Program.compile_kernel`` / ``launch_kernel``; pyproject pins
``taichi>=1.7,<1.8``).  Where they are missing, or the arguments are of a kind not
handled here, every call goes through Taichi; a ``ti.reset()`` / new ``ti.init`` makes
the binding rebuild itself.  tests/numerics/test_kernels.py checks bound = plain, bit for bit.
"""
from __future__ import annotations

import numpy as np

from .runtime import ti  # first: it sets Taichi's environment before Taichi is imported
from taichi.lang import impl  # noqa: E402, I001
from taichi.types import ndarray_type, primitive_types  # noqa: E402

_SIGNED_INT_IDS = {id(t) for t in (ti.i8, ti.i16, ti.i32, ti.i64, int)}


class BoundKernel:
    """``kernel(*args)`` with the arguments fixed; call it with no arguments."""

    def __init__(self, kernel, *args):
        self._kernel = kernel
        self._args = args
        self._runtime = None      # the Taichi runtime the binding below belongs to
        self._launch = None       # () -> None: the direct launch, or Taichi's call
        self.bound = False        # True once calls bypass Taichi's dispatch

    def __call__(self) -> None:
        if impl.pytaichi is self._runtime:   # impl.get_runtime(), without its call
            self._launch()
            return
        self._plain()                # compiles the kernel or loads it from the offline cache
        self._runtime = impl.get_runtime()
        direct = self._bind()
        self.bound = direct is not None
        self._launch = direct or self._plain

    def _plain(self) -> None:
        self._kernel(*self._args)

    def _bind(self):
        try:
            primal = self._kernel._primal
            annotations = [a.annotation for a in primal.arguments]
            if len(annotations) != len(self._args):
                return None
            key = primal.ensure_compiled(*self._args)
            compiled = primal.compiled_kernels[key]
            prog = impl.get_runtime().prog
            data = prog.compile_kernel(prog.config(), prog.get_device_caps(), compiled)
            ctx = compiled.make_launch_context()
            for i, (ann, v) in enumerate(zip(annotations, self._args)):
                if isinstance(ann, ndarray_type.NdarrayType):
                    # scalar-element arrays only: no element dims to strip from the shape
                    if not (isinstance(v, np.ndarray) and v.flags.c_contiguous
                            and (ann.dtype is None or id(ann.dtype) in primitive_types.type_ids)):
                        return None
                    ctx.set_arg_external_array_with_shape((i,), int(v.ctypes.data), v.nbytes, v.shape, 0)
                elif id(ann) in primitive_types.real_type_ids and isinstance(v, (float, int)):
                    ctx.set_arg_float((i,), float(v))
                elif id(ann) in _SIGNED_INT_IDS and isinstance(v, int):
                    ctx.set_arg_int((i,), int(v))
                else:
                    return None
        except (AttributeError, KeyError, TypeError):
            return None

        def launch():
            prog.launch_kernel(data, ctx)

        return launch
