"""Shared fixtures: cached runs so that several tests can look at one simulation; one
real Dask cluster for every test that needs one (``dask_cluster``); the report header
names the arithmetic the suite runs with (``make test-portable``)."""
import functools
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("TI_SKIP_VERSION_CHECK", "ON")

import pytest  # noqa: E402

from pse_taichi import Scenario, simulate  # noqa: E402


@functools.lru_cache(maxsize=None)
def _cached(case: str, items: tuple):
    return simulate(Scenario.load(case).with_overrides(dict(items)))


@pytest.fixture(scope="session")
def run_case():
    """run_case("C", **{"solver.t_end": 100.0}) -> Result, cached for the session."""
    def run(case, **overrides):
        return _cached(case, tuple(sorted(overrides.items())))
    return run


@pytest.fixture(scope="session")
def _dask_processes(tmp_path_factory):
    """``dask scheduler`` and two ``dask worker`` processes (one thread each, with their
    nannies) on 127.0.0.1, started once for the run: their start and each worker's Taichi
    warm-up cost seconds, paid once rather than per test file."""
    from distributed import Client

    bin_dir = Path(sys.executable).parent
    d = tmp_path_factory.mktemp("cluster")
    sfile = d / "scheduler.json"
    # the test folders on the workers' path, as pytest puts them on ours: a task may be a
    # function of a test module
    here = Path(__file__).resolve().parent
    path = [str(here), *(str(p) for p in sorted(here.iterdir()) if p.is_dir() and any(p.glob("test_*.py")))]
    env = {**os.environ, "TI_SKIP_VERSION_CHECK": "ON", "DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION": "1.0",
           "PYTHONPATH": os.pathsep.join(path + [os.environ["PYTHONPATH"]] if os.environ.get("PYTHONPATH") else path)}
    address = None
    procs = [subprocess.Popen([str(bin_dir / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard", "--scheduler-file", str(sfile)],
                              env=env, cwd=d, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        t0 = time.monotonic()
        while not sfile.exists() and time.monotonic() - t0 < 60:
            time.sleep(0.2)
        for i in range(2):
            procs.append(subprocess.Popen([str(bin_dir / "dask"), "worker", "--scheduler-file", str(sfile),
                                           "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard",
                                           "--name", f"w{i}"], env=env, cwd=d,
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        address = json.loads(sfile.read_text())["address"]
        yield address, str(sfile)
    finally:
        try:
            if address is None:
                raise RuntimeError("no scheduler came up")
            with Client(address, timeout="10s") as c:
                c.shutdown()      # the scheduler and its workers, at once
        except Exception:
            for p in procs:
                p.send_signal(signal.SIGINT)
        for p in reversed(procs):
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                p.kill()


@pytest.fixture
def dask_cluster(_dask_processes):
    """(address, scheduler file) of the run's cluster, with both workers up: a test that
    killed one leaves its nanny's new process to wait for here."""
    from distributed import Client

    with Client(_dask_processes[0], timeout="60s") as c:
        c.wait_for_workers(2, timeout=60)
    return _dask_processes


def pytest_collection_modifyitems(config, items):
    """Every test of the cluster on one pytest-xdist worker (``--dist loadgroup``), so that
    one cluster serves them all."""
    for item in items:
        if "dask_cluster" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.xdist_group("dask"))


def pytest_report_header(config):
    """The rounding this run checks: Taichi's fast math and OpenBLAS's kernel."""
    from pse_taichi.core.runtime import fast_math

    try:
        from threadpoolctl import threadpool_info

        kernels = sorted({str(i.get("architecture")) for i in threadpool_info() if i.get("internal_api") == "openblas"})
    except ImportError:
        kernels = ["(threadpoolctl not installed)"]
    return f"arithmetic: Taichi fast_math {'on' if fast_math() else 'off'}, OpenBLAS kernel {', '.join(kernels) or '-'}"
