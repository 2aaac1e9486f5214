"""Histogram edges for the streamed quantiles: chosen from a pilot sample, dyadic so that
a value's bin is found by arithmetic alone (the same function on the host and, through
``xp = jax.numpy``, on the device), with under- and overflow bins at the ends.
"""

from __future__ import annotations

import numpy as np

__all__ = ["bin_index", "dyadic_bin_index", "edges_from_pilot", "histogram",
           "histogram_from_bins", "is_dyadic"]


def is_dyadic(edges: np.ndarray) -> bool:
    """Whether every row of ``edges`` is (k0 + i) 2^p, i = 0 ... n_bins, for integers
    k0 and p with |k0| + n_bins < 2^53 (what ``edges_from_pilot`` makes): then
    ``dyadic_bin_index`` bins exactly."""
    edges = np.asarray(edges, dtype=np.float64)
    step = edges[..., 1] - edges[..., 0]
    if not np.all(step > 0) or not np.all(np.frexp(step)[0] == 0.5):
        return False
    k0 = edges[..., 0] / step
    if not np.all((k0 == np.floor(k0)) & (np.abs(k0) + edges.shape[-1] < 2.0**53)):
        return False
    i = np.arange(edges.shape[-1])
    return bool(np.array_equal(edges, (k0[..., None] + i) * step[..., None]))


def dyadic_bin_index(edges, x, xp=np):
    """``searchsorted(edges[j], x[:, j], side="right")`` for every column j of x (n, m)
    on edges (m, n_bins + 1) for which ``is_dyadic`` holds, without a search.

    With e_i = (k0 + i) 2^p, x lies in [e_{i-1}, e_i) exactly when
    floor(x / 2^p) = k0 + i - 1; dividing by a power of two is exact in binary floating
    point, except that a tiny negative x can underflow to -0 (floor -1 is then set by
    the sign), so the bin is floor(x / 2^p) - k0 + 1, clipped to the underflow (0) and
    overflow (n_bins + 1) bins. ``xp`` is numpy or jax.numpy: the device-side chunk
    reduction (``reduce``) uses this same function.
    """
    n_bins = edges.shape[-1] - 1
    step = edges[:, 1] - edges[:, 0]
    k0 = edges[:, 0] / step
    q = xp.floor(x / step)
    q = xp.where(x < 0.0, xp.minimum(q, -1.0), q)
    return xp.clip(q - k0 + 1.0, 0.0, n_bins + 1.0).astype(xp.int64)


def bin_index(edges: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``searchsorted(edges[j], x[:, j], side="right")`` for every column j, shape (n, m):
    ``dyadic_bin_index`` where the edges allow it (searchsorted over 2048 bins was 60 %
    of a Monte Carlo run's host time), else searchsorted (1-D only: a loop over columns)."""
    if is_dyadic(edges):
        return dyadic_bin_index(edges, x)
    idx = np.empty(x.shape, dtype=np.int64)
    for j in range(x.shape[1]):
        idx[:, j] = np.searchsorted(edges[j], x[:, j], side="right")
    return idx


def histogram_from_bins(idx: np.ndarray, n_bins: int) -> np.ndarray:
    """Counts (m, n_bins + 2) from bin indices (n, m) (``dyadic_bin_index``)."""
    m = idx.shape[1]
    flat = idx.astype(np.int64) + (n_bins + 2) * np.arange(m, dtype=np.int64)[None, :]
    return np.bincount(flat.ravel(), minlength=m * (n_bins + 2)).reshape(m, n_bins + 2)


def histogram(edges: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Per-element histogram of ``x`` (shape ``(n, m)``) on ``edges`` (shape ``(m, n_bins+1)``)."""
    n_bins = edges.shape[-1] - 1
    idx = bin_index(edges, x)
    # side="right" puts x == e_last into overflow; close the last regular bin instead so that a
    # pilot maximum used as the top edge is counted in range.
    idx[x == edges[None, :, -1]] = n_bins
    return histogram_from_bins(idx, n_bins)


def edges_from_pilot(
    pilot_batch: np.ndarray, n_bins: int = 4096, pad_fraction: float = 0.5
) -> np.ndarray:
    """Evenly spaced histogram edges per output element from a pilot sample.

    The edges cover :math:`[x_{min} - p\\,r,\\; x_{max} + p\\,r]` with :math:`r = x_{max} -
    x_{min}` over the pilot and :math:`p` = ``pad_fraction``, so the main run's histogram (and
    hence its quantiles) is a deterministic function of the pilot, independent of how the main
    run is chunked. They are dyadic (``is_dyadic``): the bin width is the smallest power of
    two w with (n_bins - 1) w >= (1 + 2p) r and the edges are integer multiples of w, so
    every value is binned exactly by arithmetic (``dyadic_bin_index``) and the bins are up
    to twice as wide as (1 + 2p) r / n_bins. The padding leaves room for tails the pilot
    did not reach; anything beyond still lands in the under/overflow bins (see
    :func:`finalize`).

    Parameters
    ----------
    pilot_batch : array_like
        Pilot samples, shape ``(n_pilot,) + S`` with ``n_pilot >= 1``; must be finite.
    n_bins : int, optional
        Number of regular bins per element.  The quantile resolution (the bin width) is
        between :math:`(1 + 2p)\\,r / n_{bins}` and twice that.
    pad_fraction : float, optional
        Relative padding :math:`p \\ge 0` on each side.

    Returns
    -------
    numpy.ndarray
        Shape ``S + (n_bins + 1,)``, strictly increasing along the last axis.

    Notes
    -----
    An element that is constant over the pilot (up to a relative spread of 1e-9, i.e.
    rounding) gets a span of :math:`10^{-6}\\max(|x|, 1)` around its value so the edges
    stay strictly increasing and dyadic; the padding is applied on top.
    """
    x = np.asarray(pilot_batch, dtype=np.float64)
    if x.ndim < 1 or x.shape[0] < 1:
        raise ValueError(f"pilot_batch must have shape (n_pilot >= 1,) + S, got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(
            f"pilot_batch contains {int(np.count_nonzero(~np.isfinite(x)))} non-finite value(s)"
        )
    n_bins = int(n_bins)
    if n_bins < 1:
        raise ValueError(f"n_bins must be >= 1, got {n_bins}")
    if not pad_fraction >= 0:
        raise ValueError(f"pad_fraction must be >= 0, got {pad_fraction}")
    lo, hi = x.min(axis=0), x.max(axis=0)
    span = hi - lo
    centre = 0.5 * (lo + hi)
    # Constant up to rounding (a fixed source: 0.1 +- 1 ulp) counts as constant: a span
    # that small would put the edges' integer multipliers beyond 2^53.
    degenerate = span <= 1e-9 * np.maximum(np.abs(lo), np.abs(hi))
    fallback = 1e-6 * np.maximum(np.abs(centre), 1.0)
    span = np.where(degenerate, fallback, span)
    lo = np.where(degenerate, centre - 0.5 * span, lo)
    lo = lo - pad_fraction * span
    width = span * (1.0 + 2.0 * pad_fraction)
    step = np.exp2(np.ceil(np.log2(width / max(n_bins - 1, 1))))
    step = np.where(step * max(n_bins - 1, 1) < width, 2.0 * step, step)  # log2 rounding
    k0 = np.floor(lo / step)
    return (k0[..., None] + np.arange(n_bins + 1)) * step[..., None]
