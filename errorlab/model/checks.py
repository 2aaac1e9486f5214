"""Input checks for the public API.

The checks run only on concrete values: inside ``jit``/``vmap``/``grad`` the
arguments are tracers and are passed through unchecked, so the pure functions
stay transformable while a direct call with bad input fails loudly.
"""

from __future__ import annotations

import jax
import numpy as np


def is_concrete(*values) -> bool:
    """True when every leaf is a number or a concrete array (not a tracer, and not one
    of the placeholder objects JAX passes when it rebuilds a pytree)."""
    import numbers

    for v in jax.tree_util.tree_leaves(values):
        if isinstance(v, jax.core.Tracer):
            return False
        if not isinstance(v, numbers.Number | np.ndarray | np.generic | jax.Array):
            return False
    return True


def _fmt(v) -> str:
    a = np.asarray(v, dtype=float)
    return f"{float(a):g}" if a.ndim == 0 else np.array2string(a, precision=4, threshold=6)


def check_interval(name: str, value, low: float, high: float, *, closed=(True, True),
                   unit: str = "") -> None:
    """Raise ``ValueError`` unless every element of ``value`` lies in the interval."""
    if not is_concrete(value):
        return
    a = np.asarray(value, dtype=float)
    lo_ok = a >= low if closed[0] else a > low
    hi_ok = a <= high if closed[1] else a < high
    bad = ~(lo_ok & hi_ok) | ~np.isfinite(a)
    if np.any(bad):
        left = "[" if closed[0] else "("
        right = "]" if closed[1] else ")"
        first = a[bad].ravel()[0] if a.ndim else a
        u = f" {unit}" if unit else ""
        raise ValueError(
            f"{name} = {_fmt(first)}{u} is outside the allowed range "
            f"{left}{low:g}, {high:g}{right}{u}"
        )


def check_positive(name: str, value, unit: str = "") -> None:
    check_interval(name, value, 0.0, np.inf, closed=(False, False), unit=unit)
