"""Every use of Taichi's private internals, and the switch that turns them all off.

Two things the project does faster than Taichi's public API lets it, both with internals
of Taichi 1.7 (pyproject pins ``taichi>=1.7,<1.8``):

- :func:`direct_launch`: a kernel launched on arguments bound once, without Taichi's
  per-call dispatch (``Kernel.ensure_compiled``, ``compiled_kernels``,
  ``make_launch_context``, ``Program.compile_kernel`` / ``launch_kernel``);
  :class:`.launch.BoundKernel` uses it;
- :func:`lighten_front_end`: two costs of Taichi's Python front end that change nothing
  it builds (``ast_transformer_utils.TextWrapper``, ``kernel_impl.getsourcelines``,
  ``ASTTransformerContext.get_pos_info``); :mod:`.runtime` applies it on import.

``PSE_TAICHI_PRIVATE=0`` (or ``off``, ``false``, ``no``) in the environment of a process
turns both off: every launch is a plain ``kernel(*args)`` call on the same buffers and
Taichi's front end is left as it is, so the process uses Taichi's public API only.  The
kernels, their inputs and so the numbers are the same, bit for bit
(tests/numerics/test_taichi_private.py); start-up and every launch are slower.  It is
the way out where a Taichi release changes these internals; each use here also falls
back to the public call by itself where the internals it needs are missing.
"""
from __future__ import annotations

import functools
import os
import re
import textwrap

ENV = "PSE_TAICHI_PRIVATE"


def _enabled() -> bool:
    return os.environ.get(ENV, "").strip().lower() not in ("0", "off", "false", "no")


ENABLED = _enabled()
"""Whether this process uses Taichi's internals (``PSE_TAICHI_PRIVATE``, read on import)."""


# ----- the direct launch ---------------------------------------------------------------

def direct_launch(kernel, args: tuple):
    """A callable that launches the compiled ``kernel`` on ``args`` and returns True, or
    returns False without launching once Taichi's runtime has been replaced (``ti.reset``,
    a new ``ti.init``: the caller binds again).  None where this is off, the internals
    are missing or an argument is of a kind not handled here (the caller calls Taichi).

    Call it after a first ``kernel(*args)``, which compiles the kernel or loads it from
    the offline cache.  NumPy arrays (C-contiguous, scalar elements) are bound by
    address: the caller keeps them alive and writes its inputs into them in place;
    Python floats and ints by value."""
    if not ENABLED:
        return None
    try:
        import numpy as np
        from taichi.lang import impl
        from taichi.types import ndarray_type, primitive_types

        signed = {id(t) for t in (primitive_types.i8, primitive_types.i16, primitive_types.i32,
                                  primitive_types.i64, int)}
        primal = kernel._primal
        annotations = [a.annotation for a in primal.arguments]
        if len(annotations) != len(args):
            return None
        key = primal.ensure_compiled(*args)
        compiled = primal.compiled_kernels[key]
        runtime = impl.get_runtime()
        prog = runtime.prog
        data = prog.compile_kernel(prog.config(), prog.get_device_caps(), compiled)
        ctx = compiled.make_launch_context()
        for i, (ann, v) in enumerate(zip(annotations, args)):
            if isinstance(ann, ndarray_type.NdarrayType):
                # scalar-element arrays only: no element dims to strip from the shape
                if not (isinstance(v, np.ndarray) and v.flags.c_contiguous
                        and (ann.dtype is None or id(ann.dtype) in primitive_types.type_ids)):
                    return None
                ctx.set_arg_external_array_with_shape((i,), int(v.ctypes.data), v.nbytes, v.shape, 0)
            elif id(ann) in primitive_types.real_type_ids and isinstance(v, (float, int)):
                ctx.set_arg_float((i,), float(v))
            elif id(ann) in signed and isinstance(v, int):
                ctx.set_arg_int((i,), int(v))
            else:
                return None
    except (AttributeError, KeyError, TypeError, ImportError):
        return None
    launch_kernel = prog.launch_kernel

    def launch() -> bool:
        if impl.pytaichi is not runtime:      # impl.get_runtime(), without its call
            return False
        launch_kernel(data, ctx)
        return True

    return launch


def write_offline_cache() -> None:
    """Write the kernels this process compiled to Taichi's offline cache now (Taichi
    writes it when its program is finalized, which an ``os._exit`` skips); nothing
    where this is off or no program exists."""
    if not ENABLED:
        return
    import sys
    impl = sys.modules.get("taichi.lang.impl")
    try:
        prog = impl.get_runtime().prog if impl is not None else None
        if prog is not None:
            prog.finalize()
    except Exception:
        pass


# ----- the lighter front end -----------------------------------------------------------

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


def lighten_front_end() -> None:
    """Two costs of Taichi 1.7's Python front end that change nothing it builds: it
    word-wraps the source line and a caret line of every AST node it compiles (kept for
    an error message, if one comes), and it reads and tokenizes a ti.func's source again
    at every call site it inlines.  The first goes to :class:`OneLineWrapper`, the second
    is read once per function.  Together about a third of a Simulation's first
    construction in a process (``benchmarks/README.md``, start-up).  Nothing where this
    is off or Taichi's internals differ from 1.7's."""
    if not ENABLED:
        return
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
