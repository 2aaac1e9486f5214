"""Synthetic test images of known geometry: fundus photographs and front views of a
cornea, with noise, blur, vignetting, ellipticity, occlusion and texture."""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from ..errors import InputError


def _grid(size_px):
    if np.ndim(size_px) == 0:
        w = h = int(size_px)
    else:
        w, h = (int(v) for v in size_px)
    if w < 16 or h < 16:
        raise InputError(f"size_px = {size_px} is too small (at least 16 px a side)")
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    return xx, yy, w, h


def _ellipse_coverage(xx, yy, cx, cy, a, b, angle_deg):
    """Anti-aliased ellipse mask (area coverage from the signed distance) and rho."""
    th = math.radians(angle_deg)
    c, s = math.cos(th), math.sin(th)
    dx, dy = xx - cx, yy - cy
    u, v = c * dx + s * dy, -s * dx + c * dy
    rho = np.sqrt((u / a) ** 2 + (v / b) ** 2)
    grad = np.sqrt((u / a**2) ** 2 + (v / b**2) ** 2) / np.maximum(rho, 1e-12)
    dist = (rho - 1.0) / np.maximum(grad, 1e-12)
    return np.clip(0.5 - dist, 0.0, 1.0), rho, u, v


def _smooth_field(rng, shape, scale_px):
    """Zero-mean, unit-SD random field with correlation length ~scale_px."""
    h, w = shape
    k = max(1, int(scale_px / 4))
    small = rng.standard_normal((h // k + 3, w // k + 3))
    small = ndimage.gaussian_filter(small, 2.0, mode="wrap")
    big = ndimage.zoom(small, k, order=1)[:h, :w]
    big = big - big.mean()
    return big / max(float(big.std()), 1e-12)


def _finish(img, blur_px, noise_sd, rng):
    if blur_px > 0:
        img = ndimage.gaussian_filter(img, blur_px)
    if noise_sd > 0:
        img = img + rng.normal(0.0, noise_sd, img.shape)
    return np.clip(img, 0.0, 1.0)


def _check_knobs(radius_px, ellipticity, noise_sd, blur_px, vignetting, occlusion):
    if not radius_px > 2:
        raise InputError(f"radius_px = {radius_px} must be > 2")
    for nm, val, hi in (("ellipticity", ellipticity, 0.9), ("vignetting", vignetting, 1.0),
                        ("occlusion", occlusion, 0.9)):
        if not 0.0 <= val <= hi:
            raise InputError(f"{nm} = {val} is outside the allowed range [0, {hi}]")
    for nm, val in (("noise_sd", noise_sd), ("blur_px", blur_px)):
        if not val >= 0:
            raise InputError(f"{nm} = {val} must be >= 0")


def synthetic_fundus(size_px: int | tuple[int, int], centre_xy: tuple[float, float],
                     radius_px: float, *, ellipticity: float = 0.0, angle_deg: float = 0.0,
                     noise_sd: float = 0.0, blur_px: float = 0.0, vignetting: float = 0.0,
                     occlusion: float = 0.0, texture: bool = True,
                     seed: int = 0) -> np.ndarray:
    """A grayscale fundus photograph of known geometry, float64 in [0, 1].

    size_px : int (square) or (width, height).
    centre_xy, radius_px : disc centre (x, y) and semi-major axis a [px]; the semi-minor
        axis is b = a (1 - ellipticity), the major axis at ``angle_deg`` from +x toward
        +y. The true D_pixel is 2 sqrt(a b) (``detect_disc`` with "fundus").
    noise_sd : SD of additive Gaussian noise (clipped to [0, 1], as a sensor does).
    blur_px : SD of a Gaussian blur of the whole image (defocus, JPEG-like softness).
    vignetting : relative darkening at the rim, intensity * (1 - vignetting rho^2).
    occlusion : fraction of the disc's height hidden under a dark eyelid/eyelash
        shadow from the top edge (soft-edged).
    texture : background mottling, a ridge network of dark vessels, a bright optic
        disc and a darker macula at the centre.
    """
    _check_knobs(radius_px, ellipticity, noise_sd, blur_px, vignetting, occlusion)
    rng = np.random.default_rng(seed)
    xx, yy, w, h = _grid(size_px)
    cx, cy = (float(v) for v in centre_xy)
    a = float(radius_px)
    b = a * (1.0 - ellipticity)
    cov, rho, u, v = _ellipse_coverage(xx, yy, cx, cy, a, b, angle_deg)
    fund = np.full((h, w), 0.55)
    if texture:
        fund += 0.03 * _smooth_field(rng, (h, w), 0.08 * a)
        ridge = _smooth_field(rng, (h, w), 0.25 * a)
        width = 0.02 + 0.02 * (1.0 - np.clip(rho, 0, 1))
        fund *= 1.0 - 0.25 * np.exp(-((ridge / width) ** 2) / 2.0)
        side = 1.0 if rng.random() < 0.5 else -1.0
        od = np.hypot(xx - (cx + side * 0.35 * a), yy - cy) / (0.09 * a)
        fund += 0.35 * np.exp(-(od**2) / 2.0)
        mac = np.hypot(xx - cx, yy - cy) / (0.12 * a)
        fund -= 0.12 * np.exp(-(mac**2) / 2.0)
    fund *= 1.0 - vignetting * np.clip(rho, 0.0, 1.2) ** 2
    img = 0.02 + (np.clip(fund, 0.0, 1.0) - 0.02) * cov
    if occlusion > 0:
        half_h = math.sqrt((a * math.sin(math.radians(angle_deg))) ** 2
                           + (b * math.cos(math.radians(angle_deg))) ** 2)
        y_lid = cy - half_h + 2.0 * half_h * occlusion
        lid = np.clip((yy - y_lid) / max(2.0, 0.01 * a) + 0.5, 0.0, 1.0)
        img = 0.02 + (img - 0.02) * (0.03 + 0.97 * lid)
    return _finish(img, blur_px, noise_sd, rng)


def synthetic_cornea(size_px: int | tuple[int, int], centre_xy: tuple[float, float],
                     radius_px: float, *, ellipticity: float = 0.0, angle_deg: float = 0.0,
                     noise_sd: float = 0.0, blur_px: float = 0.0, vignetting: float = 0.0,
                     occlusion: float = 0.0, polarity: str = "dark",
                     pupil_fraction: float = 0.4, texture: bool = True,
                     seed: int = 0) -> np.ndarray:
    """A front view of an eye/phantom with a cornea (limbus) of known geometry.

    The cornea is an ellipse with semi-major axis ``radius_px`` (its true diameter, the
    D_pixel of ``detect_disc`` with "cornea"), semi-minor axis radius_px (1 -
    ellipticity) (foreshortening of a tilted view) and a concentric pupil.
    polarity : "dark" - a dark iris (0.35) and pupil (0.08) on a bright sclera (0.8);
        "bright" - a bright cornea (0.8) with a darker pupil (0.45) on a dark surround.
    texture : mottled, vein-streaked surround and radial iris streaks (SD ~0.04-0.06),
        so the edge detector works against texture as in a real photograph.
    vignetting : illumination falloff with the distance from the image centre.
    occlusion : fraction of the cornea's height covered from the top by an eyelid of
        surround-like intensity.
    Other knobs as in ``synthetic_fundus``.
    """
    _check_knobs(radius_px, ellipticity, noise_sd, blur_px, vignetting, occlusion)
    if polarity not in ("dark", "bright"):
        raise InputError(f"polarity = {polarity!r} is not allowed (allowed: dark, bright)")
    rng = np.random.default_rng(seed)
    xx, yy, w, h = _grid(size_px)
    cx, cy = (float(v) for v in centre_xy)
    a = float(radius_px)
    b = a * (1.0 - ellipticity)
    cov, rho, u, v = _ellipse_coverage(xx, yy, cx, cy, a, b, angle_deg)
    pa, pb = pupil_fraction * a, pupil_fraction * b
    pcov = _ellipse_coverage(xx, yy, cx, cy, pa, pb, angle_deg)[0]
    if polarity == "dark":
        sur, iris, pup, lid_level = 0.8, 0.35, 0.08, 0.7
    else:
        sur, iris, pup, lid_level = 0.22, 0.8, 0.45, 0.3
    surround = np.full((h, w), sur)
    cornea = np.full((h, w), iris)
    if texture:
        surround += 0.04 * _smooth_field(rng, (h, w), 0.05 * a)
        veins = _smooth_field(rng, (h, w), 0.3 * a)
        surround -= 0.12 * np.exp(-((veins / 0.03) ** 2) / 2.0)
        phi = np.arctan2(v, u)
        streak = np.zeros((h, w))
        for m in rng.integers(20, 90, size=6):
            streak += np.cos(m * phi + rng.uniform(0, 2 * np.pi))
        cornea += 0.06 * streak / np.sqrt(3.0) * (rho > pupil_fraction)
        cornea += 0.02 * _smooth_field(rng, (h, w), 0.05 * a)
    cornea = cornea * (1.0 - pcov) + pup * pcov
    img = surround * (1.0 - cov) + cornea * cov
    if occlusion > 0:
        half_h = math.sqrt((a * math.sin(math.radians(angle_deg))) ** 2
                           + (b * math.cos(math.radians(angle_deg))) ** 2)
        y_lid = cy - half_h + 2.0 * half_h * occlusion
        lid = np.clip((y_lid - yy) / max(2.0, 0.02 * a) + 0.5, 0.0, 1.0)
        skin = lid_level + (0.03 * _smooth_field(rng, (h, w), 0.05 * a) if texture else 0.0)
        img = img * (1.0 - lid) + skin * lid
    if vignetting > 0:
        r_img = np.hypot(xx - (w - 1) / 2, yy - (h - 1) / 2) / (0.5 * math.hypot(w, h))
        img = img * (1.0 - vignetting * r_img**2)
    return _finish(img, blur_px, noise_sd, rng)
