"""The study kinds errorlab ships, registered in this order (the README's)."""

from . import calibration, linear, map, montecarlo, sobol, sweep, tolerance  # noqa: F401
