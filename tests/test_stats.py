"""Tests for errorlab.propagate.stats (mergeable streaming statistics)."""

import itertools

import numpy as np
import pytest

from errorlab.propagate import histogram, stats
from errorlab.propagate.stats import Accumulator, edges_from_pilot, finalize, init, merge, update

S = (3, 2)
THRESHOLDS = np.array([0.5, 1.0, 2.0])


def _sample(n, seed=0):
    rng = np.random.default_rng(seed)
    # Distinct location/scale per element so a mix-up between elements cannot pass.
    loc = np.arange(6.0).reshape(S) - 2.0
    scale = 0.5 + np.arange(6.0).reshape(S) / 4
    return loc + scale * rng.standard_normal((n,) + S)


def _fresh(x):
    edges = edges_from_pilot(x[:500], n_bins=256)
    return init(S, edges, THRESHOLDS)


def _assert_same(a, b, rtol=1e-12):
    assert int(a.count) == int(b.count)
    np.testing.assert_allclose(a.mean, b.mean, rtol=rtol, atol=1e-14)
    np.testing.assert_allclose(a.m2, b.m2, rtol=rtol)
    np.testing.assert_array_equal(a.min, b.min)
    np.testing.assert_array_equal(a.max, b.max)
    np.testing.assert_array_equal(a.hist, b.hist)
    np.testing.assert_array_equal(a.n_within, b.n_within)


def test_merge_any_order_equals_single_pass():
    x = _sample(5000)
    acc0 = _fresh(x)
    single = update(acc0, x)
    bounds = [0, 1, 17, 1000, 1001, 3333, 5000]
    parts = [update(acc0, x[i:j]) for i, j in zip(bounds[:-1], bounds[1:], strict=True)]
    rng = np.random.default_rng(1)
    for _ in range(5):
        order = rng.permutation(len(parts))
        left = parts[order[0]]
        for k in order[1:]:
            left = merge(left, parts[k])
        _assert_same(left, single)
    # Tree-shaped (pairwise) reduction gives the same answer as a left fold.
    tree = list(parts)
    while len(tree) > 1:
        tree = [
            merge(*tree[i : i + 2]) if i + 1 < len(tree) else tree[i]
            for i in range(0, len(tree), 2)
        ]
    _assert_same(tree[0], single)
    # Sequential updates with small batches also agree.
    seq = acc0
    for i, j in zip(bounds[:-1], bounds[1:], strict=True):
        seq = update(seq, x[i:j])
    _assert_same(seq, single)
    sd_single = finalize(single)["sd"]
    sd_tree = finalize(tree[0])["sd"]
    np.testing.assert_allclose(sd_tree, sd_single, rtol=1e-12)


