"""Smoothed indicators: the differentiable stand-ins for P(spec), a quantile and the
reachability flags that the design kind optimises (``errorlab.propagate.optimise``).

Method. The indicator 1{m >= 0} of a margin m (a spec ``|y| <= L`` has the margin
m = (L - |y|) / L, a fraction of the limit) has no useful derivative: it is a step, so a
pathwise gradient is zero almost everywhere. It is replaced by the logistic
sigmoid(m / t) with a temperature t (a fraction of the limit as well), lowered in stages
during the optimisation. On common random numbers (the same draws y_i for every step of a
stage) the smoothed estimate mean_i sigmoid(m_i / t) is a smooth function of the design,
and its gradient is the pathwise (reparameterisation) gradient of the smoothed
objective: exact for the sample, to be tested against finite differences of the same
sample.

Bias at a temperature. With y = the output and e a standard logistic variable
independent of it, sigmoid((L - y) / tau) averaged over y is P(y + tau e <= L), tau = t L:
the smoothed probability is the CDF of the output blurred by a logistic of scale tau,
evaluated at the limit. As E[e] = 0,

    P_tau - P = E[F(L - tau e) - F(L)] = (tau^2 / 2) E[e^2 f'(xi)]     (second order),

about (pi^2 / 6) tau^2 f'(L), and never more than (first order, rigorous)

    |P_tau - P| <= 2 ln 2 * tau * f_max + 2 / (1 + e^10),

where f_max is the largest density of |y| within 10 tau of L (E|e| = 2 ln 2; the last
term is the probability that |e| > 10, where the bound uses |F - F| <= 1). ``bias_bound``
evaluates it with f_max from a histogram of the sample. For several outputs bounded
together (a product of indicators) the bounds add.

A smoothed quantile Q_tau solves sum_i w_i sigmoid((Q - y_i) / tau) = q; its gradient
follows from the implicit function theorem, dQ/dd = sum_i w_i s'_i dy_i/dd / sum_i w_i s'_i
(s'_i the sigmoid's derivative at (Q - y_i) / tau): a kernel average of the outputs'
derivatives near the quantile. Its bias obeys |Q_tau - Q| <= bound(F) / f_min.

Score-function (likelihood-ratio) estimators need a parameter that changes only the
distribution of the draws; every design variable of errorlab is a scenario parameter that
moves the model's outputs, so the pathwise estimator above is the one used.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from ..types import ArrayLike

# The first-order bound's window: |logistic| > 10 has probability 2 / (1 + e^10).
BOUND_WINDOW = 10.0
BOUND_TAIL = 2.0 / (1.0 + math.exp(BOUND_WINDOW))
MEAN_ABS_LOGISTIC = 2.0 * math.log(2.0)
BIAS_BINS = 40  # histogram bins over the window, for f_max


def spec_margin(values: ArrayLike, limit: ArrayLike) -> jax.Array:
    """(L - |y|) / L: the margin of the spec |y| <= L as a fraction of the limit
    (>= 0 where the spec holds)."""
    return (limit - jnp.abs(values)) / limit


def smooth_indicator(margin: ArrayLike, temperature: ArrayLike) -> jax.Array:
    """sigmoid(margin / temperature): the smoothed 1{margin >= 0}."""
    return jax.nn.sigmoid(margin / temperature)


def smoothed_all(margins: ArrayLike, temperature: ArrayLike) -> tuple[jax.Array, jax.Array]:
    """(smoothed, hard) indicator that every margin on the last axis is >= 0: the product
    of the sigmoids, and of the indicators."""
    margins = jnp.asarray(margins)
    soft = jnp.prod(smooth_indicator(margins, temperature), axis=-1)
    hard = jnp.all(margins >= 0.0, axis=-1).astype(margins.dtype)
    return soft, hard


def _weighted_cdf(q, values, weights, tau):
    return jnp.sum(weights * jax.nn.sigmoid((q - values) / tau))


def smoothed_quantile(values: ArrayLike, weights: ArrayLike, level: float,
                      temperature: ArrayLike, iterations: int = 80) -> jax.Array:
    """Q_tau with sum(w sigmoid((Q - y) / tau)) = level * sum(w), differentiable in the
    values (implicit function theorem; see the module doc). ``temperature`` is tau in the
    values' unit."""
    values = jnp.asarray(values).ravel()
    weights = jnp.broadcast_to(jnp.asarray(weights, dtype=values.dtype), values.shape).ravel()
    weights = weights / jnp.sum(weights)
    y, w, tau = jax.lax.stop_gradient((values, weights, temperature))
    lo = jnp.min(y) - 40.0 * tau
    hi = jnp.max(y) + 40.0 * tau

    def bisect(_, bounds):
        a, b = bounds
        mid = 0.5 * (a + b)
        below = _weighted_cdf(mid, y, w, tau) < level
        return jnp.where(below, mid, a), jnp.where(below, b, mid)

    a, b = jax.lax.fori_loop(0, iterations, bisect, (lo, hi))
    q_star = jax.lax.stop_gradient(0.5 * (a + b))
    slope = jax.lax.stop_gradient(jax.grad(_weighted_cdf)(q_star, y, w, tau))
    # Q* - (F(Q*; d) - level) / dF/dQ: the value Q*, the gradient -dF/dd / dF/dQ.
    return q_star - (_weighted_cdf(q_star, values, weights, temperature) - level) / slope


def weighted_quantile(values: np.ndarray, weights: np.ndarray, level: float) -> float:
    """The hard quantile of a weighted sample: the smallest y with F(y) >= level."""
    values = np.asarray(values, dtype=float).ravel()
    weights = np.broadcast_to(np.asarray(weights, dtype=float), values.shape).ravel()
    order = np.argsort(values, kind="stable")
    cum = np.cumsum(weights[order]) / np.sum(weights)
    return float(values[order][min(np.searchsorted(cum, level), len(values) - 1)])


def window_density(values: np.ndarray, weights: np.ndarray, centre: float,
                   tau: float) -> tuple[float, float]:
    """(largest, smallest) density of a weighted sample within BOUND_WINDOW tau of
    ``centre``, from a histogram of BIAS_BINS bins (per unit of the values)."""
    values = np.asarray(values, dtype=float).ravel()
    weights = np.broadcast_to(np.asarray(weights, dtype=float), values.shape).ravel()
    half = BOUND_WINDOW * tau
    edges = np.linspace(centre - half, centre + half, BIAS_BINS + 1)
    mass, _ = np.histogram(values, bins=edges, weights=weights / np.sum(weights))
    density = mass / np.diff(edges)
    return float(density.max()), float(density.min())


def bias_bound(f_max: float, tau: float) -> float:
    """The first-order bound of |P_tau - P|: 2 ln 2 tau f_max + 2 / (1 + e^10)."""
    return MEAN_ABS_LOGISTIC * tau * f_max + BOUND_TAIL
