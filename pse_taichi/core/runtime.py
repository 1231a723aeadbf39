"""The process's one Taichi runtime: CPU, f64, no fast math, initialised once.

Taichi reads its settings from the environment when it is imported, so the variables
below are set here, before that import, and nowhere else; every kernel module imports
``ti`` from this module.  A second ``ti.init`` would invalidate compiled kernels, so
:func:`init_taichi` is idempotent (SPEC 6).
"""
import contextlib
import io
import os
import threading

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")
os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")  # keep stdout for results
os.environ.setdefault("TI_LOG_LEVEL", "error")

import taichi as ti  # noqa: E402

_init_lock = threading.Lock()
_initialised = False
_init_thread = None


def init_taichi() -> None:
    """Initialise Taichi once per process (CPU, f64, no fast math).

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
                fast_math=False,
                log_level=ti.ERROR,
                cpu_max_num_threads=nthreads,
                offline_cache=True,
            )
        _initialised = True
        _init_thread = threading.get_ident()


vec3 = ti.types.vector(3, ti.f64)
vec8 = ti.types.vector(8, ti.f64)
