"""Gauss-Legendre quadrature on [0, 1] for the element integrals (dimensionless)."""
import numpy as np

# Gauss-Legendre on [0, 1].  Three points integrate the gravity work to O((l/r)^6):
# the tension comes from the gravity gradient, a 1e-2 effect of g over the tether.
GAUSS_XI = (0.5 - 0.5 * np.sqrt(3.0 / 5.0), 0.5, 0.5 + 0.5 * np.sqrt(3.0 / 5.0))
GAUSS_W = (5.0 / 18.0, 8.0 / 18.0, 5.0 / 18.0)
