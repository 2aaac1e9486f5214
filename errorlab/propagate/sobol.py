"""Sobol' global sensitivity indices with the Saltelli sampling design.

For a model :math:`Y = f(X_1, \\dots, X_d)` with independent inputs, the first-order index
:math:`S_i = V[E(Y|X_i)]/V(Y)` is the fraction of output variance explained by :math:`X_i` alone
and the total index :math:`S_{T,i} = E[V(Y|X_{\\sim i})]/V(Y)` the fraction involving
:math:`X_i` in any way (alone or through interactions).

The design uses two independent :math:`n \\times d` matrices :math:`A`, :math:`B` and the
:math:`d` hybrids :math:`A_B^{(i)}` (:math:`A` with column :math:`i` taken from :math:`B`), i.e.
:math:`n(d + 2)` model runs.  With the outputs centred, :math:`f \\leftarrow f - \\hat\\mu`,

.. math::

    \\hat S_i = \\frac{\\frac1n\\sum_j f(B)_j\\,[f(A_B^{(i)})_j - f(A)_j]}{\\hat V},
    \\qquad
    \\hat S_{T,i} = \\frac{\\frac1{2n}\\sum_j [f(A)_j - f(A_B^{(i)})_j]^2}{\\hat V},

where :math:`\\hat\\mu` and :math:`\\hat V` are the mean and variance of the pooled
:math:`f(A), f(B)` sample.  The first-order estimator is that of Saltelli et al. (2010) [1]_
(their Table 2, (b)) and the total-order one is Jansen's (1999) [2]_.  Centring does not change
either estimator in exact arithmetic but removes the cancellation that a large output mean
would otherwise cause in :math:`\\hat S_i`.

Confidence intervals come from a nonparametric bootstrap over the rows :math:`j` (each
resample keeps the :math:`A`, :math:`B`, :math:`A_B^{(i)}` rows of one base point together,
re-estimates :math:`\\hat\\mu`, :math:`\\hat V` and the indices) with percentile intervals [4]_.
For scrambled Sobol' designs the bootstrap treats the points as i.i.d., which overstates the
sampling error of a QMC estimate, so the intervals are conservative.

A resample drawn with replacement is a vector of counts :math:`w \\sim \\mathrm{Mult}(n; 1/n,
\\dots, 1/n)`, :math:`w_j` the number of times row :math:`j` is drawn, and every statistic of
it is a weighted sum over the rows.  With the outputs centred once by the full-sample pooled
mean, :math:`a_j = f(A)_j - \\hat\\mu`, :math:`b_j = f(B)_j - \\hat\\mu`,
:math:`\\Delta_{ij} = f(A_B^{(i)})_j - f(A)_j`, the resample's pooled mean and variance and
its indices are

.. math::

    \\mu^* = \\frac{\\sum_j w_j (a_j + b_j)}{2n}, \\qquad
    V^* = \\frac{\\sum_j w_j (a_j^2 + b_j^2) - 2n\\,\\mu^{*2}}{2n - 1},

    S_i^* = \\frac{\\sum_j w_j b_j \\Delta_{ij} - \\mu^* \\sum_j w_j \\Delta_{ij}}{n V^*},
    \\qquad
    S_{T,i}^* = \\frac{\\sum_j w_j \\Delta_{ij}^2}{2n V^*},

exactly the estimators above on the resampled rows, re-centred by the resample's own pooled
mean :math:`\\hat\\mu + \\mu^*` (:math:`\\sum_j w_j = n`).  The point estimates are the
same sums with :math:`w = 1`.  Because :math:`\\mu^*` is only the resample's offset from the
full-sample mean, :math:`O(\\sigma/\\sqrt n)`, the raw sums carry no cancellation.  All
resamples together are one matrix product: the :math:`B \\times n` counts times the
:math:`n \\times (2 + 3d)` per-row terms (per output column), which is computed in chunks
of rows, so memory does not grow with :math:`n`.

The counts are drawn per block of :data:`RESAMPLE_BLOCK` rows (sizes :math:`s_b`), by the
multinomial's conditional structure: each resample's block totals
:math:`M_b \\sim \\mathrm{Mult}(n; s_b/n)`, then :math:`M_b` positions uniform on the block's
rows, which makes :math:`w` exactly :math:`\\mathrm{Mult}(n; 1/n, \\dots, 1/n)`, the law of
``idx = rng.integers(0, n, n)`` counts of the textbook bootstrap.  The random streams are keyed
by block (and by group of :data:`RESAMPLE_GROUP` resamples), not by the chunk, so the results
do not depend on the chunk size.  :func:`sobol_indices_reference` keeps the textbook version
(gather the rows of each resample, recompute); its intervals differ only by the random stream.

References
----------
.. [1] A. Saltelli, P. Annoni, I. Azzini, F. Campolongo, M. Ratto, S. Tarantola, "Variance based
   sensitivity analysis of model output. Design and estimator for the total sensitivity index",
   Comput. Phys. Commun. 181(2):259-270, 2010. doi:10.1016/j.cpc.2009.09.018
.. [2] M. J. W. Jansen, "Analysis of variance designs for model output", Comput. Phys. Commun.
   117(1-2):35-43, 1999. doi:10.1016/S0010-4655(98)00154-4
.. [3] I. M. Sobol', "Global sensitivity indices for nonlinear mathematical models and their
   Monte Carlo estimates", Math. Comput. Simul. 55(1-3):271-280, 2001.
.. [4] B. Efron, R. J. Tibshirani, *An Introduction to the Bootstrap*, Chapman & Hall, 1993,
   ch. 13 (percentile intervals).
"""

