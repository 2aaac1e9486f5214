"""Function 1: from a click on the fundus image to a 3D retinal target.

Frames and conventions (docs/model.md, section "Frames"):

* Eye frame: origin at the eye centre, +Z toward the microscope (anterior pole at
  (0, 0, r)), posterior pole at (0, 0, -r). +Y points to 3 o'clock and +X to
  6 o'clock as seen from the microscope, so that the robot of the seed (which stands
  at 3 or 9 o'clock and tilts about X, Eqs. (RCMandFOV1), (reverserotate)) lies on
  the Y axis exactly as the seed's equations assume.
* Image: pixel (x, y) with x to the right (columns) and y downward (rows), as
  numpy/scikit-image/matplotlib show images. With the image centre (c_x, c_y) and
  the scale k = k_pixel2mm, the eye-frame offsets are X = k (y - c_y) (down) and
  Y = k (x - c_x) (right); the seed's (x, y) in Eq. (polarcoordinate) are these
  (X, Y), i.e. matrix (row, column) offsets.
* Polar coordinates of a retinal point: theta from the anterior pole (180 deg is the
  posterior pole) and phi, the clock angle: 0 at 12 o'clock (-X), 90 deg at 3 o'clock
  (+Y), clockwise as seen from the microscope. With image axes x right and v = -y up
  this is the seed's phi = arctan(x / v) (Eq. (polarcoordinate)) made quadrant-safe,
  phi = atan2(Y, -X). The point is
  p = r (-sin(theta) cos(phi), sin(theta) sin(phi), cos(theta)).
  This convention reproduces the seed's gamma = -4.19 deg and 5.90 mm for the target
  (150, 140) deg (docs/model.md, "Calibration").

Angles are degrees at the public interface and radians inside (``*_rad``).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..types import ArrayLike, Pixels, Scalar, Vec3
from . import fastmath
from .checks import check_interval, check_positive, is_concrete
from .fastmath import sincos
from .pytree import pytree_dataclass
from .rotations import rotx

RADIUS_MM = 12.1
KAPPA_DEG = 5.0
NODAL_MM = 16.4


@pytree_dataclass
class EyeGeometry:
    """The eye as the planner models it (seed Function 1 constants).

    radius_mm : eyeball radius r (seed Eq. (conversion): 12.1 mm).
    kappa_deg : angle kappa between the visual and the optical axis (5 deg). Its sign
        gives the side of the fovea: +kappa puts the fovea on the +Y (3 o'clock) side,
        the seed's rotx(+kappa2) in Eq. (foveaconpensate3).
    nodal_mm : distance of the nodal point from the posterior pole, l_nodal (16.4 mm).
    """

    radius_mm: float = RADIUS_MM
    kappa_deg: float = KAPPA_DEG
    nodal_mm: float = NODAL_MM


@pytree_dataclass
class FundusImage:
    """The diagnostic image: its disc diameter in pixels, angle of view and centre.

    d_pixel : diameter of the image disc, D_pixel [px] (seed Eq. (conversion)).
    fov_deg : angle of view psi_view [deg], seen from the eye centre as the seed assumes.
    centre_x_px, centre_y_px : the disc centre [px], which the seed takes as the fovea.
    """

    d_pixel: float
    fov_deg: float = 45.0
    centre_x_px: float = 0.0
    centre_y_px: float = 0.0


def fovea_angle_rad(kappa_rad: ArrayLike, nodal_mm: ArrayLike, radius_mm: ArrayLike) -> Scalar:
    """kappa2, the fovea's angle from the optical axis (seed Eqs. (foveaconpensate1-2)).

    In the meridian section with the posterior pole at x = +r and the nodal point at
    x = -(l_nodal - r), the visual axis y = tan(kappa) (x + l_nodal - r) meets the
    circle x^2 + y^2 = r^2 on the posterior side at
    x = (-t^2 d + sqrt(r^2 (1 + t^2) - t^2 d^2)) / (1 + t^2), with t = tan(kappa) and
    d = l_nodal - r; then kappa2 = arcsin(y / r). The sign of kappa carries over.
    """
    t = jnp.tan(kappa_rad)
    d = nodal_mm - radius_mm
    x = (-(t**2) * d + jnp.sqrt(radius_mm**2 * (1.0 + t**2) - t**2 * d**2)) / (1.0 + t**2)
    y = t * (x + d)
    return fastmath.asin(y / radius_mm)


def fovea_angle_deg(kappa_deg: ArrayLike = KAPPA_DEG, nodal_mm: ArrayLike = NODAL_MM,
                    radius_mm: ArrayLike = RADIUS_MM) -> Scalar:
    """kappa2 in degrees; 6.77 deg for the seed's constants (Eq. (foveaconpensate2))."""
    check_interval("kappa_deg", kappa_deg, -45.0, 45.0, unit="deg")
    check_positive("radius_mm", radius_mm, unit="mm")
    return jnp.degrees(fovea_angle_rad(jnp.radians(kappa_deg), nodal_mm, radius_mm))


def pixel_scale_mm(image: FundusImage, radius_mm: ArrayLike) -> Scalar:
    """k_pixel2mm = D_FoV / D_pixel with D_FoV = 2 r sin(psi_view / 2), seed Eq. (conversion)."""
    d_fov = 2.0 * radius_mm * jnp.sin(jnp.radians(image.fov_deg) / 2.0)
    return d_fov / image.d_pixel


def polar_to_point(theta_rad: ArrayLike, phi_rad: ArrayLike, radius_mm: ArrayLike) -> Vec3:
    """Retinal point of polar (theta, phi) [rad], theta from the anterior pole."""
    theta = sincos(theta_rad)
    phi = sincos(phi_rad)
    return radius_mm * jnp.stack([-theta.sin * phi.cos, theta.sin * phi.sin, theta.cos], axis=-1)


def point_to_polar(point: Vec3) -> tuple[Scalar, Scalar]:
    """(theta, phi) [rad] of a point; phi = atan2(Y, -X), the quadrant-safe seed phi."""
    x, y, z = point[..., 0], point[..., 1], point[..., 2]
    rho = jnp.hypot(x, y)
    theta_rad = fastmath.atan2(rho, z)
    phi_rad = jnp.mod(fastmath.atan2(y, -x), 2.0 * jnp.pi)
    return theta_rad, phi_rad


def _kappa2_rad(eye: EyeGeometry, compensate: bool) -> Scalar:
    if not compensate:
        return jnp.zeros_like(jnp.asarray(eye.kappa_deg, dtype=float))
    return fovea_angle_rad(jnp.radians(eye.kappa_deg), eye.nodal_mm, eye.radius_mm)


def pixel_to_point(pixel_xy: Pixels, image: FundusImage, eye: EyeGeometry,
                   compensate_kappa: bool = True) -> Vec3:
    """Function 1: image pixel (x, y) -> 3D retinal target in the eye frame [mm].

    Seed Eqs. (conversion), (polarcoordinate), (foveaconpensate1-3): the eye-frame
    offsets (X, Y) = k (y - c_y, x - c_x) lie at l = |(X, Y)| from the axis through the
    fovea, the orthographic projection of the retina, so the point in the fovea frame
    is (X, Y, -sqrt(r^2 - l^2)) (theta_seed = arcsin(l / r) from the posterior pole);
    rotx(kappa2) then moves it from the fovea-centred frame to the eye frame.
    Pure and transformable; ``locate_target`` is the checked public entry point.
    """
    pixel_xy = jnp.asarray(pixel_xy)
    k = pixel_scale_mm(image, eye.radius_mm)
    big_x = k * (pixel_xy[..., 1] - image.centre_y_px)
    big_y = k * (pixel_xy[..., 0] - image.centre_x_px)
    z = -jnp.sqrt(jnp.maximum(eye.radius_mm**2 - big_x**2 - big_y**2, 0.0))
    point_fovea_frame = jnp.stack([big_x, big_y, z], axis=-1)
    rotation = rotx(_kappa2_rad(eye, compensate_kappa))
    return jnp.einsum("...ij,...j->...i", rotation, point_fovea_frame)


def point_to_pixel(point: Vec3, image: FundusImage, eye: EyeGeometry,
                   compensate_kappa: bool = True) -> Pixels:
    """Inverse of ``pixel_to_point`` for a point on the posterior retina."""
    rotation = rotx(-_kappa2_rad(eye, compensate_kappa))
    point_fovea_frame = jnp.einsum("...ij,...j->...i", rotation, jnp.asarray(point))
    k = pixel_scale_mm(image, eye.radius_mm)
    x = image.centre_x_px + point_fovea_frame[..., 1] / k
    y = image.centre_y_px + point_fovea_frame[..., 0] / k
    return jnp.stack([x, y], axis=-1)


def check_image(image: FundusImage) -> None:
    """Raise ``ValueError`` unless D_pixel > 0 and the angle of view is in (0, 180) deg."""
    check_positive("d_pixel", image.d_pixel, unit="px")
    check_interval("fov_deg", image.fov_deg, 0.0, 180.0, closed=(False, False), unit="deg")


def check_polar(theta_deg: ArrayLike, phi_deg: ArrayLike | None = None) -> None:
    """Targets must lie on the posterior retina: theta in [90, 180] deg."""
    check_interval("theta_deg", theta_deg, 90.0, 180.0, unit="deg")
    if phi_deg is not None:
        check_interval("phi_deg", phi_deg, -360.0, 360.0, unit="deg")


def check_pixel_in_disc(pixel_xy: ArrayLike, image: FundusImage) -> None:
    """Raise ``ValueError`` for a pixel farther than D_pixel / 2 from the image centre."""
    if not is_concrete(pixel_xy, image):
        return
    pixels = np.atleast_2d(np.asarray(pixel_xy, dtype=float))
    dist = np.hypot(pixels[:, 0] - image.centre_x_px, pixels[:, 1] - image.centre_y_px)
    bad = dist > image.d_pixel / 2.0 * (1 + 1e-12)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise ValueError(
            f"pixel ({pixels[i, 0]:g}, {pixels[i, 1]:g}) lies {dist[i]:.4g} px from the image "
            f"centre, outside the image disc (allowed: distance <= D_pixel/2 = "
            f"{image.d_pixel / 2:g} px)"
        )


def locate_target(pixel_xy: ArrayLike, image: FundusImage, eye: EyeGeometry = EyeGeometry(),
                  compensate_kappa: bool = True) -> tuple[Scalar, Scalar, Vec3]:
    """Checked Function 1: returns (theta_deg, phi_deg, point_mm) for pixel(s) (x, y).

    Raises ``ValueError`` for a pixel outside the image disc, a non-positive D_pixel
    or an angle of view outside (0, 180) deg.
    """
    check_image(image)
    check_positive("radius_mm", eye.radius_mm, unit="mm")
    check_pixel_in_disc(pixel_xy, image)
    point = pixel_to_point(pixel_xy, image, eye, compensate_kappa)
    theta_rad, phi_rad = point_to_polar(point)
    return jnp.degrees(theta_rad), jnp.degrees(phi_rad), point
