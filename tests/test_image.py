"""Tests of the Function 1 front end: image loading, disc detection, ``errorlab locate``."""

import argparse
import json
import math

import numpy as np
import pytest
from PIL import Image

from errorlab.cli import locate as image_cli
from errorlab.errors import InputError
from errorlab.image import (
    DiscDetection,
    bench_locate,
    characterise_d_pixel,
    detect_disc,
    ellipse_distance,
    load_image,
    synthetic_cornea,
    synthetic_fundus,
)
from errorlab.model.eye import (
    EyeGeometry,
    FundusImage,
    locate_target,
    point_to_pixel,
    polar_to_point,
)

CENTRE_TOL_PX = 1.5
D_TOL_PCT = 1.0


def save_png(path, img):
    Image.fromarray(np.round(np.clip(img, 0, 1) * 255).astype(np.uint8)).save(path)
    return path


def check(det: DiscDetection, cx, cy, d_true):
    c_err = math.hypot(det.centre_x_px - cx, det.centre_y_px - cy)
    d_err = 100.0 * abs(det.d_pixel - d_true) / d_true
    assert c_err < CENTRE_TOL_PX, (c_err, det)
    assert d_err < D_TOL_PCT, (d_err, det)
    return c_err, d_err


FUNDUS_CASES = {
    "clean": dict(),
    "noise": dict(noise_sd=0.12),
    "blur": dict(blur_px=3.0),
    "vignetting": dict(vignetting=0.6),
    "occlusion": dict(occlusion=0.3),
    "elliptical": dict(ellipticity=0.08, angle_deg=35.0),
    "all": dict(noise_sd=0.08, blur_px=2.0, vignetting=0.4, occlusion=0.15,
                ellipticity=0.03, angle_deg=-20.0),
}


@pytest.mark.parametrize("case", sorted(FUNDUS_CASES))
def test_fundus_located_from_png(tmp_path, case):
    kw = FUNDUS_CASES[case]
    cx, cy, r = 281.7, 236.2, 190.0  # off-centre in a 560 x 480 image
    img = synthetic_fundus((560, 480), (cx, cy), r, seed=7, **kw)
    gray = load_image(save_png(tmp_path / f"{case}.png", img))
    assert gray.shape == (480, 560) and 0.0 <= gray.min() and gray.max() <= 1.0
    det = detect_disc(gray, "fundus")
    d_true = 2.0 * r * math.sqrt(1.0 - kw.get("ellipticity", 0.0))
    check(det, cx, cy, d_true)
    assert det.inlier_fraction >= 0.5 and det.n_edge_points > 100
    if "ellipticity" in kw and kw["ellipticity"] >= 0.05:
        assert det.model == "ellipse"
        assert abs((det.angle_deg - kw["angle_deg"] + 90) % 180 - 90) < 2.0
    if case == "clean":
        assert det.d_pixel_se_px < 0.05 and det.semi_major_px - det.semi_minor_px < 0.1


def test_fundus_cropped_by_sensor_and_large_image():
    # disc cut at the top and bottom, as many fundus cameras deliver it
    img = synthetic_fundus((1400, 1000), (702.4, 498.9), 560.0, noise_sd=0.05, blur_px=1.5,
                           vignetting=0.3, seed=3)
    det = detect_disc(img)
    check(det, 702.4, 498.9, 1120.0)
    assert det.arc_coverage < 0.9


CORNEA_CASES = {
    "dark": dict(),
    "bright": dict(polarity="bright"),
    "noise_blur": dict(noise_sd=0.1, blur_px=2.5),
    "vignetting": dict(vignetting=0.5),
    "eyelid": dict(occlusion=0.25),
    "tilted": dict(ellipticity=0.15, angle_deg=70.0),
    "bright_all": dict(polarity="bright", noise_sd=0.06, blur_px=1.5, occlusion=0.15,
                       ellipticity=0.05, angle_deg=10.0),
}


@pytest.mark.parametrize("case", sorted(CORNEA_CASES))
def test_cornea_located(case):
    kw = CORNEA_CASES[case]
    cx, cy, r = 331.4, 228.9, 120.0
    img = synthetic_cornea((640, 480), (cx, cy), r, seed=11, **kw)
    det = detect_disc(img, "cornea")
    check(det, cx, cy, 2.0 * r)  # the cornea's D_pixel is the major axis
    assert det.reference == "cornea"


