"""How well ``detect_disc`` measures D_pixel (``characterise_d_pixel``), and how fast it
and ``locate_target`` run (``bench_locate``), on synthetic images."""

from __future__ import annotations

import math
import time
from collections.abc import Iterable
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError
from .detect import detect_disc
from .synthetic import synthetic_cornea, synthetic_fundus

if TYPE_CHECKING:
    import pandas as pd


def characterise_d_pixel(noise_levels: Iterable[float] = (0.0, 0.02, 0.05, 0.1, 0.2),
                         n_images: int = 20, size_px: int = 1024, seed: int = 0, *,
                         reference: str = "fundus", blur_px: float = 1.5,
                         vignetting: float = 0.3,
                         occlusion_max: float = 0.15) -> pd.DataFrame:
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

    from ..model.eye import EyeGeometry, locate_target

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


def markdown_table(df: pd.DataFrame) -> str:
    """A DataFrame as a Markdown table, floats to 4 significant digits (the
    characterisation printout)."""
    cols = list(df.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, row in df.iterrows():
        cells = [f"{v:.4g}" if isinstance(v, float) else str(v) for v in row]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
