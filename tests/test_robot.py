"""The robot (errorlab.model.robot): working angle, initial position, calibration (model.md 7, 10).

Expected values: the working-angle formula of model.md section 7 written out here in NumPy,
the seed's measured limits (seed-numbers.md) with the residuals model.md section 10 documents,
an independent Gauss-Newton fit of (L, b), a literal NumPy grid search and a bracketing root
solve (scipy.optimize.brentq) of centre(s0) = gamma.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq

from errorlab.model.robot import (
    LEVER_MM,
    STROKE_OFFSET_MM,
    RobotModel,
    calibrate_robot,
    grid_positions,
    initial_position,
    initial_position_bruteforce,
    theta4_limit_rad,
    working_angle_rad,
)

S = 13.5
SEED_ROWS = [(0.0, -9.86, 9.51), (5.90, -13.88, 5.39)]  # seed-numbers.md, measured
SEED_PLANNED_CENTRE = (5.90, -4.19)
DOC_RESIDUALS = [0.063, 0.045, -0.004, -0.031, -0.073]  # model.md section 10 (3 decimals)


def limits_deg(s0, lever=LEVER_MM, b=STROKE_OFFSET_MM, stroke=S):
    """model.md 7: theta2_min/max(s0) = arctan((-/+S - s0 - b) / L)."""
    lo = np.degrees(np.arctan((-stroke - s0 - b) / lever))
    hi = np.degrees(np.arctan((stroke - s0 - b) / lever))
    return lo, hi


def centre_deg(s0, lever=LEVER_MM, b=STROKE_OFFSET_MM, stroke=S):
    lo, hi = limits_deg(s0, lever, b, stroke)
    return 0.5 * (lo + hi)


@pytest.mark.parametrize("s0", [0.0, 5.90, -7.3, 13.5])
def test_working_angle_formula(s0):
    lo, hi = working_angle_rad(RobotModel(), s0)
    elo, ehi = limits_deg(s0)
    assert np.degrees(float(lo)) == pytest.approx(elo, abs=1e-12)
    assert np.degrees(float(hi)) == pytest.approx(ehi, abs=1e-12)


def test_working_angle_against_seed_within_documented_residuals():
    model = []
    for s0, _, _ in SEED_ROWS:
        lo, hi = working_angle_rad(RobotModel(), s0)
        model += [np.degrees(float(lo)), np.degrees(float(hi))]
    seed = [v for _, lo, hi in SEED_ROWS for v in (lo, hi)]
    res = np.array(model) - np.array(seed)
    # model.md prints the residuals rounded to 3 decimals.
    np.testing.assert_allclose(res, DOC_RESIDUALS[:4], atol=5e-4 + 1e-9)
    assert np.max(np.abs(res)) < 0.07  # within 0.07 deg of every measured limit


def test_planned_centre_residual_and_rms():
    c = centre_deg(SEED_PLANNED_CENTRE[0])
    assert c - SEED_PLANNED_CENTRE[1] == pytest.approx(DOC_RESIDUALS[4], abs=5e-4)
    fit = calibrate_robot()
    np.testing.assert_allclose(fit.residuals_deg, DOC_RESIDUALS, atol=5e-4 + 1e-9)
    assert fit.rms_deg == pytest.approx(0.049, abs=5e-4)


def _gauss_newton_fit():
    """Independent least squares of (L, b) to the five rows (numerical Jacobian)."""
    s0 = np.array([0.0, 0.0, 5.90, 5.90, 5.90])
    seed = np.array([-9.86, 9.51, -13.88, 5.39, -4.19])

    def model(p):
        lever, b = p
        lo0, hi0 = limits_deg(0.0, lever, b)
        lo1, hi1 = limits_deg(5.90, lever, b)
        return np.array([lo0, hi0, lo1, hi1, 0.5 * (lo1 + hi1)])

    assert s0.size == seed.size
    p = np.array([80.0, 0.0])
    for _ in range(50):
        r = model(p) - seed
        jac = np.empty((5, 2))
        for j in range(2):
            h = np.zeros(2)
            h[j] = 1e-6 * max(1.0, abs(p[j]))
            jac[:, j] = (model(p + h) - model(p - h)) / (2 * h[j])
        step = np.linalg.lstsq(jac, -r, rcond=None)[0]
        p = p + step
        if np.max(np.abs(step)) < 1e-12:
            break
    return p


def test_calibrate_robot_reproduces_constants():
    fit = calibrate_robot()
    assert fit.lever_mm == pytest.approx(LEVER_MM, abs=1e-3)
    assert fit.stroke_offset_mm == pytest.approx(STROKE_OFFSET_MM, abs=1e-3)
    lever, b = _gauss_newton_fit()
    assert lever == pytest.approx(fit.lever_mm, abs=1e-4)
    assert b == pytest.approx(fit.stroke_offset_mm, abs=1e-5)
    assert lever == pytest.approx(LEVER_MM, abs=1e-3)
    assert b == pytest.approx(STROKE_OFFSET_MM, abs=1e-3)


def test_theta4_limit():
    assert np.degrees(float(theta4_limit_rad(RobotModel()))) == pytest.approx(
        np.degrees(np.arctan(13.5 / LEVER_MM)), abs=1e-12)
    # arctan(13.5 / 79.1793) = 9.676 deg
    assert np.degrees(float(theta4_limit_rad(RobotModel()))) == pytest.approx(9.676, abs=1e-3)


def test_grid_is_the_seeds():
    g = np.asarray(grid_positions(RobotModel()))
    assert g.size == 271
    assert g[0] == pytest.approx(-13.5, abs=1e-12) and g[-1] == pytest.approx(13.5, abs=1e-12)
    np.testing.assert_allclose(np.diff(g), 0.1, atol=1e-12)


def test_centre_strictly_decreasing():
    g = np.linspace(-13.5, 13.5, 2701)
    assert np.all(np.diff(centre_deg(g)) < 0)


GRID_ROBOT = RobotModel()
EXACT_ROBOT = RobotModel(initial_position="exact")
_grid = jax.jit(jax.vmap(lambda g: initial_position(GRID_ROBOT, g)))
_exact = jax.jit(jax.vmap(lambda g: initial_position(EXACT_ROBOT, g)))
_brute = jax.jit(lambda g: initial_position_bruteforce(GRID_ROBOT, g))

# centre(-13.5) ~ +9.3 deg and centre(13.5) ~ -9.4 deg: beyond those the stroke cannot centre.
GAMMAS_DEG = np.concatenate([
    np.random.default_rng(11).uniform(-16.0, 16.0, 3000),
    [0.0, -4.19, -4.244343, 9.0, -9.0, 15.0, -15.0, 30.0, -30.0],
])


def _numpy_grid_search(gamma_deg):
    grid = np.arange(-135, 136) * 0.1
    err = np.abs(centre_deg(grid)[None, :] - np.asarray(gamma_deg)[:, None])
    return grid[np.argmin(err, axis=1)]


def test_grid_equals_bruteforce_on_random_gammas():
    g = jnp.radians(jnp.asarray(GAMMAS_DEG))
    fast = np.asarray(_grid(g).position_mm)
    brute = np.asarray(_brute(g))
    np.testing.assert_array_equal(fast, brute)
    np.testing.assert_allclose(fast, _numpy_grid_search(GAMMAS_DEG), atol=1e-12)
    beyond = np.abs(GAMMAS_DEG) > 9.5
    assert beyond.sum() > 100  # the sample does go past the stroke limit
    np.testing.assert_allclose(np.abs(fast[beyond]), 13.5, atol=1e-12)


def test_exact_solves_centre_equals_gamma():
    g = jnp.radians(jnp.asarray(GAMMAS_DEG))
    out = _exact(g)
    pos, at_limit = np.asarray(out.position_mm), np.asarray(out.at_stroke_limit)
    inside = ~at_limit
    assert inside.sum() > 1000 and at_limit.sum() > 100
    np.testing.assert_allclose(centre_deg(pos[inside]), GAMMAS_DEG[inside], atol=1e-9)
    # outside, the flag is set and the position sits at the end of the stroke on gamma's side
    lo_c, hi_c = centre_deg(13.5), centre_deg(-13.5)
    assert np.all((GAMMAS_DEG[at_limit] > hi_c) | (GAMMAS_DEG[at_limit] < lo_c))
    assert np.all((GAMMAS_DEG[inside] <= hi_c + 1e-9) & (GAMMAS_DEG[inside] >= lo_c - 1e-9))
    np.testing.assert_allclose(pos[at_limit], np.where(GAMMAS_DEG[at_limit] > 0, -13.5, 13.5),
                               atol=1e-12)


@pytest.mark.parametrize("gamma_deg", [-4.19, 0.0, 3.3, -8.8])
def test_exact_against_brentq(gamma_deg):
    root = brentq(lambda s: centre_deg(s) - gamma_deg, -13.5, 13.5, xtol=1e-14)
    got = float(initial_position(EXACT_ROBOT, np.radians(gamma_deg)).position_mm)
    assert got == pytest.approx(root, abs=1e-9)


def test_seed_gamma_grid_position():
    # With the calibrated lever, centre(5.80) is closer to -4.19 deg than centre(5.90) (the
    # documented -0.073 deg residual of the planned-centre row exceeds half a grid step's
    # change of the centre, ~0.036 deg): errorlab's grid picks 5.80 for the seed's gamma.
    c58, c59 = centre_deg(5.8), centre_deg(5.9)
    assert abs(c58 + 4.19) < abs(c59 + 4.19)
    assert float(initial_position(GRID_ROBOT, np.radians(-4.19)).position_mm) == pytest.approx(
        5.8, abs=1e-12)


def test_default_constants_are_the_documented_ones():
    assert LEVER_MM == pytest.approx(79.1793, abs=1e-9)
    assert STROKE_OFFSET_MM == pytest.approx(0.17213, abs=1e-9)
    assert RobotModel().stroke_mm == 13.5 and RobotModel().grid_step_mm == 0.1
