"""Function 1 (errorlab.model.eye) against values worked out by hand from docs/model.md section 4.

Expected values come from independent formulas written here: the line-circle intersection of
Eq. (foveaconpensate1) solved with numpy.roots, the law of sines in the triangle (eye centre,
nodal point, fovea), and the image-axis convention of model.md section 2.
"""

import numpy as np
import pytest
from helpers import rotx

from errorlab.model.eye import (
    EyeGeometry,
    FundusImage,
    fovea_angle_deg,
    locate_target,
    pixel_scale_mm,
    pixel_to_point,
    point_to_polar,
    polar_to_point,
)

R = 12.1


def kappa2_by_roots(kappa_deg, nodal_mm, r):
    """Eq. (foveaconpensate1): y = tan(kappa) (x + d), x^2 + y^2 = r^2, d = l_nodal - r.

    Substituting: (1 + t^2) x^2 + 2 t^2 d x + t^2 d^2 - r^2 = 0. The fovea is the posterior
    intersection (the posterior pole is at x = +r), i.e. the larger root.
    """
    t = np.tan(np.radians(kappa_deg))
    d = nodal_mm - r
    roots = np.roots([1.0 + t**2, 2.0 * t**2 * d, t**2 * d**2 - r**2])
    x = np.max(roots.real)
    y = t * (x + d)
    return np.degrees(np.arcsin(y / r))


def kappa2_by_sines(kappa_deg, nodal_mm, r):
    """Triangle centre O, nodal point N (|ON| = d), fovea F (|OF| = r), angle kappa at N.

    Law of sines: sin(angle at F) = d sin(kappa) / r; the exterior angle at O (the fovea's
    angle from the optical axis) is kappa + angle at F.
    """
    d = nodal_mm - r
    k = np.radians(kappa_deg)
    return np.degrees(k + np.arcsin(d * np.sin(k) / r))


def test_kappa2_seed_value():
    k2 = float(fovea_angle_deg(5.0, 16.4, 12.1))
    assert abs(k2 - 6.77) < 0.01  # the seed's printed value
    assert k2 == pytest.approx(kappa2_by_roots(5.0, 16.4, 12.1), abs=1e-10)
    assert k2 == pytest.approx(kappa2_by_sines(5.0, 16.4, 12.1), abs=1e-10)


@pytest.mark.parametrize("kappa, nodal, r",
                         [(8.0, 17.5, 11.0), (3.0, 15.0, 12.5), (-5.0, 16.4, 12.1)])
def test_kappa2_other_cases(kappa, nodal, r):
    k2 = float(fovea_angle_deg(kappa, nodal, r))
    assert k2 == pytest.approx(kappa2_by_roots(kappa, nodal, r), abs=1e-10)
    assert k2 == pytest.approx(kappa2_by_sines(kappa, nodal, r), abs=1e-10)


def test_kappa2_hand_number_second_case():
    # kappa 8 deg, l_nodal 17.5, r 11: d = 6.5, d sin(8)/r = 6.5 * 0.139173 / 11 = 0.0822386,
    # arcsin = 4.7171 deg, so kappa2 = 12.7171 deg.
    assert float(fovea_angle_deg(8.0, 17.5, 11.0)) == pytest.approx(12.7171, abs=1e-3)


def test_kappa2_zero_kappa():
    assert float(fovea_angle_deg(0.0, 16.4, 12.1)) == pytest.approx(0.0, abs=1e-15)


@pytest.mark.parametrize("d_pixel, fov", [(1000.0, 45.0), (800.0, 60.0), (1234.0, 30.0)])
def test_pixel_scale(d_pixel, fov):
    k = float(pixel_scale_mm(FundusImage(d_pixel=d_pixel, fov_deg=fov), R))
    assert k == pytest.approx(2 * R * np.sin(np.radians(fov) / 2) / d_pixel, rel=1e-14)


def test_pixel_scale_hand_number():
    # 2 * 12.1 * sin(22.5 deg) / 1000 = 24.2 * 0.3826834 / 1000 = 0.00926094 mm/px
    assert float(pixel_scale_mm(FundusImage(d_pixel=1000.0, fov_deg=45.0), R)) == pytest.approx(
        0.00926094, abs=1e-8)


IMAGE = FundusImage(d_pixel=900.0, fov_deg=45.0, centre_x_px=480.0, centre_y_px=470.0)


def test_centre_pixel_is_fovea_with_kappa():
    theta, phi, p = locate_target((480.0, 470.0), IMAGE, EyeGeometry(), compensate_kappa=True)
    k2 = kappa2_by_sines(5.0, 16.4, 12.1)
    # rotx(kappa2) (0, 0, -r) = (0, r sin kappa2, -r cos kappa2): +Y, the 3 o'clock side.
    assert float(theta) == pytest.approx(180.0 - k2, abs=1e-10)
    assert float(phi) == pytest.approx(90.0, abs=1e-10)
    k2r = np.radians(k2)
    np.testing.assert_allclose(np.asarray(p), [0.0, R * np.sin(k2r), -R * np.cos(k2r)],
                               atol=1e-12)


