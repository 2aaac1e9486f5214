"""Ellipse geometry and fitting for the disc detector.

Parameters are ``[xc, yc, a, b, theta]`` (centre, semi-axes, direction of the a axis
from +x toward +y) as in scikit-image's ``EllipseModel``. ``fit_ellipse`` is RANSAC
with ``EllipseModel`` (direct least squares) and vectorised residuals
(``ellipse_distance``); ``polish_ellipse`` and ``polish_circle`` are geometric
(orthogonal-distance) least-squares fits with their covariance.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from scipy import optimize
from skimage import measure


def ellipse_distance(xy: np.ndarray, xc: float, yc: float, a: float, b: float,
                     theta: float) -> np.ndarray:
    """Orthogonal distance of points to an ellipse (vectorised Newton on the foot point).

    xy : (n, 2) points (x, y); xc, yc, a, b, theta : the ellipse (module docstring).
    Returns the n unsigned distances [px].

    scikit-image's ``EllipseModel.residuals`` solves one ``leastsq`` per point in a
    Python loop (about 50 us a point); this gives the same distances in one pass.
    """
    c, s = math.cos(theta), math.sin(theta)
    dx = xy[:, 0] - xc
    dy = xy[:, 1] - yc
    u = np.abs(c * dx + s * dy)
    v = np.abs(-s * dx + c * dy)
    t0 = np.arctan2(a * v, b * u)
    t = t0.copy()
    e2 = a * a - b * b
    for _ in range(6):
        ct, st = np.cos(t), np.sin(t)
        g = e2 * st * ct - u * a * st + v * b * ct
        dg = e2 * (ct * ct - st * st) - u * a * ct - v * b * st
        dg = np.where(np.abs(dg) < 1e-12, -1e-12, dg)
        t = np.clip(t - g / dg, 0.0, 0.5 * np.pi)
    d0 = np.hypot(u - a * np.cos(t0), v - b * np.sin(t0))
    d1 = np.hypot(u - a * np.cos(t), v - b * np.sin(t))
    return np.minimum(d0, d1)


class _Ellipse(measure.EllipseModel):
    """``EllipseModel`` with vectorised residuals (for ``ransac``)."""

    @classmethod
    def from_estimate(cls, data):
        # degenerate samples can make EllipseModel fail with a TypeError (complex
        # eigenvector) instead of returning a failed estimation
        try:
            return super().from_estimate(data)
        except (TypeError, ValueError, ArithmeticError, np.linalg.LinAlgError):
            return None

    def residuals(self, data):
        xc, yc = self.center
        a, b = self.axis_lengths
        return ellipse_distance(np.asarray(data, float), xc, yc, a, b, self.theta)


def _params(model):
    xc, yc = (float(v) for v in model.center)
    a, b = (float(v) for v in model.axis_lengths)
    return np.array([xc, yc, abs(a), abs(b), float(model.theta)])


def _valid_model(model, *data) -> bool:
    a, b = (abs(float(v)) for v in model.axis_lengths)
    return bool(np.isfinite([a, b]).all() and min(a, b) > 2.0
                and min(a, b) >= 0.3 * max(a, b))


def fit_ellipse(points: np.ndarray, threshold: float, seed: int = 0,
                max_trials: int = 300) -> tuple[np.ndarray, np.ndarray] | None:
    """RANSAC EllipseModel; returns (params [xc, yc, a, b, theta], inlier mask) or None.

    points : (n, 2) points (x, y); threshold : inlier distance [px]; seed : RANSAC's
    random generator seed. None when there are fewer than 12 points or no valid
    ellipse (semi-axes > 2 px, axis ratio >= 0.3) is found.
    """
    if len(points) < 12:
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model, inliers = measure.ransac(
            points, _Ellipse, min_samples=5, residual_threshold=threshold,
            max_trials=max_trials, is_model_valid=_valid_model, rng=seed,
            stop_probability=0.999,
        )
    if model is None or inliers is None or not model:
        return None
    params = _params(model)
    if not np.all(np.isfinite(params)):
        return None
    return params, np.asarray(inliers, bool)


def polish_ellipse(points: np.ndarray,
                   params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Orthogonal-distance least squares of the ellipse on (inlier) points.

    Returns (params, cov): ``cov`` is the Gauss-Newton covariance s^2 (J^T J)^-1 of
    [xc, yc, a, b, theta] from the residual variance s^2 (NaN when singular).
    """
    def resid(p):
        xc, yc, a, b, th = p
        c, s = math.cos(th), math.sin(th)
        dx, dy = points[:, 0] - xc, points[:, 1] - yc
        u, v = c * dx + s * dy, -s * dx + c * dy
        rho = np.hypot(u / a, v / b)
        return np.sign(rho - 1.0) * ellipse_distance(points, xc, yc, a, b, th)

    res = optimize.least_squares(resid, params, method="lm", x_scale="jac", max_nfev=200)
    ok = res.success and np.all(np.isfinite(res.x))
    p = (res.x if ok else params).copy()
    p[2], p[3] = abs(p[2]), abs(p[3])
    cov = np.full((5, 5), np.nan)
    m = len(points)
    if ok and m > 5:
        s2 = float(np.sum(res.fun**2)) / (m - 5)
        try:
            cov = s2 * np.linalg.inv(res.jac.T @ res.jac)
        except np.linalg.LinAlgError:
            pass
    return p, cov


