"""Bad input at the public API: a ValueError that names the value and the allowed range, and
the CLI's one-line report with exit status 2."""

import dataclasses
import re

import numpy as np
import pytest

from errorlab import cli
from errorlab.anatomy import landmarks
from errorlab.model.eye import EyeGeometry, FundusImage, fovea_angle_deg, locate_target
from errorlab.model.plan import PlannerConfig
from errorlab.model.robot import RobotModel
from errorlab.model.scene import TrocarLayout
from errorlab.model.workflow import make_scenario


def raises(match):
    return pytest.raises(ValueError, match=re.escape(match))


def test_pixel_outside_the_image_disc():
    image = FundusImage(d_pixel=1000.0, fov_deg=45.0, centre_x_px=500.0, centre_y_px=500.0)
    with raises("pixel (1100, 500) lies 600 px from the image centre") as exc:
        locate_target((1100.0, 500.0), image)
    assert "D_pixel/2 = 500 px" in str(exc.value)
    # the second of two pixels is the bad one
    with raises("pixel (500, 1001)"):
        locate_target(np.array([[500.0, 500.0], [500.0, 1001.0]]), image)
    # on the edge is allowed
    theta, _, _ = locate_target((1000.0, 500.0), image, compensate_kappa=False)
    assert float(theta) == pytest.approx(180.0 - 22.5, abs=1e-9)


def test_theta_off_the_retina():
    with raises("theta_deg = 80 deg is outside the allowed range [90, 180] deg"):
        make_scenario([[80.0, 0.0]], [170.0, 0.0])
    with raises("theta_deg = 80 deg is outside the allowed range [90, 180] deg"):
        make_scenario([[170.0, 0.0]], [80.0, 0.0])  # the centre too
    with raises("theta_deg = nan deg is outside the allowed range [90, 180] deg"):
        make_scenario([[np.nan, 0.0]], [170.0, 0.0])


@pytest.mark.parametrize("fov", [180.0, 0.0, -10.0, 200.0])
def test_angle_of_view_outside_open_interval(fov):
    msg = f"fov_deg = {fov:g} deg is outside the allowed range (0, 180) deg"
    with raises(msg):
        locate_target((0.0, 0.0), FundusImage(d_pixel=1000.0, fov_deg=fov))
    with raises(msg):
        make_scenario([[170.0, 0.0]], [170.0, 0.0], image=FundusImage(d_pixel=1000.0, fov_deg=fov))


def test_non_positive_d_pixel():
    with raises("d_pixel = 0 px is outside the allowed range (0, inf) px"):
        locate_target((0.0, 0.0), FundusImage(d_pixel=0.0))


def test_target_outside_the_image_through_image():
    # 60 deg from the pole cannot be clicked on a 45 deg image
    with raises("target 0 (theta, phi) = (120, 0) deg images 1134 px from the image centre, "
                "outside the fundus image (allowed: <= D_pixel/2 = 500 px"):
        make_scenario([[120.0, 0.0]], [170.0, 0.0], through_image=True)


@pytest.mark.parametrize("stroke", [0.0, -2.0])
def test_non_positive_stroke(stroke):
    with raises(f"stroke_mm = {stroke:g} mm is outside the allowed range (0, inf) mm"):
        RobotModel(stroke_mm=stroke)


def test_coincident_trocars():
    with raises("trocars 0 and 1 coincide (offsets_deg = 0 and 0); allowed: distinct azimuths"):
        TrocarLayout(offsets_deg=(0.0, 0.0, 20.0))


def test_unknown_trocar_side():
    with raises("trocar side = 7 is not allowed (allowed: 3, 9 o'clock)"):
        TrocarLayout(side=7)


def test_other_checked_choices():
    with raises("kappa_deg = 50 deg is outside the allowed range [-45, 45] deg"):
        fovea_angle_deg(50.0)
    with raises("kappa_deg = 50 deg is outside the allowed range [-45, 45] deg"):
        # the landmarks compute it as one traced program: the check comes before it
        landmarks(dataclasses.replace(make_scenario([[170.0, 0.0]]),
                                      eye=EyeGeometry(kappa_deg=50.0)))
    with raises("trocar_selection = 'best' is not allowed (allowed: 'nearest', 'soft')"):
        PlannerConfig(trocar_selection="best")
    with raises("initial_position = 'newton' is not allowed (allowed: 'grid', 'exact')"):
        RobotModel(initial_position="newton")
    with raises("radius_mm = -1 mm is outside the allowed range (0, inf) mm"):
        locate_target((0.0, 0.0), FundusImage(d_pixel=100.0), EyeGeometry(radius_mm=-1.0))


STUDY = """\
[study]
kind = "montecarlo"

[scenario]
targets_deg = [[80, 0]]

[sources.trocar_roll_deg]
sd = 1.0
"""


def test_cli_reports_bad_study_in_one_line(tmp_path, capsys):
    study = tmp_path / "bad.toml"
    study.write_text(STUDY)
    out = tmp_path / "out"
    rc = cli.main(["run", str(study), "--out", str(out), "--samples", "16", "--quiet"])
    captured = capsys.readouterr()
    assert rc == 2
    err = captured.err
    assert err.endswith("\n") and len(err.splitlines()) == 1, err
    assert str(study) in err
    assert "scenario.targets_deg" in err
    assert "80" in err and "[90, 180]" in err
    assert "Traceback" not in err and "Traceback" not in captured.out
    assert not out.exists()
