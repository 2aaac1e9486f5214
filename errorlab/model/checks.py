"""Input checks for the public API.

The checks run only on concrete values: inside ``jit``/``vmap``/``grad`` the
arguments are tracers and are passed through unchecked, so the pure functions
stay transformable while a direct call with bad input fails loudly.
"""

from __future__ import annotations

from typing import Any

import jax
import numpy as np

from ..types import ArrayLike


def is_concrete(*values: Any) -> bool:
    """True when every leaf is a number or a concrete array (not a tracer, and not one
    of the placeholder objects JAX passes when it rebuilds a pytree)."""
    import numbers

    for leaf in jax.tree_util.tree_leaves(values):
        if isinstance(leaf, jax.core.Tracer):
            return False
        if not isinstance(leaf, numbers.Number | np.ndarray | np.generic | jax.Array):
            return False
    return True


def _format(value: ArrayLike) -> str:
    array = np.asarray(value, dtype=float)
    if array.ndim == 0:
        return f"{float(array):g}"
    return np.array2string(array, precision=4, threshold=6)


def check_interval(name: str, value: ArrayLike, low: float, high: float, *,
                   closed: tuple[bool, bool] = (True, True),
                   unit: str = "") -> None:
    """Raise ``ValueError`` unless every element of ``value`` lies in the interval."""
    if not is_concrete(value):
        return
    array = np.asarray(value, dtype=float)
    above_low = array >= low if closed[0] else array > low
    below_high = array <= high if closed[1] else array < high
    bad = ~(above_low & below_high) | ~np.isfinite(array)
    if np.any(bad):
        left = "[" if closed[0] else "("
        right = "]" if closed[1] else ")"
        first = array[bad].ravel()[0] if array.ndim else array
        unit_text = f" {unit}" if unit else ""
        raise ValueError(
            f"{name} = {_format(first)}{unit_text} is outside the allowed range "
            f"{left}{low:g}, {high:g}{right}{unit_text}"
        )


def check_positive(name: str, value: ArrayLike, unit: str = "") -> None:
    """Raise ``ValueError`` unless every element of ``value`` is finite and > 0."""
    check_interval(name, value, 0.0, np.inf, closed=(False, False), unit=unit)
