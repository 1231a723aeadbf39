"""One runner for many simulations: Dask distributed, on one machine or a cluster.

``pse sweep``, ``pse study ensemble`` and ``pse design`` run their simulations through
:class:`Runner`.  It owns a Dask client and, unless it is given an existing scheduler, a
``LocalCluster`` of worker *processes* (one thread each, as many as cores): a Taichi
runtime is one per process (``ti.init`` once), so simulations never share a process
with another running simulation.  Each worker initialises Taichi and compiles the
kernels once, when it starts (:class:`TaichiWarmup`, a Dask worker plugin, also run on a
worker that the nanny restarts), so the first task on a worker costs what the others do.

Which cluster (first that applies):

1. ``Runner(scheduler="tcp://HOST:PORT")`` (``--scheduler`` on the command line), or the
   path of a scheduler file ``*.json`` (``dask scheduler --scheduler-file FILE``), which
   must exist;
2. the environment variable ``PSE_SCHEDULER``;
3. Dask's own configuration key ``scheduler-address`` (for instance the environment
   variable ``DASK_SCHEDULER_ADDRESS``, or ``~/.config/dask/*.yaml``);
4. otherwise a ``LocalCluster`` of ``workers`` processes (default: ``os.cpu_count()``).

:func:`check_scheduler` checks the address or file before anything runs; a scheduler that
does not answer within ``connect_timeout`` seconds (default 5) raises
:class:`SchedulerError`.

``Runner(inline=True)`` runs every task in the calling process, one after another,
without Dask: the same interface for debugging and for the one-process default of
``pse study ensemble --workers 1``.

Interface (all a design optimizer needs)::

    with Runner(workers=4) as runner:          # or Runner(scheduler="tcp://10.0.0.5:8786")
        ys = runner.map(f, xs)                 # [f(x) for x in xs], in order, in parallel
        for key, value, error in runner.as_completed(f, {"a": (1,), "b": (2,)}):
            ...                                # each key once, in the order tasks finish

- ``map(fn, items)`` returns ``[fn(x) for x in items]`` in order and raises the first
  task's exception.  The runner itself is callable the same way, so it can be given as
  ``scipy.optimize.differential_evolution(..., workers=runner)``.
- ``as_completed(fn, tasks)`` takes ``{key: args}`` (args a tuple) and yields
  ``(key, result, None)`` or ``(key, None, exception)`` as tasks finish; a failing task
  does not stop the others.  Keys name the Dask tasks (``pse-<key>``), so a key
  submitted twice runs once.  ``on_progress(done, running, failed, total)`` is called
  after each result has been taken in, and about twice a second while tasks run.
- ``fn`` must be importable by the workers (a module-level function of an installed
  module) and its arguments and results picklable.
- A worker that dies mid-task (killed, out of memory) has its task rerun by the
  scheduler on another worker (up to Dask's ``distributed.scheduler.allowed-failures``,
  default 3, then the task fails with ``KilledWorker``); each key is still yielded once.
- Leaving the ``with`` block (normally, on an exception or on Ctrl-C) cancels the tasks
  not finished and closes the client and the cluster it started.

``dashboard_link`` is the Dask dashboard's address, or None where there is none (the
dashboard needs ``bokeh``, which is optional).
"""
from __future__ import annotations

import hashlib
import importlib.util
import logging
import math
import os
import time
from typing import Any, Callable, Iterable, Iterator, Mapping

from distributed.diagnostics.plugin import WorkerPlugin

ENV_SCHEDULER = "PSE_SCHEDULER"
WARMUP_NAME = "pse-taichi-warmup"


def warm_taichi() -> float:
    """Initialise Taichi in this process and compile the element kernel by one step of
    case C; returns the time it took, s."""
    os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")
    t0 = time.perf_counter()
    from pse_taichi.scenario import Scenario
    from pse_taichi.simulation import simulate

    simulate(Scenario.load("C").with_overrides({"solver.t_end": 0.5, "solver.output_interval": 0.5}))
    return time.perf_counter() - t0


class TaichiWarmup(WorkerPlugin):
    """Dask worker plugin: :func:`warm_taichi` once per worker process, when it starts
    (the scheduler runs it on workers that join later, restarted ones included).  The
    time it took is kept as ``worker.pse_warm_s``; a worker that has it already (another
    client registered the plugin before) is left as it is."""

    name = WARMUP_NAME

    def __init__(self, ignore_sigint: bool = False):
        self.ignore_sigint = ignore_sigint

    def setup(self, worker):
        import asyncio
        import signal
        import threading

        if self.ignore_sigint and threading.current_thread() is threading.main_thread():
            # a LocalCluster's workers share the terminal's process group: Ctrl-C is for the
            # client, which cancels the tasks and closes the cluster (no traceback per worker)
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        if getattr(worker, "pse_warm_s", None) is not None:
            return None
        # in the worker's task thread, the one that launches the kernels; awaited, so the
        # worker's event loop (heartbeats) goes on meanwhile
        fut = worker.executors["default"].submit(warm_taichi)

        async def wait():
            worker.pse_warm_s = await asyncio.wrap_future(fut)
        return wait()


SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss")
CONNECT_TIMEOUT = 5.0   # s: a scheduler that answers at all answers well within this


class SchedulerError(ValueError):
    """A scheduler that is neither an address nor a scheduler file, or that does not answer."""


def check_scheduler(scheduler: str | None = None) -> str | None:
    """The address of the existing cluster to use (:func:`scheduler_address`), checked: an
    address ``tcp://HOST:PORT`` (or tls, ws, wss), or a scheduler file ``*.json`` that
    exists and holds one (``dask scheduler --scheduler-file``), which is returned read.
    None: a LocalCluster.  Raises :class:`SchedulerError` naming the value and its source."""
    import json
    from urllib.parse import urlsplit

    given = scheduler_address(scheduler)
    if given is None:
        return None
    where = "--scheduler" if scheduler else (f"${ENV_SCHEDULER}" if os.environ.get(ENV_SCHEDULER)
                                             else "Dask's scheduler-address")
    allowed = (f"expected {'|'.join(SCHEDULER_SCHEMES)}://HOST:PORT or a scheduler file FILE.json "
               "(dask scheduler --scheduler-file)")
    if given.endswith(".json"):
        try:
            text = open(given, encoding="utf-8").read()
        except OSError as exc:
            raise SchedulerError(f"{where} {given}: cannot read the scheduler file ({exc.strerror or exc})") from None
        try:
            address = json.loads(text)["address"]
        except (ValueError, KeyError, TypeError):
            raise SchedulerError(f"{where} {given}: not a Dask scheduler file (JSON with an \"address\")") from None
        if not isinstance(address, str):
            raise SchedulerError(f"{where} {given}: not a Dask scheduler file (its address is not a string)")
        given, where = address, f"{where} {given}: address"
    try:
        u = urlsplit(given)
        ok = u.scheme in SCHEDULER_SCHEMES and bool(u.hostname) and u.port is not None and u.path in ("", "/")
    except ValueError:     # a port that is not a number, a broken IPv6 host
        ok = False
    if not ok:
        raise SchedulerError(f"{where} {given}: {allowed}")
    return given


def scheduler_address(scheduler: str | None = None) -> str | None:
    """The address of the existing cluster to use (see the module doc), or None."""
    if scheduler:
        return scheduler
    if os.environ.get(ENV_SCHEDULER):
        return os.environ[ENV_SCHEDULER]
    import dask

    return dask.config.get("scheduler-address", None)


def worker_name() -> str:
    """The address of the Dask worker running the calling task, or ``local`` outside one."""
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return "local"


def run_key(scenario_toml: str, nudge=(0.0, 0.0, 0.0)) -> str:
    """The run's key: 16 hex digits of the SHA-256 of its scenario's TOML text and its
    nudge (m; a zero nudge is the plain run)."""
    text = scenario_toml
    if any(x != 0.0 for x in nudge):
        text += "\n# nudge of the first climber, m\nnudge = [" + ", ".join(repr(float(x)) for x in nudge) + "]\n"
    return hashlib.sha256(text.encode()).hexdigest()[:16]


