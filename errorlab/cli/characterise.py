"""``errorlab characterise``: D_pixel characterisation of the disc detector on synthetic
images, and its speed (also ``python -m errorlab.image``).

    errorlab characterise [--noise 0,0.02,0.05,0.1,0.2] [--n-images 40] [--size-px 1024]
                          [--reference fundus|cornea] [--seed 0] [--bench-size-px 2000]

Prints the table of ``errorlab.image.characterise_d_pixel`` (Markdown) and the median
time of ``errorlab.image.bench_locate`` over 5 runs. Bad input is one ``InputError``
(one line on stderr, exit status 2), found before any work.
"""

from __future__ import annotations

import argparse
import math
import time

from ..errors import InputError
from . import check_count, integer

HELP = "D_pixel characterisation of the disc detector on synthetic images, and its speed"
MIN_SIZE_PX = 16  # the smallest synthetic image
MAX_SIZE_PX = 10_000
MAX_N_IMAGES = 100_000


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``characterise`` subcommand to an argparse ``subparsers`` object."""
    p = subparsers.add_parser(
        "characterise", help=HELP,
        description="Print the D_pixel characterisation and the speed: D_pixel errors of "
                    "the disc detector on synthetic images at each noise level, then the "
                    "time to detect the disc and locate a target in one image.")
    p.add_argument("--noise", default="0,0.02,0.05,0.1,0.2",
                   help="comma-separated noise SDs (default 0,0.02,0.05,0.1,0.2)")
    p.add_argument("--n-images", type=integer, default=40,
                   help="synthetic images per noise level (default 40)")
    p.add_argument("--size-px", type=integer, default=1024,
                   help="side of the square synthetic images [px] (default 1024)")
    p.add_argument("--reference", choices=("fundus", "cornea"), default="fundus",
                   help="fundus image disc (default) or cornea")
    p.add_argument("--seed", type=integer, default=0, help="random seed (default 0)")
    p.add_argument("--bench-size-px", type=integer, default=2000,
                   help="side of the image timed for the speed [px] (default 2000)")
    p.set_defaults(func=run)
    return p


def parse_noise(text: str) -> list[float]:
    """'0,0.05,0.1' -> [0.0, 0.05, 0.1]; ``InputError`` unless every item is a finite
    number >= 0."""
    try:
        noise = [float(v) for v in str(text).split(",")]
    except ValueError:
        noise = None
    if noise is None or not all(math.isfinite(v) and v >= 0.0 for v in noise):
        raise InputError(f"--noise {text!r} is not allowed (allowed: comma-separated noise "
                         "SDs, finite numbers >= 0, e.g. --noise 0,0.05,0.1)")
    return noise


def check_args(args: argparse.Namespace) -> list[float]:
    """Validate the arguments (``InputError`` for the first bad one); the noise SDs."""
    noise = parse_noise(args.noise)
    check_count("--n-images", args.n_images, 1, MAX_N_IMAGES)
    check_count("--size-px", args.size_px, MIN_SIZE_PX, MAX_SIZE_PX)
    check_count("--bench-size-px", args.bench_size_px, MIN_SIZE_PX, MAX_SIZE_PX)
    if args.seed < 0:
        raise InputError(f"--seed = {args.seed} is not allowed (allowed: an integer >= 0)")
    return noise


def run(args: argparse.Namespace) -> int:
    """Run ``errorlab characterise``: print the table and the speed; 0."""
    noise = check_args(args)
    from ..image.characterise import bench_locate, characterise_d_pixel, markdown_table

    t0 = time.perf_counter()
    df = characterise_d_pixel(noise, n_images=args.n_images, size_px=args.size_px,
                              seed=args.seed, reference=args.reference)
    print(f"D_pixel characterisation ({args.reference}, {args.n_images} images of "
          f"{args.size_px} px per noise level, seed {args.seed}; "
          f"{time.perf_counter() - t0:.0f} s)\n")
    print(markdown_table(df))
    b = bench_locate(args.bench_size_px, repeats=5, reference=args.reference)
    print(f"\nspeed: {b['size_px']} x {b['size_px']} px {args.reference} image: "
          f"detect {b['detect_s'] * 1e3:.0f} ms + locate {b['locate_s'] * 1e3:.1f} ms = "
          f"{b['seconds_per_image']:.3f} s per image (median of {b['repeats']})")
    return 0
