"""Properties of the planner and the truth model over random targets (fixed NumPy seed).

Targets have theta in [150, 180] deg and any phi: N = 96 scenarios of a target and a
separate centre each, run one by one through a jitted simulate (one compilation per scenario
structure, shared with the other test modules), plus one vmapped function over 10^5 targets.

Symmetries (docs/model.md sections 2, 5-8), derived here:

* Let Rz = rotz(pi) = diag(-1, -1, 1). The 9 o'clock set-up is the 3 o'clock one turned by Rz:
  side-3 trocar i is at (-rho cos phi_i, rho sin phi_i, z) with phi_i = 90 + off_i and Rz maps
  it to the clock angle phi_i + 180 = 270 + off_i, the side-9 trocar i; F9 = rotz(pi) rotx(-ti)
  = Rz F3. Rz commutes with rotz and conjugates rotx(a) -> rotx(-a), roty(b) -> roty(-b), so a
  target c -> Rz c (phi -> phi + 180) gets alpha -> -alpha, beta -> -beta (Eq. (insertionvector)
  with x, y -> -x, -y), R(-alpha, -beta) = Rz R(alpha, beta) Rz^T, every world vector turns by
  Rz, the X distances used for the trocar choice keep their size, v_s = rotz(-psi) v is the
  same, so theta_ini, F^T v and hence theta2, theta4, Z are identical. The same holds under a
  perturbation with the eye tilt, eye detection and microscope-level angles negated (they are
  rotx/roty angles); the trocar frame (t = p x ez, n = p / |p|), the ring and meridian moves and
  rotz(robot_alignment) are covariant under Rz, the rest acts in the robot frame.
* The mirror between the sides: side 3 is symmetric under Mx = diag(-1, 1, 1) (its trocar
  offsets +-20 swap), and My = diag(1, -1, 1) = Rz Mx maps side-3 trocar (rho sin off,
  rho cos off, z) to (rho sin off, -rho cos off, z), the side-9 trocar with offset -off. For the
  target, My c maps phi -> -phi (phi = atan2(y, -x)), i.e. alpha -> -alpha, beta unchanged
  (My rotx(a) My = rotx(-a), My roty(b) My = roty(b)), so the tilted world is mirrored too.
  The frames: My F3 has columns (1, 0, 0), My (0, c, -s), My (0, s, c) while F9 = Rz F3 has
  (-1, 0, 0), (0, -c, -s), (0, -s, c): My F3 = F9 diag(-1, 1, 1) (theta_ini is unchanged since
  rotz(-pi) My v = diag(-1, 1, 1) v keeps the y and z components). So w9 = F9^T My v3 =
  diag(-1, 1, 1) w3: theta2 = arcsin(-w_x / k) changes sign, theta4 = atan2(w_y, -w_z) and
  Z = k do not; gamma changes sign and the chosen trocar index i becomes 2 - i.
"""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import rotx, roty

from errorlab.model.eye import (
    EyeGeometry,
    FundusImage,
    pixel_to_point,
    point_to_pixel,
    point_to_polar,
    polar_to_point,
)
from errorlab.model.robot import RobotModel
from errorlab.model.scene import (
    PERTURBATION_FIELDS,
    Perturbation,
    TrocarLayout,
    perturbation_from_vector,
)
from errorlab.model.workflow import make_scenario, simulate

R = 12.1
N = 96  # random scenarios per property
T = 1  # targets per scenario (besides the centre)
RNG_SEED = 20240611

# The scenarios are run one by one through one jitted simulate: with one target (and, for
# the image, initial_position "exact") the compilations are the ones test_plan, test_execute
# and test_gradients use too (jax caches them across jit wrappers of simulate).
SIM = jax.jit(simulate)
BASE = {
    (3, False): make_scenario([[170.0, 0.0]] * T, [170.0, 0.0]),
    (9, False): make_scenario([[170.0, 0.0]] * T, [170.0, 0.0], layout=TrocarLayout(side=9)),
    # a 90 deg image: every target (up to 30 deg from the pole, the fovea 6.8 deg off it) is
    # a click inside the disc
    (3, True): make_scenario([[170.0, 0.0]] * T, [170.0, 0.0], through_image=True,
                             image=FundusImage(d_pixel=1000.0, fov_deg=90.0),
                             robot=RobotModel(initial_position="exact")),
}

