"""The study kinds errorlab ships, registered in this order (the README's)."""

from importlib import import_module

from . import linear, map, montecarlo, sobol, sweep, tolerance  # noqa: F401

# The design kind registers last: the README lists it after the kinds of error analysis.
import_module(f"{__package__}.design")