def test_moments_match_numpy():
    x = _sample(4000, seed=3)
    res = finalize(update(_fresh(x), x))
    assert int(res["count"]) == 4000
    np.testing.assert_allclose(res["mean"], x.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(res["sd"], x.std(axis=0, ddof=1), rtol=1e-12)
    np.testing.assert_allclose(res["sem"], x.std(axis=0, ddof=1) / np.sqrt(4000), rtol=1e-12)
    np.testing.assert_array_equal(res["min"], x.min(axis=0))
    np.testing.assert_array_equal(res["max"], x.max(axis=0))


def test_moments_stable_with_large_offset():
    # A large common offset defeats naive sum-of-squares; the two-pass + Chan update must not.
    x = 1e8 + _sample(3000, seed=4)
    acc = init(S, edges_from_pilot(x[:100]))
    for chunk in np.array_split(x, 7):
        acc = update(acc, chunk)
    np.testing.assert_allclose(finalize(acc)["sd"], x.std(axis=0, ddof=1), rtol=1e-7)


def test_quantiles_within_one_bin_of_numpy():
    rng = np.random.default_rng(7)
    x = rng.standard_normal((100_000, 2))
    edges = edges_from_pilot(x[:1000], n_bins=2048)
    acc = init((2,), edges)
    for chunk in np.array_split(x, 9):
        acc = update(acc, chunk)
    levels = (0.001, 0.05, 0.25, 0.5, 0.75, 0.95, 0.999)
    res = finalize(acc, quantiles=levels)
    ref = np.quantile(x, levels, axis=0)
    width = edges[:, 1] - edges[:, 0]
    assert res["quantiles"].shape == (len(levels), 2)
    np.testing.assert_array_equal(res["quantile_levels"], levels)
    assert np.all(np.abs(res["quantiles"] - ref) <= width)


def test_quantiles_outside_edges_report_extrema():
    x = np.linspace(0.0, 10.0, 1001)[:, None]
    acc = update(init((1,), np.linspace(4.0, 6.0, 21)), x)
    assert acc.hist[0, 0] == 400 and acc.hist[0, -1] == 400  # under/overflow mass
    res = finalize(acc, quantiles=(0.0, 0.1, 0.5, 0.9, 1.0))
    q = res["quantiles"][:, 0]
    assert q[0] == 0.0 and q[1] == 0.0  # underflow -> min
    assert q[3] == 10.0 and q[4] == 10.0  # overflow -> max
    assert abs(q[2] - 5.0) <= 0.1


def test_last_edge_is_inclusive():
    acc = update(init((), [0.0, 1.0, 2.0]), np.array([0.0, 1.0, 2.0, 2.5, -1.0]))
    np.testing.assert_array_equal(acc.hist, [1, 1, 2, 1])


def test_p_within_matches_empirical_fraction():
    x = _sample(2000, seed=5)
    per_elem = np.broadcast_to(np.array([0.1, 1.5]), S + (2,)) * (1 + np.arange(6)).reshape(
        S + (1,)
    )
    for thr in (THRESHOLDS, per_elem):
        acc = update(init(S, edges_from_pilot(x), thr), x)
        res = finalize(acc)
        thr_b = np.broadcast_to(thr, S + (np.shape(thr)[-1],))
        emp = (np.abs(x)[..., None] <= thr_b).mean(axis=0)
        np.testing.assert_array_equal(res["p_within"], emp)
        np.testing.assert_allclose(res["p_within_se"], np.sqrt(emp * (1 - emp) / 2000))
        np.testing.assert_array_equal(res["thresholds"], thr_b)


def test_nan_raises_with_count():
    x = _sample(10)
    x[2, 0, 1] = np.nan
    x[5, 1, 1] = np.nan
    with pytest.raises(ValueError, match="2 NaN"):
        update(_fresh(_sample(600)), x)
    with pytest.raises(ValueError, match="shape"):
        update(_fresh(_sample(600)), x[:, 0])


def test_empty_is_identity():
    x = _sample(700, seed=9)
    empty = _fresh(x)
    full = update(empty, x)
    for merged in (merge(empty, full), merge(full, empty)):
        for f_merged, f_full in zip(merged, full, strict=True):
            np.testing.assert_array_equal(f_merged, f_full)
    assert update(full, x[:0]) is full
    res = finalize(empty)
    assert int(res["count"]) == 0 and np.all(np.isnan(res["mean"]))


def test_frozen_and_method_forms():
    x = _sample(600)
    acc = Accumulator.init(S, edges_from_pilot(x), THRESHOLDS)
    assert isinstance(acc, tuple) and acc._fields[0] == "count"
    a = Accumulator.update(acc, x)
    b = acc.update(x)
    _assert_same(a, b, rtol=0)
    assert a.merge(acc) is a
    with pytest.raises(ValueError):
        a.mean[0, 0] = 1.0
    assert set(a.finalize()) >= {"mean", "sd", "sem", "min", "max", "quantiles", "p_within"}
    assert stats.finalize(a)["mean"].dtype == np.float64


def test_merge_rejects_incompatible():
    x = _sample(600)
    a = init(S, edges_from_pilot(x), THRESHOLDS)
    b = init(S, edges_from_pilot(x + 1), THRESHOLDS)
    with pytest.raises(ValueError, match="edges"):
        merge(a, b)
    with pytest.raises(ValueError, match="thresholds"):
        merge(a, init(S, a.edges, THRESHOLDS[:2]))


def test_edges_from_pilot():
    x = _sample(300)
    e = edges_from_pilot(x, n_bins=64, pad_fraction=0.25)
    assert e.shape == S + (65,)
    r = x.max(0) - x.min(0)
    assert np.all(e[..., 0] <= x.min(0) - 0.25 * r)
    assert np.all(e[..., -1] >= x.max(0) + 0.25 * r)
    const = edges_from_pilot(np.full((5, 2), 3.0))
    assert np.all(np.diff(const, axis=-1) > 0)
    assert np.all((const[:, 0] < 3.0) & (const[:, -1] > 3.0))
    # Constant up to rounding (an output fixed at 0.1 by a fixed source, +- 1 ulp): the
    # edges stay strictly increasing and dyadic (a span of 1 ulp once broke both).
    ulp = np.array([0.1, np.nextafter(0.1, 1.0), 0.1, np.nextafter(0.1, 0.0)])[:, None]
    for pilot in (ulp, -ulp * 1e6, ulp * 1e-300):
        e = edges_from_pilot(pilot)
        assert np.all(np.diff(e, axis=-1) > 0) and histogram.is_dyadic(e)
        assert e[0, 0] <= pilot.min() and e[0, -1] >= pilot.max()
    with pytest.raises(ValueError):
        edges_from_pilot(np.array([[np.nan]]))
    with pytest.raises(ValueError):
        init((2,), np.array([0.0, 0.0, 1.0]))


@pytest.mark.parametrize("perm", list(itertools.permutations(range(3))))
def test_three_way_merge_order(perm):
    x = _sample(900, seed=11)
    acc0 = _fresh(x)
    parts = [update(acc0, c) for c in np.array_split(x, 3)]
    ref = merge(merge(parts[0], parts[1]), parts[2])
    got = merge(parts[perm[0]], merge(parts[perm[1]], parts[perm[2]]))
    _assert_same(got, ref, rtol=1e-13)


@pytest.mark.parametrize("dyadic", [True, False])
def test_bin_index_equals_searchsorted_including_values_on_edges(dyadic):
    rng = np.random.default_rng(7)
    m, n_bins = 5, 300
    if dyadic:
        pilot = rng.normal(size=(50, m)) * rng.uniform(1e-5, 1e3, m) + rng.normal(size=m) * 1e3
        edges = edges_from_pilot(pilot, n_bins=n_bins)
        assert histogram.is_dyadic(edges)
    else:
        edges = np.cumsum(rng.uniform(0.01, 1.0, (m, n_bins + 1)), axis=1)
        assert not histogram.is_dyadic(edges)
    span = edges[:, -1] - edges[:, 0]
    x = edges[:, 0] - 0.2 * span + rng.random((4000, m)) * 1.4 * span
    on_edge = edges[np.arange(m), rng.integers(0, n_bins + 1, (1000, m))]
    x = np.concatenate([x, on_edge, np.nextafter(on_edge, -np.inf), edges[:, :1].T,
                        edges[:, -1:].T])
    want = np.stack([np.searchsorted(edges[j], x[:, j], side="right") for j in range(m)], 1)
    np.testing.assert_array_equal(histogram.bin_index(edges, x), want)


def test_pilot_edges_are_dyadic_and_cover_the_padded_range():
    x = _sample(300)
    for n_bins in (64, 4096):
        e = edges_from_pilot(x, n_bins=n_bins, pad_fraction=0.25)
        r = x.max(0) - x.min(0)
        assert histogram.is_dyadic(e)
        assert np.all(e[..., 0] <= x.min(0) - 0.25 * r)
        assert np.all(e[..., -1] >= x.max(0) + 0.25 * r)
        width = e[..., 1] - e[..., 0]
        assert np.all(width <= 2 * 1.5 * r / (n_bins - 1))  # at most twice the span / bins