SD = dict(robot_alignment_z_deg=2.0, instrument_offset_x_mm=0.3, instrument_offset_y_mm=0.3,
          joint_offset_theta2_deg=1.0, joint_offset_theta4_deg=1.0, joint_offset_depth_mm=0.3,
          trocar_roll_deg=3.0, trocar_yaw_deg=3.0, trocar_placement_ring_mm=0.4,
          trocar_placement_meridian_mm=0.4, trocar_detection_ring_mm=0.2,
          trocar_detection_meridian_mm=0.2, eye_tilt_x_deg=2.0, eye_tilt_y_deg=2.0,
          eye_detection_x_deg=1.0, eye_detection_y_deg=1.0, kappa_deg=1.0, eye_radius_mm=0.4,
          d_pixel_percent=2.0, microscope_level_x_deg=1.0, microscope_level_y_deg=1.0,
          trocar_pitch_deg=3.0, eye_centre_x_mm=0.5, eye_centre_y_mm=0.5, eye_centre_z_mm=0.5,
          eye_centre_detection_x_mm=0.3, eye_centre_detection_y_mm=0.3,
          eye_centre_detection_z_mm=0.3, rcm_offset_axial_mm=0.5, rcm_offset_ring_mm=0.3,
          rcm_offset_meridian_mm=0.3, instrument_attachment_mm=0.5, target_theta_deg=1.0,
          target_phi_deg=2.0)
SD_VEC = np.array([SD[f] for f in PERTURBATION_FIELDS])


def random_targets(rng, n, t):
    th = rng.uniform(150.0, 180.0, (n, t))
    ph = rng.uniform(0.0, 360.0, (n, t))
    return np.stack([th, ph], axis=-1)


_RNG = np.random.default_rng(RNG_SEED)
TARGETS = random_targets(_RNG, N, T)
CENTRES = random_targets(_RNG, N, 1)[:, 0]
PERTURBATIONS = _RNG.normal(size=(N, len(PERTURBATION_FIELDS))) * SD_VEC


def perturbation(x, strong=False):
    """Perturbation of a vector: Python floats (as Perturbation() has), or float64 arrays as
    test_gradients passes them (the image runs share that compilation)."""
    if strong:
        return perturbation_from_vector(jnp.asarray(x, dtype=float))
    return Perturbation(**{n: float(v) for n, v in zip(PERTURBATION_FIELDS, x, strict=True)})


def scenario(key, targets, centre):
    return dataclasses.replace(BASE[key], targets_deg=jnp.asarray(targets, dtype=float),
                               centre_deg=jnp.asarray(centre, dtype=float))


def run(key, targets, centre, x=None):
    """Trials of N scenarios, stacked along a leading axis (NumPy)."""
    x = np.zeros((len(targets), len(PERTURBATION_FIELDS))) if x is None else x
    trials = [SIM(scenario(key, t, c), perturbation(xi, strong=key[1]))
              for t, c, xi in zip(targets, centre, x, strict=True)]
    return jax.tree_util.tree_map(lambda *a: np.stack([np.asarray(v) for v in a]), *trials)


@functools.cache
def nominal(key):
    return run(key, TARGETS, CENTRES)


def wrap180(a):
    return (np.asarray(a) + 180.0) % 360.0 - 180.0


