"""The previous NumPy Sobol' estimator, kept as a reference: it resamples the rows of the
outputs for each bootstrap replicate (``fa[idx]``), the textbook scheme. ``errorlab bench
--sobol`` times it beside ``sobol.sobol_indices`` when SALib is absent, and the tests check
that both give the same point estimates and statistically the same intervals."""

from __future__ import annotations

import numpy as np

from .sobol import SobolResult, check_outputs, make_result, percentile_intervals

__all__ = ["sobol_indices_reference"]


def reference_estimate(
    fa: np.ndarray, fb: np.ndarray, fab: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Point estimates on a (possibly bootstrap-resampled) batch.

    Shapes: ``fa``, ``fb`` ``(..., n, k)``; ``fab`` ``(..., d, n, k)``.  Returns first and total
    of shape ``(..., d, k)`` and the variance ``(..., k)``.
    """
    pooled = np.concatenate([fa, fb], axis=-2)
    mu = pooled.mean(axis=-2, keepdims=True)
    var = pooled.var(axis=-2, ddof=1)
    fa_c, fb_c = fa - mu, fb - mu
    fab_c = fab - mu[..., None, :, :]
    diff = fab_c - fa_c[..., None, :, :]
    with np.errstate(invalid="ignore", divide="ignore"):
        first = np.mean(fb_c[..., None, :, :] * diff, axis=-2) / var[..., None, :]
        total = 0.5 * np.mean(diff**2, axis=-2) / var[..., None, :]
    return first, total, var


def sobol_indices_reference(
    fA: np.ndarray,
    fB: np.ndarray,
    fAB: np.ndarray,
    n_bootstrap: int = 200,
    confidence: float = 0.95,
    seed: int = 0,
) -> SobolResult:
    """errorlab's previous estimator, kept as the reference for tests and ``errorlab bench
    --sobol``: the same estimators and percentile bootstrap as :func:`sobol_indices`, by
    direct NumPy arithmetic on each resample's gathered rows (``fa[idx]`` for ``idx`` from
    ``numpy.random.default_rng(seed).integers(0, n, (chunk, n))``, chunks of resamples
    sized to ~2**22 floats).  Slow (it materialises every resample) but plainly the
    textbook formulas; its intervals differ from :func:`sobol_indices`' only by the random
    stream.  Same parameters and result.  One difference: an output column whose values
    are all equal but whose mean rounds inexactly gets a tiny nonzero variance here, and
    indices of 0 rather than NaN.
    """
    fa, fb, fab, scalar = check_outputs(fA, fB, fAB, confidence)
    first, total, var = reference_estimate(fa, fb, fab)

    d, k = fab.shape[0], fa.shape[1]
    n = fa.shape[0]
    n_bootstrap = int(n_bootstrap)
    boot_first = np.empty((max(n_bootstrap, 0), d, k))
    boot_total = np.empty((max(n_bootstrap, 0), d, k))
    if n_bootstrap > 0:
        rng = np.random.default_rng(seed)
        # Resample in chunks so peak memory stays ~chunk * (d + 2) * n * k floats.
        chunk = max(1, min(n_bootstrap, int(2**22 // max(1, (d + 2) * n * k))))
        for s in range(0, n_bootstrap, chunk):
            idx = rng.integers(0, n, size=(min(chunk, n_bootstrap - s), n))
            bf, bt, _ = reference_estimate(fa[idx], fb[idx], fab[:, idx].transpose(1, 0, 2, 3))
            boot_first[s : s + len(idx)] = bf
            boot_total[s : s + len(idx)] = bt
    first_ci, total_ci = percentile_intervals(boot_first, boot_total, confidence, first.shape)
    return make_result(first, total, var, first_ci, total_ci, scalar)
