"""PSE simulator: partial space elevator with parallel tethers and moving climbers.

Nodal position finite elements in an ALE description (Taichi kernels), Backward Euler /
BDF2 with Newton-Raphson on the constrained equations (SciPy sparse).

    >>> import pse_taichi as pse
    >>> sc = pse.Scenario.load("C").with_overrides({"solver.t_end": 100.0})
    >>> result = pse.simulate(sc)
    >>> result["tether[1].alpha[1]"]
"""
from .scenario import Scenario, ScenarioError, list_cases
from .simulation import Result, Simulation, SimulationStopped, simulate

__all__ = ["Scenario", "ScenarioError", "list_cases", "Simulation", "SimulationStopped", "Result", "simulate"]
__version__ = "0.1.0"
