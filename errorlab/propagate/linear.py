"""Linearised (first-order) propagation by automatic differentiation.

At the linearisation point x0 (every source at its expectation) the sensitivity matrix
J = d outputs / d sources comes from ``jax.jacfwd`` in physical units (deg/deg,
deg/mm, mm/deg, ...). With Sigma_x = D C D (D the sources' SDs, C their correlation)
the first-order covariance of the outputs is

    Sigma_y = J Sigma_x J^T,

and, for independent sources, the contribution of source i to the SD of output k is
|J_ki| sigma_i (the tornado chart plots it).

Where linearisation fails, which the tests demonstrate: the argmin trocar selection
is piecewise constant (a trocar switch is invisible to J); clipped limits (tilt,
theta_ini) have zero derivative where they bind; large errors are nonlinear; and the
tip error is a norm, |d|, of the landing offset d (landing point minus target), which
has no derivative at d = 0 (the same holds for the visible-centre error). For these
errorlab linearises the vector d instead: Sigma_d = J_d Sigma_x J_d^T, and the
first-order error is the norm of a Gaussian vector N(d0, Sigma_d) (``norm_moments``).
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import heap
from ..model import fastmath
from ..model.scene import PERTURBATION_FIELDS, perturbation_from_vector
from ..model.workflow import simulate
from ..outputs import index
from ..traced import cached
from .problem import Problem, trial_arrays

# Outputs that are norms of a vector: linearised through the vector (module docstring).
NORMS = ("tip_error_mm", "visible_centre_error_mm")


class LinearResult(NamedTuple):
    """F = len(PERTURBATION_FIELDS) sources, T targets, K outputs."""

    names: tuple  # every registry source, the columns of the Jacobians
    x0: np.ndarray  # (F,) linearisation point
    source_sd: np.ndarray  # (F,) SDs (0 for fixed sources)
    mean: np.ndarray  # (T, K) outputs at x0
    jacobian: np.ndarray  # (T, K, F) d output / d source, physical units
    covariance: np.ndarray  # (T, K, K) J Sigma_x J^T
    sd: np.ndarray  # (T, K) first-order SD (norm outputs: from their vector)
    contribution_sd: np.ndarray  # (T, K, F) |J| sigma (norm outputs: |J_d[:, i]| sigma_i)
    first_order_mean: np.ndarray  # (T, K) = mean, except norm outputs: E|d| under N(d0, S_d)
    vector_jacobian: np.ndarray  # (2, T, 3, F) d vector / d source for NORMS
    vector_nominal: np.ndarray  # (2, T, 3) the vectors at x0
    source_covariance: np.ndarray  # (F, F) Sigma_x


def source_covariance(problem: Problem) -> tuple[np.ndarray, np.ndarray]:
    """(sd, Sigma_x) over all F = len(PERTURBATION_FIELDS) sources: D C D with the
    problem's correlation."""
    sd = np.array([problem.distributions[n].sd_equivalent if n in problem.distributions else 0.0
                   for n in PERTURBATION_FIELDS])
    corr = np.eye(len(PERTURBATION_FIELDS))
    if problem.correlation is not None:
        idx = [PERTURBATION_FIELDS.index(n) for n in problem.correlation.names]
        corr[np.ix_(idx, idx)] = np.asarray(problem.correlation.matrix, dtype=float)
    return sd, sd[:, None] * corr * sd[None, :]


def _outputs_and_vectors(scenario, nominal_index, x):
    trial = simulate(scenario, perturbation_from_vector(x))
    outs, _ = trial_arrays(trial, nominal_index)
    o = trial.outcome
    vis = jnp.broadcast_to(o.visible_offset_mm, o.landing_offset_mm.shape)
    return outs, jnp.stack([o.landing_offset_mm, vis], axis=1)  # (T, 2, 3)


def _value_and_jacobian(scenario, nominal_index, x):
    """f(x) and its Jacobian from one forward-mode pass (jacfwd's pushforward with the
    primal kept), so the model is traced once; shared by every problem of the same
    scenario structure (one compilation). One point, so traced with XLA's own sin, cos
    and atan2 (``fastmath.native``): a third fewer instructions, the same values to
    rounding (tested to 1e-12)."""
    with fastmath.native():
        return _pushforward_columns(scenario, nominal_index, x)


def _pushforward_columns(scenario, nominal_index, x):
    def f(v):
        return _outputs_and_vectors(scenario, nominal_index, v)

    def pushforward(t):
        return jax.jvp(f, (x,), (t,))

    value, columns = jax.vmap(pushforward, out_axes=(None, -1))(jnp.eye(x.shape[0],
                                                                         dtype=x.dtype))
    return value, columns


_value_and_jacobian = cached(_value_and_jacobian, "value_and_jacobian", keep_results=True)


# norm_moments' points: 2^16 standard normals in 3D, a scrambled Sobol' set (seed 0) made
# by ``make_gauss3`` with scipy 1.17.1 and shipped as data, so that every run uses the
# same points whatever scipy is installed (its scrambling may change between versions),
# and none imports scipy.stats for them (0.57-0.62 s and 57 MB of RSS, imported alone
# after numpy and JAX on the 2-core machine; tests/test_linear_points.py checks the file
# against make_gauss3 bit for bit).
GAUSS3_FILE = Path(__file__).with_name("gauss3_sobol_2e16.npy")


