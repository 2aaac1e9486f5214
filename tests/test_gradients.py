"""Derivatives of the smooth path of the workflow.

The smooth path: initial_position "exact", trocar_selection "soft" (at a point far from a
switch, where the soft weights are one-hot to rounding), no limit binding, targets through the
image so that every one of the 21 error sources acts. One function ``G(z)`` of
z = (perturbation vector, theta, phi of the target centre) is compiled once and its
derivatives are checked three ways: jax.test_util.check_grads (fwd and rev, order 1) at a
point off zero (the tip and view-centre errors are norms, not differentiable at 0), jax.jacfwd
against central finite differences, and jacobian entries known in closed form.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from errorlab.eye import FundusImage
from errorlab.plan import PlannerConfig
from errorlab.robot import RobotModel, initial_position
from errorlab.scene import PERTURBATION_FIELDS, perturbation_from_vector
from errorlab.workflow import make_scenario, simulate

NP = len(PERTURBATION_FIELDS)
CENTRE0 = np.array([166.0, 130.0])
SECOND = [172.0, 200.0]
SC = make_scenario([CENTRE0, SECOND], CENTRE0, through_image=True,
                   image=FundusImage(d_pixel=1000.0, fov_deg=90.0),
                   planner=PlannerConfig(trocar_selection="soft"),
                   robot=RobotModel(initial_position="exact"))
Z0 = np.concatenate([np.random.default_rng(7).normal(scale=0.5, size=NP), CENTRE0])
Z0[PERTURBATION_FIELDS.index("eye_tilt_x_deg")] = 1.0  # keeps the view-centre error off zero


def trial(z):
    centre = z[NP:]
    targets = jnp.stack([centre, jnp.asarray(SECOND)])
    sc = SC.__class__(**{**SC.__dict__, "targets_deg": targets, "centre_deg": centre})
    return simulate(sc, perturbation_from_vector(z[:NP]))


OUTPUTS = ["alpha_deg", "beta_deg", "theta_ini_deg", "gamma_deg", "initial_position_mm",
           "theta2_deg", "theta4_deg", "depth_mm", "theta2_error_deg", "theta4_error_deg",
           "depth_error_mm", "tip_error_mm", "tip_gap_mm", "visible_centre_error_mm"]


def outputs(z):
    tr = trial(z)
    vals = []
    for name in OUTPUTS:
        src = tr.plan if hasattr(tr.plan, name) else tr.outcome
        vals.append(jnp.atleast_1d(getattr(src, name)))
    return jnp.concatenate(vals)


G = jax.jit(outputs)
JAC = jax.jit(jax.jacfwd(outputs))
TRIAL = jax.jit(trial)


SIZES = {n: (2 if n.startswith(("theta2", "theta4", "depth", "tip")) else 1) for n in OUTPUTS}
N_OUT = sum(SIZES.values())


def _index(name, k=0):
    """Row of output ``name`` (k-th target) in G's result."""
    start = 0
    for n in OUTPUTS:
        if n == name:
            return start + k
        start += SIZES[n]
    raise KeyError(name)


def test_point_is_on_the_smooth_path():
    tr = TRIAL(jnp.asarray(Z0))
    p, o = tr.plan, tr.outcome
    assert not bool(p.tilt_limited) and not bool(p.theta_ini_limited)
    assert not bool(p.initial_position_at_limit)
    assert not np.any(np.asarray(o.misses_retina))
    w = np.asarray(p.trocar_weights)
    assert np.max(w) > 1 - 1e-12  # far from a trocar switch
    # the norms are away from zero
    assert np.min(np.asarray(o.tip_error_mm)) > 0.05
    assert float(o.visible_centre_error_mm) > 0.05
    assert G(jnp.asarray(Z0)).shape == (N_OUT,)


def test_check_grads_fwd_and_rev():
    # one random direction in the joint (perturbation, target angle) space per mode
    check_grads(G, (jnp.asarray(Z0),), order=1, modes=("fwd", "rev"))


def test_jacfwd_against_central_differences():
    # Step h = 1e-5 (deg, mm or %): the outputs are O(10) deg/mm and smooth on the scale of a
    # degree, so the truncation error h^2 |f'''| / 6 is ~1e-10 and the rounding error
    # eps |f| / h ~ 2.2e-16 * 30 / 1e-5 ~ 1e-9; 1e-7 leaves a margin of 100.
    h = 1e-5
    jac = np.asarray(JAC(jnp.asarray(Z0)))
    cols = {name: PERTURBATION_FIELDS.index(name) for name in (
        "eye_tilt_x_deg", "trocar_roll_deg", "eye_radius_mm", "kappa_deg", "d_pixel_percent",
        "trocar_detection_ring_mm", "eye_detection_y_deg")}
    cols.update(theta=NP, phi=NP + 1)
    for name, j in cols.items():
        e = np.zeros_like(Z0)
        e[j] = h
        fd = (np.asarray(G(jnp.asarray(Z0 + e))) - np.asarray(G(jnp.asarray(Z0 - e)))) / (2 * h)
        np.testing.assert_allclose(jac[:, j], fd, atol=1e-7, err_msg=name)
        assert np.max(np.abs(fd)) > 1e-3, name  # the source does act
    assert jac.shape == (N_OUT, NP + 2)


def test_jacobian_entries_in_closed_form():
    jac = np.asarray(JAC(jnp.asarray(Z0)))
    col = PERTURBATION_FIELDS.index
    # error = planned - (required - offset): d/d offset = 1; the plan does not see it
    for k in (0, 1):
        assert jac[_index("theta2_error_deg", k), col("joint_offset_theta2_deg")] == pytest.approx(
            1.0, abs=1e-12)
        assert jac[_index("theta4_error_deg", k), col("joint_offset_theta4_deg")] == pytest.approx(
            1.0, abs=1e-12)
        assert jac[_index("depth_error_mm", k), col("joint_offset_depth_mm")] == pytest.approx(
            1.0, abs=1e-12)
        assert jac[_index("theta2_deg", k), col("joint_offset_theta2_deg")] == 0.0
    # bend: d/dx of deg(arctan(x / 15)) = (180 / pi) / (15 (1 + (x / 15)^2))
    x = Z0[col("instrument_offset_x_mm")]
    expected = np.degrees(1.0) / (15.0 * (1.0 + (x / 15.0) ** 2))
    assert jac[_index("theta2_error_deg", 0), col("instrument_offset_x_mm")] == pytest.approx(
        expected, abs=1e-12)
    # the microscope level acts on the view only
    for name in ("theta2_error_deg", "theta4_error_deg", "tip_error_mm", "theta2_deg"):
        assert jac[_index(name), col("microscope_level_x_deg")] == 0.0


def test_exact_initial_position_derivative():
    # s0(gamma) solves centre(s0) = gamma, so ds0/dgamma = 1 / centre'(s0) with
    # centre'(s) = -(1 / 2L) (1 / (1 + a^2) + 1 / (1 + c^2)), a = (-S - s - b) / L,
    # c = (S - s - b) / L.
    robot = RobotModel(initial_position="exact")
    lev, s, b = robot.lever_mm, robot.stroke_mm, robot.stroke_offset_mm
    for gamma in (-0.07, 0.0, 0.05):
        s0 = float(initial_position(robot, gamma).position_mm)
        a, c = (-s - s0 - b) / lev, (s - s0 - b) / lev
        dcentre = -(0.5 / lev) * (1 / (1 + a**2) + 1 / (1 + c**2))
        got = float(jax.grad(lambda g: initial_position(robot, g).position_mm)(gamma))
        assert got == pytest.approx(1.0 / dcentre, rel=1e-10)
