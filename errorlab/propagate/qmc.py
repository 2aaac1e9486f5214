"""Reproducible, chunk-size-independent samplers on the unit hypercube.

:func:`unit_samples` returns rows ``[start, start + n)`` of one fixed, infinite (or, for Latin
hypercube designs, fixed-length) sequence determined by ``(method, d, seed)``.  A Monte Carlo
run can therefore be split into chunks of any size, processed on different workers, and the
union of the chunks is bit-for-bit the sample a single call would have produced.  The rows are
mapped to the physical input distributions by inverse CDFs elsewhere.

Methods
-------
``"random"``
    Independent uniforms.  Rows are produced in fixed blocks of :data:`RANDOM_BLOCK` rows, block
    :math:`b` drawn from ``Generator(PCG64(SeedSequence([seed, b])))``, so row :math:`r` depends
    only on ``(seed, d, r)``; the RMSE of a mean estimate decays as :math:`O(n^{-1/2})`.
``"sobol"``
    Owen-scrambled Sobol' sequence [1]_ [2]_ (:class:`scipy.stats.qmc.Sobol`), positioned with
    ``fast_forward(start)``.  For smooth integrands the RMSE decays as roughly
    :math:`O(n^{-3/2+\\epsilon})` [2]_, but only prefixes of length :math:`2^m` are balanced:
    use a power-of-two *total* sample size (chunks themselves may be any size).
``"lhs"``
    Latin hypercube design [3]_ (:class:`scipy.stats.qmc.LatinHypercube`).  Its stratification
    depends on the total size, so the full design of ``n_total`` rows is generated (and cached)
    and then sliced; ``n_total`` is required and must not change between chunks.

References
----------
.. [1] I. M. Sobol', "On the distribution of points in a cube and the approximate evaluation of
   integrals", USSR Comput. Math. Math. Phys. 7(4):86-112, 1967.
.. [2] A. B. Owen, "Scrambled net variance for integrals of smooth functions", Ann. Statist.
   25(4):1541-1562, 1997.
.. [3] M. D. McKay, R. J. Beckman, W. J. Conover, "A comparison of three methods for selecting
   values of input variables in the analysis of output from a computer code", Technometrics
   21(2):239-245, 1979.
"""

from __future__ import annotations

import functools
import inspect
import warnings

import numpy as np

__all__ = ["EPS", "METHODS", "RANDOM_BLOCK", "unit_samples"]

METHODS = ("random", "sobol", "lhs")
RANDOM_BLOCK = 4096
# Samples are clipped to [EPS, 1 - EPS].  Sobol' (unscrambled, or scrambled at coarse bit depth)
# and Generator.random can return exactly 0, and an inverse CDF maps 0 or 1 to +-inf.  2**-53
# is the spacing of doubles just below 1, so 1 - 2**-53 is the largest double < 1; the factor 8
# keeps 1 - EPS and EPS comfortably representable after further affine transforms (e.g.
# 2u - 1 or 1 - u) while moving a sample by < 1e-15, far below any statistical effect.  The
# standard normal ppf at EPS is about -7.9, finite.
EPS = 2.0**-53 * 8


def _qmc_kwargs(cls: type, seed: int) -> dict:
    # An explicit Generator gives the same stream under scipy's legacy ``seed=`` and the newer
    # ``rng=`` keyword (plain ints differ between the two), keeping designs stable across versions.
    gen = np.random.default_rng(seed)
    key = "rng" if "rng" in inspect.signature(cls.__init__).parameters else "seed"
    return {key: gen}


def _check_seed(seed: int) -> int:
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return int(seed)


def _random_rows(n: int, d: int, seed: int, start: int) -> np.ndarray:
    out = np.empty((n, d))
    first, last = start // RANDOM_BLOCK, (start + n - 1) // RANDOM_BLOCK
    pos = 0
    for blk in range(first, last + 1):
        rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, blk])))
        block = rng.random((RANDOM_BLOCK, d))
        lo = max(start - blk * RANDOM_BLOCK, 0)
        hi = min(start + n - blk * RANDOM_BLOCK, RANDOM_BLOCK)
        out[pos : pos + hi - lo] = block[lo:hi]
        pos += hi - lo
    return out


