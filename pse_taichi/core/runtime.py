"""The process's one Taichi runtime: CPU, f64, no fast math, initialised once.

``PSE_FAST_MATH=1`` in the environment compiles the kernels with Taichi's ``fast_math``
instead (FMA contraction and reassociation): a second rounding of the same model on the
same machine, which the test suite must also pass (``make test-portable``), as it must
on another CPU whose LLVM target contracts or vectorizes differently.  It is for that
check only; results are made with it off.

Taichi reads its settings from the environment when it is imported, so the variables
below are set here, before that import, and nowhere else; every kernel module imports
``ti`` from this module.  A second ``ti.init`` would invalidate compiled kernels, so
:func:`init_taichi` is idempotent (SPEC 6).  The lighter front end of
:mod:`.taichi_private` is applied on import (``PSE_TAICHI_PRIVATE=0``: not).
"""
import contextlib
import io
import os
import threading

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")
os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")  # keep stdout for results
os.environ.setdefault("TI_LOG_LEVEL", "error")

import taichi as ti  # noqa: E402

from . import taichi_private  # noqa: E402, I001

taichi_private.lighten_front_end()   # nothing under PSE_TAICHI_PRIVATE=0

_init_lock = threading.Lock()
_initialised = False
_init_thread = None


def fast_math() -> bool:
    """Whether the kernels are compiled with Taichi's fast math (``PSE_FAST_MATH=1``)."""
    return os.environ.get("PSE_FAST_MATH", "").strip().lower() in ("1", "on", "true", "yes")


def init_taichi() -> None:
    """Initialise Taichi once per process (CPU, f64, fast math only if :func:`fast_math`).

    A second ``ti.init`` would invalidate compiled kernels, so this is idempotent.
    """
    global _initialised, _init_thread
    with _init_lock:
        if _initialised:
            return
        nthreads = os.cpu_count() or 1
        with contextlib.redirect_stdout(io.StringIO()):  # ti.init prints a banner to stdout
            ti.init(
                arch=ti.cpu,
                default_fp=ti.f64,
                default_ip=ti.i32,
                fast_math=fast_math(),
                log_level=ti.ERROR,
                cpu_max_num_threads=nthreads,
                offline_cache=True,
            )
        _initialised = True
        _init_thread = threading.get_ident()


vec3 = ti.types.vector(3, ti.f64)
vec8 = ti.types.vector(8, ti.f64)


@ti.func
def dot3(a, b):
    """a . b of two 3-vectors: Taichi's ``a.dot(b)``, the same products summed in the same
    order ((a0 b0 + a1 b1) + a2 b2), as one inlined function where Taichi's is three (dot,
    sum, _reduce, and a vector product between them), which its Python front end compiles
    again at each of the kernels' ~60 call sites (~0.06 s of every process's start-up,
    ``benchmarks/startup.py``)."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
