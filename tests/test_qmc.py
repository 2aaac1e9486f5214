"""Tests for errorlab.propagate.qmc (chunk-independent unit-hypercube samplers)."""

import numpy as np
import pytest

from errorlab.propagate.qmc import EPS, RANDOM_BLOCK, unit_samples

# Chunk sizes chosen to straddle the random sampler's block boundaries (4096) irregularly.
CHUNKS = [1, 4095, 4097, 3000, 7, 1]


def _chunked(method, d, seed, sizes, n_total=None):
    parts, start = [], 0
    for size in sizes:
        parts.append(unit_samples(method, size, d, seed, start=start, n_total=n_total))
        start += size
    return np.vstack(parts)


@pytest.mark.parametrize("method", ["random", "sobol", "lhs"])
def test_chunks_equal_single_call(method):
    total = sum(CHUNKS)
    n_total = total if method == "lhs" else None
    whole = unit_samples(method, total, 3, seed=11, n_total=n_total)
    assert whole.shape == (total, 3) and whole.dtype == np.float64
    np.testing.assert_array_equal(_chunked(method, 3, 11, CHUNKS, n_total), whole)
    np.testing.assert_array_equal(_chunked(method, 3, 11, CHUNKS[::-1], n_total), whole)
    # An offset slice is the same rows as the corresponding part of the full sequence.
    part = unit_samples(method, 100, 3, seed=11, start=RANDOM_BLOCK - 50, n_total=n_total)
    np.testing.assert_array_equal(part, whole[RANDOM_BLOCK - 50 : RANDOM_BLOCK + 50])
    # Same (method, d, seed) -> same sequence; another seed -> another sequence.
    np.testing.assert_array_equal(unit_samples(method, 64, 3, 11, n_total=n_total), whole[:64])
    assert not np.array_equal(unit_samples(method, 64, 3, 12, n_total=n_total), whole[:64])


@pytest.mark.parametrize("method", ["random", "sobol", "lhs"])
def test_values_in_open_unit_interval(method):
    x = unit_samples(method, 5000, 4, seed=0, n_total=5000)
    assert np.all(x > 0.0) and np.all(x < 1.0)
    assert np.all(x >= EPS) and np.all(x <= 1.0 - EPS)
    assert 1.0 - EPS < 1.0


def test_lhs_is_latin():
    n = 257
    x = unit_samples("lhs", n, 3, seed=2, n_total=n)
    for j in range(3):
        np.testing.assert_array_equal(np.sort(np.floor(x[:, j] * n)), np.arange(n))


def test_sobol_beats_random_on_smooth_mean():
    n, exact = 4096, 1.0 / 8.0  # E[x1 x2 x3] for independent U(0,1)
    err = {}
    for method in ("random", "sobol"):
        err[method] = np.mean(
            [
                abs(np.prod(unit_samples(method, n, 3, seed=s), axis=1).mean() - exact)
                for s in range(8)
            ]
        )
    assert err["sobol"] < err["random"] / 4, err


def test_invalid_arguments():
    with pytest.raises(ValueError, match=r"'halton'.*random, sobol, lhs"):
        unit_samples("halton", 10, 2, seed=0)
    with pytest.raises(ValueError, match="n_total"):
        unit_samples("lhs", 10, 2, seed=0)
    with pytest.raises(ValueError, match="exceed"):
        unit_samples("lhs", 10, 2, seed=0, start=5, n_total=12)
    with pytest.raises(ValueError, match="seed"):
        unit_samples("random", 10, 2, seed=-1)
    assert unit_samples("sobol", 0, 2, seed=0).shape == (0, 2)
