"""Function 1 front end: find the reference disc in an image and measure D_pixel.

The seed (section "Function1", Eq. (conversion)) converts pixels to millimetres with
k_pixel2mm = D_FoV / D_pixel, where D_pixel is the diameter of the image disc, found
"after removing the colour channel and denoising, utilizing the Ellipse Hough
Transform"; in its phantom experiment the reference is the cornea, to which "an ellipse
is manually fitted". This module does that step automatically and reports how well the
disc was found.

Method (``detect_disc``)
------------------------
1. **Downscale** by an integer factor (block mean, ``downscale_local_mean``) so the
   long side is at most ``COARSE_SIDE_PX`` px, and **denoise** with a Gaussian filter.
   A 2000 x 2000 px image is then handled like a 500 x 500 one.
2. **Coarse region** at low resolution. Fundus: a bright disc on a black surround, so
   a threshold 40 % of the way from the surround level to the disc level (robust to a
   dark, vignetted rim where Otsu's threshold would cut into the disc). Cornea: Otsu's
   threshold of the strongly smoothed image, both polarities (a darker iris/cornea on
   a bright sclera, or a brighter cornea on a dark surround); candidate regions must
   not touch the image border. Holes (pupil, optic disc, vessels) are filled. Regions
   below ``MIN_AREA_FRACTION`` of the image or less convex than ``MIN_SOLIDITY`` are
   not discs; two regions of comparable area (the second >= ``AMBIGUOUS_AREA_RATIO``
   of the first, not nested) make the image ambiguous.
3. **Coarse ellipse**: RANSAC (``skimage.measure.ransac``) with scikit-image's
   ``EllipseModel`` (Halir-Flusser direct least squares) on the region's contour,
   leaving out contour points on the image border (a disc cropped by the sensor) and
   points on an occluder (eyelid shadow, eyelash) as outliers.
4. **Edge refinement at full resolution**: along ``n_rays`` normals of the coarse
   ellipse, a tangentially averaged intensity profile is sampled, smoothed and
   differentiated, and the sub-pixel maximum of the gradient of the expected sign is
   the edge point (a 1-D Canny: gradient maximum along the normal). Rays without a
   clear edge (occluded or cropped parts) give no point. Two passes, the second with
   a narrow window around the first fit.
5. **Fine ellipse**: RANSAC ``EllipseModel`` on the edge points, then a geometric
   (orthogonal-distance) least-squares polish on the inliers (``scipy.optimize``),
   leaving out stray points (in 10-deg sectors with too few edge points to count as
   seen) and the sector at each end of a visible arc (where an occluder's own edge
   biases the points). A geometric circle fit on the same points replaces the
   ellipse unless the ellipse is significantly better (F test, p <
   ``ELLIPSE_TEST_P``, with the points' correlation allowed for): both the fundus
   field stop and the limbus are circles up to a small foreshortening, and on a
   partly hidden rim the two extra ellipse parameters are poorly determined.
   Standard errors of D_pixel and of the centre come from the fit's covariance.

Why not ``hough_ellipse``: it is O(N^2) or worse in the number of edge pixels and takes
minutes on a full-size image; even on a downscaled image it gives only pixel-level
parameters. RANSAC + direct least squares is robust to the same outliers (vessels,
texture, occluders, a cropped rim), gives sub-pixel parameters and runs in
milliseconds. Why not a full-image Canny for the cornea: on a textured surround it
returns thousands of texture edges that must then be told apart from the limbus; the
smoothed region finds *where* the limbus is and the gradient search along the normals
finds it *precisely*, touching only the pixels near it.

D_pixel (``DiscDetection.d_pixel``): for the **fundus** the disc is the image of the
camera's circular field stop, so any ellipticity is pixel aspect or fitting noise and
the equal-area diameter 2 sqrt(a b) is the single isotropic scale that the seed's
k_pixel2mm assumes. For the **cornea** a circle seen slightly off-axis is foreshortened
only across the tilt axis, so the major axis 2 a is the true diameter.

Quality limits (``InputError`` below them): inlier fraction >= ``MIN_INLIER_FRACTION``
(0.5) of the edge points; edge inliers in >= ``MIN_ARC_COVERAGE`` (0.4) of the 10-deg
sectors of the ellipse; standard error of D_pixel (from the covariance of the geometric
fit) <= ``MAX_D_SE_PCT`` (0.5 %) of D_pixel; axis ratio b / a >= ``MIN_AXIS_RATIO``
(0.5).

Pixel convention: (x, y) = (column, row), x right and y down; ``angle_deg`` is the
direction of the major axis from +x toward +y (clockwise on screen), in [0, 180).
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from pathlib import Path

import numpy as np
from scipy import ndimage, optimize, spatial, stats
from skimage import filters, measure, morphology, transform

from .errors import InputError

COARSE_SIDE_PX = 512
MIN_AREA_FRACTION = 0.01
MIN_SOLIDITY = 0.85
AMBIGUOUS_AREA_RATIO = 0.5
MIN_INLIER_FRACTION = 0.5
MIN_ARC_COVERAGE = 0.4
MIN_AXIS_RATIO = 0.5
MAX_D_SE_PCT = 0.5
ELLIPSE_TEST_P = 1e-3
BLANK_RANGE = 0.02
REFERENCES = ("fundus", "cornea")
CHANNELS = ("luminance", "red", "green")


@dataclasses.dataclass(frozen=True)
class DiscDetection:
    """The reference disc found in an image (pixels, x right / y down).

    centre_x_px, centre_y_px : ellipse centre.
    semi_major_px, semi_minor_px : semi-axes a >= b.
    angle_deg : direction of the major axis from +x toward +y, in [0, 180).
    d_pixel : the D_pixel to use in Eq. (conversion): 2 sqrt(a b) for the fundus,
        2 a for the cornea (module docstring).
    inlier_fraction : RANSAC inliers / edge points of the fine fit.
    residual_rms_px : RMS orthogonal distance of the inliers to the ellipse.
    n_edge_points : edge points found along the normals (rays with a clear edge).
    arc_coverage : fraction of the 36 10-deg sectors of the ellipse in which at least a
        quarter of the rays gave inlier edge points.
    d_pixel_se_px, centre_se_px : standard errors of D_pixel and of the centre from the
        covariance of the geometric fit (inflated for the overlap of neighbouring rays);
        they grow with noise and with the part of the rim that is hidden.
    reference : "fundus" or "cornea".
    model : "circle" (a = b, angle_deg = 0) or "ellipse", the fit chosen by the F test.
    """

    centre_x_px: float
    centre_y_px: float
    semi_major_px: float
    semi_minor_px: float
    angle_deg: float
    d_pixel: float
    inlier_fraction: float
    residual_rms_px: float
    n_edge_points: int
    arc_coverage: float
    d_pixel_se_px: float = float("nan")
    centre_se_px: float = float("nan")
    reference: str = "fundus"
    model: str = "ellipse"

    def quality(self) -> dict:
        """The fit-quality fields as a JSON-ready dict (NaN becomes None)."""
        q = {
            "reference": self.reference,
            "model": self.model,
            "semi_major_px": self.semi_major_px,
            "semi_minor_px": self.semi_minor_px,
            "angle_deg": self.angle_deg,
            "inlier_fraction": self.inlier_fraction,
            "residual_rms_px": self.residual_rms_px,
            "n_edge_points": self.n_edge_points,
            "arc_coverage": self.arc_coverage,
            "d_pixel_se_px": self.d_pixel_se_px,
            "centre_se_px": self.centre_se_px,
        }
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in q.items()}

    def fundus_image(self, fov_deg: float = 45.0):
        """The ``errorlab.model.eye.FundusImage`` of this disc for Function 1."""
        from .model.eye import FundusImage

        return FundusImage(d_pixel=float(self.d_pixel), fov_deg=float(fov_deg),
                           centre_x_px=float(self.centre_x_px),
                           centre_y_px=float(self.centre_y_px))


# --------------------------------------------------------------------------- loading


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def load_image(path, channel: str = "luminance") -> np.ndarray:
    """Read a PNG/JPEG/TIFF/BMP image (first frame) as float64 grayscale in [0, 1].

    channel : "luminance" (ITU-R BT.709 weights, the seed's "removing the colour
        channel"), "red" or "green". For colour fundus photographs "red" gives the
        strongest contrast between the (reddish) fundus and the black surround, which
        is what the disc detector needs; "green" has the best vessel contrast but a
        dim periphery. A grayscale file gives the same result for every choice.

    Raises ``InputError`` (one line naming the file) for a missing file, a file that is
    not a readable image, or a blank (near-constant) image.
    """
    if channel not in CHANNELS:
        raise InputError(f"channel = {channel!r} is not allowed (allowed: {', '.join(CHANNELS)})")
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file")
    if p.is_dir():
        raise InputError(f"{p}: is a directory, not an image file")
    if p.stat().st_size == 0:
        raise InputError(f"{p}: empty file, not an image")
    raw = _read_pixels(p)
    gray = _to_gray(raw, channel, p)
    if not np.all(np.isfinite(gray)):
        raise InputError(f"{p}: image contains NaN or infinite values")
    lo, hi = np.percentile(gray, [0.5, 99.5])
    if hi - lo < BLANK_RANGE:
        raise InputError(
            f"{p}: image is blank (near-constant intensity {float(np.median(gray)):.3g}, "
            f"99% range {hi - lo:.2g} < {BLANK_RANGE:g})"
        )
    return gray


def _read_pixels(p: Path) -> np.ndarray:
    """Pixels of the first frame via Pillow (PNG, JPEG, TIFF, BMP, GIF, WebP, ...)."""
    from PIL import Image, UnidentifiedImageError

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with Image.open(p) as im:
                im.load()
                if im.mode in ("P", "PA", "CMYK", "YCbCr", "LAB", "HSV"):
                    im = im.convert("RGBA" if "transparency" in im.info or im.mode == "PA"
                                    else "RGB")
                raw = np.array(im)
    except UnidentifiedImageError:
        raise InputError(f"{p}: not an image file (cannot identify the format; "
                         "PNG, JPEG, TIFF or BMP expected)") from None
    except Exception as exc:  # truncated or corrupt files, decoder errors
        raise InputError(f"{p}: cannot read the image ({type(exc).__name__}: "
                         f"{_one_line(exc)[:160]})") from None
    if raw.dtype == np.int32 or (raw.dtype.kind in "iu" and raw.dtype.itemsize > 2):
        top = float(raw.max())
        raw = raw.astype(float) / (65535.0 if top > 255 else 255.0)
    return raw


def _to_gray(raw: np.ndarray, channel: str, p: Path) -> np.ndarray:
    if raw.dtype == bool:
        a = raw.astype(float)
    elif np.issubdtype(raw.dtype, np.integer):
        a = raw.astype(float) / float(np.iinfo(raw.dtype).max)
    elif np.issubdtype(raw.dtype, np.floating):
        a = raw.astype(float)
        if a.size and np.nanmax(a) > 1.0:
            a = a / np.nanmax(a)
    else:
        raise InputError(f"{p}: unsupported pixel type {raw.dtype}")
    if a.ndim == 3 and a.shape[-1] in (2, 4):  # drop alpha
        a = a[..., :-1]
    if a.ndim == 3 and a.shape[-1] == 1:
        a = a[..., 0]
    if a.ndim == 2:
        gray = a
    elif a.ndim == 3 and a.shape[-1] == 3:
        if channel == "red":
            gray = a[..., 0]
        elif channel == "green":
            gray = a[..., 1]
        else:
            gray = a @ np.array([0.2126, 0.7152, 0.0722])
    else:
        raise InputError(
            f"{p}: image has shape {raw.shape}; expected one grayscale or colour frame"
        )
    if min(gray.shape) < 16:
        raise InputError(f"{p}: image is {gray.shape[1]} x {gray.shape[0]} px, too small")
    return np.clip(gray, 0.0, 1.0)


# ------------------------------------------------------------------ ellipse helpers


def _ellipse_distance(xy, xc, yc, a, b, theta):
    """Orthogonal distance of points to an ellipse (vectorised Newton on the foot point).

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
        return _ellipse_distance(np.asarray(data, float), xc, yc, a, b, self.theta)


def _params(model):
    xc, yc = (float(v) for v in model.center)
    a, b = (float(v) for v in model.axis_lengths)
    return np.array([xc, yc, abs(a), abs(b), float(model.theta)])


def _valid_model(model, *data) -> bool:
    a, b = (abs(float(v)) for v in model.axis_lengths)
    return bool(np.isfinite([a, b]).all() and min(a, b) > 2.0
                and min(a, b) >= 0.3 * max(a, b))


def _fit_ellipse(points, threshold, seed=0, max_trials=300):
    """RANSAC EllipseModel; returns (params [xc, yc, a, b, theta], inlier mask) or None."""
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


def _polish(points, params):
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
        return np.sign(rho - 1.0) * _ellipse_distance(points, xc, yc, a, b, th)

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


def _polish_circle(points, params):
    """Geometric circle fit; returns ellipse-style params (a = b, theta = 0) and cov."""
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


def _canonical(params):
    """(xc, yc, a >= b, angle in [0, pi)) from any EllipseModel parameters."""
    xc, yc, a, b, th = params
    if b > a:
        a, b, th = b, a, th + 0.5 * np.pi
    return xc, yc, a, b, float(np.mod(th, np.pi))


def _ellipse_points(params, t):
    xc, yc, a, b, th = params
    c, s = math.cos(th), math.sin(th)
    x = xc + a * c * np.cos(t) - b * s * np.sin(t)
    y = yc + a * s * np.cos(t) + b * c * np.sin(t)
    # outward normal: gradient of (u/a)^2 + (v/b)^2
    nu, nv = np.cos(t) / a, np.sin(t) / b
    nx, ny = c * nu - s * nv, s * nu + c * nv
    norm = np.hypot(nx, ny)
    return np.stack([x, y], -1), np.stack([nx / norm, ny / norm], -1)


def _ellipse_angle(points, params):
    """Parametric angle t in [0, 2 pi) of points relative to an ellipse."""
    xc, yc, a, b, th = params
    c, s = math.cos(th), math.sin(th)
    dx, dy = points[:, 0] - xc, points[:, 1] - yc
    u, v = c * dx + s * dy, -s * dx + c * dy
    return np.mod(np.arctan2(v / b, u / a), 2 * np.pi)


# ------------------------------------------------------------------ detection


def _prefix(name):
    return f"{name}: " if name else ""


def _hull_area(mask):
    """Area of the convex hull of a mask's pixels (squares), from its boundary pixels."""
    edge = mask & ~ndimage.binary_erosion(mask)
    pts = np.argwhere(edge).astype(float)
    if len(pts) < 3:
        return max(float(mask.sum()), 1.0)
    try:
        hull = spatial.ConvexHull(pts)
    except spatial.QhullError:
        return max(float(mask.sum()), 1.0)
    # hull of the pixel centres grown by half a pixel (perimeter / 2 + 1 for the corners)
    return float(hull.volume + 0.5 * hull.area + 1.0)


def _coarse_regions(small, reference):
    """Candidate disc masks at low resolution: list of (area, mask, polarity)."""
    h, w = small.shape
    side = min(h, w)
    cands = []
    if reference == "fundus":
        sm = filters.gaussian(small, sigma=max(1.0, side / 300), preserve_range=True)
        t = filters.threshold_otsu(sm)
        bg = float(np.median(sm[sm < t])) if np.any(sm < t) else float(sm.min())
        fg = float(np.median(sm[sm >= t]))
        masks = [(sm > bg + 0.4 * (fg - bg), +1)]
        border_ok = True
    else:
        sm = filters.gaussian(small, sigma=max(1.5, side / 120), preserve_range=True)
        t = filters.threshold_otsu(sm)
        masks = [(sm < t, -1), (sm >= t, +1)]
        border_ok = False
    min_area = MIN_AREA_FRACTION * h * w
    for mask, pol in masks:
        m = ndimage.binary_opening(mask, structure=morphology.disk(2))
        lab = measure.label(m)
        for r in measure.regionprops(lab):
            if r.area < min_area:
                continue
            r0, c0, r1, c1 = r.bbox
            if not border_ok and (r0 == 0 or c0 == 0 or r1 == h or c1 == w):
                continue
            filled = np.zeros((h, w), bool)
            filled[r0:r1, c0:c1] = ndimage.binary_fill_holes(r.image)
            area = int(filled.sum())
            solidity = area / _hull_area(filled[r0:r1, c0:c1])
            cands.append(dict(area=area, mask=filled, pol=pol, solidity=solidity,
                              centroid=(r.centroid[1], r.centroid[0])))
    return cands


def _coarse_fit(small, reference, name, f=1):
    cands = _coarse_regions(small, reference)
    compact = [c for c in cands if c["solidity"] >= MIN_SOLIDITY]
    if not compact:
        what = ("bright disc on a dark surround" if reference == "fundus"
                else "darker or brighter ellipse inside the surround")
        extra = ""
        if cands:
            best = max(cands, key=lambda c: c["area"])
            extra = f"; the largest region has solidity {best['solidity']:.2f} < {MIN_SOLIDITY}"
        raise InputError(f"{_prefix(name)}no disc found (looked for a {what}{extra})")
    compact.sort(key=lambda c: -c["area"])
    # drop candidates nested inside a larger one (pupil inside cornea, optic disc)
    kept = []
    for c in compact:
        cx, cy = c["centroid"]
        if any(k["mask"][int(round(cy)), int(round(cx))] for k in kept):
            continue
        kept.append(c)
    if len(kept) > 1 and kept[1]["area"] >= AMBIGUOUS_AREA_RATIO * kept[0]["area"]:
        n_comp = sum(c["area"] >= AMBIGUOUS_AREA_RATIO * kept[0]["area"] for c in kept)
        locs = ", ".join(f"({c['centroid'][0] * f + (f - 1) / 2:.0f}, "
                         f"{c['centroid'][1] * f + (f - 1) / 2:.0f})" for c in kept[:n_comp])
        raise InputError(
            f"{_prefix(name)}ambiguous: {n_comp} candidate discs of comparable size "
            f"(areas {kept[0]['area'] * f * f} and {kept[1]['area'] * f * f} px, centres "
            f"(x, y) {locs}); crop the image to one disc"
        )
    best = kept[0]
    contours = measure.find_contours(best["mask"].astype(float), 0.5)
    pts = np.concatenate([c[:, ::-1] for c in contours], axis=0)  # (x, y)
    h, w = small.shape
    on_border = ((pts[:, 0] < 1.5) | (pts[:, 1] < 1.5)
                 | (pts[:, 0] > w - 2.5) | (pts[:, 1] > h - 2.5))
    pts = pts[~on_border]
    fit = _fit_ellipse(pts, threshold=1.5, seed=0)
    if fit is None:
        raise InputError(f"{_prefix(name)}no disc found (the candidate region's outline is "
                         "not elliptical)")
    return fit[0], best["pol"]


def _edge_points(img, params, polarity, half_width, n_rays, sigma):
    """Sub-pixel gradient maxima along the normals of an ellipse (x, y points)."""
    h, w = img.shape
    t = np.linspace(0.0, 2 * np.pi, n_rays, endpoint=False)
    base, nrm = _ellipse_points(params, t)
    tan = np.stack([-nrm[:, 1], nrm[:, 0]], -1)
    step = 0.5
    s = np.arange(-half_width, half_width + step / 2, step)
    offs = np.arange(-3.0, 3.5, 1.0)
    # sample grid: rays x tangential offsets x positions along the normal
    px = (base[:, None, None, 0] + offs[None, :, None] * tan[:, None, None, 0]
          + s[None, None, :] * nrm[:, None, None, 0])
    py = (base[:, None, None, 1] + offs[None, :, None] * tan[:, None, None, 1]
          + s[None, None, :] * nrm[:, None, None, 1])
    inside = (px >= 0) & (px <= w - 1) & (py >= 0) & (py <= h - 1)
    vals = ndimage.map_coordinates(img, [py.ravel(), px.ravel()], order=1, mode="nearest")
    vals = vals.reshape(px.shape)
    prof = vals.mean(axis=1)
    ok_ray = inside.all(axis=(1, 2))
    sig = sigma / step
    grad = -polarity * ndimage.gaussian_filter1d(prof, sig, axis=1, order=1) / step
    k = np.argmax(grad, axis=1)
    idx = np.arange(n_rays)
    peak = grad[idx, k]
    interior = (k > 0) & (k < len(s) - 1)
    kk = np.clip(k, 1, len(s) - 2)
    g0, g1, g2 = grad[idx, kk - 1], grad[idx, kk], grad[idx, kk + 1]
    den = g0 - 2 * g1 + g2
    frac = np.where(np.abs(den) > 1e-12, 0.5 * (g0 - g2) / den, 0.0)
    frac = np.clip(frac, -0.5, 0.5)
    pos = s[kk] + frac * step
    # noise of the averaged profile from the spread across the tangential offsets,
    # carried through the derivative-of-Gaussian filter
    noise = 1.25 * float(np.median(vals.std(axis=1))) / math.sqrt(len(offs))
    delta = np.zeros(int(8 * sig) + 1)
    delta[len(delta) // 2] = 1.0
    gain = float(np.sqrt(np.sum(ndimage.gaussian_filter1d(delta, sig, order=1) ** 2))) / step
    # a clear edge: positive, not at the window end, above the noise and not weak next
    # to the other rays (occluded or cropped parts of the rim)
    good = ok_ray & interior & (peak > 4.0 * noise * gain)
    if np.any(good):
        good &= peak >= 0.35 * np.median(peak[good])
    pts = base + pos[:, None] * nrm
    return pts[good]


def detect_disc(gray, reference: str = "fundus", *, name: str | None = None,
                n_rays: int | None = None) -> DiscDetection:
    """Locate the reference disc (fundus image disc or cornea) and measure D_pixel.

    gray : 2-D float array in [0, 1] (``load_image``), x = column, y = row.
    reference : "fundus" (a bright disc on a black surround) or "cornea" (a darker or
        brighter ellipse - limbus - inside a textured surround).
    name : file name put in front of error messages.
    n_rays : normals sampled in the full-resolution refinement (default: one per
        ~3 px of rim, between 180 and 2048).

    Raises ``InputError`` (one line) when no disc is found, when several discs of
    comparable size are found, or when the fit is poor (module docstring).
    """
    if reference not in REFERENCES:
        raise InputError(f"reference = {reference!r} is not allowed "
                         f"(allowed: {', '.join(REFERENCES)})")
    img = np.asarray(gray, dtype=float)
    if img.ndim != 2 or min(img.shape) < 16:
        raise InputError(f"{_prefix(name)}expected a 2-D grayscale image of at least "
                         f"16 x 16 px, got shape {img.shape}")
    f = max(1, int(math.ceil(max(img.shape) / COARSE_SIDE_PX)))
    small = transform.downscale_local_mean(img, (f, f)) if f > 1 else img
    if f > 1:  # drop the zero-padded partial blocks
        small = small[: img.shape[0] // f, : img.shape[1] // f]
    lo, hi = np.percentile(small, [0.5, 99.5])
    if not np.isfinite([lo, hi]).all() or hi - lo < BLANK_RANGE:
        raise InputError(f"{_prefix(name)}image is blank (99% intensity range {hi - lo:.2g})")
    cp, polarity = _coarse_fit(small, reference, name, f)
    # low-res pixel i covers full-res pixels i f .. i f + f - 1
    params = np.array([cp[0] * f + (f - 1) / 2, cp[1] * f + (f - 1) / 2,
                       cp[2] * f, cp[3] * f, cp[4]])
    a_mean = 0.5 * (params[2] + params[3])
    if n_rays is None:
        n_rays = int(np.clip(2 * np.pi * a_mean / 3.0, 180, 2048))
    h, w = img.shape
    inl = None
    pts = np.empty((0, 2))
    # pass 1: wide window, a quarter of the rays; pass 2: narrow window, all rays
    passes = ((3.0 * f + 6.0, max(1.5, 0.6 * f), max(90, n_rays // 4), 1.5),
              (max(5.0, 1.5 * f), 1.0, n_rays, 1.0))
    for half_width, thr, rays, sigma in passes:
        pts = _edge_points(img, params, polarity, half_width, rays, sigma)
        if len(pts) >= 12:  # widen the inlier band to the points' own scatter
            r0 = _ellipse_distance(pts, *params)
            thr = max(thr, 3.0 * 1.4826 * float(np.median(np.abs(r0 - np.median(r0)))))
        fit = _fit_ellipse(pts, threshold=thr, seed=1)
        if fit is None:
            raise InputError(f"{_prefix(name)}fit quality too poor: only {len(pts)} edge "
                             "points found along the disc rim")
        params, inl = fit
    for _ in range(2):  # polish, re-select the inliers around the polished fit, polish
        params, cov = _polish(pts[inl], params)
        res = _ellipse_distance(pts, *params)
        inl = res < 1.0 + 2.5 * float(np.sqrt(np.mean(res[inl] ** 2)))
        if inl.sum() < 12:
            break
    # where the rim disappears (under an eyelid shadow, or at the sensor's edge) the
    # occluder's own edge pulls the last few edge points inward: leave out the sector
    # at each end of every visible arc from the final fit
    min_count = max(2.0, 0.25 * n_rays / 36)
    sec = np.floor(_ellipse_angle(pts, params) / (2 * np.pi / 36)).astype(int) % 36
    seen = np.bincount(sec[inl], minlength=36) >= min_count
    # (and points in sectors too sparse to count as seen are stray noise maxima)
    use = inl
    if seen.any() and not seen.all():
        arc_end = seen & ~(np.roll(seen, 1) & np.roll(seen, -1))
        trimmed = inl & seen[sec] & ~arc_end[sec]
        if trimmed.sum() >= 12:
            use = trimmed
            params, cov = _polish(pts[use], params)
    # neighbouring rays share pixels (7 px tangential averaging), so the points are not
    # independent: n_eff = n / infl^2 for the test and the standard errors
    spacing = 2 * np.pi * math.sqrt(0.5 * (params[2] ** 2 + params[3] ** 2)) / n_rays
    infl = math.sqrt(max(1.0, 7.0 / spacing))
    # circle unless the ellipse fits significantly better (F test at ELLIPSE_TEST_P):
    # both discs are circles up to a small foreshortening, and the two extra
    # parameters are poorly determined on a partly hidden rim
    circ, ccov = _polish_circle(pts[use], params)
    n_in = int(use.sum())
    rss_e = float(np.sum(_ellipse_distance(pts[use], *params) ** 2))
    rss_c = float(np.sum(_ellipse_distance(pts[use], *circ) ** 2))
    n_eff = n_in / infl**2
    is_ellipse = False
    if n_eff > 8 and rss_e > 0:
        f_stat = ((rss_c - rss_e) / 2.0) / (rss_e / (n_in - 5)) / infl**2
        is_ellipse = bool(stats.f.sf(f_stat, 2, n_eff - 5) < ELLIPSE_TEST_P)
    if not is_ellipse:
        params, cov = circ, ccov
    res = _ellipse_distance(pts, *params)
    inl = res < 1.0 + 2.5 * float(np.sqrt(np.mean(res[use] ** 2)))
    rms = float(np.sqrt(np.mean(res[inl] ** 2))) if np.any(inl) else float("nan")
    frac = float(np.mean(inl)) if len(inl) else 0.0
    # a sector counts as seen when it holds a quarter of the rays it would get on a
    # full rim, so that a few stray noise points do not make a short arc look complete
    sec = np.floor(_ellipse_angle(pts[inl], params) / (2 * np.pi / 36)).astype(int) % 36
    coverage = float(np.mean(np.bincount(sec, minlength=36) >= min_count))
    # standard errors, inflated for the correlation of neighbouring rays
    aa, bb = params[2], params[3]
    if reference == "fundus":
        grad = np.array([0.0, 0.0, math.sqrt(bb / aa), math.sqrt(aa / bb), 0.0])
    else:
        grad = np.array([0.0, 0.0, 2.0 * (aa >= bb), 2.0 * (bb > aa), 0.0])
    d_se = infl * float(np.sqrt(max(grad @ cov @ grad, 0.0)))
    c_se = infl * float(np.sqrt(max(cov[0, 0] + cov[1, 1], 0.0)))
    xc, yc, a, b, th = _canonical(params)
    d_pixel = 2.0 * math.sqrt(a * b) if reference == "fundus" else 2.0 * a
    where = f"{_prefix(name)}fit quality too poor"
    if frac < MIN_INLIER_FRACTION:
        raise InputError(f"{where}: inlier fraction {frac:.2f} < {MIN_INLIER_FRACTION} "
                         f"({len(pts)} edge points)")
    if coverage < MIN_ARC_COVERAGE:
        raise InputError(f"{where}: the rim is seen over only {coverage:.0%} of its "
                         f"circumference (< {MIN_ARC_COVERAGE:.0%})")
    if not d_se <= MAX_D_SE_PCT / 100.0 * d_pixel:
        raise InputError(f"{where}: D_pixel = {d_pixel:.1f} px is uncertain (standard error "
                         f"{d_se:.2g} px > {MAX_D_SE_PCT:g} %; {int(inl.sum())} inliers, rms "
                         f"{rms:.2g} px)")
    if b < MIN_AXIS_RATIO * a:
        raise InputError(f"{where}: axis ratio {b / a:.2f} < {MIN_AXIS_RATIO} is not a disc")
    if not (0 <= xc < w and 0 <= yc < h):
        raise InputError(f"{_prefix(name)}no disc found (fitted centre ({xc:.0f}, {yc:.0f}) "
                         "lies outside the image)")
    return DiscDetection(
        centre_x_px=float(xc), centre_y_px=float(yc), semi_major_px=float(a),
        semi_minor_px=float(b), angle_deg=float(np.degrees(th)) % 180.0,
        d_pixel=float(d_pixel), inlier_fraction=frac, residual_rms_px=rms,
        n_edge_points=int(len(pts)), arc_coverage=float(coverage), d_pixel_se_px=d_se,
        centre_se_px=c_se, reference=reference, model="ellipse" if is_ellipse else "circle",
    )


# ------------------------------------------------------------------ synthetic images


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


def synthetic_fundus(size_px, centre_xy, radius_px, *, ellipticity=0.0, angle_deg=0.0,
                     noise_sd=0.0, blur_px=0.0, vignetting=0.0, occlusion=0.0,
                     texture=True, seed=0) -> np.ndarray:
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


def synthetic_cornea(size_px, centre_xy, radius_px, *, ellipticity=0.0, angle_deg=0.0,
                     noise_sd=0.0, blur_px=0.0, vignetting=0.0, occlusion=0.0,
                     polarity="dark", pupil_fraction=0.4, texture=True, seed=0) -> np.ndarray:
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


# ------------------------------------------------------------------ characterisation


def characterise_d_pixel(noise_levels=(0.0, 0.02, 0.05, 0.1, 0.2), n_images: int = 20,
                         size_px: int = 1024, seed: int = 0, *, reference: str = "fundus",
                         blur_px: float = 1.5, vignetting: float = 0.3,
                         occlusion_max: float = 0.15):
    """D_pixel error statistics of ``detect_disc`` versus the image noise level.

    For each noise SD, ``n_images`` synthetic images (``synthetic_fundus`` or
    ``synthetic_cornea``) are made with a random centre (within 6 % of the image side
    of the middle), radius (0.36-0.46 of the side), ellipticity (0-2 %), axis angle,
    occlusion (0-``occlusion_max``) and texture, and fixed blur and vignetting. The
    error is detected minus true D_pixel.

    Returns a ``pandas.DataFrame``, one row per noise level: noise_sd, n_images,
    n_failed, d_pixel_mean_px (mean true D_pixel), err_mean_px, err_sd_px,
    err_mean_pct, err_sd_pct, err_max_abs_pct, centre_err_rms_px.
    """
    import pandas as pd

    rng = np.random.default_rng(seed)
    make = synthetic_fundus if reference == "fundus" else synthetic_cornea
    rows = []
    for noise in noise_levels:
        errs, pct, cerr, dtrue = [], [], [], []
        failed = 0
        for _ in range(n_images):
            cx = size_px / 2 + rng.uniform(-0.06, 0.06) * size_px
            cy = size_px / 2 + rng.uniform(-0.06, 0.06) * size_px
            rad_frac = 0.36 + 0.10 * rng.random() if reference == "fundus" else (
                0.22 + 0.08 * rng.random())
            rad = rad_frac * size_px
            ell = 0.02 * rng.random()
            ang = 180.0 * rng.random()
            occ = occlusion_max * rng.random()
            img = make(size_px, (cx, cy), rad, ellipticity=ell, angle_deg=ang,
                       noise_sd=float(noise), blur_px=blur_px, vignetting=vignetting,
                       occlusion=occ, seed=int(rng.integers(2**31)))
            true_d = 2 * rad * math.sqrt(1 - ell) if reference == "fundus" else 2 * rad
            try:
                det = detect_disc(img, reference)
            except InputError:
                failed += 1
                continue
            errs.append(det.d_pixel - true_d)
            pct.append(100.0 * (det.d_pixel - true_d) / true_d)
            cerr.append(math.hypot(det.centre_x_px - cx, det.centre_y_px - cy))
            dtrue.append(true_d)
        e, p, c = np.array(errs), np.array(pct), np.array(cerr)
        n_ok = len(e)
        rows.append(dict(
            noise_sd=float(noise), n_images=n_images, n_failed=failed,
            d_pixel_mean_px=float(np.mean(dtrue)) if n_ok else float("nan"),
            err_mean_px=float(e.mean()) if n_ok else float("nan"),
            err_sd_px=float(e.std(ddof=1)) if n_ok > 1 else float("nan"),
            err_mean_pct=float(p.mean()) if n_ok else float("nan"),
            err_sd_pct=float(p.std(ddof=1)) if n_ok > 1 else float("nan"),
            err_max_abs_pct=float(np.abs(p).max()) if n_ok else float("nan"),
            centre_err_rms_px=float(np.sqrt(np.mean(c**2))) if n_ok else float("nan"),
        ))
    return pd.DataFrame(rows)


def bench_locate(size_px: int = 2000, repeats: int = 3, reference: str = "fundus") -> dict:
    """Time ``detect_disc`` + ``locate_target`` on a synthetic image (median seconds).

    The image (noise 0.05, blur 1.5 px, vignetting 0.3, texture) is made once and not
    timed; ``detect_s`` and ``locate_s`` are the medians over ``repeats`` runs and
    ``seconds_per_image`` their sum.
    """
    import jax

    from .model.eye import EyeGeometry, locate_target

    make = synthetic_fundus if reference == "fundus" else synthetic_cornea
    rad = (0.44 if reference == "fundus" else 0.25) * size_px
    img = make(size_px, (0.52 * size_px, 0.49 * size_px), rad, noise_sd=0.05, blur_px=1.5,
               vignetting=0.3, seed=0)
    det_t, loc_t = [], []
    eye = EyeGeometry()
    for _ in range(max(1, int(repeats))):
        t0 = time.perf_counter()
        det = detect_disc(img, reference)
        t1 = time.perf_counter()
        target = (det.centre_x_px + 0.3 * rad, det.centre_y_px - 0.2 * rad)
        out = locate_target(np.array(target), det.fundus_image(45.0), eye)
        jax.block_until_ready(out)
        t2 = time.perf_counter()
        det_t.append(t1 - t0)
        loc_t.append(t2 - t1)
    detect_s = float(np.median(det_t))
    locate_s = float(np.median(loc_t))
    return {"size_px": int(size_px), "repeats": int(repeats), "reference": reference,
            "detect_s": detect_s, "locate_s": locate_s,
            "seconds_per_image": detect_s + locate_s, "seconds_median": detect_s + locate_s}


def _markdown(df) -> str:
    cols = list(df.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, row in df.iterrows():
        cells = [f"{v:.4g}" if isinstance(v, float) else str(v) for v in row]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    """``python -m errorlab.image``: print the D_pixel characterisation and the speed."""
    import argparse

    import jax

    jax.config.update("jax_enable_x64", True)
    p = argparse.ArgumentParser(prog="python -m errorlab.image", description=main.__doc__)
    p.add_argument("--noise", default="0,0.02,0.05,0.1,0.2",
                   help="comma-separated noise SDs (default 0,0.02,0.05,0.1,0.2)")
    p.add_argument("--n-images", type=int, default=40)
    p.add_argument("--size-px", type=int, default=1024)
    p.add_argument("--reference", choices=REFERENCES, default="fundus")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--bench-size-px", type=int, default=2000)
    args = p.parse_args(argv)
    noise = [float(v) for v in args.noise.split(",")]
    t0 = time.perf_counter()
    df = characterise_d_pixel(noise, n_images=args.n_images, size_px=args.size_px,
                              seed=args.seed, reference=args.reference)
    print(f"D_pixel characterisation ({args.reference}, {args.n_images} images of "
          f"{args.size_px} px per noise level, seed {args.seed}; "
          f"{time.perf_counter() - t0:.0f} s)\n")
    print(_markdown(df))
    b = bench_locate(args.bench_size_px, repeats=5, reference=args.reference)
    print(f"\nspeed: {b['size_px']} x {b['size_px']} px {args.reference} image: "
          f"detect {b['detect_s'] * 1e3:.0f} ms + locate {b['locate_s'] * 1e3:.1f} ms = "
          f"{b['seconds_per_image']:.3f} s per image (median of {b['repeats']})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