def test_centre_pixel_is_posterior_pole_without_kappa():
    theta, _, p = locate_target((480.0, 470.0), IMAGE, EyeGeometry(), compensate_kappa=False)
    assert float(theta) == pytest.approx(180.0, abs=1e-12)
    np.testing.assert_allclose(np.asarray(p), [0.0, 0.0, -R], atol=1e-12)


@pytest.mark.parametrize(
    "dx, dy, phi_expected",
    [
        (450.0, 0.0, 90.0),  # image right = +Y = 3 o'clock
        (0.0, 450.0, 180.0),  # image down (rows grow) = +X = 6 o'clock
        (-450.0, 0.0, 270.0),  # image left = 9 o'clock
        (0.0, -450.0, 0.0),  # image up = 12 o'clock
    ],
)
def test_disc_edge_without_kappa(dx, dy, phi_expected):
    # At the disc edge l = D/2 px, l k = r sin(psi/2): theta_seed = psi/2 from the pole.
    theta, phi, _ = locate_target((480.0 + dx, 470.0 + dy), IMAGE, EyeGeometry(),
                                  compensate_kappa=False)
    assert float(theta) == pytest.approx(180.0 - 45.0 / 2, abs=1e-9)
    dphi = (float(phi) - phi_expected + 180.0) % 360.0 - 180.0
    assert abs(dphi) < 1e-9


def test_pixel_to_point_axes_and_depth_by_hand():
    k = 2 * R * np.sin(np.radians(22.5)) / 900.0
    px = (480.0 + 100.0, 470.0 + 50.0)  # 100 px right, 50 px down
    big_x, big_y = k * 50.0, k * 100.0
    q = np.array([big_x, big_y, -np.sqrt(R**2 - big_x**2 - big_y**2)])
    p0 = pixel_to_point(np.array(px), IMAGE, EyeGeometry(), compensate_kappa=False)
    np.testing.assert_allclose(np.asarray(p0), q, atol=1e-12)
    p1 = pixel_to_point(np.array(px), IMAGE, EyeGeometry(), compensate_kappa=True)
    np.testing.assert_allclose(np.asarray(p1), rotx(np.radians(kappa2_by_sines(5, 16.4, R))) @ q,
                               atol=1e-12)


def test_theta_seed_is_arcsin_of_distance():
    # Eq. (polarcoordinate) with D4: theta = 180 - arcsin(l k / r) without compensation.
    rng = np.random.default_rng(3)
    k = 2 * R * np.sin(np.radians(22.5)) / 900.0
    ang = rng.uniform(0, 2 * np.pi, 20)
    rad = 450.0 * np.sqrt(rng.uniform(0, 1, 20))
    px = np.stack([480.0 + rad * np.cos(ang), 470.0 + rad * np.sin(ang)], axis=1)
    theta, phi, _ = locate_target(px, IMAGE, EyeGeometry(), compensate_kappa=False)
    np.testing.assert_allclose(np.asarray(theta), 180.0 - np.degrees(np.arcsin(rad * k / R)),
                               atol=1e-9)
    # phi = atan2(Y, -X) with X = k dy (down), Y = k dx (right)
    dx, dy = px[:, 0] - 480.0, px[:, 1] - 470.0
    np.testing.assert_allclose(np.asarray(phi), np.degrees(np.arctan2(dx, -dy)) % 360.0,
                               atol=1e-9)


@pytest.mark.parametrize(
    "theta, phi, expected",
    [
        (180.0, 37.0, (0.0, 0.0, -R)),  # posterior pole
        (90.0, 0.0, (-R, 0.0, 0.0)),  # equator at 12 o'clock (-X)
        (90.0, 90.0, (0.0, R, 0.0)),  # 3 o'clock (+Y)
        (135.0, 180.0, (R / np.sqrt(2), 0.0, -R / np.sqrt(2))),  # 6 o'clock, 45 deg from pole
        (150.0, 270.0, (0.0, -R / 2, -R * np.sqrt(3) / 2)),  # 9 o'clock, 30 deg from pole
    ],
)
def test_polar_to_point_by_hand(theta, phi, expected):
    p = np.asarray(polar_to_point(np.radians(theta), np.radians(phi), R))
    np.testing.assert_allclose(p, expected, atol=1e-12)
    if theta < 180.0:
        th, ph = point_to_polar(np.asarray(expected))
        assert np.degrees(float(th)) == pytest.approx(theta, abs=1e-10)
        assert np.degrees(float(ph)) == pytest.approx(phi, abs=1e-10)