def test_d_pixel_rule():
    a, ell = 200.0, 0.1
    img = synthetic_fundus(520, (260, 260), a, ellipticity=ell, angle_deg=0.0, seed=2)
    f = detect_disc(img, "fundus")
    assert f.d_pixel == pytest.approx(2 * math.sqrt(f.semi_major_px * f.semi_minor_px))
    assert f.semi_major_px == pytest.approx(a, abs=0.5)
    assert f.semi_minor_px == pytest.approx(a * (1 - ell), abs=0.5)
    c = detect_disc(synthetic_cornea(520, (260, 260), 120.0, ellipticity=ell, seed=2), "cornea")
    assert c.d_pixel == pytest.approx(2 * c.semi_major_px)


def test_fast_residuals_match_skimage():
    from skimage.measure import EllipseModel

    model = EllipseModel((10.0, -4.0), (30.0, 18.0), 0.6)
    rng = np.random.default_rng(0)
    t = rng.uniform(0, 2 * np.pi, 60)
    pts = model.predict_xy(t) + rng.normal(0, 3.0, (60, 2))
    ours = ellipse_distance(pts, 10.0, -4.0, 30.0, 18.0, 0.6)
    np.testing.assert_allclose(ours, np.abs(model.residuals(pts)), atol=1e-6)


@pytest.mark.parametrize("theta,phi", [(175.0, 30.0), (165.0, 200.0), (170.5, 300.0)])
def test_click_round_trip(theta, phi):
    eye = EyeGeometry()
    cx, cy, r = 300.6, 288.3, 255.0
    truth = FundusImage(d_pixel=2 * r, fov_deg=45.0, centre_x_px=cx, centre_y_px=cy)
    p_true = polar_to_point(np.radians(theta), np.radians(phi), eye.radius_mm)
    # the point as seen from the fovea-centred frame (what a fundus image shows)
    pix = np.asarray(point_to_pixel(p_true, truth, eye))
    img = synthetic_fundus(600, (cx, cy), r, noise_sd=0.05, blur_px=1.5, vignetting=0.3,
                           seed=5)
    det = detect_disc(img)
    th, ph, _ = locate_target(pix, det.fundus_image(45.0), eye)
    assert float(th) == pytest.approx(theta, abs=0.3)
    assert (float(ph) - phi + 180.0) % 360.0 - 180.0 == pytest.approx(0.0, abs=0.3)


# ----------------------------------------------------------------- bad input


def bad_files(tmp_path):
    text = tmp_path / "notes.png"
    text.write_text("this is not an image\n")
    blank = save_png(tmp_path / "blank.png", np.full((300, 300), 0.4))
    rng = np.random.default_rng(1)
    nodisc = save_png(tmp_path / "nodisc.png", rng.random((300, 300)))
    two = np.maximum(synthetic_fundus((600, 300), (150, 150), 120, seed=1),
                     synthetic_fundus((600, 300), (450, 150), 120, seed=2))
    twodisc = save_png(tmp_path / "twodisc.png", two)
    return {
        "missing": (tmp_path / "missing.png", "no such file"),
        "text": (text, "not an image"),
        "blank": (blank, "blank"),
        "nodisc": (nodisc, "no disc found"),
        "twodisc": (twodisc, "ambiguous"),
    }


def _load_and_detect(path):
    return detect_disc(load_image(path), "fundus", name=str(path))


def test_bad_images_raise_input_error(tmp_path):
    for path, words in bad_files(tmp_path).values():
        with pytest.raises(InputError) as info:
            _load_and_detect(path)
        msg = str(info.value)
        assert str(path) in msg and words in msg and "\n" not in msg


def test_poor_fit_and_bad_options():
    rng = np.random.default_rng(3)
    ramp = np.tile(np.linspace(0, 1, 300), (300, 1))
    with pytest.raises(InputError, match="no disc found"):
        detect_disc(ramp)
    with pytest.raises(InputError, match="reference"):
        detect_disc(rng.random((50, 50)), "iris")
    with pytest.raises(InputError, match="blank"):
        detect_disc(np.zeros((64, 64)))
    # a heavily occluded, very noisy disc: too little rim left to trust
    img = synthetic_fundus(400, (200, 200), 160, occlusion=0.85, noise_sd=0.25, seed=4)
    with pytest.raises(InputError, match="no disc found|fit quality too poor"):
        detect_disc(img)


def make_parser():
    parser = argparse.ArgumentParser(prog="errorlab")
    image_cli.add_parser(parser.add_subparsers(dest="command"))
    return parser


