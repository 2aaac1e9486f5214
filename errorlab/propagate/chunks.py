"""Evaluate a compiled function over many rows in chunks of one shape.

``map_chunks(f, x, chunk)`` calls ``f`` on consecutive slices of ``chunk`` rows of ``x``,
padding the last slice with copies of its last row so that ``f`` sees one shape (one
compilation), and returns the outputs (a pytree of arrays, rows first) as NumPy arrays
with the padding removed. Memory is O(chunk) on the device; the outputs are gathered on
the host.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import jax
import numpy as np

BLOCK = 1024  # samples per Philox block: the unit in which a seed's streams are numbered


def model_rows(chunk_size: int) -> int:
    """Rows per compiled call of the model for a requested ``chunk_size``: whole BLOCKs
    per device. Every evaluation of a study's model (the Monte Carlo chunks, the
    simulated experiments, the tolerance search) uses this one shape, so a study compiles
    (or loads from the cache) one model program, not one per analysis."""
    n_dev = len(jax.devices())
    blocks = max(1, math.ceil(int(chunk_size) / BLOCK))
    return math.ceil(blocks / n_dev) * n_dev * BLOCK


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
