"""Study kinds: one module each, behind one interface (``interface.Analysis``).

montecarlo, linear, sweep, sobol, tolerance and map ship with errorlab
(``builtin``); ``interface.register`` adds another. ``common`` holds what several kinds
share (the problem of a study, output statistics, the comparison with the seed),
``allocation`` the tolerance search.
"""

from .interface import Analysis, Cost, get, kinds, register, unregister

__all__ = ["Analysis", "Cost", "get", "kinds", "register", "unregister"]