def run_cli(argv):
    args = make_parser().parse_args(argv)
    return args.func(args)


def test_cli_bad_input_one_line(tmp_path, capsys):
    good = save_png(tmp_path / "good.png", synthetic_fundus(400, (200, 200), 170, seed=1))
    cases = [[str(p), "--target", "10,10"] for p, _ in bad_files(tmp_path).values()]
    cases += [[str(good), "--target", t] for t in ("1,2,3", "x,y", "inf,2", "399,399", "900,5")]
    cases += [[str(good), "--target", "200,200", "--fov-deg", "190"],
              [str(good), "--target", "200,200", "--reference-mm", "40"]]
    for argv in cases:
        assert run_cli(["locate", *argv]) == 2, argv
        out, err = capsys.readouterr()
        assert out == ""
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in err, err
        assert lines[0].startswith("errorlab locate: error: ")


def test_cli_json_and_table(tmp_path, capsys):
    cx, cy, r = 251.0, 239.5, 200.0
    path = save_png(tmp_path / "f.png", synthetic_fundus(500, (cx, cy), r, noise_sd=0.03,
                                                         seed=2))
    assert run_cli(["locate", str(path), "--target", "300,200", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    for key in ("d_pixel", "k_pixel2mm", "theta_deg", "phi_deg", "point_mm", "centre_x_px",
                "centre_y_px", "quality"):
        assert key in res
    assert len(res["point_mm"]) == 3 and res["d_pixel"] == pytest.approx(2 * r, rel=0.01)
    assert res["quality"]["inlier_fraction"] > 0.9
    eye = EyeGeometry()
    assert res["k_pixel2mm"] == pytest.approx(
        2 * eye.radius_mm * math.sin(math.radians(22.5)) / res["d_pixel"])
    assert np.linalg.norm(res["point_mm"]) == pytest.approx(eye.radius_mm, rel=1e-9)
    # --no-kappa moves the point; the default compensates kappa
    assert run_cli(["locate", str(path), "--target", "300,200", "--json", "--no-kappa"]) == 0
    res2 = json.loads(capsys.readouterr().out)
    assert res2["theta_deg"] != pytest.approx(res["theta_deg"], abs=1e-3)
    assert run_cli(["locate", str(path), "--target", "300,200"]) == 0
    table = capsys.readouterr().out
    assert "D_pixel" in table and "k_pixel2mm" in table and "theta" in table


def test_cli_cornea_reference_mm(tmp_path, capsys):
    path = save_png(tmp_path / "c.png", synthetic_cornea(480, (240, 240), 117.0, seed=3))
    assert run_cli(["locate", str(path), "--target", "260,250", "--reference", "cornea",
                    "--reference-mm", "11.7", "--json", "--no-kappa"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["k_pixel2mm"] == pytest.approx(11.7 / res["d_pixel"], rel=1e-9)
    assert res["d_pixel"] == pytest.approx(234.0, rel=0.01)


def test_load_image_colour_and_16bit(tmp_path):
    img = synthetic_fundus(200, (100, 100), 80, seed=1)
    rgb = np.stack([img, 0.5 * img, 0.2 * img], -1)
    Image.fromarray(np.round(rgb * 255).astype(np.uint8)).save(tmp_path / "rgb.png")
    Image.fromarray(np.round(img * 65535).astype(np.uint16)).save(tmp_path / "g16.png")
    red = load_image(tmp_path / "rgb.png", channel="red")
    lum = load_image(tmp_path / "rgb.png")
    np.testing.assert_allclose(red, img, atol=1 / 255)
    assert lum.max() < red.max()
    np.testing.assert_allclose(load_image(tmp_path / "g16.png"), img, atol=1e-4)
    with pytest.raises(InputError, match="channel"):
        load_image(tmp_path / "rgb.png", channel="blue")


def test_characterise_and_bench_smoke():
    df = characterise_d_pixel([0.0, 0.1], n_images=2, size_px=256, seed=1)
    assert list(df["noise_sd"]) == [0.0, 0.1]
    assert (df["n_failed"] == 0).all() and (df["err_max_abs_pct"] < D_TOL_PCT).all()
    b = bench_locate(size_px=400, repeats=1)
    assert b["seconds_per_image"] > 0 and b["size_px"] == 400
    assert image_cli.bench_locate(size_px=300, repeats=1)["seconds_median"] > 0
