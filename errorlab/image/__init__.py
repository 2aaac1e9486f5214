"""Function 1 front end: find the reference disc in an image and measure D_pixel.

Submodules:

- ``detect``: the disc detector, ``detect_disc`` and ``DiscDetection``, its quality
  limits and constants; its docstring describes the method.
- ``load``: ``load_image``, an image file as float64 grayscale in [0, 1].
- ``ellipse``: ellipse geometry and fitting (RANSAC ``EllipseModel``, orthogonal
  distances, geometric ellipse and circle fits) used by the detector.
- ``synthetic``: ``synthetic_fundus`` and ``synthetic_cornea``, test images of known
  geometry.
- ``characterise``: ``characterise_d_pixel`` (D_pixel errors versus image noise) and
  ``bench_locate`` (speed).

``python -m errorlab.image`` is ``errorlab characterise`` (``errorlab.cli.characterise``).
"""

from .characterise import bench_locate, characterise_d_pixel, markdown_table
from .detect import (
    AMBIGUOUS_AREA_RATIO,
    BLANK_RANGE,
    CHANNELS,
    COARSE_SIDE_PX,
    ELLIPSE_TEST_P,
    MAX_D_SE_PCT,
    MIN_ARC_COVERAGE,
    MIN_AREA_FRACTION,
    MIN_AXIS_RATIO,
    MIN_INLIER_FRACTION,
    MIN_SOLIDITY,
    REFERENCES,
    DiscDetection,
    detect_disc,
)
from .ellipse import ellipse_distance
from .load import load_image
from .synthetic import synthetic_cornea, synthetic_fundus

__all__ = [
    "AMBIGUOUS_AREA_RATIO", "BLANK_RANGE", "CHANNELS", "COARSE_SIDE_PX", "ELLIPSE_TEST_P",
    "MAX_D_SE_PCT", "MIN_ARC_COVERAGE", "MIN_AREA_FRACTION", "MIN_AXIS_RATIO",
    "MIN_INLIER_FRACTION", "MIN_SOLIDITY", "REFERENCES",
    "DiscDetection", "bench_locate", "characterise_d_pixel", "detect_disc",
    "ellipse_distance", "load_image", "markdown_table", "synthetic_cornea",
    "synthetic_fundus",
]