# --- no perturbation: every error zero -----------------------------------------------------
@pytest.mark.parametrize("key", list(BASE))
def test_nominal_every_error_zero(key):
    tr = nominal(key)
    o = tr.outcome
    for name in ("theta2_error_deg", "theta4_error_deg", "depth_error_mm", "tip_error_mm",
                 "tip_gap_mm", "landing_offset_mm"):
        assert np.max(np.abs(getattr(o, name))) < 1e-9, name
    assert not np.any(o.misses_retina)
    # the view centre reaches the target centre wherever the tilt limit does not bind
    limited = tr.plan.tilt_limited
    assert 0 < limited.sum() < N  # both cases occur in the sample
    assert np.max(o.visible_centre_error_mm[~limited]) < 1e-9
    assert np.min(o.visible_centre_error_mm[limited]) > 1e-6
    # the truth model's visible flag agrees with the planner's
    np.testing.assert_array_equal(o.outside_visible, tr.plan.outside_visible)


# --- round trips ---------------------------------------------------------------------------
@pytest.mark.parametrize("compensate", [True, False])
def test_pixel_point_pixel_round_trip(compensate):
    rng = np.random.default_rng(RNG_SEED + 1)
    image = FundusImage(d_pixel=777.0, fov_deg=60.0, centre_x_px=401.5, centre_y_px=388.0)
    ang = rng.uniform(0, 2 * np.pi, 500)
    rad = 388.5 * np.sqrt(rng.uniform(0, 1, 500))
    px = np.stack([401.5 + rad * np.cos(ang), 388.0 + rad * np.sin(ang)], axis=1)
    eye = EyeGeometry(radius_mm=11.7, kappa_deg=6.0, nodal_mm=16.0)
    p = pixel_to_point(px, image, eye, compensate)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(p), axis=1), 11.7, atol=1e-12)
    back = np.asarray(point_to_pixel(p, image, eye, compensate))
    np.testing.assert_allclose(back, px, atol=1e-9)


def test_polar_point_polar_round_trip():
    rng = np.random.default_rng(RNG_SEED + 2)
    th = rng.uniform(90.0, 179.9, 1000)
    ph = rng.uniform(0.0, 360.0, 1000)
    p = polar_to_point(np.radians(th), np.radians(ph), R)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(p), axis=1), R, atol=1e-12)
    t2, p2 = point_to_polar(p)
    np.testing.assert_allclose(np.degrees(np.asarray(t2)), th, atol=1e-9)
    assert np.max(np.abs(wrap180(np.degrees(np.asarray(p2)) - ph))) < 1e-9
    assert np.all((np.asarray(p2) >= 0) & (np.asarray(p2) < 2 * np.pi))


# --- the planned tip lies on the retina ----------------------------------------------------
@pytest.mark.parametrize("key", [(3, False), (9, False)])
def test_planned_tip_on_the_retina(key):
    plan = nominal(key).plan
    t2, t4 = np.radians(plan.theta2_deg), np.radians(plan.theta4_deg)
    local = np.einsum("ntij,ntjk,k->nti", rotx(t4), roty(t2), np.array([0.0, 0.0, -1.0]))
    u = np.einsum("nij,ntj->nti", plan.robot_frame, local)
    tip = plan.rcm_world[:, None, :] + plan.depth_mm[..., None] * u
    np.testing.assert_allclose(np.linalg.norm(tip, axis=-1), R, atol=1e-9)
    # and it is the target, tilted by R = roty(beta) rotx(alpha)
    rot = roty(np.radians(plan.beta_deg)) @ rotx(np.radians(plan.alpha_deg))
    tg = np.asarray(polar_to_point(np.radians(TARGETS[..., 0]), np.radians(TARGETS[..., 1]), R))
    np.testing.assert_allclose(tip, np.einsum("nij,ntj->nti", rot, tg), atol=1e-9)
    # the RCM is a trocar on the sphere
    np.testing.assert_allclose(np.linalg.norm(plan.rcm_world, axis=-1), R, atol=1e-12)


# --- symmetries (derivation in the module docstring) ---------------------------------------
def mirror(a):
    """(theta, phi) -> (theta, -phi): the reflection My = diag(1, -1, 1)."""
    return np.stack([a[..., 0], (360.0 - a[..., 1]) % 360.0], axis=-1)


