"""PSE simulator: partial space elevator with parallel tethers and moving climbers.

Nodal position finite elements in an ALE description (Taichi kernels), Backward Euler /
BDF2 / generalized-alpha with Newton-Raphson on the constrained equations (SciPy sparse).

    >>> import pse_taichi as pse
    >>> sc = pse.Scenario.load("C").with_overrides({"solver.t_end": 100.0})
    >>> result = pse.simulate(sc)
    >>> result["tether[1].alpha[1]"]

The names below are imported on first use, so that ``import pse_taichi.cli`` (and
``pse --help``) does not start Taichi.
"""
from importlib import import_module

__all__ = ["Scenario", "ScenarioError", "list_cases", "Simulation", "SimulationStopped", "Result", "simulate"]
__version__ = "0.1.0"

_WHERE = {"Scenario": "scenario", "ScenarioError": "scenario", "list_cases": "scenario",
          "Simulation": "simulation", "SimulationStopped": "simulation", "Result": "simulation",
          "simulate": "simulation"}


def __getattr__(name: str):
    if name in _WHERE:
        value = getattr(import_module(f".{_WHERE[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted([*globals(), *__all__])
