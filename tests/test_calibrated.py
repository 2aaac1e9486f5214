"""[calibrated]: a study's sources at a calibration's posterior means (plug-in), applied the
way the calibration's likelihood applied its parameters; refusals are one line."""

import json
import tomllib

import numpy as np
import pytest

from errorlab.errors import InputError
from errorlab.study import parse_study

STUDY = """
[study]
kind = "{kind}"
[scenario]
targets_deg = [[160, 80], [170, 100]]
centre_deg = [165, 90]
[sources]
joint_offset_theta2_deg = "default"
joint_offset_theta4_deg = {{ distribution = "uniform", low = -0.5, high = 0.5 }}
robot_alignment_z_deg = "default"
instrument_attachment_mm = {{ distribution = "normal", mean = 0.1, sd = 0.4 }}
[calibrated]
summary_json = "calib/summary.json"
"""


def _summary(tmp_path, converged=True, parameters=None):
    parameters = parameters or {
        "kin_scale": {"kind": "scale", "posterior_mean": 3.0,
                      "sources": ["joint_offset_theta2_deg", "joint_offset_theta4_deg"]},
        "align_sd": {"kind": "sd", "posterior_mean": 0.7, "sources": ["robot_alignment_z_deg"]},
        "attach_mean": {"kind": "mean", "posterior_mean": 0.6,
                        "sources": ["instrument_attachment_mm"]},
    }
    # the SDs the calibration study gave its sources (a scale multiplies these)
    sources = {"joint_offset_theta2_deg": {"sd_equivalent": 0.25},
               "joint_offset_theta4_deg": {"sd_equivalent": 0.1}}
    (tmp_path / "calib").mkdir(exist_ok=True)
    (tmp_path / "calib" / "summary.json").write_text(json.dumps(
        {"study": {"kind": "calibration"}, "sources": sources,
         "calibration": {"converged": converged, "parameters": parameters}}))


def _parse(tmp_path, kind="montecarlo", text=None):
    text = text or STUDY.format(kind=kind)
    return parse_study(tomllib.loads(text), str(tmp_path / "study.toml"), text)


def test_posterior_means_set_the_sources(tmp_path):
    _summary(tmp_path)
    study = _parse(tmp_path)
    d = {n: s.distribution for n, s in study.sources.items()}
    # scale: the factor times the calibration study's SD, whatever this study wrote
    assert d["joint_offset_theta2_deg"].kind == "normal"
    assert d["joint_offset_theta2_deg"].sd == pytest.approx(3.0 * 0.25, rel=1e-12)
    # a uniform stays uniform, centred where it was, with the calibrated SD
    u = d["joint_offset_theta4_deg"]
    assert u.kind == "uniform" and u.low + u.high == pytest.approx(0.0, abs=1e-12)
    assert (u.high - u.low) / np.sqrt(12.0) == pytest.approx(3.0 * 0.1, rel=1e-12)
    assert d["robot_alignment_z_deg"].sd == pytest.approx(0.7, rel=1e-12)
    # mean: the expectation moves to the value, the SD stays
    a = d["instrument_attachment_mm"]
    assert (a.mean, a.sd) == (pytest.approx(0.6, rel=1e-12), 0.4)
    assert any("posterior means" in n and "not propagated" in n for n in study.notes)


@pytest.mark.parametrize("case, match", [
    ("not_converged", "did not converge"),
    ("missing_source", "does not draw"),
    ("missing_file", "cannot be read"),
    ("not_calibration", "not the summary of a calibration"),
])
def test_refusals_are_one_line(tmp_path, case, match):
    if case == "not_converged":
        _summary(tmp_path, converged=False)
    elif case == "missing_source":
        _summary(tmp_path, parameters={"tilt": {"kind": "sd", "posterior_mean": 1.0,
                                                "sources": ["eye_tilt_x_deg"]}})
    elif case == "not_calibration":
        (tmp_path / "calib").mkdir()
        (tmp_path / "calib" / "summary.json").write_text('{"outputs": {}}')
    with pytest.raises(InputError, match=match) as err:
        _parse(tmp_path)
    assert "calibrated.summary_json" in str(err.value) and "\n" not in str(err.value)


def test_only_kinds_that_draw_the_budget_take_it(tmp_path):
    _summary(tmp_path)
    assert _parse(tmp_path, "tolerance", STUDY.format(kind="tolerance") +
                  "[tolerance]\noutput = \"tip_error_mm\"\nlimit = 1.0\n").kind == "tolerance"
    with pytest.raises(InputError, match="not used by kind = sobol"):
        _parse(tmp_path, "sobol")