def turn(a):
    """(theta, phi) -> (theta, phi + 180): the rotation rotz(pi)."""
    return np.stack([a[..., 0], (a[..., 1] + 180.0) % 360.0], axis=-1)


def test_mirror_between_sides():
    p3 = nominal((3, False)).plan
    p9 = run((9, False), mirror(TARGETS), mirror(CENTRES)).plan
    np.testing.assert_allclose(p9.theta2_deg, -p3.theta2_deg, atol=1e-9)
    np.testing.assert_allclose(p9.theta4_deg, p3.theta4_deg, atol=1e-9)
    np.testing.assert_allclose(p9.depth_mm, p3.depth_mm, atol=1e-9)
    np.testing.assert_allclose(p9.alpha_deg, -p3.alpha_deg, atol=1e-9)
    np.testing.assert_allclose(p9.beta_deg, p3.beta_deg, atol=1e-9)
    np.testing.assert_allclose(p9.theta_ini_deg, p3.theta_ini_deg, atol=1e-9)
    np.testing.assert_allclose(p9.gamma_deg, -p3.gamma_deg, atol=1e-9)
    np.testing.assert_array_equal(p9.trocar_index, 2 - p3.trocar_index)
    # the property is not trivial: theta2 takes both signs across the sample
    assert np.min(p3.theta2_deg) < -1.0 < 1.0 < np.max(p3.theta2_deg)


NEGATED_UNDER_RZ = ("eye_tilt_x_deg", "eye_tilt_y_deg", "eye_detection_x_deg",
                    "eye_detection_y_deg", "microscope_level_x_deg", "microscope_level_y_deg")


@pytest.mark.parametrize("perturbed", [False, True])
def test_rotation_by_180_about_z_with_side_swap(perturbed):
    sign = np.array([-1.0 if f in NEGATED_UNDER_RZ else 1.0 for f in PERTURBATION_FIELDS])
    x = PERTURBATIONS if perturbed else np.zeros_like(PERTURBATIONS)
    a = run((3, False), TARGETS, CENTRES, x) if perturbed else nominal((3, False))
    b = run((9, False), turn(TARGETS), turn(CENTRES), x * sign)
    for name in ("theta2_deg", "theta4_deg", "depth_mm", "theta_ini_deg", "gamma_deg"):
        np.testing.assert_allclose(getattr(b.plan, name), getattr(a.plan, name), atol=1e-9,
                                   err_msg=name)
    np.testing.assert_array_equal(b.plan.trocar_index, a.plan.trocar_index)
    np.testing.assert_allclose(b.plan.alpha_deg, -a.plan.alpha_deg, atol=1e-9)
    np.testing.assert_allclose(b.plan.beta_deg, -a.plan.beta_deg, atol=1e-9)
    for name in ("theta2_error_deg", "theta4_error_deg", "depth_error_mm", "tip_error_mm",
                 "tip_gap_mm", "visible_centre_error_mm"):
        np.testing.assert_allclose(getattr(b.outcome, name), getattr(a.outcome, name),
                                   atol=1e-9, err_msg=name)
    if perturbed:  # the errors are not zero, so the comparison has teeth
        assert np.mean(np.abs(a.outcome.theta2_error_deg)) > 0.1


def test_function1_sources_do_nothing_with_polar_targets():
    x = np.zeros((N, len(PERTURBATION_FIELDS)))
    x[:, PERTURBATION_FIELDS.index("kappa_deg")] = 2.0
    x[:, PERTURBATION_FIELDS.index("d_pixel_percent")] = -3.0
    perturbed = run((3, False), TARGETS, CENTRES, x)
    for a, b in zip(jax.tree_util.tree_leaves(nominal((3, False))),
                    jax.tree_util.tree_leaves(perturbed), strict=True):
        np.testing.assert_array_equal(a, b)
    # through the image the same perturbation does act
    img = run((3, True), TARGETS, CENTRES, x).outcome
    assert np.mean(np.abs(img.tip_error_mm)) > 0.05


# --- vmap over 10^5 targets, jit against eager --------------------------------------------
VMAP_N = 100_000
_SC1 = make_scenario([[150.0, 140.0]], [150.0, 140.0])