# The last Sobol' engine of each (d, seed), and the row it stands at: a run asks for its
# rows in order, chunk after chunk, and a fresh engine would fast-forward from row 0 for
# every chunk (O(N^2 / chunk) over a run).
_SOBOL_ENGINES: dict = {}


def _sobol_rows(n: int, d: int, seed: int, start: int) -> np.ndarray:
    from scipy.stats import qmc  # scipy.stats costs 0.7 s to import; most runs never need it

    engine, at = _SOBOL_ENGINES.get((d, seed), (None, -1))
    if engine is None or at != start:
        engine = qmc.Sobol(d, scramble=True, **_qmc_kwargs(qmc.Sobol, seed))
        if start > 0:
            # scipy's fast_forward(0) on a fresh engine underflows (it forwards by n - 1).
            engine.fast_forward(start)
    if start + n > engine.maxn:
        raise ValueError(f"sobol sequence has at most {engine.maxn} rows, asked for {start + n}")
    # Chunks of arbitrary size are intentional here; balance is a property of the whole run.
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="The balance properties of Sobol")
        rows = engine.random(n)
    if len(_SOBOL_ENGINES) > 8:
        _SOBOL_ENGINES.clear()
    _SOBOL_ENGINES[(d, seed)] = (engine, start + n)
    return rows


@functools.lru_cache(maxsize=4)
def _lhs_design(n_total: int, d: int, seed: int) -> np.ndarray:
    from scipy.stats import qmc

    x = qmc.LatinHypercube(d, **_qmc_kwargs(qmc.LatinHypercube, seed)).random(n_total)
    x = np.asarray(x, dtype=np.float64)
    # Cached and shared between calls, so it must not be mutated by callers.
    x.flags.writeable = False
    return x


def unit_samples(
    method: str,
    n: int,
    d: int,
    seed: int,
    start: int = 0,
    n_total: int | None = None,
) -> np.ndarray:
    """Rows ``[start, start + n)`` of a reproducible sequence on the unit hypercube.

    Parameters
    ----------
    method : {"random", "sobol", "lhs"}
        Sampler (see module docstring).
    n : int
        Number of rows to return (``>= 0``).
    d : int
        Dimension (``>= 1``).
    seed : int
        Non-negative seed; together with ``method`` and ``d`` (and ``n_total`` for ``"lhs"``)
        it fixes the whole sequence.
    start : int, optional
        Index of the first row.
    n_total : int, optional
        Total design size, required for ``"lhs"`` (a Latin hypercube is defined for a fixed
        size; the full design is generated once, cached, and sliced) and ignored otherwise.

    Returns
    -------
    numpy.ndarray
        Shape ``(n, d)``, float64, every entry in ``[EPS, 1 - EPS]`` with
        ``EPS = 2**-53 * 8`` so that inverse CDFs stay finite.

    Raises
    ------
    ValueError
        For an unknown ``method`` (the message lists the allowed ones), negative ``n`` or
        ``start``, ``d < 1``, an invalid seed, or a missing/too small ``n_total`` for ``"lhs"``.

    Examples
    --------
    >>> a = unit_samples("sobol", 8, 2, seed=1)
    >>> b = np.vstack([unit_samples("sobol", 3, 2, 1), unit_samples("sobol", 5, 2, 1, start=3)])
    >>> bool(np.array_equal(a, b))
    True
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; allowed: {', '.join(METHODS)}")
    n, d, start = int(n), int(d), int(start)
    if n < 0 or start < 0:
        raise ValueError(f"n and start must be >= 0, got n={n}, start={start}")
    if d < 1:
        raise ValueError(f"d must be >= 1, got {d}")
    seed = _check_seed(seed)
    if method == "lhs":
        if n_total is None:
            raise ValueError("method 'lhs' needs n_total (the full design size)")
        n_total = int(n_total)
        if start + n > n_total:
            raise ValueError(f"rows [{start}, {start + n}) exceed the lhs design of {n_total}")
    if n == 0:
        return np.empty((0, d))

    if method == "random":
        x = _random_rows(n, d, seed, start)
    elif method == "sobol":
        x = _sobol_rows(n, d, seed, start)
    else:
        x = np.array(_lhs_design(n_total, d, seed)[start : start + n])
    return np.clip(np.asarray(x, dtype=np.float64), EPS, 1.0 - EPS)
