"""Where the tip lands on the retina: the two tangent components of the miss.

The landing offset d = (landing point - target) of ``execute`` (docs/model.md section 9)
is a world-frame vector between two points of the true retina. Taken back into the
eye's body frame by the true tilt, ``R_w^T d``, it is projected on two unit vectors
tangent to the retina at the target:

* ``lateral_right_mm``: toward 3 o'clock, to the right on the fundus maps;
* ``lateral_up_mm``: toward 12 o'clock, up on the fundus maps.

Both are the body axes +Y and -X at the posterior pole, carried to the target along the
great circle from the pole (parallel transport): the directions a fundus map in the
azimuthal equidistant projection about the posterior pole shows as right and up, and a
basis that is smooth everywhere on the posterior retina (the meridian and clock
directions are not defined at the pole). The component along the normal, the chord's
sagitta, is of second order and left out; the signed depth of the miss is ``tip_gap_mm``
(docs/model.md section 9).

The 2x2 covariance of (lateral_right, lateral_up) is the landing-error ellipse. Monte
Carlo estimates it from samples (``landing_samples``); the linearisation is
J Sigma_x J^T with J = d components / d sources from ``jax.jacfwd`` at the sources'
expectations (``landing_jacobian``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..model import fastmath
from ..model.scene import perturbation_from_vector
from ..model.workflow import Scenario, simulate
from ..traced import cached
from .chunks import map_chunks

LANDING_COMPONENTS = ("lateral_right_mm", "lateral_up_mm")
# sqrt of the chi-square quantile with 2 degrees of freedom at 0.95: the radius factor of
# the 95 % ellipse of a 2D normal (the 1-sigma ellipse holds 39.3 %).
CHI2_2_95 = 2.447746830680816


def tangent_basis(polar_deg):
    """(right, up) unit vectors (..., 3) tangent to the sphere at the body directions of
    ``polar_deg`` (..., 2) = (theta, phi) [deg]: +Y and -X carried from the posterior pole
    (0, 0, -1) along the great circle (Rodrigues' rotation taking the pole to the point,
    written with w = pole x u and c = pole . u so that it is smooth at the pole)."""
    polar = jnp.asarray(polar_deg)
    theta, phi = jnp.radians(polar[..., 0]), jnp.radians(polar[..., 1])
    u = jnp.stack([-jnp.sin(theta) * jnp.cos(phi), jnp.sin(theta) * jnp.sin(phi),
                   jnp.cos(theta)], axis=-1)
    pole = jnp.array([0.0, 0.0, -1.0])
    w = jnp.cross(jnp.broadcast_to(pole, u.shape), u)
    c = -u[..., 2]

    def carried(v):
        v = jnp.broadcast_to(v, u.shape)
        wv = jnp.sum(w * v, axis=-1, keepdims=True)
        return c[..., None] * v + jnp.cross(w, v) + w * wv / (1.0 + c[..., None])

    return carried(jnp.array([0.0, 1.0, 0.0])), carried(jnp.array([-1.0, 0.0, 0.0]))


def untilt(alpha_rad, beta_rad, v):
    """R(alpha, beta)^T v = rotx(-alpha) roty(-beta) v: world -> body (section 2)."""
    ca, sa, cb, sb = jnp.cos(alpha_rad), jnp.sin(alpha_rad), jnp.cos(beta_rad), \
        jnp.sin(beta_rad)
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    x1, z1 = cb * x - sb * z, sb * x + cb * z  # roty(-beta)
    y2, z2 = ca * y + sa * z1, -sa * y + ca * z1  # rotx(-alpha)
    return jnp.stack([x1, y2, z2], axis=-1)


def landing_components(scenario: Scenario, trial, perturbation):
    """(T, 2): (lateral_right_mm, lateral_up_mm) of one trial (module docstring)."""
    plan = trial.plan
    alpha = jnp.radians(plan.alpha_deg + perturbation.eye_tilt_x_deg)
    beta = jnp.radians(plan.beta_deg + perturbation.eye_tilt_y_deg)
    body = untilt(alpha, beta, trial.outcome.landing_offset_mm)
    right, up = tangent_basis(scenario.targets_deg)
    return jnp.stack([jnp.sum(body * right, -1), jnp.sum(body * up, -1)], axis=-1)


def components_at(scenario: Scenario, x):
    """(T, 2) landing components for one perturbation vector x (S,)."""
    p = perturbation_from_vector(x)
    return landing_components(scenario, simulate(scenario, p), p)


def _samples(scenario, x):
    return jax.vmap(lambda v: components_at(scenario, v))(x)


def _jacobian(scenario, x0):
    with fastmath.native():  # one point: XLA's own trigonometry (fastmath)
        return jax.jacfwd(lambda v: components_at(scenario, v))(x0)


# Kept traced on disk (errorlab.traced): tracing the model again cost about a second of
# every run with analysis.landing.
_samples_jit = cached(_samples, "landing_samples")
_jacobian_jit = cached(_jacobian, "landing_jacobian", keep_results=True)
# on the host too (linear_covariance): one program, not 16 small ones op by op
_tangent_basis_jit = cached(tangent_basis, "tangent_basis", keep_results=True)


def landing_samples(scenario: Scenario, x, chunk: int = 16384) -> np.ndarray:
    """(n, T, 2) landing components for the perturbation vectors x (n, S)."""
    return map_chunks(lambda part: _samples_jit(scenario, jax.device_put(part)), x,
                      min(chunk, len(x)))


def landing_jacobian(scenario: Scenario, x0) -> np.ndarray:
    """(T, 2, S) d (lateral_right, lateral_up) / d sources at x0 [mm per source unit]."""
    return np.asarray(_jacobian_jit(scenario, jax.device_put(np.asarray(x0))))


def sample_covariance(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(mean (T, 2), covariance (T, 2, 2)) of samples c (n, T, 2), ddof = 1."""
    c = np.asarray(c, dtype=float)
    mean = c.mean(axis=0)
    d = c - mean
    return mean, np.einsum("nta,ntb->tab", d, d) / max(len(c) - 1, 1)


