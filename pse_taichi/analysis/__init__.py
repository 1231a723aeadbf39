"""Studies over many runs: case tables, convergence studies, nudged ensembles.

These functions return data; the command line (:mod:`pse_taichi.cli`) prints it.
"""
