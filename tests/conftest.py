"""Shared fixtures: cached runs so that several tests can look at one simulation; the
report header names the arithmetic the suite runs with (``make test-portable``)."""
import functools
import os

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


def pytest_report_header(config):
    """The rounding this run checks: Taichi's fast math and OpenBLAS's kernel."""
    from pse_taichi.core.runtime import fast_math

    try:
        from threadpoolctl import threadpool_info

        kernels = sorted({str(i.get("architecture")) for i in threadpool_info() if i.get("internal_api") == "openblas"})
    except ImportError:
        kernels = ["(threadpoolctl not installed)"]
    return f"arithmetic: Taichi fast_math {'on' if fast_math() else 'off'}, OpenBLAS kernel {', '.join(kernels) or '-'}"
