"""Tests for errorlab.propagate.sobol, errorlab.testfunctions and ``errorlab bench --sobol``."""

import json

import numpy as np
import pytest
from scipy.stats import binom, chisquare, ks_2samp

from errorlab.propagate.sobol import (
    RESAMPLE_BLOCK,
    RESAMPLE_GROUP,
    SobolResult,
    bootstrap_counts,
    indices_from_sums,
    row_terms,
    saltelli_design,
    sobol_estimates,
    sobol_indices,
)
from errorlab.propagate.sobol_reference import reference_estimate, sobol_indices_reference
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


# ------------------------------------------------ the weighted-sum estimator vs the reference


def _iid_design(rng, n, d):
    """Pseudo-random Saltelli design (i.i.d. rows: the bootstrap's model, unlike QMC)."""
    a, b = rng.random((n, d)), rng.random((n, d))
    ab = np.repeat(a[None], d, axis=0)
    ab[np.arange(d), :, np.arange(d)] = b.T
    return a, b, ab


def _interacting(u):
    """k = 3 outputs with interactions, an offset of ~1e3 SDs and very different scales, so
    the centring and the variance normalisation are exercised."""
    y = np.sin(2 * np.pi * u[..., 0]) * (1 + u[..., 1] ** 2) + 0.3 * u[..., -1] * u[..., 0]
    return np.stack([y, 1e3 + 0.5 * y**2, -50.0 * y + u[..., 1]], axis=-1)


@pytest.mark.parametrize("n, d, multi", [(37, 1, False), (3000, 4, True),
                                         (2 * RESAMPLE_BLOCK + 17, 3, True)])
def test_point_estimates_equal_reference(n, d, multi):
    a, b, ab = _iid_design(np.random.default_rng(n), n, max(d, 2))
    ab = ab[:d]

    def f(u):
        y = _interacting(u)
        return y if multi else y[..., 0]

    new = sobol_indices(f(a), f(b), f(ab), n_bootstrap=7)
    ref = sobol_indices_reference(f(a), f(b), f(ab), n_bootstrap=0)
    assert new.first.shape == ref.first.shape and new.variance.shape == ref.variance.shape
    # Indices are fractions of the variance: atol 1e-12 is 1e-12 of their unit scale (the
    # reference's own rounding, through its rounded pooled mean, is ~1e-14 here).
    for x, y in ((new.first, ref.first), (new.total, ref.total)):
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(new.variance, ref.variance, rtol=1e-12)


def test_point_estimates_exact_for_a_large_offset():
    """Mean / SD = 1e7: the first-order estimator depends on the centring constant through
    c * sum(fAB - fA), so a pooled mean rounded at 1e4 * eps moves it by ~1e-9 relative.
    The weighted sums track the centre exactly (the subtraction of a close centre is exact
    and mu* is the sum of the exact offsets): they match exact rational arithmetic on the
    same float inputs to ~1e-15."""
    from fractions import Fraction

    n, d = 200, 2
    a, b, ab = _iid_design(np.random.default_rng(4), n, d)

    def f(u):
        return 1e4 + 1e-3 * _interacting(u)[..., 0]

    fa, fb, fab = f(a), f(b), f(ab)
    res = sobol_indices(fa, fb, fab, n_bootstrap=0)
    qa, qb = [Fraction(x) for x in fa], [Fraction(x) for x in fb]
    mu = (sum(qa) + sum(qb)) / (2 * n)
    var = (sum((x - mu) ** 2 for x in qa) + sum((x - mu) ** 2 for x in qb)) / (2 * n - 1)
    for i in range(d):
        qab = [Fraction(x) for x in fab[i]]
        first = sum((y - mu) * (z - x) for x, y, z in zip(qa, qb, qab, strict=True)) / n / var
        total = sum((x - z) ** 2 for x, z in zip(qa, qab, strict=True)) / (2 * n) / var
        assert res.first[i] == pytest.approx(float(first), rel=1e-13, abs=1e-15)
        assert res.total[i] == pytest.approx(float(total), rel=1e-13)
    assert res.variance == pytest.approx(float(var), rel=1e-13)