class Runner:
    """Runs picklable tasks on Dask worker processes (see the module doc).

    Parameters
    ----------
    workers : number of worker processes of the LocalCluster (default ``os.cpu_count()``);
        ignored when connecting to an existing cluster.
    scheduler : address of an existing Dask scheduler, ``tcp://HOST:PORT``, or its
        scheduler file (``*.json``).
    connect_timeout : seconds to wait for an existing scheduler to answer.
    inline : run the tasks in this process, one after another, without Dask.
    warm : register :class:`TaichiWarmup` on the workers.
    dashboard : start the LocalCluster's dashboard (on a free port) if bokeh is installed.
    """

    def __init__(self, workers: int | None = None, scheduler: str | None = None, *, inline: bool = False,
                 warm: bool = True, dashboard: bool = True, connect_timeout: float = CONNECT_TIMEOUT):
        if workers is not None and workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        if not (connect_timeout > 0 and math.isfinite(connect_timeout)):
            raise ValueError(f"connect_timeout must be > 0 s, got {connect_timeout}")
        self.inline = inline
        self.address = None if inline else scheduler_address(scheduler)
        self.connect_timeout = connect_timeout
        self.workers = workers
        self.warm = warm
        self.dashboard = dashboard
        self.client = None
        self.cluster = None
        self._futures: list = []

    # ----- life cycle -----------------------------------------------------
    def __enter__(self) -> "Runner":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def start(self) -> "Runner":
        if self.inline or self.client is not None:
            return self
        import dask
        from distributed import Client, LocalCluster

        if self.address:
            # a scheduler file (dask scheduler --scheduler-file, the usual hand-over on a batch
            # system) is read here: Dask's own reading waits for a missing file to appear
            address = check_scheduler(self.address)
            try:
                self.client = Client(address, timeout=f"{self.connect_timeout}s")
            except OSError as exc:     # TimeoutError included
                raise SchedulerError(f"cannot reach the Dask scheduler {self.address} within "
                                     f"{self.connect_timeout:g} s ({exc})") from None
        else:
            # one task at a time per one-thread worker: "processing" is then "running", and a
            # worker that dies loses one task, not a queue of them
            with dask.config.set({"distributed.scheduler.worker-saturation": 1.0}):
                self.cluster = LocalCluster(
                    n_workers=self.workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                    # a free port: the HTTP server (health, metrics; the dashboard with bokeh)
                    # starts either way, and the default port may be another cluster's
                    dashboard_address=":0",
                    silence_logs=logging.ERROR)
            self.client = Client(self.cluster)
        if self.warm:
            self.client.register_plugin(TaichiWarmup(ignore_sigint=self.cluster is not None), name=WARMUP_NAME)
        return self

    def close(self) -> None:
        if self.client is not None:
            if self._futures:
                self.client.cancel(self._futures)
            self._futures = []
            self.client.close()
            self.client = None
        if self.cluster is not None:
            self.cluster.close()
            self.cluster = None

    # ----- about the cluster ---------------------------------------------
    @property
    def dashboard_link(self) -> str | None:
        if self.client is None:
            return None
        if self.cluster is not None:
            return self.cluster.dashboard_link if self.dashboard and _have_bokeh() else None
        services = self.client.scheduler_info().get("services", {})
        return self.client.dashboard_link if "dashboard" in services else None

    def nthreads(self) -> int:
        """Task slots: worker threads in the cluster now (1 inline)."""
        if self.client is None:
            return 1
        return sum(self.client.nthreads().values())

    def worker_pids(self) -> dict[str, int]:
        """Worker address -> process id (for tests and diagnostics)."""
        if self.client is None:
            return {"local": os.getpid()}
        return self.client.run(os.getpid)

    def describe(self) -> str:
        if self.inline:
            return "in this process"
        where = f"scheduler {self.address}" if self.address else "LocalCluster"
        procs = len(self.client.nthreads()) if self.client is not None else 0
        threads = self.nthreads()
        return f"{where}, {procs} worker processes" + (f" ({threads} threads)" if threads != procs else "")

    # ----- work -----------------------------------------------------------
    def map(self, fn: Callable, items: Iterable) -> list:
        """``[fn(x) for x in items]`` computed on the workers, in order; raises the first
        task's exception."""
        items = list(items)
        if self.client is None and not self.inline:
            self.start()
        if self.inline:
            return [fn(x) for x in items]
        futures = self.client.map(fn, items, pure=False)
        self._futures += futures
        try:
            return self.client.gather(futures)
        finally:
            self._forget(futures)

    __call__ = map

    def as_completed(self, fn: Callable, tasks: Mapping[str, tuple],
                     on_progress: Callable[[int, int, int, int], Any] | None = None
                     ) -> Iterator[tuple[str, Any, BaseException | None]]:
        """``fn(*args)`` for each ``key: args`` of ``tasks``; yields ``(key, result, None)``
        or ``(key, None, exception)`` in the order the tasks finish, each key once."""
        total, done, failed = len(tasks), 0, 0

        def progress(running):
            if on_progress is not None:
                on_progress(done, running, failed, total)

        if self.client is None and not self.inline:
            self.start()
        if self.inline:
            for key, args in tasks.items():
                progress(1)
                try:
                    value, error = fn(*args), None
                except Exception as exc:  # a failed task is reported, the others go on
                    value, error = None, exc
                done += 1
                failed += error is not None
                yield key, value, error
                progress(0)     # after the caller has taken the result in
            return
        from distributed import as_completed

        futures = {self.client.submit(fn, *args, key=f"pse-{key}", pure=False): key for key, args in tasks.items()}
        self._futures += list(futures)
        pending = set(futures)
        ac = as_completed(list(futures))
        last = 0.0
        try:
            progress(self._running(pending))
            while not ac.is_empty():
                batch = ac.next_batch(block=False)
                if not batch:
                    if on_progress is not None and time.monotonic() - last > 0.5:
                        last = time.monotonic()
                        progress(self._running(pending))
                    time.sleep(0.05)
                    continue
                for f in batch:
                    pending.discard(f)
                    try:
                        value, error = f.result(), None
                    except Exception as exc:
                        value, error = None, exc
                    done += 1
                    failed += error is not None
                    self._forget([f])
                    yield futures[f], value, error
                    progress(min(len(pending), self.nthreads()))   # after the caller has taken the result in
        finally:
            if pending:
                self.client.cancel(list(pending))
                self._forget(pending)

    def _running(self, pending) -> int:
        """Tasks of ``pending`` that a worker is running now: those assigned to workers
        (a worker may hold one more than it runs), at most the worker threads."""
        if not pending:
            return 0
        keys = {f.key for f in pending}
        try:
            return min(sum(1 for ks in self.client.processing().values() for k in ks if k in keys), self.nthreads())
        except Exception:  # the scheduler is busy or going away: a progress line is not worth a failure
            return 0

    def _forget(self, futures) -> None:
        drop = {id(f) for f in futures}
        self._futures = [f for f in self._futures if id(f) not in drop]


def _have_bokeh() -> bool:
    return importlib.util.find_spec("bokeh") is not None
