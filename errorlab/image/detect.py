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
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
from scipy import ndimage, spatial, stats
from skimage import filters, measure, morphology, transform

from ..errors import InputError
from .ellipse import (
    canonical_ellipse,
    ellipse_angle,
    ellipse_distance,
    ellipse_points,
    fit_ellipse,
    polish_circle,
    polish_ellipse,
)

if TYPE_CHECKING:
    from ..model.eye import FundusImage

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

    def fundus_image(self, fov_deg: float = 45.0) -> FundusImage:
        """The ``errorlab.model.eye.FundusImage`` of this disc for Function 1."""
        from ..model.eye import FundusImage

        return FundusImage(d_pixel=float(self.d_pixel), fov_deg=float(fov_deg),
                           centre_x_px=float(self.centre_x_px),
                           centre_y_px=float(self.centre_y_px))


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
    fit = fit_ellipse(pts, threshold=1.5, seed=0)
    if fit is None:
        raise InputError(f"{_prefix(name)}no disc found (the candidate region's outline is "
                         "not elliptical)")
    return fit[0], best["pol"]


def _edge_points(img, params, polarity, half_width, n_rays, sigma):
    """Sub-pixel gradient maxima along the normals of an ellipse (x, y points)."""
    h, w = img.shape
    t = np.linspace(0.0, 2 * np.pi, n_rays, endpoint=False)
    base, nrm = ellipse_points(params, t)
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


