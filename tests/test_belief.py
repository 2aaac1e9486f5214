"""The belief options of docs/model.md section 9a and the sources added with them: each
mechanism against the number the geometry predicts (expected values derived by hand
from the drawings of section 9a, not from the code's output).

The option mechanisms are measured on the NumPy oracle (``errorlab.reference``, written
from docs/model.md and checked against the JAX model under every option by
tests/test_reference.py), which needs no compilation per option; the JAX model itself
is checked here where a number or a gradient is its own (attachment, RCM offset,
reconstruction error, gradients)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from errorlab import reference
from errorlab.model.scene import BeliefModel, Perturbation
from errorlab.model.workflow import make_scenario, simulate, simulate_jit
from errorlab.seed.findings import SEED_CENTRE_DEG, SEED_TARGETS_DEG

COLUMNS = reference.PERTURBATION_FIELDS


def scenario(**belief):
    """The seed's sweep scenario with belief options, as the oracle's parameters."""
    return {"targets_deg": SEED_TARGETS_DEG, "centre_deg": SEED_CENTRE_DEG, **belief}


def run(params, **sources):
    x = np.zeros((1, len(COLUMNS)))
    for name, value in sources.items():
        x[0, COLUMNS.index(name)] = value
    return {k: v[0] for k, v in reference.simulate_vectorised(params, x).items()}


def slope(params, field, output, h=1.0):
    """Mean |d output / d source| over the targets by a central difference."""
    plus, minus = run(params, **{field: h})[output], run(params, **{field: -h})[output]
    return float(np.mean(np.abs(plus - minus) / (2 * h)))


def joint_size(sc, field):
    return max(slope(sc, field, "theta2_error_deg"), slope(sc, field, "theta4_error_deg"))


def test_defaults_are_errorlab_01():
    b = BeliefModel()
    assert (b.trocar_position, b.placement_known, b.rcm, b.eye_reference, b.trocar_angles) == \
        ("eye_pose", True, "true_trocar", "centre", "registration")


def test_eye_pose_error_is_a_frame_rotation_by_default():
    """Believed trocar and targets turn together: 1 deg of joint error per deg."""
    assert joint_size(scenario(), "eye_detection_x_deg") == pytest.approx(1.0, abs=0.02)


def test_tracked_trocar_halves_the_eye_pose_slope():
    """Only the targets turn about the centre; seen from the trocar on the far side of a
    target 10 deg from the pole, the direction turns by about half (inscribed angle)."""
    s = joint_size(scenario(trocar_position="tracked"), "eye_detection_x_deg")
    assert 0.4 < s < 0.6, s


def test_placement_reading_of_roll_is_about_half():
    reg = slope(scenario(), "trocar_roll_deg", "theta4_error_deg")
    place = slope(scenario(trocar_angles="placement"), "trocar_roll_deg", "theta4_error_deg")
    assert reg == pytest.approx(1.0, abs=1e-6)
    assert 0.4 < place < 0.6, place
    # yaw read as placement moves the trocar along the ring: theta2, about half too
    yaw = slope(scenario(trocar_angles="placement"), "trocar_yaw_deg", "theta2_error_deg")
    assert 0.4 < yaw < 0.6, yaw


def test_eye_centre_translation_cancels_only_with_the_default_belief():
    for field in ("eye_centre_x_mm", "eye_centre_detection_y_mm"):
        assert joint_size(scenario(), field) < 1e-9
        assert joint_size(scenario(rcm="believed_trocar"), field) > 0.5
    # a tracker sees the trocar where it is, the targets come from the believed centre:
    # a true and a believed translation both reach the joints
    assert joint_size(scenario(trocar_position="tracked"), "eye_centre_x_mm") > 0.5
    assert joint_size(scenario(trocar_position="tracked"), "eye_centre_detection_x_mm") > 0.5


def test_believed_rcm_insertion_error_is_the_translation():
    sc = make_scenario(SEED_TARGETS_DEG, SEED_CENTRE_DEG,
                       belief=BeliefModel(rcm="believed_trocar"))
    out = simulate_jit(sc, Perturbation(eye_centre_detection_z_mm=0.7)).outcome
    assert float(out.rcm_error_mm) == pytest.approx(0.7, abs=1e-12)
    assert run(scenario(), eye_centre_z_mm=0.7)["rcm_error_mm"] == 0.0


def test_believed_rcm_pivots_with_the_believed_eye():
    """RCM placed from the belief: the robot pivots at the turned trocar while the true
    target stays, so the joints see the target's turn from the far side, about e/2; with
    the limbus reference the believed eye is also shifted back, and the error is again
    about e (section 9a)."""
    s = joint_size(scenario(rcm="believed_trocar"), "eye_detection_x_deg")
    assert 0.4 < s < 0.6, s
    s = joint_size(scenario(rcm="believed_trocar", eye_reference="limbus"),
                   "eye_detection_y_deg")
    assert 0.95 < s < 1.2, s


def test_tracker_sees_a_placement():
    """Read as placement, roll moves the trocar; a tracker sees where it went."""
    assert joint_size(scenario(trocar_position="tracked", trocar_angles="placement"),
                      "trocar_roll_deg") < 1e-9


def test_limbus_reference_moves_the_believed_centre():
    """Referenced to the limbus, a rotation error e moves the believed centre by
    |(R_w - R_b)(0, 0, r)| = 2 r sin(e / 2) (eye untilted at the seed's centre)."""
    e = 2.0
    r = 12.1
    shift = 2 * r * np.sin(np.radians(e) / 2)
    # the believed eye turned about the limbus = turned about the centre and moved by
    # (R_w - R_b)(0, 0, r): with the RCM placed from the belief, the two RCMs differ by it
    centre = run(scenario(rcm="believed_trocar"), eye_detection_x_deg=e)
    limbus = run(scenario(rcm="believed_trocar", eye_reference="limbus"),
                 eye_detection_x_deg=e)
    moved = run(scenario(rcm="believed_trocar"), eye_detection_x_deg=e,
                eye_centre_detection_y_mm=r * np.sin(np.radians(e)),
                eye_centre_detection_z_mm=r * (1.0 - np.cos(np.radians(e))))
    assert np.hypot(r * np.sin(np.radians(e)), r * (np.cos(np.radians(e)) - 1)) == \
        pytest.approx(shift)
    for key in ("theta2_error_deg", "theta4_error_deg", "depth_error_mm", "rcm_error_mm"):
        np.testing.assert_allclose(limbus[key], moved[key], atol=1e-9, err_msg=key)
    assert abs(limbus["rcm_error_mm"] - centre["rcm_error_mm"]) > 0.05
    # with the default belief the whole believed eye only translates: no joint error
    assert joint_size(scenario(eye_reference="limbus"), "eye_detection_x_deg") == \
        pytest.approx(1.0, abs=0.02)


def test_unknown_placement_reaches_the_joints():
    known = joint_size(scenario(), "trocar_placement_meridian_mm")
    unknown = joint_size(scenario(placement_known=False), "trocar_placement_meridian_mm")
    # known: the planner re-plans from the planted trocar, only the eye radius of the
    # layout differs (nothing here); unknown: a 1 mm move of the RCM seen from ~22 mm
    assert known < 1e-6
    assert 1.5 < unknown < 4.0, unknown


def test_tracked_with_unknown_placement_is_refused():
    with pytest.raises(ValueError, match="tracker sees the planted trocar"):
        BeliefModel(trocar_position="tracked", placement_known=False)
    with pytest.raises(ValueError, match="allowed"):
        BeliefModel(rcm="elsewhere")


SEED = make_scenario(SEED_TARGETS_DEG, SEED_CENTRE_DEG)


def test_attachment_is_a_depth_bias():
    out = simulate_jit(SEED, Perturbation(instrument_attachment_mm=1.3)).outcome
    np.testing.assert_allclose(np.asarray(out.depth_error_mm), 1.3, atol=1e-12)
    np.testing.assert_allclose(np.asarray(out.theta2_error_deg), 0.0, atol=1e-12)


def test_axial_rcm_offset_moves_depth():
    """The RCM 1 mm out along the sclera normal: the needed depth grows by about
    cos(angle between the inward normal and the instrument) (24 to 34 deg here)."""
    out = simulate_jit(SEED, Perturbation(rcm_offset_axial_mm=1.0)).outcome
    z = -np.asarray(out.depth_error_mm)
    assert np.all((z > np.cos(np.radians(40))) & (z < 1.0)), z


def test_pitch_is_a_tilt_about_the_second_tangent():
    """A tilt about b (~ the robot's Y for the 3 o'clock trocar) reaches theta2 1:1."""
    assert slope(scenario(), "trocar_pitch_deg", "theta2_error_deg") > 0.8


def test_reconstruction_error_moves_the_polar_angles():
    d_theta, d_phi = 1.5, -2.0
    sc = SEED
    moved = make_scenario(np.asarray(SEED_TARGETS_DEG) + [d_theta, d_phi], SEED_CENTRE_DEG)
    plan = simulate_jit(sc, Perturbation(target_theta_deg=d_theta, target_phi_deg=d_phi)).plan
    ref = simulate_jit(moved).plan
    np.testing.assert_allclose(np.asarray(plan.theta2_deg), np.asarray(ref.theta2_deg),
                               atol=1e-9)
    np.testing.assert_allclose(np.asarray(plan.theta4_deg), np.asarray(ref.theta4_deg),
                               atol=1e-9)


@pytest.mark.parametrize("belief", [dict(trocar_position="tracked", rcm="believed_trocar",
                                         eye_reference="limbus", trocar_angles="placement")])
def test_gradients_with_the_options(belief):
    """jax.grad through simulate with respect to a scenario parameter and to the new
    sources agrees with central differences under the non-default options."""
    sc = make_scenario(SEED_TARGETS_DEG, SEED_CENTRE_DEG, belief=BeliefModel(**belief))
    x0 = Perturbation(eye_detection_x_deg=0.7, eye_centre_x_mm=0.2, trocar_roll_deg=1.0,
                      rcm_offset_axial_mm=0.3, target_theta_deg=0.4)

    @jax.jit  # one compilation for the gradient's and the differences' evaluations
    def f(ring_mm, x):
        s = jax.tree_util.tree_map(lambda v: v, sc)
        s = type(s)(**{**s.__dict__, "layout": type(s.layout)(ring_radius_mm=ring_mm,
                                                               offsets_deg=s.layout.offsets_deg,
                                                               side=s.layout.side)})
        return jnp.sum(simulate(s, x).outcome.theta2_error_deg ** 2)

    ring = float(sc.layout.ring_radius_mm)
    g = jax.grad(f, argnums=(0, 1))(ring, x0)
    h = 1e-5
    fd_ring = (f(ring + h, x0) - f(ring - h, x0)) / (2 * h)
    assert float(g[0]) == pytest.approx(float(fd_ring), rel=1e-5, abs=1e-8)
    for name in ("eye_centre_x_mm", "rcm_offset_axial_mm", "target_theta_deg",
                 "trocar_roll_deg"):
        v = getattr(x0, name)
        up = Perturbation(**{**x0.__dict__, name: v + h})
        down = Perturbation(**{**x0.__dict__, name: v - h})
        fd = (f(ring, up) - f(ring, down)) / (2 * h)
        assert float(getattr(g[1], name)) == pytest.approx(float(fd), rel=1e-5, abs=1e-8), name


def test_nominal_plan_is_the_simulated_plan_without_error():
    """``nominal_plan`` (its own, smaller program: the planner's half of the model) is
    the plan of the whole simulated trial with no error; the same program under random
    perturbations gives those trials' plans."""
    from errorlab.model import workflow

    rng = np.random.default_rng(0)
    names = ("eye_detection_x_deg", "trocar_roll_deg", "target_theta_deg",
             "eye_centre_y_mm", "robot_alignment_z_deg", "d_pixel_percent")
    pairs = [(workflow.nominal_plan(SEED), simulate_jit(SEED).plan)]
    for _ in range(3):
        x = Perturbation(**{n: float(rng.normal(0.0, 0.5)) for n in names})
        pairs.append((workflow._planned_jit(SEED, x), simulate_jit(SEED, x).plan))
    for got, want in pairs:
        assert type(got) is type(want)
        for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
            a, b = np.asarray(a), np.asarray(b)
            if a.dtype.kind in "biu":
                np.testing.assert_array_equal(a, b)
            else:
                np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
