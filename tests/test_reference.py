"""The NumPy oracle (errorlab.reference, written from docs/model.md) against itself and JAX.

Three implementations of docs/model.md must agree to 1e-9 (deg, mm) on every returned quantity:
the per-sample loop, the vectorised NumPy version and the JAX model (errorlab.model.workflow).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from errorlab import reference
from errorlab.model.execute import Instrument
from errorlab.model.eye import EyeGeometry, FundusImage
from errorlab.model.plan import PlannerConfig
from errorlab.model.pytree import replace
from errorlab.model.robot import RobotModel
from errorlab.model.scene import (
    PERTURBATION_FIELDS,
    BeliefModel,
    BeliefSwitches,
    TrocarLayout,
    perturbation_from_vector,
)
from errorlab.model.workflow import make_scenario, simulate

ATOL = 1e-9  # deg or mm
N_LOOP = 150
N_VECTOR = 400
N_COLUMNS = len(reference.PERTURBATION_FIELDS)

#: Standard deviation per perturbation column (a few degrees / tenths of a millimetre).
SD = {
    "robot_alignment_z_deg": 2.0,
    "instrument_offset_x_mm": 0.3,
    "instrument_offset_y_mm": 0.3,
    "joint_offset_theta2_deg": 1.0,
    "joint_offset_theta4_deg": 1.0,
    "joint_offset_depth_mm": 0.3,
    "trocar_roll_deg": 3.0,
    "trocar_yaw_deg": 3.0,
    "trocar_placement_ring_mm": 0.4,
    "trocar_placement_meridian_mm": 0.4,
    "trocar_detection_ring_mm": 0.2,
    "trocar_detection_meridian_mm": 0.2,
    "eye_tilt_x_deg": 2.0,
    "eye_tilt_y_deg": 2.0,
    "eye_detection_x_deg": 1.0,
    "eye_detection_y_deg": 1.0,
    "kappa_deg": 1.0,
    "eye_radius_mm": 0.4,
    "d_pixel_percent": 2.0,
    "microscope_level_x_deg": 1.0,
    "microscope_level_y_deg": 1.0,
    "trocar_pitch_deg": 3.0,
    "eye_centre_x_mm": 0.5,
    "eye_centre_y_mm": 0.5,
    "eye_centre_z_mm": 0.5,
    "eye_centre_detection_x_mm": 0.3,
    "eye_centre_detection_y_mm": 0.3,
    "eye_centre_detection_z_mm": 0.3,
    "rcm_offset_axial_mm": 0.5,
    "rcm_offset_ring_mm": 0.3,
    "rcm_offset_meridian_mm": 0.3,
    "instrument_attachment_mm": 0.5,
    "target_theta_deg": 1.0,
    "target_phi_deg": 2.0,
}

SWEEP = {
    "targets_deg": [[170.0, 0.0], [170.0, 90.0], [170.0, 180.0], [170.0, 270.0]],
    "centre_deg": [180.0, 0.0],
    "side": 3,
    "through_image": False,
}
IMAGE_SIDE9 = {
    "targets_deg": [[150.0, 140.0], [145.0, 130.0], [155.0, 150.0], [150.0, 125.0], [158.0, 140.0]],
    "centre_deg": [150.0, 140.0],
    "side": 9,
    "through_image": True,
    "compensate_kappa": False,
    "fov_deg": 90.0,  # at 45 deg these targets lie outside the fundus image
}
EXACT = {**SWEEP, "initial_position": "exact"}
# Tight limits so that the clips of theta_ini (section 7) and of the exact s0 are exercised.
LIMITS = {
    **SWEEP,
    "centre_deg": [172.0, 60.0],
    "theta_ini_range_deg": 1.0,
    "stroke_mm": 3.0,
    "initial_position": "exact",
}
# The belief options of section 9a, every non-default value in one of two cases.
BELIEF_ALT = {**SWEEP, "trocar_position": "tracked", "rcm": "believed_trocar",
              "eye_reference": "limbus", "trocar_angles": "placement"}
BELIEF_UNKNOWN = {**IMAGE_SIDE9, "placement_known": False, "rcm": "believed_trocar"}
CASES = {
    "sweep_side3_polar": SWEEP,
    "image_side9_nokappa": IMAGE_SIDE9,
    "exact_position": EXACT,
    "tight_limits": LIMITS,
    "belief_tracked_limbus_placement": BELIEF_ALT,
    "belief_unknown_placement": BELIEF_UNKNOWN,
}
# With the world equal to the belief every error is zero (section 9) -- only where the planner
# compensates kappa (the true fovea is always off-axis).
NOMINAL_CASES = {
    "sweep_side3_polar": SWEEP,
    "image_side9_kappa": {**IMAGE_SIDE9, "compensate_kappa": True},
    "exact_position": EXACT,
    "tight_limits": LIMITS,
    "belief_tracked_limbus_placement": BELIEF_ALT,
}


def _perturbations(n, seed):
    rng = np.random.default_rng(seed)
    sd = np.array([SD[name] for name in reference.PERTURBATION_FIELDS])
    return rng.standard_normal((n, sd.size)) * sd


def _scenario(params):
    """errorlab's scenario of the oracle's parameters (public API only)."""
    p = {**reference.DEFAULT_PARAMS, **params}
    return make_scenario(
        jnp.asarray(p["targets_deg"], dtype=float),
        jnp.asarray(p["centre_deg"], dtype=float),
        eye=EyeGeometry(radius_mm=p["radius_mm"], kappa_deg=p["kappa_deg"], nodal_mm=p["nodal_mm"]),
        image=FundusImage(
            d_pixel=p["d_pixel"],
            fov_deg=p["fov_deg"],
            centre_x_px=p["centre_x_px"],
            centre_y_px=p["centre_y_px"],
        ),
        layout=TrocarLayout(
            ring_radius_mm=p["ring_radius_mm"], offsets_deg=tuple(p["offsets_deg"]), side=p["side"]
        ),
        planner=PlannerConfig(
            tilt_limit_deg=p["tilt_limit_deg"],
            theta_ini_deg=p["theta_ini_deg"],
            theta_ini_range_deg=p["theta_ini_range_deg"],
            visible_half_angle_deg=p["visible_half_angle_deg"],
            max_depth_mm=p["max_depth_mm"],
            compensate_kappa=p["compensate_kappa"],
        ),
        robot=RobotModel(
            lever_mm=p["lever_mm"],
            stroke_mm=p["stroke_mm"],
            stroke_offset_mm=p["stroke_offset_mm"],
            grid_step_mm=p["grid_step_mm"],
            initial_position=p["initial_position"],
        ),
        instrument=Instrument(
            length_mm=p["instrument_length_mm"], insert_mm=p["instrument_insert_mm"]
        ),
        belief=BeliefModel(
            trocar_position=p["trocar_position"],
            placement_known=p["placement_known"],
            rcm=p["rcm"],
            eye_reference=p["eye_reference"],
            trocar_angles=p["trocar_angles"],
        ),
        through_image=p["through_image"],
    )


# One compiled program per scenario structure (as errorlab runs the model), not the
# model's operations one by one: op by op, each operation compiles a program of its own
# (about 300, 6 s).
def _rows_program():
    return jax.jit(lambda sc, xs: jax.vmap(
        lambda x: simulate(sc, perturbation_from_vector(x)))(xs))


_SIMULATE_ROWS = _rows_program()


def _jax(params, perts):
    """Run errorlab's JAX model on the same parameters."""
    return _results(_SIMULATE_ROWS(_scenario(params), jnp.asarray(perts)))


