"""Mergeable streaming statistics for Monte Carlo output.

A Monte Carlo run produces batches of outputs of shape ``(n,) + S`` where ``S`` is an
arbitrary trailing shape (for instance ``(n_targets, n_outputs)``).  Keeping every sample is
often too expensive, so this module reduces each batch into a small, immutable
:class:`Accumulator` holding

* the sample count :math:`N`, the running mean :math:`\\bar x` and the sum of squared
  deviations :math:`M_2 = \\sum_j (x_j - \\bar x)^2` (per output element),
* the running minimum and maximum,
* a fixed-edge histogram per output element (with underflow and overflow bins), from which
  quantiles are interpolated,
* the number of samples with :math:`|x| \\le t_k` for a list of thresholds :math:`t_k`.

Accumulators from independent chunks (different processes, devices or seeds) are combined
with :func:`merge`, which uses the parallel update of Chan, Golub & LeVeque:

.. math::

    N = N_a + N_b, \\qquad \\delta = \\bar x_b - \\bar x_a, \\qquad
    \\bar x = \\bar x_a + \\delta \\frac{N_b}{N}, \\qquad
    M_2 = M_{2,a} + M_{2,b} + \\delta^2 \\frac{N_a N_b}{N}.

Counts (histogram, thresholds, :math:`N`) merge exactly; mean and :math:`M_2` merge exactly in
exact arithmetic, so the result is independent of chunking and merge order up to floating-point
rounding (about ``1e-13`` relative in practice).

Typical use::

    edges = edges_from_pilot(pilot)                 # pilot: (n_pilot,) + S
    acc = init(S, edges, thresholds=[0.1, 0.5])
    for batch in batches:                           # batch: (n,) + S
        acc = update(acc, batch)
    summary = finalize(acc)

References
----------
.. [1] T. F. Chan, G. H. Golub, R. J. LeVeque, "Updating formulae and a pairwise algorithm for
   computing sample variances", Technical Report STAN-CS-79-773, Stanford University, 1979.
.. [2] B. P. Welford, "Note on a method for calculating corrected sums of squares and
   products", Technometrics 4(3):419-420, 1962.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from .histogram import (
    dyadic_bin_index,
    edges_from_pilot,
    histogram,
    histogram_from_bins,
    is_dyadic,
)

__all__ = [
    "Accumulator",
    "edges_from_pilot",
    "finalize",
    "from_parts",
    "histogram_from_bins",
    "init",
    "dyadic_bin_index",
    "is_dyadic",
    "merge",
    "update",
]


class Accumulator(NamedTuple):
    """Immutable streaming summary of Monte Carlo outputs of trailing shape ``S``.

    All arrays are float64 (int64 for counts) and are marked read-only; every operation returns
    a new accumulator.  Create one with :func:`init` (also available as ``Accumulator.init``).

    Attributes
    ----------
    count : numpy.ndarray
        Scalar int64, number of samples :math:`N` absorbed so far.
    mean : numpy.ndarray
        Shape ``S``, running mean.
    m2 : numpy.ndarray
        Shape ``S``, sum of squared deviations from the mean, :math:`\\sum_j (x_j - \\bar x)^2`.
    min, max : numpy.ndarray
        Shape ``S``, running extrema (``+inf`` / ``-inf`` while empty).
    edges : numpy.ndarray
        Shape ``S + (n_bins + 1,)``, strictly increasing histogram edges per output element.
    hist : numpy.ndarray
        Shape ``S + (n_bins + 2,)``, int64 counts.  Index 0 is the underflow bin
        (:math:`x < e_0`), index :math:`k \\in [1, n_{bins}]` is the bin
        :math:`[e_{k-1}, e_k)` (the last regular bin is closed on the right), and index
        ``n_bins + 1`` is the overflow bin (:math:`x > e_{n_{bins}}`).
    thresholds : numpy.ndarray
        Shape ``S + (n_thresholds,)``, thresholds :math:`t_k` for :math:`P(|x| \\le t_k)`.
    n_within : numpy.ndarray
        Shape ``S + (n_thresholds,)``, int64 counts of samples with :math:`|x| \\le t_k`.
    """

    count: np.ndarray
    mean: np.ndarray
    m2: np.ndarray
    min: np.ndarray
    max: np.ndarray
    edges: np.ndarray
    hist: np.ndarray
    thresholds: np.ndarray
    n_within: np.ndarray

    @property
    def shape(self) -> tuple[int, ...]:
        """Trailing output shape ``S``."""
        return self.mean.shape

    @property
    def n_bins(self) -> int:
        """Number of regular histogram bins (excluding under/overflow)."""
        return self.edges.shape[-1] - 1

    # Method forms so that ``Accumulator.update(acc, batch)`` and ``acc.update(batch)`` both
    # work; the module-level functions remain the primary API.  ``Accumulator.init`` is
    # attached after :func:`init` is defined.

    def update(self, batch: np.ndarray) -> Accumulator:
        """See :func:`update`."""
        return update(self, batch)

    def merge(self, other: Accumulator) -> Accumulator:
        """See :func:`merge`."""
        return merge(self, other)

    def finalize(self, quantiles: Sequence[float] = (0.05, 0.5, 0.95)) -> dict[str, np.ndarray]:
        """See :func:`finalize`."""
        return finalize(self, quantiles)


def _frozen(x: np.ndarray) -> np.ndarray:
    # Read-only arrays make accidental in-place mutation of a shared accumulator (e.g. one
    # captured by several merges) fail loudly instead of silently corrupting results.
    x = np.array(x, copy=True)
    x.flags.writeable = False
    return x


def init(
    shape: Sequence[int] | int,
    edges: np.ndarray | Sequence[float],
    thresholds: np.ndarray | Sequence[float] | None = None,
) -> Accumulator:
    """Create an empty accumulator.

    Parameters
    ----------
    shape : tuple of int or int
        Trailing output shape ``S`` (``()`` for scalar outputs).
    edges : array_like
        Histogram edges, shape ``(n_bins + 1,)`` (shared by all elements) or
        ``S + (n_bins + 1,)``; finite and strictly increasing along the last axis.  Use
        :func:`edges_from_pilot` to derive them from a pilot run.
    thresholds : array_like, optional
        Thresholds :math:`t_k` for the within-tolerance fractions, shape ``(n_thresholds,)``
        (broadcast) or ``S + (n_thresholds,)``.  Default: none.

    Returns
    -------
    Accumulator
        Empty accumulator (``count == 0``).

    Raises
    ------
    ValueError
        If the edges are not finite and strictly increasing, have fewer than two entries, or
        the edges/thresholds do not broadcast to ``shape``.
    """
    shape = (int(shape),) if np.ndim(shape) == 0 else tuple(int(s) for s in shape)
    edges = np.asarray(edges, dtype=np.float64)
    if edges.ndim < 1 or edges.shape[-1] < 2:
        raise ValueError(f"edges need at least 2 entries along the last axis, got {edges.shape}")
    try:
        edges = np.broadcast_to(edges, shape + edges.shape[-1:])
    except ValueError as exc:
        raise ValueError(
            f"edges of shape {edges.shape} do not broadcast to {shape + edges.shape[-1:]}"
        ) from exc
    if not np.all(np.isfinite(edges)):
        raise ValueError("edges must be finite")
    if not np.all(np.diff(edges, axis=-1) > 0):
        raise ValueError("edges must be strictly increasing along the last axis")

    if thresholds is None:
        thresholds = np.zeros((0,))
    thresholds = np.asarray(thresholds, dtype=np.float64)
    if thresholds.ndim == 0:
        thresholds = thresholds[None]
    try:
        thresholds = np.broadcast_to(thresholds, shape + thresholds.shape[-1:])
    except ValueError as exc:
        raise ValueError(
            f"thresholds of shape {thresholds.shape} do not broadcast to "
            f"{shape + thresholds.shape[-1:]}"
        ) from exc
    if np.any(np.isnan(thresholds)):
        raise ValueError("thresholds must not be NaN")

    n_bins = edges.shape[-1] - 1
    return Accumulator(
        count=_frozen(np.int64(0)),
        mean=_frozen(np.zeros(shape)),
        m2=_frozen(np.zeros(shape)),
        min=_frozen(np.full(shape, np.inf)),
        max=_frozen(np.full(shape, -np.inf)),
        edges=_frozen(edges),
        hist=_frozen(np.zeros(shape + (n_bins + 2,), dtype=np.int64)),
        thresholds=_frozen(thresholds),
        n_within=_frozen(np.zeros(thresholds.shape, dtype=np.int64)),
    )


Accumulator.init = staticmethod(init)


def from_parts(like: Accumulator, count, mean, m2, minimum, maximum, hist, n_within
               ) -> Accumulator:
    """An accumulator of one batch from its reduced parts (computed elsewhere, e.g. on
    the device by ``reduce``), with the edges and thresholds of ``like``."""
    return Accumulator(
        count=np.int64(count), mean=np.asarray(mean, dtype=np.float64),
        m2=np.asarray(m2, dtype=np.float64), min=np.asarray(minimum, dtype=np.float64),
        max=np.asarray(maximum, dtype=np.float64), edges=like.edges,
        hist=np.asarray(hist, dtype=np.int64).reshape(like.hist.shape),
        thresholds=like.thresholds,
        n_within=np.asarray(n_within, dtype=np.int64).reshape(like.n_within.shape),
    )


def update(acc: Accumulator, batch: np.ndarray) -> Accumulator:
    """Absorb a batch of samples.

    The batch moments are computed with a two-pass algorithm (stable) and combined with the
    running state through :func:`merge`'s parallel formula, so ``update`` with one big batch and
    many small ones agree up to rounding.

    Parameters
    ----------
    acc : Accumulator
        Current state.
    batch : array_like
        Samples of shape ``(n,) + S`` (a single sample needs an explicit leading axis).

    Returns
    -------
    Accumulator
        New state including the batch.

    Raises
    ------
    ValueError
        If the batch has the wrong shape or contains NaN or infinite values (the message states
        how many).  Non-finite outputs would silently poison the mean and variance, so they must
        be handled (filtered or counted as failures) by the caller.
    """
    x = np.asarray(batch, dtype=np.float64)
    shape = acc.shape
    if x.shape[1:] != shape or x.ndim != len(shape) + 1:
        raise ValueError(f"batch must have shape (n,) + {shape}, got {x.shape}")
    n_nan = int(np.count_nonzero(np.isnan(x)))
    n_inf = int(np.count_nonzero(np.isinf(x)))
    if n_nan or n_inf:
        raise ValueError(
            f"batch contains {n_nan} NaN and {n_inf} infinite value(s) out of {x.size}"
        )
    n = x.shape[0]
    if n == 0:
        return acc

    mean_b = x.mean(axis=0)
    m2_b = ((x - mean_b) ** 2).sum(axis=0)

    m = int(np.prod(shape, dtype=np.int64))
    flat = x.reshape(n, m)
    hist_b = histogram(acc.edges.reshape(m, -1), flat).reshape(acc.hist.shape)
    within_b = (np.abs(x)[..., None] <= acc.thresholds[None]).sum(axis=0, dtype=np.int64)

    part = Accumulator(
        count=np.int64(n),
        mean=mean_b,
        m2=m2_b,
        min=x.min(axis=0),
        max=x.max(axis=0),
        edges=acc.edges,
        hist=hist_b,
        thresholds=acc.thresholds,
        n_within=within_b,
    )
    return merge(acc, part)


def merge(a: Accumulator, b: Accumulator) -> Accumulator:
    """Combine two accumulators over disjoint sample sets.

    Uses the parallel formula of Chan, Golub & LeVeque [1]_ (see module docstring).  Merging is
    commutative and associative up to floating-point rounding; counts merge exactly.  An empty
    accumulator is an exact identity element.

    Parameters
    ----------
    a, b : Accumulator
        States with identical shape, histogram edges and thresholds.

    Returns
    -------
    Accumulator
        State equivalent to having absorbed both sample sets.

    Raises
    ------
    ValueError
        If the shapes, edges or thresholds differ (histograms on different edges cannot be
        combined without re-binning error).
    """
    if a.shape != b.shape:
        raise ValueError(f"cannot merge accumulators of shapes {a.shape} and {b.shape}")
    if not np.array_equal(a.edges, b.edges):
        raise ValueError("cannot merge accumulators with different histogram edges")
    if not np.array_equal(a.thresholds, b.thresholds):
        raise ValueError("cannot merge accumulators with different thresholds")

    na, nb = int(a.count), int(b.count)
    # Short-circuit empties so the identity holds bit-for-bit, not just up to rounding.
    if nb == 0:
        return a
    if na == 0:
        return b._replace(
            count=_frozen(b.count),
            mean=_frozen(b.mean),
            m2=_frozen(b.m2),
            min=_frozen(b.min),
            max=_frozen(b.max),
            edges=a.edges,
            hist=_frozen(b.hist),
            thresholds=a.thresholds,
            n_within=_frozen(b.n_within),
        )

    n = na + nb
    delta = b.mean - a.mean
    mean = a.mean + delta * (nb / n)
    m2 = a.m2 + b.m2 + delta**2 * (na * nb / n)
    return Accumulator(
        count=_frozen(np.int64(n)),
        mean=_frozen(mean),
        m2=_frozen(m2),
        min=_frozen(np.minimum(a.min, b.min)),
        max=_frozen(np.maximum(a.max, b.max)),
        edges=a.edges,
        hist=_frozen(a.hist + b.hist),
        thresholds=a.thresholds,
        n_within=_frozen(a.n_within + b.n_within),
    )


def _hist_quantiles(acc: Accumulator, levels: np.ndarray) -> np.ndarray:
    """Histogram-interpolated quantiles, shape ``(len(levels),) + S``."""
    n = int(acc.count)
    n_bins = acc.n_bins
    cum = np.cumsum(acc.hist, axis=-1)  # S + (n_bins + 2,)
    out = np.empty((levels.size,) + acc.shape)
    for i, q in enumerate(levels):
        # Sample j (0-based, sorted) is taken to sit at cumulative mass j + 1/2, which makes the
        # target mass for level q equal to numpy's default (linear) quantile position + 1/2.
        target = q * (n - 1) + 0.5
        k = np.sum(cum < target, axis=-1)  # first histogram index whose cumulative >= target
        reg = np.clip(k - 1, 0, n_bins - 1)  # regular bin number (valid only when 1 <= k <= n)
        lo = np.take_along_axis(acc.edges, reg[..., None], axis=-1)[..., 0]
        hi = np.take_along_axis(acc.edges, reg[..., None] + 1, axis=-1)[..., 0]
        c_bin = np.take_along_axis(acc.hist, k[..., None], axis=-1)[..., 0]
        c_before = np.take_along_axis(cum, np.maximum(k - 1, 0)[..., None], axis=-1)[..., 0]
        frac = (target - c_before) / np.maximum(c_bin, 1)
        val = lo + np.clip(frac, 0.0, 1.0) * (hi - lo)
        # The extrema are exact, so clamping can only reduce the interpolation error.
        val = np.clip(val, acc.min, acc.max)
        val = np.where(k == 0, acc.min, val)
        val = np.where(k >= n_bins + 1, acc.max, val)
        if q == 0.0:
            val = acc.min.copy()
        elif q == 1.0:
            val = acc.max.copy()
        out[i] = val
    return out


def finalize(
    acc: Accumulator, quantiles: Sequence[float] = (0.05, 0.5, 0.95)
) -> dict[str, np.ndarray]:
    """Summary statistics of everything absorbed so far.

    Parameters
    ----------
    acc : Accumulator
        Accumulated state.
    quantiles : sequence of float, optional
        Quantile levels in ``[0, 1]``.

    Returns
    -------
    dict of str to numpy.ndarray
        ``count``
            Scalar, :math:`N`.
        ``mean``, ``sd``, ``sem``, ``min``, ``max``
            Shape ``S``.  ``sd`` is :math:`\\sqrt{M_2/(N-1)}` (``ddof=1``) and ``sem`` is
            :math:`\\mathrm{sd}/\\sqrt N`; both are NaN when :math:`N < 2`.
        ``quantile_levels``
            Shape ``(n_q,)``, the requested levels.
        ``quantiles``
            Shape ``(n_q,) + S`` (leading axis as in :func:`numpy.quantile`).  Inside a bin the
            samples are treated as uniformly spread, sample :math:`j` (0-based, sorted) sitting
            at cumulative mass :math:`j + 1/2`; level :math:`q` maps to mass
            :math:`q(N-1) + 1/2`, i.e. numpy's default ``linear`` position.  The error against
            the empirical quantile is therefore at most one bin width (when the neighbouring
            order statistics fall in the same or adjacent occupied bins).  Mass outside the
            edges goes to the underflow/overflow bins, whose extent is unknown: a quantile
            falling there is reported as the running ``min``/``max``, which bounds it.
            Results are always clamped to ``[min, max]``; levels 0 and 1 return them exactly.
        ``thresholds``
            Shape ``S + (n_t,)``.
        ``p_within``, ``p_within_se``
            Shape ``S + (n_t,)``: the fraction :math:`\\hat p = \\#\\{|x| \\le t\\}/N` and its
            binomial standard error :math:`\\sqrt{\\hat p (1-\\hat p)/N}` (zero when
            :math:`\\hat p \\in \\{0, 1\\}`; consider a Wilson interval there).

    Raises
    ------
    ValueError
        If a quantile level lies outside ``[0, 1]``.
    """
    levels = np.atleast_1d(np.asarray(quantiles, dtype=np.float64))
    if levels.ndim != 1 or np.any(~((levels >= 0) & (levels <= 1))):
        raise ValueError(f"quantile levels must lie in [0, 1], got {quantiles!r}")
    n = int(acc.count)
    with np.errstate(invalid="ignore", divide="ignore"):
        var = acc.m2 / (n - 1) if n > 1 else np.full(acc.shape, np.nan)
        sd = np.sqrt(var)
        sem = sd / np.sqrt(n) if n > 1 else np.full(acc.shape, np.nan)
        p = acc.n_within / n if n > 0 else np.full(acc.n_within.shape, np.nan)
        p_se = np.sqrt(p * (1.0 - p) / n) if n > 0 else np.full(acc.n_within.shape, np.nan)
    if n > 0:
        q = _hist_quantiles(acc, levels)
        mean, mn, mx = np.array(acc.mean), np.array(acc.min), np.array(acc.max)
    else:
        q = np.full((levels.size,) + acc.shape, np.nan)
        mean = mn = mx = np.full(acc.shape, np.nan)
    return {
        "count": np.asarray(n, dtype=np.int64),
        "mean": mean,
        "sd": np.asarray(sd, dtype=np.float64),
        "sem": np.asarray(sem, dtype=np.float64),
        "min": mn,
        "max": mx,
        "quantile_levels": levels,
        "quantiles": q,
        "thresholds": np.array(acc.thresholds),
        "p_within": np.asarray(p, dtype=np.float64),
        "p_within_se": np.asarray(p_se, dtype=np.float64),
    }
