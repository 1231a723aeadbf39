"""The physics core: arrays and numbers only (SI units throughout).

Nothing here knows a scenario, a file, a plot or a command line: every function takes
NumPy arrays and numbers.  The modules, from the bottom up:

- :mod:`~pse_taichi.core.runtime`, :mod:`~pse_taichi.core.taichi_private`: the process's one Taichi
  runtime, and every use of Taichi's internals (off with ``PSE_TAICHI_PRIVATE=0``);
- :mod:`~pse_taichi.core.quadrature`: Gauss points of the element integrals;
- :mod:`~pse_taichi.core.kernels`, :mod:`~pse_taichi.core.contact_kernel`,
  :mod:`~pse_taichi.core.launch`: Taichi funcs for element residuals/Jacobian blocks
  and tether separation, and the bound launch of a kernel;
- :mod:`~pse_taichi.core.step_kernel`, :mod:`~pse_taichi.core.evaluators`: the one
  Taichi kernel (the Newton step, and the element loops and contact check alone) and the
  evaluators that launch it on a mesh's buffers;
- :mod:`~pse_taichi.core.oracle`: NumPy oracles, the references the tests and benchmarks
  compare the kernels with (the simulator does not import them);
- :mod:`~pse_taichi.core.mesh`, :mod:`~pse_taichi.core.assembly`: nodes, elements,
  support constraints and the sparse Newton system;
- :mod:`~pse_taichi.core.integrators`: Backward Euler, BDF2, generalized-alpha;
- :mod:`~pse_taichi.core.drives`: prescribed climber trajectories;
- :mod:`~pse_taichi.core.remesh`, :mod:`~pse_taichi.core.equilibrium`,
  :mod:`~pse_taichi.core.observables`: element dividing/merging, the initial relative
  equilibrium, energy, momentum, libration angles, separations.
"""
