"""Shared helpers of the FMU benchmarks (benchmarks/fmu_*.py): an initialized fmpy
instance, the worker's call trace, per-call timing and side-by-side blocks of steps."""
from __future__ import annotations

import contextlib
import math
import os
import statistics
import time
from pathlib import Path


@contextlib.contextmanager
def environ_set(name: str, value: str):
    """``os.environ[name]`` = value while the block runs; then as it was before."""
    old = os.environ.get(name)
    os.environ[name] = value
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = old


@contextlib.contextmanager
def worker_trace(trace: str | Path | None):
    """``PSE_FMU_TRACE`` = trace while the block runs: PSE.fmu's workers started in it
    (fmi2Instantiate) append "pid op start end" per call to that file; None: no trace."""
    if trace is None:
        yield
        return
    with environ_set("PSE_FMU_TRACE", str(trace)):   # the workers inherit it
        yield


def alternating_blocks(sides: dict, k0: int, n: int, block: int) -> dict[object, list[float]]:
    """Steps k0..n-1 in blocks of ``block``, each block made by every side in turn: in the
    order of ``sides`` for the even blocks, the reverse for the odd ones, so that no side
    always goes first.  ``sides`` maps a name to a call (k, k1) -> wall s of steps
    k..k1-1.  Each side's block times, s, in order."""
    times = {name: [] for name in sides}
    k, j = k0, 0
    while k < n:
        k1 = min(n, k + block)
        for name in (sides if j % 2 == 0 else reversed(sides)):
            times[name].append(sides[name](k, k1))
        k, j = k1, j + 1
    return times


def quartiles(ratios: list[float]) -> list[float]:
    """The first quartile, median and third quartile of per-block ratios (the one ratio
    thrice where there is one block)."""
    return statistics.quantiles(ratios, n=4) if len(ratios) > 1 else [ratios[0]] * 3


def initialized_slave(fmu: str | Path, instance_name: str):
    """An FMU instance through fmpy, instantiated and initialized: (model description,
    FMU2Slave, wall time of fmi2Instantiate in s)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu))
    f = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)), modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=instance_name)
    w = time.perf_counter()
    f.instantiate()
    t_inst = time.perf_counter() - w
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    return md, f, t_inst


def time_per_call(call, n: int, batches: int = 20) -> float:
    """Time of one ``call()``, s: the best of ``batches`` batches of n / batches calls, after
    one untimed call (on a shared machine some wake-ups wait for a CPU)."""
    call()
    k, best = max(1, n // batches), math.inf
    for _ in range(batches):
        w = time.perf_counter()
        for _ in range(k):
            call()
        best = min(best, (time.perf_counter() - w) / k)
    return best
