"""Tests for errorlab.propagate.sobol and errorlab.testfunctions."""

import numpy as np
import pytest

from errorlab.propagate.sobol import SobolResult, saltelli_design, sobol_indices
from errorlab.testfunctions import ishigami, ishigami_indices, ishigami_partial_variances


def _run(f, d, n, seed=0, **kw):
    a, b, ab = saltelli_design(d, n, seed=seed)
    return sobol_indices(f(a), f(b), f(ab), **kw)


def _ishigami_unit(u):
    return ishigami(-np.pi + 2 * np.pi * u)


def test_ishigami_analytic_values():
    ref = ishigami_indices(7.0, 0.1)
    np.testing.assert_allclose(ref.first, [0.3139, 0.4424, 0.0], atol=5e-5)
    np.testing.assert_allclose(ref.total, [0.5576, 0.4424, 0.2437], atol=5e-5)
    p = ishigami_partial_variances(7.0, 0.1)
    b = 0.1
    np.testing.assert_allclose(
        p["V"], 49 / 8 + b * np.pi**4 / 5 + b**2 * np.pi**8 / 18 + 0.5, rtol=1e-14
    )
    # Cross-check the closed form against a brute-force Monte Carlo variance.
    x = np.random.default_rng(0).uniform(-np.pi, np.pi, (400_000, 3))
    np.testing.assert_allclose(ishigami(x).var(), p["V"], rtol=0.02)


def test_ishigami_indices_estimated():
    ref = ishigami_indices(7.0, 0.1)
    res = _run(_ishigami_unit, 3, 2**13, seed=1)
    assert isinstance(res, SobolResult)
    assert res.first.shape == (3,) and res.first_ci.shape == (2, 3)
    cases = ((res.first, res.first_ci, ref.first), (res.total, res.total_ci, ref.total))
    for est, ci, true in cases:
        assert np.all(np.abs(est - true) < 0.03), (est, true)
        low, high = ci
        assert np.all(low <= est) and np.all(est <= high)
        assert np.all((low - 0.01 <= true) & (true <= high + 0.01)), (low, high, true)
    np.testing.assert_allclose(res.variance, ishigami_partial_variances()["V"], rtol=0.02)


def test_additive_linear_and_multi_output():
    c = np.array([1.0, 2.0, 0.5, 3.0])
    expected = c**2 / np.sum(c**2)

    def f(u):
        y = u @ c
        # Second column: same model with a large offset and scale, which the centring and the
        # variance normalisation must make irrelevant.
        return np.stack([y, 1e6 + 10.0 * y], axis=-1)

    res = _run(f, 4, 2**12, seed=3, n_bootstrap=50)
    assert res.first.shape == (4, 2) and res.total_ci.shape == (2, 4, 2)
    assert res.variance.shape == (2,)
    for j in range(2):
        np.testing.assert_allclose(res.first[:, j], expected, atol=0.02)
        np.testing.assert_allclose(res.total[:, j], expected, atol=0.02)


def test_design_structure():
    a, b, ab = saltelli_design(3, 16, seed=5)
    assert a.shape == b.shape == (16, 3) and ab.shape == (3, 16, 3)
    assert a.dtype == np.float64
    for i in range(3):
        np.testing.assert_array_equal(ab[i][:, i], b[:, i])
        others = [j for j in range(3) if j != i]
        np.testing.assert_array_equal(ab[i][:, others], a[:, others])
    assert np.all((a > 0) & (a < 1) & (b > 0) & (b < 1))
    a2, b2, _ = saltelli_design(3, 16, seed=5)
    np.testing.assert_array_equal(a, a2)
    np.testing.assert_array_equal(b, b2)
    assert not np.array_equal(a, saltelli_design(3, 16, seed=6)[0])


@pytest.mark.parametrize("n", [0, 3, 1000, 2.5])
def test_n_not_power_of_two_raises(n):
    with pytest.raises(ValueError, match=f"power of two.*{n}"):
        saltelli_design(2, n, seed=0)


def test_bootstrap_reproducible_and_input_checks():
    a, b, ab = saltelli_design(2, 256, seed=0)

    def f(u):
        return u[..., 0] + u[..., 1] ** 2

    r1 = sobol_indices(f(a), f(b), f(ab), n_bootstrap=20, seed=4)
    r2 = sobol_indices(f(a), f(b), f(ab), n_bootstrap=20, seed=4)
    np.testing.assert_array_equal(r1.first_ci, r2.first_ci)
    r0 = sobol_indices(f(a), f(b), f(ab), n_bootstrap=0)
    assert np.all(np.isnan(r0.first_ci))
    np.testing.assert_array_equal(r0.first, r1.first)
    with pytest.raises(ValueError, match="fAB"):
        sobol_indices(f(a), f(b), f(ab)[:, :10])
    bad = f(a).copy()
    bad[3] = np.nan
    with pytest.raises(ValueError, match="1 non-finite"):
        sobol_indices(bad, f(b), f(ab))