def test_weighted_sums_are_the_gathered_resample():
    """For given counts, the weighted-sum formulas (re-centred by the resample's pooled mean)
    equal the textbook estimator on the gathered rows fa[idx], fb[idx], fab[:, idx]."""
    rng = np.random.default_rng(5)
    n, d = 300, 3
    a, b, ab = _iid_design(rng, n, d)
    fa, fb, fab = _interacting(a), _interacting(b), _interacting(ab)
    idx = rng.integers(0, n, size=(20, n))
    counts = np.stack([np.bincount(i, minlength=n) for i in idx]).astype(float)
    centre = (fa.sum(0) + fb.sum(0)) / (2 * n)
    terms = np.empty((n, 2 + 3 * d, fa.shape[1]))
    row_terms(fa, fb, fab, centre, terms)
    sums = np.einsum("rj,jmk->rmk", counts, terms)
    first, total, var = indices_from_sums(sums, n, d, np.zeros(fa.shape[1], bool))
    ref_first, ref_total, ref_var = reference_estimate(
        fa[idx], fb[idx], fab[:, idx].transpose(1, 0, 2, 3))
    np.testing.assert_allclose(first, ref_first, rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(total, ref_total, rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(var, ref_var, rtol=1e-11)


def test_counts_are_multinomial_draws_with_replacement():
    n, reps = 2 * RESAMPLE_BLOCK + 300, RESAMPLE_GROUP + 72  # a short block, two groups
    w = bootstrap_counts(n, reps, seed=3)
    assert w.shape == (reps, n)
    np.testing.assert_array_equal(w.sum(axis=1), n)  # every resample has exactly n rows
    np.testing.assert_array_equal(w, np.round(w))
    # Marginal law of a count: Binomial(n, 1/n); chi-square over 0, 1, 2, 3, >= 4.
    obs = np.array([np.sum(w == v) for v in range(4)] + [np.sum(w >= 4)])
    pmf = binom.pmf(np.arange(4), n, 1 / n)
    exp = w.size * np.r_[pmf, 1 - pmf.sum()]
    assert chisquare(obs, exp).pvalue > 1e-3, (obs, exp)
    # Rows drawn into the short last block: Binomial(n, 300/n) per resample.
    last = w[:, 2 * RESAMPLE_BLOCK:].sum(axis=1)
    assert abs(last.mean() - 300) < 5 * np.sqrt(300 / reps)
    # Blocks and resample groups use independent streams: counts of block 0 and block 1
    # (same resample), and of resamples 0 and 128 (other group), are uncorrelated.
    for x, y in ((w[:, :RESAMPLE_BLOCK], w[:, RESAMPLE_BLOCK:2 * RESAMPLE_BLOCK]),
                 (w[0], w[RESAMPLE_GROUP]), (w[:72], w[RESAMPLE_GROUP:])):
        r = np.corrcoef(x.ravel(), y.ravel())[0, 1]
        assert abs(r) < 5 / np.sqrt(x.size), r


def _reference_replicates(fa, fb, fab, n_bootstrap, seed, size=None):
    """Bootstrap replicates of the textbook scheme (what sobol_indices_reference does);
    ``size`` rows per resample (n unless given: the negative control below)."""
    n = fa.shape[0]
    idx = np.random.default_rng(seed).integers(0, n, size=(n_bootstrap, size or n))
    first, total, _ = reference_estimate(fa[idx], fb[idx], fab[:, idx].transpose(1, 0, 2, 3))
    return first, total


def test_bootstrap_distribution_matches_reference():
    """Same data: the replicates of the weighted scheme and of the gathered-rows reference
    have the same spread (SD ratio within Monte Carlo error: SE of log SD ~ 1/sqrt(2B) each)
    and the same law (two-sample KS); the check rejects a wrong resample size n/2."""
    n, reps = 400, 1500
    a, b, ab = _iid_design(np.random.default_rng(11), n, 3)
    fa, fb, fab = (_ishigami_unit(x)[..., None] for x in (a, b, ab))
    _, _, _, new_first, new_total = sobol_estimates(fa, fb, fab, reps, seed=1)
    ref_first, ref_total = _reference_replicates(fa, fb, fab, reps, seed=2)
    half_first, _ = _reference_replicates(fa, fb, fab, reps, seed=2, size=n // 2)
    tol = 4 * np.sqrt(2 / (2 * reps))  # 4 SE of the difference of two log SDs
    for new, ref in ((new_first, ref_first), (new_total, ref_total)):
        log_ratio = np.log(new.std(axis=0, ddof=1) / ref.std(axis=0, ddof=1))
        assert np.all(np.abs(log_ratio) < tol), (log_ratio, tol)
        # Same bootstrap mean (bias) within 4 SE of the difference.
        assert np.all(np.abs(new.mean(0) - ref.mean(0)) < 4 * ref.std(0) * np.sqrt(2 / reps))
        for i in range(3):
            assert ks_2samp(new[:, i, 0], ref[:, i, 0]).pvalue > 1e-3
    wrong = np.log(half_first.std(axis=0, ddof=1) / ref_first.std(axis=0, ddof=1))
    assert np.all(wrong > tol)  # sqrt(2) too wide: log ratio ~0.35 >> tol ~0.1


def test_interval_coverage_on_ishigami():
    """95 % percentile intervals on i.i.d. designs cover the analytic indices ~93 % of the
    time at n = 512 (the percentile bootstrap is slightly liberal at small n; 400
    replications gave 0.928); 100 replications x 6 indices."""
    ref = ishigami_indices()
    covered = []
    for r in range(100):
        a, b, ab = _iid_design(np.random.default_rng(1000 + r), 512, 3)
        res = sobol_indices(_ishigami_unit(a), _ishigami_unit(b), _ishigami_unit(ab),
                            n_bootstrap=200, seed=r)
        covered.append(np.r_[(res.first_ci[0] <= ref.first) & (ref.first <= res.first_ci[1]),
                             (res.total_ci[0] <= ref.total) & (ref.total <= res.total_ci[1])])
    coverage = np.mean(covered)
    assert 0.88 < coverage < 0.98, coverage


def test_chunking_does_not_change_results():
    rng = np.random.default_rng(2)
    n = 3 * RESAMPLE_BLOCK + 123
    a, b, ab = _iid_design(rng, n, 3)
    fa, fb, fab = _interacting(a), _interacting(b), _interacting(ab)
    runs = [sobol_estimates(fa, fb, fab, 150, 7, chunk_rows=c)
            for c in (1, RESAMPLE_BLOCK, 3 * RESAMPLE_BLOCK, 10**7)]
    for other in runs[1:]:
        for x, y in zip(runs[0], other, strict=True):
            # The counts are the same and the block sums are added in the same order; only
            # a BLAS that rounds differently by buffer alignment could move the last bit.
            np.testing.assert_allclose(x, y, rtol=1e-13, atol=1e-15)


def test_seed_reproducible_and_resamples_independent_of_count():
    a, b, ab = saltelli_design(3, 1024, seed=0)
    fa, fb, fab = (_ishigami_unit(x)[..., None] for x in (a, b, ab))
    one = sobol_estimates(fa, fb, fab, 300, seed=9)
    again = sobol_estimates(fa, fb, fab, 300, seed=9)
    for x, y in zip(one, again, strict=True):
        np.testing.assert_array_equal(x, y)
    other = sobol_estimates(fa, fb, fab, 300, seed=10)
    assert not np.allclose(one[3], other[3])
    np.testing.assert_array_equal(one[0], other[0])  # point estimates: no randomness
    # Resample r is the same whatever n_bootstrap (also across the group boundary at 128).
    fewer = sobol_estimates(fa, fb, fab, 130, seed=9)
    np.testing.assert_allclose(fewer[3], one[3][:130], rtol=1e-13)
    np.testing.assert_allclose(fewer[4], one[4][:130], rtol=1e-13)


def test_zero_variance_column_is_nan():
    a, b, ab = saltelli_design(2, 256, seed=0)

    def f(u):
        y = u[..., 0] + u[..., 1] ** 2
        return np.stack([y, np.full_like(y, 0.1)], axis=-1)  # 0.1: its mean rounds

    res = sobol_indices(f(a), f(b), f(ab), n_bootstrap=10)
    assert res.variance[1] == 0.0 and res.variance[0] > 0
    assert np.all(np.isnan(res.first[:, 1])) and np.all(np.isnan(res.total_ci[..., 1]))
    assert np.all(np.isfinite(res.first[:, 0])) and np.all(np.isfinite(res.total_ci[..., 0]))


# ------------------------------------------------------------------- errorlab bench --sobol


def test_bench_sobol_smoke(capsys):
    from errorlab.cli import main

    rc = main(["bench", "--sobol", "--sobol-n", "512", "--sobol-bootstrap", "10",
               "--sobol-baseline", "reference", "--json"])
    r = json.loads(capsys.readouterr().out)
    assert rc == 0 and r["ok"], r["checks"]
    assert (r["n"], r["bootstrap"], r["baseline"]) == (512, 10, "reference")
    el, ref = r["errorlab"], r["baselines"]["reference"]
    for x in (el, ref):
        assert x["seconds"] > 0 and x["peak_rss_mb"] >= x["rss_after_imports_mb"] > 0
        assert x["seconds"] == pytest.approx(x["design_s"] + x["evaluate_s"] + x["analyze_s"])
    # Same design and data in both processes: the point estimates agree to rounding.
    assert ref["max_abs_diff_vs_errorlab"] <= 1e-12
    assert ref["errorlab_speedup"] == pytest.approx(ref["seconds"] / el["seconds"])
    assert main(["bench", "--sobol", "--sobol-n", "500"]) == 2  # not a power of two


def test_bench_sobol_checks_and_baseline_choice(monkeypatch):
    import errorlab.bench.sobol as bs

    truth = ishigami_indices()
    offset = {"errorlab": 0.0, "reference": 0.0, "salib": 0.2}  # a wrong SALib estimate

    def fake_worker(impl, n, b, seed):
        t = 1.0 if impl == "errorlab" else 12.0
        return {"seconds": t, "design_s": 0.0, "evaluate_s": 0.0, "analyze_s": t,
                "peak_rss_mb": 100.0, "rss_after_imports_mb": 50.0,
                "first": (truth.first + offset[impl]).tolist(),
                "total": (truth.total + offset[impl]).tolist()}

    monkeypatch.setattr(bs, "_run_worker", fake_worker)
    monkeypatch.setattr(bs, "salib_available", lambda: False)
    r = bs.run_sobol_bench(n=1 << 16, n_bootstrap=5)
    assert r["baseline"] == "reference" and r["ok"] and r["speedup"] == 12.0
    monkeypatch.setattr(bs, "salib_available", lambda: True)
    r = bs.run_sobol_bench(n=1 << 16, n_bootstrap=5, baseline="all")
    assert list(r["baselines"]) == ["salib", "reference"] and r["baseline"] == "salib"
    assert not r["ok"] and r["checks"] == {"errorlab_matches_analytic": True,
                                           "salib_matches_analytic": False,
                                           "reference_matches_analytic": True,
                                           "errorlab_equals_reference_point_estimates": True}
    assert "FAILED salib_matches_analytic" in bs.format_sobol_bench(r)