def polish_circle(points: np.ndarray,
                  params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Geometric circle fit; returns ellipse-style params (a = b, theta = 0) and cov.

    Starts from the centre of ``params`` and the radius sqrt(a b); ``cov`` is the 5 x 5
    covariance of [xc, yc, a, b, theta] with the radius's variance in both semi-axes
    (NaN when singular).
    """
    def resid(p):
        return np.hypot(points[:, 0] - p[0], points[:, 1] - p[1]) - p[2]

    p0 = np.array([params[0], params[1], math.sqrt(params[2] * params[3])])
    res = optimize.least_squares(resid, p0, method="lm", x_scale="jac", max_nfev=100)
    ok = res.success and np.all(np.isfinite(res.x))
    p = res.x if ok else p0
    cov5 = np.full((5, 5), np.nan)
    m = len(points)
    if ok and m > 3:
        s2 = float(np.sum(res.fun**2)) / (m - 3)
        try:
            cov = s2 * np.linalg.inv(res.jac.T @ res.jac)
        except np.linalg.LinAlgError:
            cov = np.full((3, 3), np.nan)
        # a = b = r: the radius enters both semi-axes
        emb = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, 1], [0, 0, 0]], float)
        cov5 = emb @ cov @ emb.T
    return np.array([p[0], p[1], abs(p[2]), abs(p[2]), 0.0]), cov5


def canonical_ellipse(params: np.ndarray) -> tuple[float, float, float, float, float]:
    """(xc, yc, a >= b, angle in [0, pi)) from any EllipseModel parameters."""
    xc, yc, a, b, th = params
    if b > a:
        a, b, th = b, a, th + 0.5 * np.pi
    return xc, yc, a, b, float(np.mod(th, np.pi))


def ellipse_points(params: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points (n, 2) at parametric angles ``t`` on an ellipse and their unit outward
    normals (n, 2)."""
    xc, yc, a, b, th = params
    c, s = math.cos(th), math.sin(th)
    x = xc + a * c * np.cos(t) - b * s * np.sin(t)
    y = yc + a * s * np.cos(t) + b * c * np.sin(t)
    # outward normal: gradient of (u/a)^2 + (v/b)^2
    nu, nv = np.cos(t) / a, np.sin(t) / b
    nx, ny = c * nu - s * nv, s * nu + c * nv
    norm = np.hypot(nx, ny)
    return np.stack([x, y], -1), np.stack([nx / norm, ny / norm], -1)


def ellipse_angle(points: np.ndarray, params: np.ndarray) -> np.ndarray:
    """Parametric angle t in [0, 2 pi) of points relative to an ellipse."""
    xc, yc, a, b, th = params
    c, s = math.cos(th), math.sin(th)
    dx, dy = points[:, 0] - xc, points[:, 1] - yc
    u, v = c * dx + s * dy, -s * dx + c * dy
    return np.mod(np.arctan2(v / b, u / a), 2 * np.pi)