from __future__ import annotations

import inspect
from typing import NamedTuple

import numpy as np

__all__ = ["SobolResult", "saltelli_design", "sobol_engine", "sobol_indices"]


class SobolResult(NamedTuple):
    """Sobol' indices with bootstrap confidence intervals.

    Shapes are ``(d,)`` for a scalar output and ``(d, k)`` for ``k`` output columns.

    Attributes
    ----------
    first : numpy.ndarray
        First-order indices :math:`S_i`.
    total : numpy.ndarray
        Total-order indices :math:`S_{T,i}`.
    first_ci : numpy.ndarray
        Shape ``(2,) + first.shape``: percentile interval ``(low, high)``, so
        ``low, high = result.first_ci`` unpacks it.
    total_ci : numpy.ndarray
        Same for the total indices.
    variance : numpy.ndarray
        Shape ``()`` or ``(k,)``: pooled output variance :math:`\\hat V` (``ddof=1``).
    """

    first: np.ndarray
    total: np.ndarray
    first_ci: np.ndarray
    total_ci: np.ndarray
    variance: np.ndarray


def sobol_engine(d: int, scramble: bool, seed: int | np.random.Generator):
    """scipy's ``qmc.Sobol`` engine in ``d`` dimensions, seeded the same way under every
    supported scipy (the Saltelli design here, the linearisation's normal points in
    ``linear.make_gauss3``)."""
    from scipy.stats import qmc  # scipy.stats costs 0.7 s to import; most runs never need it

    # An explicit Generator behaves identically under scipy's legacy ``seed=`` and the SPEC-7
    # ``rng=`` keyword (a plain int does not: the two map ints to different streams), so the
    # design is the same across scipy versions.
    gen = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    if "rng" in inspect.signature(qmc.Sobol.__init__).parameters:
        return qmc.Sobol(d, scramble=scramble, rng=gen)
    return qmc.Sobol(d, scramble=scramble, seed=gen)  # pragma: no cover - scipy < 1.15


