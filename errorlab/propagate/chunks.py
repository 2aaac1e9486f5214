"""Evaluate a compiled function over many rows in chunks of one shape.

``map_chunks(f, x, chunk)`` calls ``f`` on consecutive slices of ``chunk`` rows of ``x``,
padding the last slice with copies of its last row so that ``f`` sees one shape (one
compilation), and returns the outputs (a pytree of arrays, rows first) as NumPy arrays
with the padding removed. Memory is O(chunk) on the device; the outputs are gathered on
the host.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import numpy as np


def map_chunks(f: Callable, x, chunk: int):
    """``f(x)`` for a leading axis of any length, evaluated ``chunk`` rows at a time."""
    x = np.asarray(x)
    n = len(x)
    if n == 0:
        raise ValueError("map_chunks needs at least one row")
    chunk = max(1, int(chunk))
    parts = []
    for i in range(0, n, chunk):
        part = x[i:i + chunk]
        pad = chunk - len(part)
        if pad:
            part = np.concatenate([part, np.repeat(part[-1:], pad, axis=0)])
        out = f(part)
        parts.append(jax.tree_util.tree_map(lambda a, keep=chunk - pad: np.asarray(a)[:keep],
                                            out))
    return jax.tree_util.tree_map(lambda *a: np.concatenate(a), *parts)
