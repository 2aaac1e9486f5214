"""Reading an image file as float64 grayscale for ``detect_disc``.

``load_image`` reads the first frame of a PNG/JPEG/TIFF/BMP file with Pillow, drops
the colour (luminance, or the red or green channel) and alpha, scales to [0, 1] and
refuses missing, unreadable, tiny and blank images with a one-line ``InputError``.
"""

from __future__ import annotations

import os
import stat
import warnings
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..schema import shown_text
from .detect import BLANK_RANGE, CHANNELS


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def load_image(path: str | os.PathLike, channel: str = "luminance") -> np.ndarray:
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
    try:
        st = p.stat()
    except FileNotFoundError:
        raise InputError(f"{shown_text(str(p))}: no such file") from None
    except OSError as exc:
        raise InputError(f"{shown_text(str(p))}: cannot be read ({exc.strerror})") from None
    if stat.S_ISDIR(st.st_mode):
        raise InputError(f"{p}: is a directory, not an image file")
    if not stat.S_ISREG(st.st_mode):
        raise InputError(f"{p}: is not a regular file (allowed: an image file)")
    if st.st_size == 0:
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
