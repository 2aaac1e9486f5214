"""scenario.eye.laterality: a left eye is the right eye's study mirrored across the 12-6
o'clock meridian (docs/model.md section 13).

The symmetry is checked on the model, not on the mirroring code alone: the study file
is parsed twice (right, left), both scenarios run through errorlab's independent NumPy
model (``errorlab.reference``, no compilation), the left one with every error source
mirrored by the signs of docs/model.md's table, on random targets and perturbations.
"""

import numpy as np
import pytest

from errorlab import reference
from errorlab.study import parse_study

# docs/model.md section 13: how each source maps under the mirror M = diag(1, -1, 1).
FLIPPED = {"robot_alignment_z_deg", "instrument_offset_x_mm", "joint_offset_theta2_deg",
           "trocar_yaw_deg", "trocar_placement_ring_mm", "trocar_detection_ring_mm",
           "eye_tilt_x_deg", "eye_detection_x_deg", "kappa_deg", "microscope_level_x_deg",
           "trocar_pitch_deg", "eye_centre_y_mm", "eye_centre_detection_y_mm",
           "rcm_offset_ring_mm", "target_phi_deg"}
SIGNS = np.array([-1.0 if n in FLIPPED else 1.0 for n in reference.PERTURBATION_FIELDS])
SD = {"robot_alignment_z_deg": 2.0, "instrument_offset_x_mm": 0.4,
      "instrument_offset_y_mm": 0.4, "joint_offset_theta2_deg": 1.0,
      "joint_offset_theta4_deg": 1.0, "joint_offset_depth_mm": 0.3, "trocar_roll_deg": 3.0,
      "trocar_yaw_deg": 3.0, "trocar_placement_ring_mm": 0.8,
      "trocar_placement_meridian_mm": 0.8, "trocar_detection_ring_mm": 0.5,
      "trocar_detection_meridian_mm": 0.5, "eye_tilt_x_deg": 1.0, "eye_tilt_y_deg": 1.0,
      "eye_detection_x_deg": 1.0, "eye_detection_y_deg": 1.0, "kappa_deg": 2.0,
      "eye_radius_mm": 0.5, "d_pixel_percent": 1.0, "microscope_level_x_deg": 1.0,
      "microscope_level_y_deg": 1.0, "trocar_pitch_deg": 3.0, "eye_centre_x_mm": 0.3,
      "eye_centre_y_mm": 0.3, "eye_centre_z_mm": 0.3, "eye_centre_detection_x_mm": 0.3,
      "eye_centre_detection_y_mm": 0.3, "eye_centre_detection_z_mm": 0.3,
      "rcm_offset_axial_mm": 0.3, "rcm_offset_ring_mm": 0.2, "rcm_offset_meridian_mm": 0.2,
      "instrument_attachment_mm": 0.5, "target_theta_deg": 0.5, "target_phi_deg": 1.5}
SAME = ("theta4_error_deg", "depth_error_mm", "tip_error_mm", "tip_gap_mm",
        "visible_centre_error_mm", "theta4_deg", "depth_mm", "theta_ini_deg", "beta_deg")
NEGATED = ("theta2_error_deg", "theta2_deg", "gamma_deg", "alpha_deg")


def _params(study) -> dict:
    """errorlab.reference's parameters of a parsed study's scenario."""
    s = study.scenario
    return {"targets_deg": np.asarray(s.targets_deg), "centre_deg": np.asarray(s.centre_deg),
            "radius_mm": float(s.eye.radius_mm), "kappa_deg": float(s.eye.kappa_deg),
            "nodal_mm": float(s.eye.nodal_mm), "d_pixel": float(s.image.d_pixel),
            "fov_deg": float(s.image.fov_deg), "ring_radius_mm": float(s.layout.ring_radius_mm),
            "offsets_deg": tuple(float(o) for o in s.layout.offsets_deg),
            "side": int(s.layout.side), "through_image": bool(s.through_image),
            "compensate_kappa": bool(s.planner.compensate_kappa)}


def _pair(scenario: dict):
    def study(laterality):
        sc = {**scenario, "eye": {**scenario.get("eye", {}), "laterality": laterality}}
        return parse_study({"study": {"kind": "sweep"}, "scenario": sc,
                            "sweep": {"trocar_roll_deg": [-1, 1]}})
    return study("right"), study("left")


@pytest.mark.parametrize("seed,through_image,side", [(0, False, 3), (1, True, 3), (2, True, 9)])
def test_left_eye_is_the_mirror_image(seed, through_image, side):
    rng = np.random.default_rng(seed)
    # random targets within 25 deg of the posterior pole, at random clock angles
    targets = np.stack([180.0 - rng.uniform(0.0, 25.0, 5), rng.uniform(0.0, 360.0, 5)], -1)
    scenario = {"targets_deg": targets.round(3).tolist(), "side": side,
                "trocars": {"offsets_deg": [-25.0, 0.0, 15.0]},
                "through_image": through_image}
    if through_image:
        scenario["image"] = {"fov_deg": 70.0}
        scenario["eye"] = {"kappa_deg": 4.0}
    right, left = _pair(scenario)
    assert left.laterality == "left" and right.laterality == "right"
    # what the mirroring did, from the study file's numbers
    t_r, t_l = np.asarray(right.scenario.targets_deg), np.asarray(left.scenario.targets_deg)
    np.testing.assert_array_equal(t_l[:, 0], t_r[:, 0])
    np.testing.assert_allclose(np.mod(t_l[:, 1] + t_r[:, 1], 360.0) % 360.0, 0.0, atol=1e-12)
    assert left.scenario.layout.side == 12 - side
    assert tuple(left.scenario.layout.offsets_deg) == (25.0, 0.0, -15.0)
    assert float(left.scenario.eye.kappa_deg) == -float(right.scenario.eye.kappa_deg)

    x = rng.standard_normal((400, len(SIGNS))) * np.array(
        [SD[n] for n in reference.PERTURBATION_FIELDS])
    if not through_image:
        x[:, [reference.PERTURBATION_FIELDS.index(n)
              for n in ("kappa_deg", "d_pixel_percent")]] = 0.0
    a = reference.simulate_vectorised(_params(right), x)
    b = reference.simulate_vectorised(_params(left), x * SIGNS)
    for k in SAME:
        np.testing.assert_allclose(b[k], a[k], atol=1e-9, err_msg=k)
    for k in NEGATED:
        np.testing.assert_allclose(b[k], -a[k], atol=1e-9, err_msg=k)
    # the trocars are the same ones, listed in mirrored order (offsets negated)
    np.testing.assert_array_equal(b["trocar_index"], a["trocar_index"])
    # errors not trivially zero: the property is not vacuous
    assert np.std(a["tip_error_mm"]) > 0.1 and np.std(a["theta2_error_deg"]) > 0.1


def test_mirroring_without_the_signs_breaks_the_symmetry():
    """The table's signs matter: the same perturbation, unmirrored, does not give the
    right eye's errors (so the test above would catch a wrong sign)."""
    right, left = _pair({"targets_deg": [[170.0, 30.0], [165.0, 200.0]]})
    rng = np.random.default_rng(5)
    x = rng.standard_normal((200, len(SIGNS))) * np.array(
        [SD[n] for n in reference.PERTURBATION_FIELDS])
    x[:, [reference.PERTURBATION_FIELDS.index(n) for n in ("kappa_deg", "d_pixel_percent")]] = 0
    a = reference.simulate_vectorised(_params(right), x)
    b = reference.simulate_vectorised(_params(left), x)
    assert np.max(np.abs(b["tip_error_mm"] - a["tip_error_mm"])) > 0.1