def detect_disc(gray: npt.ArrayLike, reference: str = "fundus", *, name: str | None = None,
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
    img, small, f = _prepare(gray, reference, name)
    cp, polarity = _coarse_fit(small, reference, name, f)
    # low-res pixel i covers full-res pixels i f .. i f + f - 1
    params = np.array([cp[0] * f + (f - 1) / 2, cp[1] * f + (f - 1) / 2,
                       cp[2] * f, cp[3] * f, cp[4]])
    a_mean = 0.5 * (params[2] + params[3])
    if n_rays is None:
        n_rays = int(np.clip(2 * np.pi * a_mean / 3.0, 180, 2048))
    pts, params, inl = _edge_fit(img, params, polarity, f, n_rays, name)
    params, cov, inl = _polish_inliers(pts, params, inl)
    # a sector counts as seen when it holds a quarter of the rays it would get on a
    # full rim, so that a few stray noise points do not make a short arc look complete
    min_count = max(2.0, 0.25 * n_rays / 36)
    use, params, cov = _trim_arc_ends(pts, params, cov, inl, min_count)
    infl = _ray_overlap_inflation(params, n_rays)
    params, cov, is_ellipse = _circle_or_ellipse(pts[use], params, cov, infl)
    inl, rms, frac, coverage = _final_inliers(pts, use, params, min_count)
    d_se, c_se = _standard_errors(params, cov, infl, reference)
    xc, yc, a, b, th = canonical_ellipse(params)
    d_pixel = 2.0 * math.sqrt(a * b) if reference == "fundus" else 2.0 * a
    det = DiscDetection(
        centre_x_px=float(xc), centre_y_px=float(yc), semi_major_px=float(a),
        semi_minor_px=float(b), angle_deg=float(np.degrees(th)) % 180.0,
        d_pixel=float(d_pixel), inlier_fraction=frac, residual_rms_px=rms,
        n_edge_points=int(len(pts)), arc_coverage=float(coverage), d_pixel_se_px=d_se,
        centre_se_px=c_se, reference=reference, model="ellipse" if is_ellipse else "circle",
    )
    _check_quality(det, int(inl.sum()), img.shape, name)
    return det


def _prepare(gray, reference, name):
    """Check the input; (image, image downscaled to <= COARSE_SIDE_PX a side, factor)."""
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
    return img, small, f


def _edge_fit(img, params, polarity, f, n_rays, name):
    """Edge points along the normals of the coarse ellipse and a RANSAC fit to them, in
    two passes; (points, params, inlier mask) of the second."""
    inl = None
    pts = np.empty((0, 2))
    # pass 1: wide window, a quarter of the rays; pass 2: narrow window, all rays
    passes = ((3.0 * f + 6.0, max(1.5, 0.6 * f), max(90, n_rays // 4), 1.5),
              (max(5.0, 1.5 * f), 1.0, n_rays, 1.0))
    for half_width, thr, rays, sigma in passes:
        pts = _edge_points(img, params, polarity, half_width, rays, sigma)
        if len(pts) >= 12:  # widen the inlier band to the points' own scatter
            r0 = ellipse_distance(pts, *params)
            thr = max(thr, 3.0 * 1.4826 * float(np.median(np.abs(r0 - np.median(r0)))))
        fit = fit_ellipse(pts, threshold=thr, seed=1)
        if fit is None:
            raise InputError(f"{_prefix(name)}fit quality too poor: only {len(pts)} edge "
                             "points found along the disc rim")
        params, inl = fit
    return pts, params, inl


def _polish_inliers(pts, params, inl):
    """Polish, re-select the inliers around the polished fit, polish; (params, cov,
    inlier mask)."""
    for _ in range(2):
        params, cov = polish_ellipse(pts[inl], params)
        res = ellipse_distance(pts, *params)
        inl = res < 1.0 + 2.5 * float(np.sqrt(np.mean(res[inl] ** 2)))
        if inl.sum() < 12:
            break
    return params, cov, inl


def _sectors(pts, params):
    """The 10-deg sector (0-35) of the ellipse that each point lies in."""
    return np.floor(ellipse_angle(pts, params) / (2 * np.pi / 36)).astype(int) % 36


def _trim_arc_ends(pts, params, cov, inl, min_count):
    """The points to fit (mask) without the sector at each end of a visible arc, and the
    fit to them; (mask, params, cov).

    Where the rim disappears (under an eyelid shadow, or at the sensor's edge) the
    occluder's own edge pulls the last few edge points inward; points in sectors too
    sparse to count as seen (fewer than ``min_count`` inliers) are stray noise maxima.
    """
    sec = _sectors(pts, params)
    seen = np.bincount(sec[inl], minlength=36) >= min_count
    use = inl
    if seen.any() and not seen.all():
        arc_end = seen & ~(np.roll(seen, 1) & np.roll(seen, -1))
        trimmed = inl & seen[sec] & ~arc_end[sec]
        if trimmed.sum() >= 12:
            use = trimmed
            params, cov = polish_ellipse(pts[use], params)
    return use, params, cov


def _ray_overlap_inflation(params, n_rays):
    """Neighbouring rays share pixels (7 px tangential averaging), so the points are not
    independent: n_eff = n / infl^2 for the F test and the standard errors."""
    spacing = 2 * np.pi * math.sqrt(0.5 * (params[2] ** 2 + params[3] ** 2)) / n_rays
    return math.sqrt(max(1.0, 7.0 / spacing))


def _circle_or_ellipse(points, params, cov, infl):
    """A circle unless the ellipse fits significantly better (F test at
    ELLIPSE_TEST_P); (params, cov, is_ellipse).

    Both discs are circles up to a small foreshortening, and the two extra parameters
    are poorly determined on a partly hidden rim.
    """
    circ, ccov = polish_circle(points, params)
    n_in = len(points)
    rss_e = float(np.sum(ellipse_distance(points, *params) ** 2))
    rss_c = float(np.sum(ellipse_distance(points, *circ) ** 2))
    n_eff = n_in / infl**2
    is_ellipse = False
    if n_eff > 8 and rss_e > 0:
        f_stat = ((rss_c - rss_e) / 2.0) / (rss_e / (n_in - 5)) / infl**2
        is_ellipse = bool(stats.f.sf(f_stat, 2, n_eff - 5) < ELLIPSE_TEST_P)
    if not is_ellipse:
        params, cov = circ, ccov
    return params, cov, is_ellipse


def _final_inliers(pts, use, params, min_count):
    """Inliers of the final fit among all edge points; (mask, rms, fraction, fraction of
    the 36 sectors seen)."""
    res = ellipse_distance(pts, *params)
    inl = res < 1.0 + 2.5 * float(np.sqrt(np.mean(res[use] ** 2)))
    rms = float(np.sqrt(np.mean(res[inl] ** 2))) if np.any(inl) else float("nan")
    frac = float(np.mean(inl)) if len(inl) else 0.0
    sec = _sectors(pts[inl], params)
    coverage = float(np.mean(np.bincount(sec, minlength=36) >= min_count))
    return inl, rms, frac, coverage


def _standard_errors(params, cov, infl, reference):
    """Standard errors of D_pixel and of the centre, inflated for the correlation of
    neighbouring rays."""
    aa, bb = params[2], params[3]
    if reference == "fundus":
        grad = np.array([0.0, 0.0, math.sqrt(bb / aa), math.sqrt(aa / bb), 0.0])
    else:
        grad = np.array([0.0, 0.0, 2.0 * (aa >= bb), 2.0 * (bb > aa), 0.0])
    d_se = infl * float(np.sqrt(max(grad @ cov @ grad, 0.0)))
    c_se = infl * float(np.sqrt(max(cov[0, 0] + cov[1, 1], 0.0)))
    return d_se, c_se


def _check_quality(det, n_inliers, shape, name):
    """``InputError`` when the fit is below the quality limits (module docstring)."""
    h, w = shape
    frac, coverage, d_pixel = det.inlier_fraction, det.arc_coverage, det.d_pixel
    a, b, xc, yc = det.semi_major_px, det.semi_minor_px, det.centre_x_px, det.centre_y_px
    where = f"{_prefix(name)}fit quality too poor"
    if frac < MIN_INLIER_FRACTION:
        raise InputError(f"{where}: inlier fraction {frac:.2f} < {MIN_INLIER_FRACTION} "
                         f"({det.n_edge_points} edge points)")
    if coverage < MIN_ARC_COVERAGE:
        raise InputError(f"{where}: the rim is seen over only {coverage:.0%} of its "
                         f"circumference (< {MIN_ARC_COVERAGE:.0%})")
    if not det.d_pixel_se_px <= MAX_D_SE_PCT / 100.0 * d_pixel:
        raise InputError(f"{where}: D_pixel = {d_pixel:.1f} px is uncertain (standard error "
                         f"{det.d_pixel_se_px:.2g} px > {MAX_D_SE_PCT:g} %; {n_inliers} "
                         f"inliers, rms {det.residual_rms_px:.2g} px)")
    if b < MIN_AXIS_RATIO * a:
        raise InputError(f"{where}: axis ratio {b / a:.2f} < {MIN_AXIS_RATIO} is not a disc")
    if not (0 <= xc < w and 0 <= yc < h):
        raise InputError(f"{_prefix(name)}no disc found (fitted centre ({xc:.0f}, {yc:.0f}) "
                         "lies outside the image)")
