"""The study kinds errorlab ships, and their order in the README and the CLI.

The order is stated here, not left to whichever module happens to be imported first (a
test that imports ``analyses.map`` early would otherwise move it)."""

from . import calibration, design, linear, map, montecarlo, sobol, sweep, tolerance  # noqa: F401

ORDER = ("montecarlo", "linear", "map", "sobol", "sweep", "tolerance", "calibration", "design")