def ellipse_axes(cov) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(major SD, minor SD, angle of the major axis from 'right' toward 'up' [deg]) of
    2x2 covariances (..., 2, 2)."""
    cov = np.asarray(cov, dtype=float)
    lam, vec = np.linalg.eigh(cov)
    lam = np.clip(lam, 0.0, None)
    major = vec[..., :, 1]
    angle = np.degrees(np.arctan2(major[..., 1], major[..., 0]))
    angle = (angle + 90.0) % 180.0 - 90.0  # an axis, not a direction
    return np.sqrt(lam[..., 1]), np.sqrt(lam[..., 0]), angle


def _basis_np(target_deg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u, right, up) at one target direction, in NumPy (as ``tangent_basis``)."""
    th, ph = np.radians(np.asarray(target_deg, dtype=float))
    u = np.array([-np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])
    w = np.cross([0.0, 0.0, -1.0], u)
    c = -u[2]

    def carried(v):
        v = np.asarray(v, dtype=float)
        return c * v + np.cross(w, v) + w * np.dot(w, v) / (1.0 + c)

    return u, carried([0.0, 1.0, 0.0]), carried([-1.0, 0.0, 0.0])


def ellipse_polyline(target_deg, radius_mm: float, mean, cov, scale: float,
                     n: int = 41) -> list:
    """[[theta, phi], ...] of the ellipse {mean + scale L (cos t, sin t)} (L L^T = cov,
    in mm along right and up) laid on the sphere of ``radius_mm`` at the target and
    projected back to polar angles [deg]: how the fundus figures and map.html draw it."""
    u, right, up = _basis_np(target_deg)
    lam, vec = np.linalg.eigh(np.asarray(cov, dtype=float))
    half = vec * np.sqrt(np.clip(lam, 0.0, None))[None, :]
    t = np.linspace(0.0, 2.0 * np.pi, n)
    d = np.asarray(mean, dtype=float)[None, :] + scale * (
        np.cos(t)[:, None] * half[:, 0] + np.sin(t)[:, None] * half[:, 1])
    p = radius_mm * u[None, :] + d[:, :1] * right[None, :] + d[:, 1:] * up[None, :]
    theta = np.degrees(np.arctan2(np.hypot(p[:, 0], p[:, 1]), p[:, 2]))
    phi = np.degrees(np.arctan2(p[:, 1], -p[:, 0])) % 360.0
    return np.stack([theta, phi], axis=-1).round(5).tolist()


def covariance_of(sd_right, sd_up, corr) -> np.ndarray:
    """2x2 covariance from the SDs along right and up and their correlation."""
    c = float(corr) * float(sd_right) * float(sd_up)
    return np.array([[float(sd_right) ** 2, c], [c, float(sd_up) ** 2]])


LANDING_SAMPLES = 65536


def linear_covariance(lin, scenario: Scenario, alpha_deg: float, beta_deg: float
                      ) -> np.ndarray:
    """(T, 2, 2) first-order covariance of the landing components from a linearisation
    ``lin`` (``propagate.linear.LinearResult``: the world-frame landing offset's Jacobian)
    and the nominal tilt: J = B R0^T J_d. Exact to first order where the nominal landing
    offset is 0, as it is with the sources at zero mean (the tilt's own derivative then
    multiplies a zero offset)."""
    jd = lin.vector_jacobian[0]  # (T, 3, S), landing offset (propagate.linear.NORMS[0])
    a, b = np.radians(alpha_deg), np.radians(beta_deg)
    rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    body = np.einsum("ba,tbi->tai", ry @ rx, jd)  # R0^T J_d
    right, up = (np.asarray(v) for v in _tangent_basis_jit(scenario.targets_deg))
    j = np.stack([np.einsum("ta,tai->ti", right, body), np.einsum("ta,tai->ti", up, body)], 1)
    return np.einsum("tai,ij,tbj->tab", j, lin.source_covariance, j)