def _results(trial):
    plan, outcome = trial.plan, trial.outcome
    out = {
        key: getattr(plan, key)
        for key in ("theta2_deg", "theta4_deg", "depth_mm", "alpha_deg", "beta_deg")
    }
    for key in ("trocar_index", "theta_ini_deg", "gamma_deg", "initial_position_mm"):
        out[key] = getattr(plan, key)
    for key in (
        "theta2_error_deg",
        "theta4_error_deg",
        "depth_error_mm",
        "tip_error_mm",
        "tip_gap_mm",
        "visible_centre_error_mm",
        "rcm_error_mm",
    ):
        out[key] = getattr(outcome, key)
    return {key: np.asarray(value) for key, value in out.items()}


def _assert_agree(a, b, label):
    keys = reference.TARGET_KEYS + reference.SAMPLE_KEYS
    assert set(keys) <= set(a) and set(keys) <= set(b)
    n = a["alpha_deg"].shape[0]
    for key in keys:
        x, y = np.asarray(a[key]), np.asarray(b[key])
        assert x.shape == y.shape, f"{label}: {key} shapes {x.shape} vs {y.shape}"
        assert x.shape[0] == n
        if key == "trocar_index":
            np.testing.assert_array_equal(x, y, err_msg=f"{label}: {key}")
            continue
        assert np.all(np.isfinite(x)) and np.all(np.isfinite(y)), f"{label}: {key} not finite"
        err = np.max(np.abs(x - y))
        assert err <= ATOL, f"{label}: {key} differs by {err:.3g} (> {ATOL})"


