"""The process's one Taichi runtime: CPU, f64, no fast math, initialised once.

``PSE_FAST_MATH=1`` in the environment compiles the kernels with Taichi's ``fast_math``
instead (FMA contraction and reassociation): a second rounding of the same model on the
same machine, which the test suite must also pass (``make test-portable``), as it must
on another CPU whose LLVM target contracts or vectorizes differently.  It is for that
check only; results are made with it off.

Taichi reads its settings from the environment when it is imported, so the variables
below are set here, before that import, and nowhere else; every kernel module imports
``ti`` from this module.  A second ``ti.init`` would invalidate compiled kernels, so
:func:`init_taichi` is idempotent (SPEC 6).
"""
import contextlib
import functools
import io
import os
import re
import textwrap
import threading

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")
os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "False")  # keep stdout for results
os.environ.setdefault("TI_LOG_LEVEL", "error")

import taichi as ti  # noqa: E402


class OneLineWrapper(textwrap.TextWrapper):
    """A TextWrapper whose ``wrap`` answers a line that fits the width and holds no tab
    or line break at once, with what TextWrapper gives for it: the line less its
    trailing spaces.  Any other text goes to TextWrapper."""

    _BREAKS = re.compile(r"[\t\n\r\x0b\x0c]")

    def wrap(self, text: str) -> list[str]:
        line = text.rstrip(" ")
        if line and len(line) <= self.width and not line[-1].isspace() and not self.initial_indent \
                and self.max_lines is None and not self._BREAKS.search(line):
            return [line]
        return super().wrap(text)


def _lighter_front_end() -> None:
    """Two costs of Taichi 1.7's Python front end that change nothing it builds: it
    word-wraps the source line and a caret line of every AST node it compiles (kept for
    an error message, if one comes), and it reads and tokenizes a ti.func's source again
    at every call site it inlines.  The first goes to :class:`OneLineWrapper`, the second
    is read once per function.  Together about a third of a Simulation's first
    construction in a process (``benchmarks/README.md``, start-up).  Left as they are
    where Taichi's internals differ from 1.7's."""
    try:
        from taichi.lang import kernel_impl
        from taichi.lang.ast import ast_transformer_utils as utils
    except ImportError:
        return
    if getattr(utils, "TextWrapper", None) is textwrap.TextWrapper:
        utils.TextWrapper = OneLineWrapper
    read = getattr(kernel_impl, "getsourcelines", None)
    if callable(read) and not hasattr(read, "reads"):
        kernel_impl.getsourcelines = _read_once(read)
    ctx = getattr(utils, "ASTTransformerContext", None)
    get = getattr(ctx, "get_pos_info", None)
    if callable(get) and not hasattr(get, "messages"):
        ctx.get_pos_info = _pos_info_once(get)


_MULTI_LINE_HEADS = ("For", "While", "FunctionDef", "If")


def _pos_info_once(get):
    """Taichi's ``get_pos_info(ctx, node)`` (the source position and caret lines of an AST
    node) once per distinct node position and source text: a ti.func inlined at many call
    sites has its nodes compiled, and these lines made, at each.  The key holds every
    input the message is made from, the source lines it quotes included; ``messages`` is
    the cache."""
    messages = {}

    def get_pos_info(self, node):
        try:
            last = node.end_lineno
            if last != node.lineno and type(node).__name__ in _MULTI_LINE_HEADS:
                last = max(node.body[0].lineno - 1, node.lineno)
            key = (self.file, self.lineno_offset, self.func.func.__name__, self.indent, type(node),
                   node.lineno, node.end_lineno, node.col_offset, node.end_col_offset,
                   tuple(self.src[node.lineno - 1:last]))
        except (AttributeError, TypeError, IndexError):
            return get(self, node)
        msg = messages.get(key)
        if msg is None:
            msg = messages[key] = get(self, node)
        return msg

    get_pos_info.messages = messages
    return get_pos_info


def _read_once(read):
    """``read(obj)`` (inspect's getsourcelines: the lines and the first line number) once
    per function; ``reads`` is the cache.  The caller makes new lists from the lines."""
    cached = functools.lru_cache(maxsize=None)(read)

    def read_once(obj):
        try:
            hash(obj)
        except TypeError:
            return read(obj)
        return cached(obj)

    read_once.reads = cached
    return read_once


_lighter_front_end()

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
