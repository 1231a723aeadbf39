"""Shared fixtures: cached runs so that several tests can look at one simulation."""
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