def test_perturbation_columns_match_errorlab():
    assert tuple(PERTURBATION_FIELDS) == reference.PERTURBATION_FIELDS


def test_kappa2_value():
    assert round(float(reference.kappa2_deg(5.0, 16.4, 12.1)), 2) == 6.77


def test_pixel_round_trip():
    k2 = reference.kappa2_deg(5.0, 16.4, 12.1)
    point = reference.polar_to_point(np.array([150.0, 170.0, 180.0]), np.array([140.0, 0, 0]), 12.1)
    image = {"radius_mm": 12.1, "d_pixel": 1000.0, "fov_deg": 45.0, "centre_x_px": 3.0}
    pixel = reference.point_to_pixel(point, kappa2_angle_deg=k2, **image)
    np.testing.assert_allclose(
        reference.pixel_to_point(pixel, kappa2_angle_deg=k2, **image), point, atol=1e-12
    )


def test_click_outside_image_raises():
    with pytest.raises(ValueError, match="outside the fundus image"):
        reference.simulate_vectorised({**IMAGE_SIDE9, "fov_deg": 45.0}, np.zeros((1, N_COLUMNS)))
    with pytest.raises(ValueError, match="outside the fundus image"):
        reference.simulate_loop({**IMAGE_SIDE9, "fov_deg": 45.0}, np.zeros((1, N_COLUMNS)))


@pytest.mark.parametrize("case", list(NOMINAL_CASES))
def test_nominal_has_no_error(case):
    out = reference.simulate_vectorised(NOMINAL_CASES[case], np.zeros((1, N_COLUMNS)))
    for key in ("theta2_error_deg", "theta4_error_deg", "depth_error_mm", "tip_error_mm"):
        assert np.max(np.abs(out[key])) < 1e-9, key
    assert np.max(np.abs(out["tip_gap_mm"])) < 1e-9


@pytest.fixture(scope="module")
def jax_results():
    """JAX outcomes per case on the same N_VECTOR perturbations (each case compiled once,
    when a test first asks for it)."""
    perts = _perturbations(N_VECTOR, seed=3)
    results: dict = {}

    def get(case):
        if case not in results:
            results[case] = _jax(CASES[case], perts)
        return results[case]

    return perts, get


# The JAX side compiles the model once per case; the default run checks one case, the
# slow run (.ci/run) all of them.
FAST_CASES = ("sweep_side3_polar",)
JAX_CASES = [pytest.param(c, marks=() if c in FAST_CASES else pytest.mark.slow)
             for c in CASES]


