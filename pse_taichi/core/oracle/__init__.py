"""NumPy oracles: reference implementations that the tests and benchmarks compare the
Taichi kernels with.  The simulator never imports them.

- :mod:`~pse_taichi.core.oracle.element`: the element's residual (paper eq. 1) and its
  Jacobian by complex step, element by element.
"""
