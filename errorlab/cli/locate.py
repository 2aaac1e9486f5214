"""``errorlab locate``: Function 1 on an image file - click pixel to 3D retinal target.

    errorlab locate IMAGE --target X,Y [--fov-deg 45] [--reference fundus|cornea]
                    [--reference-mm D] [--channel auto|luminance|red|green]
                    [--no-kappa] [--json]

The reference disc (the fundus image disc, or the cornea in a front view of an eye or
phantom as in the seed's experiment) is found by ``errorlab.image.detect_disc``; its
centre is taken as the fovea and its diameter as D_pixel in
k_pixel2mm = 2 r sin(fov / 2) / D_pixel (seed Eq. (conversion)). ``--reference-mm D``
gives the reference's true diameter instead of an angle of view (the cornea's, e.g.
11.7 mm): then fov = 2 arcsin(D / 2r), so that k_pixel2mm = D / D_pixel.

Bad input (file, target, options) is reported as one line on stderr, exit status 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from ..errors import InputError
from . import decimal


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``locate`` subcommand to an argparse ``subparsers`` object."""
    p = subparsers.add_parser(
        "locate",
        help="find the image disc and turn a clicked pixel into a 3D retinal target",
        description=(
            "Function 1 of the planner on an image file: detect the reference disc "
            "(fundus image disc or cornea), take its centre as the fovea and its "
            "diameter as D_pixel, and convert the target pixel (x = column to the "
            "right, y = row downward) into polar angles and a 3D point in the eye frame."
        ),
    )
    p.add_argument("image", metavar="IMAGE", help="PNG/JPEG/TIFF image file")
    p.add_argument("--target", required=True, metavar="X,Y",
                   help="target pixel, x (column) and y (row) separated by a comma")
    p.add_argument("--fov-deg", type=decimal, default=45.0,
                   help="angle of view of the image disc [deg] (default 45)")
    p.add_argument("--reference", choices=("fundus", "cornea"), default="fundus",
                   help="what the disc is: the fundus image disc (default) or the cornea")
    p.add_argument("--reference-mm", type=decimal, default=None, metavar="D",
                   help="true diameter of the reference [mm]; replaces --fov-deg by "
                        "2 arcsin(D / 2r)")
    p.add_argument("--channel", choices=("auto", "luminance", "red", "green"),
                   default="auto",
                   help="colour to grayscale: auto = red for fundus, luminance for cornea")
    p.add_argument("--no-kappa", action="store_true",
                   help="do not compensate the angle kappa (fovea off the optical axis)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)
    return p


def parse_target(text: str) -> tuple[float, float]:
    """'X,Y' -> (x, y) floats; ``InputError`` for anything else."""
    parts = str(text).replace(" ", "").split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        x, y = float(parts[0]), float(parts[1])
    except ValueError:
        raise InputError(f"--target {text!r} is not allowed (expected X,Y, two numbers "
                         "separated by a comma, e.g. --target 512.5,480)") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise InputError(f"--target {text!r} is not allowed (X and Y must be finite)")
    return x, y


def locate(args: argparse.Namespace) -> dict:
    """Do the work of ``run`` and return the result dict (raises ``InputError``)."""
    import numpy as np

    from .. import enable_x64
    from ..image.detect import detect_disc
    from ..image.load import load_image
    from ..model.eye import EyeGeometry, locate_target, pixel_scale_mm

    enable_x64()
    x, y = parse_target(args.target)
    eye = EyeGeometry()
    fov = float(args.fov_deg)
    if args.reference_mm is not None:
        d_ref = float(args.reference_mm)
        if not (0.0 < d_ref < 2.0 * eye.radius_mm):
            raise InputError(f"--reference-mm {d_ref:g} is outside the allowed range "
                             f"(0, {2 * eye.radius_mm:g}) mm (the eye's diameter)")
        fov = math.degrees(2.0 * math.asin(d_ref / (2.0 * eye.radius_mm)))
    if not (0.0 < fov < 180.0):
        raise InputError(f"--fov-deg {fov:g} is outside the allowed range (0, 180) deg")
    channel = args.channel
    if channel == "auto":
        channel = "red" if args.reference == "fundus" else "luminance"
    gray = load_image(args.image, channel=channel)
    h, w = gray.shape
    if not (0.0 <= x <= w - 1 and 0.0 <= y <= h - 1):
        raise InputError(f"--target {x:g},{y:g} lies outside the image "
                         f"({args.image}: {w} x {h} px, x in [0, {w - 1}], y in [0, {h - 1}])")
    det = detect_disc(gray, args.reference, name=str(args.image))
    image = det.fundus_image(fov)
    try:
        theta, phi, point = locate_target(np.array([x, y], dtype=float), image, eye,
                                          compensate_kappa=not args.no_kappa)
    except ValueError as exc:
        raise InputError(f"--target {x:g},{y:g}: {' '.join(str(exc).split())} "
                         f"(detected in {args.image})") from None
    k = float(pixel_scale_mm(image, eye.radius_mm))
    return {
        "image": str(args.image),
        "reference": args.reference,
        "target_px": [x, y],
        "fov_deg": fov,
        "compensate_kappa": not args.no_kappa,
        "d_pixel": float(det.d_pixel),
        "k_pixel2mm": k,
        "theta_deg": float(theta),
        "phi_deg": float(phi),
        "point_mm": [float(v) for v in np.asarray(point)],
        "centre_x_px": float(det.centre_x_px),
        "centre_y_px": float(det.centre_y_px),
        "quality": det.quality(),
    }


def _table(res: dict) -> str:
    q = res["quality"]
    p = res["point_mm"]
    rows = [
        ("image", res["image"]),
        ("reference", f"{res['reference']} (fov {res['fov_deg']:.4g} deg)"),
        ("target (x, y)", f"{res['target_px'][0]:g}, {res['target_px'][1]:g} px"),
        ("disc centre (x, y)", f"{res['centre_x_px']:.2f}, {res['centre_y_px']:.2f} px"),
        ("D_pixel", f"{res['d_pixel']:.2f} px"),
        ("k_pixel2mm", f"{res['k_pixel2mm']:.6f} mm/px"),
        ("theta", f"{res['theta_deg']:.3f} deg"),
        ("phi", f"{res['phi_deg']:.3f} deg"),
        ("point (X, Y, Z)", f"{p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f} mm"),
        ("kappa compensated", "yes" if res["compensate_kappa"] else "no"),
        ("disc fit", f"a {q['semi_major_px']:.2f} px, b {q['semi_minor_px']:.2f} px, "
                     f"angle {q['angle_deg']:.1f} deg"),
        ("fit quality", f"inliers {q['inlier_fraction']:.0%} of {q['n_edge_points']} edge "
                        f"points, rms {q['residual_rms_px']:.2f} px, "
                        f"rim seen {q['arc_coverage']:.0%}"),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def bench_locate(size_px: int = 2000, repeats: int = 3) -> dict:
    """Seconds to locate the disc and a target in a ``size_px`` square fundus image.

    ``seconds_median`` is the median over ``repeats`` of ``detect_disc`` +
    ``locate_target`` (synthetic image, not timed; see ``errorlab.image.bench_locate``).
    """
    from .. import enable_x64
    from ..image.characterise import bench_locate as bench_image

    enable_x64()
    return bench_image(size_px=size_px, repeats=repeats, reference="fundus")


def run(args: argparse.Namespace) -> int:
    """Run ``errorlab locate``; 0 on success, 2 (one line on stderr) for bad input."""
    try:
        res = locate(args)
    except InputError as exc:
        print(f"errorlab locate: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(res))
    else:
        print(_table(res))
    return 0
