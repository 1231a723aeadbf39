"""Physical constants (SI)."""

MU_EARTH = 3.986004418e14
"""Earth's gravitational parameter, m^3/s^2."""
