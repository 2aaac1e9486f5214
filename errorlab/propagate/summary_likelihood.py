"""The likelihood of an experiment's reported mean and SD under the linearised model.

An experiment of ``trials`` repeats at each of T targets reports, per output, the mean
x̄ and the SD s (ddof 1) of its n = trials x T points (the seed's Sec. exfunction3-5,
exfunction1,3-5 and exphantomeye). With the workflow linearised at the study's
sources' expectations x0 (``propagate.linear``: outputs f0 and Jacobian J per target),
the point of trial i at target t is, for output k,

    y_itk = f0_tk + sum_j J_tkj (mu_j - x0_j) + sum_j J_tkj sd_j z_j(i, t),

with z_j a standard normal drawn once per session, per trial or per target (the
source's scope, docs/model.md section 11): the n points are jointly Gaussian with mean
m_k and covariance Sigma_k = sum_j sd_j^2 (a_jk a_jk^T * M_j), where a_jk holds
J_tkj at every point and M_j is the 0/1 mask of the point pairs that share z_j. J is
fixed, so the blocks a a^T * M are computed once and Sigma is their sd^2-weighted sum.

The likelihood of the reported pair, per output and experiment:

- x̄ = 1^T y / n ~ N(mean(m_k), 1^T Sigma_k 1 / n^2) (exact for the Gaussian linear
  model);
- q = (n - 1) s^2 = y^T C y (C the centring matrix) is a Gaussian quadratic form. It is
  approximated by a scaled chi-square, q / g ~ chi2(nu), matching its mean
  E q = tr(C Sigma) + m^T C m and variance Var q = 2 tr((C Sigma)^2) + 4 m^T C Sigma C m
  (Satterthwaite): g = Var q / (2 E q), nu = 2 (E q)^2 / Var q. For independent,
  identically distributed points (every source per target, the same J at every target)
  this is exactly the textbook (n - 1) s^2 / sigma^2 ~ chi2(n - 1), and
  x̄ ~ N(mu, sigma^2 / n) (tests/test_calibration.py checks both against scipy.stats).
  A session source shared by all points adds to Var x̄ but not to E q: sessions are
  why 16 points are not 16 independent ones.

x̄ and s^2 are treated as independent, and the outputs of one experiment as
independent of each other (they share sources, so this is an approximation that
overweights the data when one source drives several outputs). Everything is a pure
function of the source SDs and means (``sd``, ``mu``): differentiable, jit-able.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jax.scipy.special import gammaln
from jax.scipy.stats import norm

SCOPES = ("session", "trial", "target")


class LinearExperiment(NamedTuple):
    """An experiment's design over the linearised model, for the fitted outputs."""

    trials: int
    targets: int
    points_mean: np.ndarray  # (K, n): f0 at every point (trial-major, then target)
    jacobian: np.ndarray  # (K, n, F): J at every point
    active: np.ndarray  # (A,) the sources whose J is not zero at some point
    blocks: np.ndarray  # (A, K, n, n): a a^T * M of each active source, sd = 1
    x0: np.ndarray  # (F,) the linearisation point (the sources' expectations)


class StatisticMoments(NamedTuple):
    """Per output: the distribution of x̄ and of q = (n - 1) s^2."""

    mean: jnp.ndarray  # (K,) E x̄
    mean_var: jnp.ndarray  # (K,) Var x̄
    q_mean: jnp.ndarray  # (K,) E q
    q_var: jnp.ndarray  # (K,) Var q


def scope_mask(scope: str, trials: int, targets: int) -> np.ndarray:
    """(n, n) 1 where the points (trial i, target t) and (i', t') share a draw."""
    if scope not in SCOPES:
        raise ValueError(f"scope {scope!r} is not one of {SCOPES}")
    trial = np.repeat(np.arange(trials), targets)
    target = np.tile(np.arange(targets), trials)
    if scope == "session":
        return np.ones((trials * targets,) * 2)
    same_trial = trial[:, None] == trial[None, :]
    if scope == "trial":
        return same_trial.astype(float)
    return (same_trial & (target[:, None] == target[None, :])).astype(float)