@jax.jit
def _many(t):
    def one(t1):
        tr = simulate(dataclasses.replace(_SC1, targets_deg=t1[None], centre_deg=t1))
        return (tr.plan.theta2_deg[0], tr.plan.theta4_deg[0], tr.plan.depth_mm[0],
                tr.outcome.tip_error_mm[0])
    return jax.vmap(one)(t)


def test_vmap_1e5_targets_equals_loop():
    rng = np.random.default_rng(RNG_SEED + 3)
    t = random_targets(rng, VMAP_N, 1)[:, 0]
    t2, t4, z, tip = (np.asarray(v) for v in _many(jnp.asarray(t)))
    assert t2.shape == (VMAP_N,) and np.all(np.isfinite(t2))
    assert np.max(tip) < 1e-9  # every one of the 10^5 nominal plans lands
    for i in rng.choice(VMAP_N, 5, replace=False):
        plan = SIM(make_scenario([t[i]], t[i]), Perturbation()).plan
        assert float(plan.theta2_deg[0]) == pytest.approx(t2[i], abs=1e-10)
        assert float(plan.theta4_deg[0]) == pytest.approx(t4[i], abs=1e-10)
        assert float(plan.depth_mm[0]) == pytest.approx(z[i], abs=1e-10)


def test_jit_equals_eager():
    sc = make_scenario([[155.0, 120.0]], [160.0, 110.0])
    p = perturbation(PERTURBATIONS[5])
    eager, jitted = simulate(sc, p), SIM(sc, p)
    for a, b in zip(jax.tree_util.tree_leaves(eager), jax.tree_util.tree_leaves(jitted),
                    strict=True):
        a, b = np.asarray(a), np.asarray(b)
        if a.dtype == bool or np.issubdtype(a.dtype, np.integer):
            np.testing.assert_array_equal(a, b)
        else:
            np.testing.assert_allclose(a, b, atol=1e-10, rtol=1e-12)
    assert float(np.max(np.asarray(eager.outcome.tip_error_mm))) > 1e-3


def test_jit_lower_of_a_scenario_argument():
    sc = make_scenario([[170.0, 0.0]], [170.0, 0.0])
    jax.jit(simulate).lower(sc, Perturbation())


@pytest.mark.parametrize("case", ["polar_seed_sweep",
                                  pytest.param("image_45", marks=pytest.mark.slow),
                                  pytest.param("image_wide", marks=pytest.mark.slow)])
def test_model_is_finite_at_both_ends_of_every_source_range(case):
    """The physical ranges the study validator enforces (docs/model.md section 11) are
    ranges where the model holds: every output is finite with each source at either end
    of its range, alone, in scenarios of either target mode."""
    from errorlab.model.eye import FundusImage
    from errorlab.model.scene import PERTURBATION_FIELDS
    from errorlab.model.workflow import make_scenario
    from errorlab.propagate.problem import Problem
    from errorlab.sources import value_range

    four = [[170, 0], [170, 90], [170, 180], [170, 270]]
    sc = {"polar_seed_sweep": lambda: make_scenario(four, [180, 0]),
          "image_45": lambda: make_scenario(four, [180, 0], through_image=True),
          "image_wide": lambda: make_scenario([[140, 0], [130, 90], [135, 180], [150, 270]],
                                              through_image=True,
                                              image=FundusImage(1000.0, 120.0))}[case]()
    rows = []
    for i, name in enumerate(PERTURBATION_FIELDS):
        low, high, _ = value_range(name, sc)
        for v in (low, high):
            x = np.zeros(len(PERTURBATION_FIELDS))
            x[i] = v
            rows.append(x)
    ev = Problem(sc, {}).evaluate_jit(np.array(rows))
    bad = ~np.all(np.isfinite(np.asarray(ev.outputs)), axis=(1, 2))
    assert not bad.any(), [PERTURBATION_FIELDS[i // 2] for i in np.flatnonzero(bad)]