def saltelli_design(
    d: int, n: int, seed: int, scramble: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Saltelli sampling design on the unit hypercube.

    One :math:`2d`-dimensional Sobol' sequence of :math:`n` points is drawn; its first
    :math:`d` columns form :math:`A` and the last :math:`d` columns :math:`B`, which makes
    :math:`A` and :math:`B` jointly low-discrepancy (as recommended in [1]_).

    Parameters
    ----------
    d : int
        Number of inputs, ``d >= 1``.
    n : int
        Number of base points; must be a power of two so the Sobol' net keeps its balance
        properties.
    seed : int
        Seed of the Owen scrambling (ignored draws when ``scramble=False``).
    scramble : bool, optional
        Scramble the sequence.  Without scrambling the first row is exactly 0, which an
        inverse CDF maps to :math:`-\\infty`; clip or skip it in that case.

    Returns
    -------
    A : numpy.ndarray
        Shape ``(n, d)``.
    B : numpy.ndarray
        Shape ``(n, d)``.
    AB : numpy.ndarray
        Shape ``(d, n, d)``, ``AB[i]`` equals ``A`` with column ``i`` replaced by ``B[:, i]``.

    Raises
    ------
    ValueError
        If ``n`` is not a positive power of two or ``d < 1``.

    References
    ----------
    .. [1] A. Saltelli et al., Comput. Phys. Commun. 181:259-270, 2010.
    """
    d = int(d)
    if d < 1:
        raise ValueError(f"d must be >= 1, got {d}")
    if int(n) != n or n < 1 or (int(n) & (int(n) - 1)) != 0:
        raise ValueError(f"n must be a power of two, got {n}")
    n = int(n)
    x = sobol_engine(2 * d, scramble, seed).random_base2(n.bit_length() - 1)
    x = np.asarray(x, dtype=np.float64)
    a, b = x[:, :d].copy(), x[:, d:].copy()
    ab = np.repeat(a[None], d, axis=0)
    idx = np.arange(d)
    ab[idx, :, idx] = b.T
    return a, b, ab


#: Rows per block of bootstrap counts: the unit of the random streams (fixed, so that the
#: counts, and hence the intervals, do not depend on the memory chunking).
RESAMPLE_BLOCK = 4096
#: Resamples per random stream within a block: bounds the counts held at once for any
#: ``n_bootstrap`` (memory ~ ``RESAMPLE_GROUP * RESAMPLE_BLOCK`` floats per block).
RESAMPLE_GROUP = 128
# Floats of working memory per chunk of rows (counts, per-row terms, temporaries): 16 MB.
_CHUNK_BUDGET = 1 << 21


def check_outputs(
    fA, fB, fAB, confidence: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """Validate and reshape to ``fa, fb (n, k)``, ``fab (d, n, k)``; ``scalar`` if 1-D."""
    fa = np.asarray(fA, dtype=np.float64)
    fb = np.asarray(fB, dtype=np.float64)
    fab = np.asarray(fAB, dtype=np.float64)
    if fa.ndim not in (1, 2):
        raise ValueError(f"fA must have shape (n,) or (n, k), got {fa.shape}")
    scalar = fa.ndim == 1
    if scalar:
        fa, fb, fab = fa[:, None], (fb[:, None] if fb.ndim == 1 else fb), fab[..., None]
    if fb.shape != fa.shape:
        raise ValueError(f"fB shape {np.shape(fB)} does not match fA shape {np.shape(fA)}")
    if fab.ndim != 3 or fab.shape[1:] != fa.shape:
        raise ValueError(f"fAB must have shape (d,) + {np.shape(fA)}, got {np.shape(fAB)}")
    n = fa.shape[0]
    if n < 2:
        raise ValueError(f"need at least 2 base points, got {n}")
    n_bad = sum(int(np.count_nonzero(~np.isfinite(v))) for v in (fa, fb, fab))
    if n_bad:
        raise ValueError(f"model outputs contain {n_bad} non-finite value(s)")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence}")
    return fa, fb, fab, scalar


def percentile_intervals(boot_first, boot_total, confidence, shape):
    if len(boot_first) == 0:
        return np.full((2,) + shape, np.nan), np.full((2,) + shape, np.nan)
    alpha = 1.0 - confidence
    levels = [alpha / 2, 1 - alpha / 2]
    return np.quantile(boot_first, levels, axis=0), np.quantile(boot_total, levels, axis=0)


def make_result(first, total, var, first_ci, total_ci, scalar) -> SobolResult:
    if scalar:
        first, total, var = first[:, 0], total[:, 0], var[0]
        first_ci, total_ci = first_ci[..., 0], total_ci[..., 0]
    return SobolResult(
        first=first, total=total, first_ci=first_ci, total_ci=total_ci, variance=np.asarray(var)
    )


# --------------------------------------------------------------------------- bootstrap counts


def _block_sizes(n: int) -> np.ndarray:
    n_blocks = -(-n // RESAMPLE_BLOCK)
    sizes = np.full(n_blocks, RESAMPLE_BLOCK, dtype=np.int64)
    sizes[-1] = n - (n_blocks - 1) * RESAMPLE_BLOCK
    return sizes


def _block_totals(n: int, n_bootstrap: int, seed: int) -> np.ndarray:
    """``(n_bootstrap, n_blocks)`` rows drawn into each block: ``Mult(n; size_b / n)`` per
    resample, from the stream ``SeedSequence(seed, spawn_key=(0,))`` (resample ``r``'s row
    does not depend on ``n_bootstrap``: Generator.multinomial draws the rows in order)."""
    sizes = _block_sizes(n)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0,)))
    return rng.multinomial(n, sizes / n, size=n_bootstrap)


def _block_counts(totals: np.ndarray, size: int, seed: int, block: int, group: int,
                  out: np.ndarray) -> None:
    """Counts of the rows of one block for one group of resamples, into ``out[:size]``
    (shape ``(rows, resamples)``: row-major over resamples, the layout BLAS multiplies
    fastest, and steadily, on a busy machine).

    Resample ``r`` of the group puts its ``totals[r]`` draws uniformly on the block's
    ``size`` rows (positions from ``SeedSequence(seed, spawn_key=(1, block, group))``,
    ``Generator.integers(0, size, dtype=int64)``, in resample order); with block totals
    ~ ``Mult(n; size_b/n)`` this makes each resample's count vector exactly
    ``Mult(n; 1/n, ..., 1/n)``, the law of the counts of ``n`` draws with replacement.
    One ``bincount`` over flat ids ``position * g + r``, no loop.
    """
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1, block, group)))
    g = len(totals)
    ids = rng.integers(0, size, size=int(totals.sum()), dtype=np.int64)
    ids *= g
    ids += np.repeat(np.arange(g, dtype=np.int64), totals)
    out[:size] = np.bincount(ids, minlength=size * g).reshape(size, g)


def bootstrap_counts(n: int, n_bootstrap: int, seed: int) -> np.ndarray:
    """The full ``(n_bootstrap, n)`` count matrix the estimator uses (for tests: it is
    ``n_bootstrap * n`` floats, which the estimator itself never holds)."""
    totals = _block_totals(n, n_bootstrap, seed)
    sizes = _block_sizes(n)
    w = np.zeros((n, n_bootstrap))
    for b, size in enumerate(sizes):
        r0 = b * RESAMPLE_BLOCK
        for g, s in enumerate(range(0, n_bootstrap, RESAMPLE_GROUP)):
            e = min(s + RESAMPLE_GROUP, n_bootstrap)
            _block_counts(totals[s:e, b], int(size), seed, b, g, w[r0:r0 + size, s:e])
    return w.T


# ----------------------------------------------------------------------- weighted estimator


def row_terms(fa, fb, fab, centre, out) -> None:
    """Per-row terms whose weighted sums give every statistic, into ``out (rows, 2+3d, k)``:
    ``a + b``, ``a^2 + b^2``, ``b * D_i``, ``D_i``, ``D_i^2`` with ``a = fA - centre``,
    ``b = fB - centre``, ``D_i = fAB_i - fA`` (``D_i`` does not depend on the centring)."""
    d = fab.shape[0]
    a, b = fa - centre, fb - centre
    diff = (fab - fa).transpose(1, 0, 2)  # (rows, d, k)
    out[:, 0] = a + b
    out[:, 1] = a * a + b * b
    np.multiply(b[:, None], diff, out=out[:, 2:2 + d])
    out[:, 2 + d:2 + 2 * d] = diff
    np.multiply(diff, diff, out=out[:, 2 + 2 * d:])


def indices_from_sums(sums: np.ndarray, n: int, d: int, degenerate: np.ndarray):
    """First, total and variance from weighted sums ``(..., 2+3d, k)`` of :func:`row_terms`
    with weights summing to ``n`` (formulas in the module docstring)."""
    mu = sums[..., 0, :] / (2 * n)
    # Raw second moment minus the mean: no cancellation, mu is the resample's offset from
    # the full-sample centre, O(sd / sqrt(n)).
    var = (sums[..., 1, :] - 2 * n * mu * mu) / (2 * n - 1)
    # A pooled sample with no spread has every resample constant too: V = 0 exactly (the
    # sums would leave ~1e-33 of rounding and a meaningless 0/tiny index).
    var = np.where(degenerate, 0.0, var)
    num_first = sums[..., 2:2 + d, :] - mu[..., None, :] * sums[..., 2 + d:2 + 2 * d, :]
    with np.errstate(invalid="ignore", divide="ignore"):
        first = num_first / n / var[..., None, :]
        total = 0.5 * sums[..., 2 + 2 * d:, :] / n / var[..., None, :]
    return first, total, var


def _one_blas_thread():
    """Run BLAS on one thread (threadpoolctl, where installed).

    The counts-times-terms products are skinny (``2 + 3d`` columns per output) and memory
    bound, so a second thread gains little; but each multi-threaded call must wake its
    workers, and on a machine whose other cores are busy that wait dominated: measured on
    2 shared cores, N = 2^20, B = 100, the estimator took 2.3-4.3 s with OpenBLAS's default
    threads and 1.2-1.4 s with one; at N ~ 10^4 it was 10x.  The limit is process-wide
    while it lasts (threadpoolctl's semantics).
    """
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1, user_api="blas")


def _default_chunk_rows(n_resamples: int, d: int, k: int) -> int:
    per_row = min(n_resamples, RESAMPLE_GROUP) + 1 + (2 + 3 * d) * k + 2 * d * k
    return max(RESAMPLE_BLOCK, _CHUNK_BUDGET // per_row // RESAMPLE_BLOCK * RESAMPLE_BLOCK)


def sobol_estimates(fa, fb, fab, n_bootstrap: int, seed: int, chunk_rows: int | None = None):
    """Point estimates and bootstrap replicates by chunked weighted sums.

    ``fa, fb (n, k)``, ``fab (d, n, k)`` (validated).  Returns ``first, total (d, k)``,
    ``var (k,)`` and ``boot_first, boot_total (n_bootstrap, d, k)``.  ``chunk_rows`` (rounded
    up to whole blocks) only sets the memory per step: the counts are drawn per block and
    the block sums are added in block order, so the results do not depend on it.
    """
    n, k = fa.shape
    d = fab.shape[0]
    m = 2 + 3 * d
    sizes = _block_sizes(n)
    width = int(sizes[0])  # rows per block (the last one may be shorter: zero padding)
    if chunk_rows is None:
        chunk_rows = _default_chunk_rows(n_bootstrap, d, k)
    per_chunk = max(1, -(-int(chunk_rows) // width))  # blocks per chunk
    totals = _block_totals(n, n_bootstrap, seed) if n_bootstrap else None
    # Resample groups (s, e): one random stream each per block.
    groups = [(s, min(s + RESAMPLE_GROUP, n_bootstrap))
              for s in range(0, n_bootstrap, RESAMPLE_GROUP)]

    # Centre once by the full-sample pooled mean: the estimators are shift invariant in
    # exact arithmetic, and centred terms keep the raw sums free of cancellation.
    centre = (fa.sum(axis=0) + fb.sum(axis=0)) / (2 * n)
    degenerate = np.maximum(fa.max(0), fb.max(0)) == np.minimum(fa.min(0), fb.min(0))

    point = np.zeros(m * k)
    boot = np.zeros((n_bootstrap, m * k))
    with _one_blas_thread():
        _accumulate(fa, fb, fab, centre, seed, totals, groups, per_chunk, point, boot)
    first, total, var = indices_from_sums(point.reshape(m, k), n, d, degenerate)
    boot_first, boot_total, _ = indices_from_sums(boot.reshape(-1, m, k), n, d, degenerate)
    return first, total, var, boot_first, boot_total


def _accumulate(fa, fb, fab, centre, seed, totals, groups, per_chunk, point, boot) -> None:
    """Add the unit-weight sums into ``point (m k,)`` and the resamples' into
    ``boot (B, m k)``, chunk by chunk of ``per_chunk`` blocks."""
    n, k = fa.shape
    m = 2 + 3 * fab.shape[0]
    sizes = _block_sizes(n)
    width = int(sizes[0])
    for c0 in range(0, len(sizes), per_chunk):
        blocks = range(c0, min(c0 + per_chunk, len(sizes)))
        r0, r1 = c0 * width, min(n, (c0 + len(blocks)) * width)
        terms = np.zeros((len(blocks) * width, m, k))  # zero rows pad a short last block
        row_terms(fa[r0:r1], fb[r0:r1], fab[:, r0:r1], centre, terms[:r1 - r0])
        terms = terms.reshape(len(blocks), width, m * k)
        # Point estimates: unit weights.  Summed on their own (not as one more column of the
        # product below), so they do not depend on n_bootstrap even in the last bit.
        part = terms.sum(axis=1)
        for j in range(len(blocks)):  # in block order, whatever the chunking
            point += part[j]
        for g, (s, e) in enumerate(groups):
            w = np.zeros((len(blocks), width, e - s))
            for j, b in enumerate(blocks):
                _block_counts(totals[s:e, b], int(sizes[b]), seed, b, g, w[j])
            part = np.matmul(w.transpose(0, 2, 1), terms)  # (blocks, resamples, m k)
            for j in range(len(blocks)):
                boot[s:e] += part[j]


def sobol_indices(
    fA: np.ndarray,
    fB: np.ndarray,
    fAB: np.ndarray,
    n_bootstrap: int = 200,
    confidence: float = 0.95,
    seed: int = 0,
) -> SobolResult:
    """First-order and total Sobol' indices from a Saltelli design.

    Estimators (outputs centred by the pooled mean of ``fA`` and ``fB``; see module docstring):
    first order :math:`S_i = \\overline{f_B (f_{AB}^{(i)} - f_A)} / V` (Saltelli et al. 2010 [1]_),
    total :math:`S_{T,i} = \\overline{(f_A - f_{AB}^{(i)})^2} / (2V)` (Jansen 1999 [2]_).

    Both, and every bootstrap resample of them, are computed as weighted sums over the rows:
    a resample with replacement is a vector of multinomial counts
    :math:`w \\sim \\mathrm{Mult}(n; 1/n, \\dots, 1/n)` and its statistics are :math:`W T`, the
    ``(n_bootstrap, n)`` counts times the ``(n, 2 + 3d)`` per-row terms (per output column),
    done in chunks of rows so memory does not grow with ``n``.  The point estimates are the
    same sums with :math:`w = 1`; they equal :func:`sobol_indices_reference`'s to rounding
    (and are the closer to exact arithmetic on the same inputs where ``|mean| / sd`` is large:
    the reference rounds its pooled mean, which the first-order estimator depends on).

    Parameters
    ----------
    fA, fB : array_like
        Model outputs at the rows of ``A`` and ``B``, shape ``(n,)`` or ``(n, k)``.
    fAB : array_like
        Outputs at ``AB[i]``, shape ``(d, n)`` or ``(d, n, k)`` (matching ``fA``).
    n_bootstrap : int, optional
        Number of bootstrap resamples of the rows (0 gives NaN intervals).
    confidence : float, optional
        Coverage of the percentile intervals, in ``(0, 1)``.
    seed : int, optional
        Seed (a non-negative integer) of the resampling.  The counts come from NumPy
        ``PCG64`` streams keyed by :class:`numpy.random.SeedSequence` ``(seed, spawn_key)``:
        key ``(0,)`` draws each resample's totals over blocks of :data:`RESAMPLE_BLOCK` rows,
        key ``(1, b, g)`` the positions within block ``b`` for resamples
        ``RESAMPLE_GROUP * g ...`` (see the module docstring).  The same seed gives the same
        intervals whatever the memory chunking; resample ``r`` does not depend on
        ``n_bootstrap``.

    Returns
    -------
    SobolResult
        ``first`` and ``total`` of shape ``(d,)`` or ``(d, k)``, their intervals of shape
        ``(2,) + first.shape`` and the pooled variance.  Indices are undefined (NaN) for an
        output column with zero variance (all ``fA``, ``fB`` values equal; its variance is
        then exactly 0).

    Raises
    ------
    ValueError
        On inconsistent shapes, non-finite outputs, ``n < 2`` or an invalid ``confidence``.

    References
    ----------
    .. [1] A. Saltelli, P. Annoni, I. Azzini, F. Campolongo, M. Ratto, S. Tarantola, Comput.
       Phys. Commun. 181(2):259-270, 2010.
    .. [2] M. J. W. Jansen, Comput. Phys. Commun. 117:35-43, 1999.
    .. [3] B. Efron, R. J. Tibshirani, *An Introduction to the Bootstrap*, Chapman & Hall,
       1993, ch. 13 (percentile intervals).
    """
    fa, fb, fab, scalar = check_outputs(fA, fB, fAB, confidence)
    n_bootstrap = max(0, int(n_bootstrap))  # as before: <= 0 means no bootstrap
    first, total, var, boot_first, boot_total = sobol_estimates(fa, fb, fab, n_bootstrap, seed)
    first_ci, total_ci = percentile_intervals(boot_first, boot_total, confidence, first.shape)
    return make_result(first, total, var, first_ci, total_ci, scalar)
