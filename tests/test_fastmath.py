"""The vectorisable float64 sin/cos/atan2/asin against NumPy, ndtr against SciPy, and
their derivatives."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from errorlab.model import fastmath

RNG = np.random.default_rng(42)


def test_sincos_matches_numpy_to_two_ulp():
    x = np.concatenate([RNG.uniform(-1e4, 1e4, 200_000), RNG.uniform(-7, 7, 200_000),
                        RNG.normal(0, 1e-4, 10_000), [0.0, -0.0, np.pi / 2, np.pi, 1e-300]])
    s, c = (np.asarray(a) for a in jax.jit(fastmath.sincos)(jnp.asarray(x)))
    assert np.max(np.abs(s - np.sin(x))) <= 4.5e-16
    assert np.max(np.abs(c - np.cos(x))) <= 4.5e-16
    small = np.abs(x) < 1e-2
    rel = np.abs(s[small] - np.sin(x[small])) / np.maximum(np.abs(np.sin(x[small])), 1e-300)
    assert np.max(rel) <= 2.3e-16


def test_atan2_asin_match_numpy_including_axes_and_signs():
    y = RNG.normal(size=200_000) * 10 ** RNG.uniform(-6, 6, 200_000)
    x = RNG.normal(size=200_000) * 10 ** RNG.uniform(-6, 6, 200_000)
    y = np.concatenate([y, [0.0, 0.0, -0.0, 1.0, -1.0, 0.0, 2.0]])
    x = np.concatenate([x, [1.0, -1.0, -1.0, 0.0, 0.0, 0.0, -np.inf * 0 + 3.0]])
    got = np.asarray(jax.jit(fastmath.atan2)(jnp.asarray(y), jnp.asarray(x)))
    np.testing.assert_allclose(got, np.arctan2(y, x), rtol=0, atol=4.5e-16)
    u = np.concatenate([RNG.uniform(-1, 1, 200_000), [-1.0, 1.0, 0.0, 1 - 1e-12]])
    np.testing.assert_allclose(np.asarray(jax.jit(fastmath.asin)(jnp.asarray(u))), np.arcsin(u),
                               rtol=0, atol=4.5e-16)


def test_ndtr_matches_scipy_in_both_tails():
    from scipy.special import ndtr

    x = np.concatenate([np.linspace(-37.0, 9.0, 100_001), RNG.normal(0.0, 3.0, 100_000)])
    got = np.asarray(jax.jit(fastmath.ndtr)(jnp.asarray(x)))
    want = ndtr(x)
    assert np.max(np.abs(got - want)) <= 2.3e-16
    lower = x < -1.0  # the lower tail keeps its relative accuracy (erfc, not 1 - erf)
    assert np.max(np.abs(got[lower] - want[lower]) / want[lower]) <= 4e-15


def test_derivatives_are_the_analytic_ones():
    check_grads(lambda t: fastmath.sincos(t)[0] + 2 * fastmath.sincos(t)[1], (0.7,), order=2)
    check_grads(lambda a, b: fastmath.atan2(a, b), (0.3, -0.8), order=1)
    check_grads(fastmath.asin, (0.4,), order=1)
    assert abs(float(jax.grad(fastmath.sin)(0.3)) - np.cos(0.3)) <= 2.3e-16


def _primitives(fn, *args):
    # a new function each time: JAX keeps the trace of a function it has seen, and the
    # switch acts when a function is traced
    return {e.primitive.name for e in jax.make_jaxpr(lambda *a: fn(*a))(*args).jaxpr.eqns}


def test_inside_native_the_functions_are_xla_s_own_and_outside_the_polynomials():
    x = jnp.asarray(RNG.uniform(-7, 7, 1000))
    y = jnp.asarray(RNG.normal(size=1000))
    with fastmath.native():
        s, c = fastmath.sincos(x)
        assert {"sin", "cos"} <= _primitives(fastmath.sincos, x)
        assert "atan2" in _primitives(fastmath.atan2, y, x)
        a = fastmath.atan2(y, x)
        g = jax.grad(lambda t: fastmath.sin(t) * fastmath.atan(t))(0.3)
    np.testing.assert_array_equal(s, jnp.sin(x))
    np.testing.assert_array_equal(c, jnp.cos(x))
    np.testing.assert_array_equal(a, jnp.arctan2(y, x))
    assert float(g) == pytest.approx(np.cos(0.3) * np.arctan(0.3) + np.sin(0.3) / 1.09,
                                     rel=1e-15)
    # outside the block again: the polynomials, within their accuracy of the above
    assert not {"sin", "cos", "atan2"} & (_primitives(fastmath.sincos, x)
                                          | _primitives(fastmath.atan2, y, x))
    np.testing.assert_allclose(fastmath.sincos(x)[0], s, rtol=0, atol=4.5e-16)
    np.testing.assert_allclose(fastmath.atan2(y, x), a, rtol=0, atol=4.5e-16)


def test_native_ends_with_its_block_even_on_an_error():
    try:
        with fastmath.native():
            raise KeyError("x")
    except KeyError:
        pass
    assert "sin" not in _primitives(fastmath.sin, 0.5)


def test_every_call_of_one_shape_refers_to_one_traced_polynomial_even_under_vmap():
    # The model calls sincos and atan2 dozens of times; tracing each call anew (a
    # custom_jvp under vmap is traced at every call) was half of its tracing time.
    def f(a, b, c):
        return (fastmath.sincos(a)[0] + fastmath.sincos(b)[1]
                + fastmath.atan2(a, c) + fastmath.atan2(b, c))

    x = jnp.asarray(RNG.normal(size=(6, 3)))
    for fn in (f, jax.vmap(f)):
        calls = [e for e in jax.make_jaxpr(fn)(x, x + 1.0, x - 2.0).jaxpr.eqns
                 if "jaxpr" in e.params]
        assert len(calls) == 4
        bodies = [e.params["jaxpr"] for e in calls]
        assert bodies[0] is bodies[1] and bodies[2] is bodies[3]
        assert bodies[0] is not bodies[2]
    # compiled, the same values as the polynomials traced inline (XLA inlines the
    # calls), and the analytic derivative
    np.testing.assert_array_equal(jax.jit(f)(x, x + 1.0, x - 2.0),
                                  jax.jit(jax.vmap(f))(x, x + 1.0, x - 2.0))
    for got, inline in zip(jax.jit(fastmath.sincos)(x), jax.jit(fastmath._sincos64)(x),
                           strict=True):
        np.testing.assert_array_equal(got, inline)
    assert float(jax.grad(lambda t: fastmath.cos(t) * fastmath.atan(t))(0.3)) == \
        pytest.approx(-np.sin(0.3) * np.arctan(0.3) + np.cos(0.3) / 1.09, rel=1e-15)