def linear_experiment(f0: np.ndarray, jacobian: np.ndarray, scopes, trials: int,
                      x0: np.ndarray) -> LinearExperiment:
    """From the per-target linearisation (f0 (T, K), J (T, K, F)) and each source's
    scope (F names from SCOPES), the experiment's point design."""
    t = f0.shape[0]
    pm = np.tile(np.asarray(f0).T, (1, trials))  # (K, trials * T), trial-major
    jac = np.tile(np.moveaxis(np.asarray(jacobian), 0, 1), (1, trials, 1))  # (K, n, F)
    active = np.flatnonzero(np.any(jac != 0, axis=(0, 1)))
    blocks = np.stack([jac[:, :, f, None] * jac[:, None, :, f]
                       * scope_mask(scopes[f], trials, t) for f in active]) \
        if active.size else np.zeros((0,) + jac.shape[:2] + jac.shape[1:2])
    return LinearExperiment(trials, t, pm, jac, active, blocks, np.asarray(x0, dtype=float))


def point_moments(exp: LinearExperiment, sd, mu):
    """(m (K, n), Sigma (K, n, n)) of the experiment's points for source SDs ``sd``
    (F,) and means ``mu`` (F,)."""
    jac = jnp.asarray(exp.jacobian)
    m = jnp.asarray(exp.points_mean) + jac @ (jnp.asarray(mu) - exp.x0)
    var = jnp.asarray(sd)[exp.active] ** 2
    sigma = jnp.tensordot(var, jnp.asarray(exp.blocks), axes=1)  # (K, n, n)
    return m, sigma


def statistic_moments(m, sigma) -> StatisticMoments:
    """Moments of x̄ and q = (n - 1) s^2 of Gaussian points N(m, Sigma), per output."""
    n = m.shape[-1]
    c = jnp.eye(n) - jnp.full((n, n), 1.0 / n)
    cs = c @ sigma  # (K, n, n)
    cm = m @ c  # (K, n): C m (C symmetric)
    q_mean = jnp.einsum("kaa->k", cs) + jnp.sum(cm * m, -1)
    q_var = 2 * jnp.einsum("kab,kba->k", cs, cs) + 4 * jnp.einsum("ka,kab,kb->k", cm,
                                                                     sigma, cm)
    return StatisticMoments(m.mean(-1), sigma.sum((-1, -2)) / n**2, q_mean, q_var)


def chi2_logpdf(x, nu):
    """log density of chi2(nu) at x > 0 (nu real, > 0)."""
    return (nu / 2 - 1) * jnp.log(x) - x / 2 - (nu / 2) * jnp.log(2.0) - gammaln(nu / 2)


def summary_loglik(mom: StatisticMoments, measured_mean, measured_sd, n: int):
    """log p(x̄, s^2) per output: the Gaussian mean and the scaled-chi2 variance (module
    docstring); the density of s^2 (not of s)."""
    q = (n - 1) * jnp.asarray(measured_sd) ** 2
    tiny = 1e-300
    g = mom.q_var / jnp.maximum(2 * mom.q_mean, tiny)
    nu = 2 * mom.q_mean**2 / jnp.maximum(mom.q_var, tiny)
    g = jnp.maximum(g, tiny)
    log_q = chi2_logpdf(q / g, nu) - jnp.log(g) + jnp.log(n - 1.0)
    log_m = norm.logpdf(measured_mean, mom.mean, jnp.sqrt(jnp.maximum(mom.mean_var, tiny)))
    return log_m + log_q


def experiment_loglik(exp: LinearExperiment, sd, mu, measured_mean, measured_sd):
    """Sum over the outputs of ``summary_loglik`` for one experiment."""
    m, sigma = point_moments(exp, sd, mu)
    n = exp.trials * exp.targets
    return jnp.sum(summary_loglik(statistic_moments(m, sigma), measured_mean, measured_sd, n))