@pytest.mark.parametrize("case", list(CASES))
def test_loop_matches_vectorised(case):
    perts = _perturbations(N_LOOP, seed=1)
    loop = reference.simulate_loop(CASES[case], perts)
    vec = reference.simulate_vectorised(CASES[case], perts)
    _assert_agree(loop, vec, f"{case} loop vs vectorised")


@pytest.mark.parametrize("case", JAX_CASES)
def test_loop_matches_jax(case, jax_results):
    perts, results = jax_results
    expected = {key: value[:N_LOOP] for key, value in results(case).items()}
    _assert_agree(reference.simulate_loop(CASES[case], perts[:N_LOOP]), expected, f"{case} loop")


@pytest.mark.parametrize("case", JAX_CASES)
def test_vectorised_matches_jax(case, jax_results):
    perts, results = jax_results
    _assert_agree(
        reference.simulate_vectorised(CASES[case], perts), results(case), f"{case} vectorised"
    )


# Every belief (docs/model.md section 9a): the five choices in all their allowed
# combinations (a tracked trocar is a known one), 24 in all.
ALL_BELIEFS = [dict(trocar_position=t, placement_known=k, rcm=r, eye_reference=e,
                    trocar_angles=a)
               for t in ("eye_pose", "tracked") for k in (True, False)
               for r in ("true_trocar", "believed_trocar") for e in ("centre", "limbus")
               for a in ("registration", "placement") if not (t == "tracked" and not k)]


def _with_switches(params, belief, perts):
    """The JAX model with ``belief`` as traced switches (BeliefSwitches), in the one
    program that every belief shares."""
    scenario = replace(_scenario(params), belief=BeliefSwitches.of(BeliefModel(**belief)))
    return _results(_SWITCHES_ROWS(scenario, jnp.asarray(perts)))


_SWITCHES_ROWS = _rows_program()  # its own jit: the test counts its programs


def test_every_belief_as_switches_matches_the_oracle_in_one_program():
    """The sweep kind's belief options share one program (BeliefSwitches); under each of
    the 24 beliefs it must be that belief's model: the oracle's, which branches on the
    options in plain NumPy."""
    perts = _perturbations(N_LOOP, seed=5)
    for belief in ALL_BELIEFS:
        _assert_agree(reference.simulate_vectorised({**SWEEP, **belief}, perts),
                      _with_switches(SWEEP, belief, perts), f"switches {belief}")
    assert _SWITCHES_ROWS._cache_size() == 1  # one program for all of them


@pytest.mark.slow
@pytest.mark.parametrize("case", ["sweep_side3_polar", "belief_tracked_limbus_placement",
                                  "belief_unknown_placement"])
def test_switches_equal_the_static_belief_to_rounding(case, jax_results):
    """Where the belief is static each choice is its own program (only its branch
    traced); as switches both branches are computed and one selected: the same numbers
    to rounding."""
    perts, results = jax_results
    belief = {k: v for k, v in CASES[case].items() if k in ALL_BELIEFS[0]}
    got, expected = _with_switches(CASES[case], belief, perts), results(case)
    for key, value in expected.items():
        np.testing.assert_allclose(got[key], value, rtol=0, atol=1e-12, err_msg=key)


def test_limits_are_exercised():
    """The tight-limits case really hits the clips it is there for."""
    out = reference.simulate_vectorised(LIMITS, _perturbations(N_VECTOR, seed=3))
    assert np.any(np.isclose(np.abs(out["initial_position_mm"]), 3.0, rtol=0, atol=1e-12))
    assert np.any(np.isclose(out["theta_ini_deg"], 22.0, rtol=0, atol=1e-12))
    assert np.any(np.isclose(out["theta_ini_deg"], 24.0, rtol=0, atol=1e-12))
    image = reference.simulate_vectorised(IMAGE_SIDE9, _perturbations(10, seed=3))
    assert np.all(image["beta_deg"] == 10.0)  # tilt limited
