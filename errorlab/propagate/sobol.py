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
re-estimates :math:`\\hat\\mu`, :math:`\\hat V` and the indices) with percentile intervals.  For
scrambled Sobol' designs the bootstrap treats the points as i.i.d., which overstates the
sampling error of a QMC estimate, so the intervals are conservative.

References
----------
.. [1] A. Saltelli, P. Annoni, I. Azzini, F. Campolongo, M. Ratto, S. Tarantola, "Variance based
   sensitivity analysis of model output. Design and estimator for the total sensitivity index",
   Comput. Phys. Commun. 181(2):259-270, 2010. doi:10.1016/j.cpc.2009.09.018
.. [2] M. J. W. Jansen, "Analysis of variance designs for model output", Comput. Phys. Commun.
   117(1-2):35-43, 1999. doi:10.1016/S0010-4655(98)00154-4
.. [3] I. M. Sobol', "Global sensitivity indices for nonlinear mathematical models and their
   Monte Carlo estimates", Math. Comput. Simul. 55(1-3):271-280, 2001.
"""

from __future__ import annotations

import inspect
from typing import NamedTuple

import numpy as np
from scipy.stats import qmc

__all__ = ["SobolResult", "saltelli_design", "sobol_indices"]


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


def _sobol_engine(d: int, scramble: bool, seed: int | np.random.Generator) -> qmc.Sobol:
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
    x = _sobol_engine(2 * d, scramble, seed).random_base2(n.bit_length() - 1)
    x = np.asarray(x, dtype=np.float64)
    a, b = x[:, :d].copy(), x[:, d:].copy()
    ab = np.repeat(a[None], d, axis=0)
    idx = np.arange(d)
    ab[idx, :, idx] = b.T
    return a, b, ab


def _estimate(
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
        Seed of the :class:`numpy.random.Generator` used for resampling.

    Returns
    -------
    SobolResult
        ``first`` and ``total`` of shape ``(d,)`` or ``(d, k)``, their intervals of shape
        ``(2,) + first.shape`` and the pooled variance.  Indices are undefined (NaN) for an
        output column with zero variance.

    Raises
    ------
    ValueError
        On inconsistent shapes, non-finite outputs, ``n < 2`` or an invalid ``confidence``.

    References
    ----------
    .. [1] A. Saltelli, P. Annoni, I. Azzini, F. Campolongo, M. Ratto, S. Tarantola, Comput.
       Phys. Commun. 181(2):259-270, 2010.
    .. [2] M. J. W. Jansen, Comput. Phys. Commun. 117:35-43, 1999.
    """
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

    first, total, var = _estimate(fa, fb, fab)

    d, k = fab.shape[0], fa.shape[1]
    n_bootstrap = int(n_bootstrap)
    if n_bootstrap > 0:
        rng = np.random.default_rng(seed)
        boot_first = np.empty((n_bootstrap, d, k))
        boot_total = np.empty((n_bootstrap, d, k))
        # Resample in chunks so peak memory stays ~chunk * (d + 2) * n * k floats.
        chunk = max(1, min(n_bootstrap, int(2**22 // max(1, (d + 2) * n * k))))
        for s in range(0, n_bootstrap, chunk):
            idx = rng.integers(0, n, size=(min(chunk, n_bootstrap - s), n))
            bf, bt, _ = _estimate(fa[idx], fb[idx], fab[:, idx].transpose(1, 0, 2, 3))
            boot_first[s : s + len(idx)] = bf
            boot_total[s : s + len(idx)] = bt
        alpha = 1.0 - confidence
        levels = [alpha / 2, 1 - alpha / 2]
        first_ci = np.quantile(boot_first, levels, axis=0)
        total_ci = np.quantile(boot_total, levels, axis=0)
    else:
        first_ci = np.full((2, d, k), np.nan)
        total_ci = np.full((2, d, k), np.nan)

    if scalar:
        first, total, var = first[:, 0], total[:, 0], var[0]
        first_ci, total_ci = first_ci[..., 0], total_ci[..., 0]
    return SobolResult(
        first=first, total=total, first_ci=first_ci, total_ci=total_ci, variance=np.asarray(var)
    )


SOBOL_OUTPUTS = ("theta2_deg", "theta4_deg", "depth_mm", "tip_error_mm")


def run_sobol(problem, n: int, seed: int = 0, n_bootstrap: int = 200,
              confidence: float = 0.95, chunk_size: int = 65536) -> dict:
    """Sobol' indices of the problem's random sources for the joint and tip errors.

    The Saltelli design lives on the unit cube of the random sources and is mapped by
    ``problem.perturbations_from_unit`` (inverse CDFs and the copula; with correlated
    sources the indices are those of the independent copula variables). Cost:
    n (d + 2) model runs. Indices are estimated per target; the pooled index of an
    output is the variance-weighted mean over targets, i.e. the index of the output
    of a target drawn at random.
    """
    import jax
    import jax.numpy as jnp
    import pandas as pd

    from .problem import OUTPUTS

    d = problem.dimension
    a, b, ab = saltelli_design(d, n, seed)
    keep = [OUTPUTS.index(o) for o in SOBOL_OUTPUTS]
    run = jax.jit(lambda u: problem.evaluate(problem.perturbations_from_unit(u)).outputs)

    def f(u):
        outs = [np.asarray(run(jnp.asarray(u[i:i + chunk_size])))
                for i in range(0, len(u), chunk_size)]
        y = np.concatenate(outs)[:, :, keep]  # (n, T, K')
        return y.reshape(len(u), -1)

    fa, fb = f(a), f(b)
    fab = np.stack([f(ab[i]) for i in range(d)])
    res = sobol_indices(fa, fb, fab, n_bootstrap=n_bootstrap, confidence=confidence,
                        seed=seed)
    t = fa.shape[1] // len(keep)
    shape = (d, t, len(keep))
    first, total = res.first.reshape(shape), res.total.reshape(shape)
    fci, tci = res.first_ci.reshape((2,) + shape), res.total_ci.reshape((2,) + shape)
    var = np.asarray(res.variance).reshape(t, len(keep))
    w = var / np.where(var.sum(0) > 0, var.sum(0), 1.0)

    def pool(x):
        return np.einsum("...tk,tk->...k", np.nan_to_num(x), w)

    rows, summary = [], {}
    for k, o in enumerate(SOBOL_OUTPUTS):
        summary[o] = {}
        for i, name in enumerate(problem.random_names):
            summary[o][name] = {
                "first": pool(first)[i, k], "first_ci": pool(fci)[:, i, k].tolist(),
                "total": pool(total)[i, k], "total_ci": pool(tci)[:, i, k].tolist()}
            for j in range(t):
                rows.append({"output": o, "source": name, "target": j,
                             "first": first[i, j, k], "first_low": fci[0, i, j, k],
                             "first_high": fci[1, i, j, k], "total": total[i, j, k],
                             "total_low": tci[0, i, j, k], "total_high": tci[1, i, j, k]})
    return {"summary": {"base_samples": n, "model_runs": n * (d + 2),
                        "confidence": confidence, "indices": summary},
            "table": pd.DataFrame(rows)}