def make_gauss3(n_log2: int = 16) -> np.ndarray:
    """2^n_log2 standard normal points in 3D: the scrambled Sobol' set of seed 0
    (``sobol.sobol_engine``, scipy.stats.qmc) through the normal ppf, its points
    clipped to [1e-15, 1 - 1e-15]. ``GAUSS3_FILE`` holds n_log2 = 16."""
    from scipy.stats import norm

    from .sobol import sobol_engine

    u = sobol_engine(3, True, 0).random_base2(n_log2)
    return norm.ppf(np.clip(u, 1e-15, 1 - 1e-15))


def _gauss3() -> np.ndarray:
    """The shipped points (``GAUSS3_FILE``), (2^16, 3) float64."""
    return np.load(GAUSS3_FILE, allow_pickle=False)


_G3 = None


def norm_moments(d0: np.ndarray, cov: np.ndarray):
    """Mean and SD of |d| for d ~ N(d0, cov) in 3D (d0 (..., 3), cov (..., 3, 3)).

    E|d|^2 = |d0|^2 + tr(cov) exactly; E|d| by a fixed scrambled-Sobol' sample of 2^16
    standard normal points (|d| is not smooth at 0, which defeats Gauss-Hermite
    quadrature; the QMC error is ~1e-4 relative, checked against sampling in the tests).
    """
    global _G3
    if _G3 is None:
        _G3 = _gauss3()
    lam, vec = np.linalg.eigh(cov)
    a = vec * np.sqrt(np.clip(lam, 0.0, None))[..., None, :]
    # (..., n, 3) points a @ g + d0: a matrix product, twelve times faster than the
    # equivalent einsum, which NumPy does not hand to BLAS
    pts = d0[..., None, :] + _G3 @ np.swapaxes(a, -1, -2)
    mean = np.linalg.norm(pts, axis=-1).mean(axis=-1)
    second = np.sum(d0**2, -1) + np.clip(lam, 0.0, None).sum(-1)
    return mean, np.sqrt(np.clip(second - mean**2, 0.0, None))


def done() -> None:
    """No more linearisations in this computation: the Jacobian's program is dropped
    where that is allowed (``heap.done_with``)."""
    heap.done_with(_value_and_jacobian)


def linearise_ahead(problem: Problem) -> None:
    """Make ``linearise``'s program (the Jacobian at one point) ready in the background
    while the caller computes something else (``traced``: the same numbers)."""
    _value_and_jacobian.ahead(*_nominal_arguments(problem))


def _nominal_arguments(problem: Problem) -> tuple:
    """The Jacobian program's arguments, put on the device as they are (``jnp.asarray``
    and ``jnp.int32`` would each lower and look up a small program first)."""
    return (problem.scenario, jax.device_put(np.int32(problem.nominal_trocar)),
            jax.device_put(np.asarray(problem.nominal_vector())))


def linearise(problem: Problem) -> LinearResult:
    """First-order propagation of the problem's sources (see module docstring)."""
    (mean, vec0), (jac, jac_v) = _value_and_jacobian(*_nominal_arguments(problem))
    mean, vec0 = np.array(mean), np.asarray(vec0)
    jac, jac_v = np.array(jac), np.asarray(jac_v)  # (T, K, F), (T, 2, 3, F)
    sd, cov_x = source_covariance(problem)
    first_mean = mean.copy()
    contribution = np.abs(jac) * sd[None, None, :]
    norm_sd = {}
    for j, name in enumerate(NORMS):
        k = index(name)
        jv = jac_v[:, j]  # (T, 3, F)
        first_mean[:, k], norm_sd[k] = norm_moments(
            vec0[:, j], np.einsum("tai,ij,tbj->tab", jv, cov_x, jv))
        # The norm's own row of J is undefined at d = 0: use the vector's component along
        # its nominal direction where d0 != 0 and 0 otherwise, so J stays finite.
        norm0 = np.linalg.norm(vec0[:, j], axis=-1, keepdims=True)
        unit = np.where(norm0 > 1e-12, vec0[:, j] / np.maximum(norm0, 1e-300), 0.0)
        jac[:, k, :] = np.einsum("ta,tai->ti", unit, jv)
        contribution[:, k, :] = np.linalg.norm(jv, axis=1) * sd[None, :]
    cov = np.einsum("tki,ij,tlj->tkl", jac, cov_x, jac)
    out_sd = np.sqrt(np.clip(np.einsum("tkk->tk", cov), 0.0, None))
    for k, v in norm_sd.items():
        out_sd[:, k] = v
    return LinearResult(
        names=PERTURBATION_FIELDS, x0=np.asarray(problem.nominal_vector()), source_sd=sd, mean=mean,
        jacobian=jac, covariance=cov, sd=out_sd, contribution_sd=contribution,
        first_order_mean=first_mean,
        vector_jacobian=np.moveaxis(jac_v, 1, 0), vector_nominal=np.moveaxis(vec0, 1, 0),
        source_covariance=cov_x,
    )
