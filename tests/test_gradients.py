"""Derivatives of the smooth path of the workflow.

The smooth path: initial_position "exact", the nearest trocar at a point far from a switch,
no limit binding, targets through the image so that every one of the 21 error sources acts.
One function ``outputs(z)`` of z = (perturbation vector, theta and phi of the target centre;
the target sits at a fixed offset from the centre) is checked three ways:
jax.test_util.check_grads (fwd and rev, order 1) at a point off zero (the tip and view-centre
errors are norms, not differentiable at 0), jax.jacfwd against central finite differences,
and jacobian entries known in closed form.

``outputs`` calls a jitted simulate on a one-target image scenario with the structure that
test_properties uses, so jax compiles the model once for both; here only its derivatives
(jvp, vjp, and jacfwd's batched jvp) are compiled.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from errorlab.model.eye import FundusImage
from errorlab.model.robot import RobotModel, initial_position
from errorlab.model.scene import PERTURBATION_FIELDS, perturbation_from_vector
from errorlab.model.workflow import make_scenario, simulate

NP = len(PERTURBATION_FIELDS)
CENTRE0 = np.array([166.0, 130.0])
OFFSET = np.array([5.0, 25.0])  # target = centre + OFFSET (deg)
SC = make_scenario([CENTRE0 + OFFSET], CENTRE0, through_image=True,
                   image=FundusImage(d_pixel=1000.0, fov_deg=90.0),
                   robot=RobotModel(initial_position="exact"))
SIM = jax.jit(simulate)
Z0 = np.concatenate([np.random.default_rng(7).normal(scale=0.5, size=NP), CENTRE0])
Z0[PERTURBATION_FIELDS.index("eye_tilt_x_deg")] = 1.0  # keeps the view-centre error off zero


def trial(z):
    z = jnp.asarray(z)
    centre = z[NP:]
    sc = dataclasses.replace(SC, targets_deg=(centre + OFFSET)[None, :], centre_deg=centre)
    return SIM(sc, perturbation_from_vector(z[:NP]))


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


N_OUT = len(OUTPUTS)  # one target: every output is a scalar


@pytest.fixture(scope="module")
def jac():
    return np.asarray(jax.jacfwd(outputs)(jnp.asarray(Z0)))


def test_point_is_on_the_smooth_path():
    tr = trial(Z0)
    p, o = tr.plan, tr.outcome
    assert not bool(p.tilt_limited) and not bool(p.theta_ini_limited)
    assert not bool(p.initial_position_at_limit)
    assert not np.any(np.asarray(o.misses_retina))
    # the norms are away from zero
    assert float(o.tip_error_mm[0]) > 0.05
    assert float(o.visible_centre_error_mm) > 0.05
    # far from a trocar switch: half a degree or millimetre on any input keeps the trocar
    index = int(p.trocar_index)
    for j in range(NP + 2):
        for step in (-0.5, 0.5):
            z = Z0.copy()
            z[j] += step
            assert int(trial(z).plan.trocar_index) == index, j
    assert outputs(Z0).shape == (N_OUT,)


@pytest.mark.slow  # reverse mode compiles the model again; forward mode is checked fast
def test_check_grads_rev():
    # One random direction in the joint (perturbation, target angle) space, reverse mode;
    # forward mode is checked column by column against central differences below.
    check_grads(outputs, (jnp.asarray(Z0),), order=1, modes=("rev",))


def test_jacfwd_against_central_differences(jac):
    # Step h = 1e-5 (deg, mm or %): the outputs are O(10) deg/mm and smooth on the scale of a
    # degree, so the truncation error h^2 |f'''| / 6 is ~1e-10 and the rounding error
    # eps |f| / h ~ 2.2e-16 * 30 / 1e-5 ~ 1e-9; 1e-7 leaves a margin of 100.
    h = 1e-5
    cols = {name: PERTURBATION_FIELDS.index(name) for name in (
        "eye_tilt_x_deg", "trocar_roll_deg", "eye_radius_mm", "kappa_deg", "d_pixel_percent",
        "trocar_detection_ring_mm", "eye_detection_y_deg")}
    cols.update(theta=NP, phi=NP + 1)
    for name, j in cols.items():
        e = np.zeros_like(Z0)
        e[j] = h
        fd = (np.asarray(outputs(Z0 + e)) - np.asarray(outputs(Z0 - e))) / (2 * h)
        np.testing.assert_allclose(jac[:, j], fd, atol=1e-7, err_msg=name)
        assert np.max(np.abs(fd)) > 1e-3, name  # the source does act
    assert jac.shape == (N_OUT, NP + 2)


def test_jacobian_entries_in_closed_form(jac):
    col = PERTURBATION_FIELDS.index
    row = OUTPUTS.index
    # error = planned - (required - offset): d/d offset = 1; the plan does not see it
    assert jac[row("theta2_error_deg"), col("joint_offset_theta2_deg")] == pytest.approx(
        1.0, abs=1e-12)
    assert jac[row("theta4_error_deg"), col("joint_offset_theta4_deg")] == pytest.approx(
        1.0, abs=1e-12)
    assert jac[row("depth_error_mm"), col("joint_offset_depth_mm")] == pytest.approx(
        1.0, abs=1e-12)
    assert jac[row("theta2_deg"), col("joint_offset_theta2_deg")] == 0.0
    # bend: d/dx of deg(arctan(x / 15)) = (180 / pi) / (15 (1 + (x / 15)^2))
    x = Z0[col("instrument_offset_x_mm")]
    expected = np.degrees(1.0) / (15.0 * (1.0 + (x / 15.0) ** 2))
    assert jac[row("theta2_error_deg"), col("instrument_offset_x_mm")] == pytest.approx(
        expected, abs=1e-12)
    # the microscope level acts on the view only
    for name in ("theta2_error_deg", "theta4_error_deg", "tip_error_mm", "theta2_deg"):
        assert jac[row(name), col("microscope_level_x_deg")] == 0.0
    assert abs(jac[row("visible_centre_error_mm"), col("microscope_level_x_deg")]) > 1e-3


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
