"""The truth model (errorlab.model.execute via workflow.simulate) on cases worked out by hand.

Most cases use the posterior-pole target with the main 3 o'clock trocar, where the geometry
has closed forms (docs/model.md section 9): the RCM is p = (0, rho, z_t), the chord to the
pole v = (0, -rho, -h) with h = r + z_t, |v| = Z0 = sqrt(2 r h), theta_ini = atan(rho / h),
the robot's x axis is the world X and the instrument's chord length from p in a direction u
is -2 p.u.
"""

import jax
import numpy as np
import pytest
from helpers import rodrigues, rotx

from errorlab.model.execute import Instrument, bend_angle_rad
from errorlab.model.plan import PlannerConfig
from errorlab.model.scene import Perturbation
from errorlab.model.workflow import make_scenario, simulate

R = 12.1
RHO = 3.0 / np.sin(np.radians(20.0))
ZT = np.sqrt(R**2 - RHO**2)
H = R + ZT
Z0 = np.hypot(RHO, H)
TI = np.arctan2(RHO, H)
RCM = np.array([0.0, RHO, ZT])
POLE = np.array([0.0, 0.0, -R])
d2r, r2d = np.radians, np.degrees
SC = make_scenario([[180.0, 0.0]], [180.0, 0.0])
SIM = jax.jit(simulate)  # shares its compilation with test_plan and errorlab.seed.paper


def run(**p):
    return SIM(SC, Perturbation(**p))


def out_scalars(trial):
    o = trial.outcome
    return (float(o.theta2_error_deg[0]), float(o.theta4_error_deg[0]),
            float(o.depth_error_mm[0]), float(o.tip_error_mm[0]), float(o.tip_gap_mm[0]))


def test_closed_forms_of_the_pole_case():
    assert Z0 == pytest.approx(np.sqrt(2 * R * H), abs=1e-12)  # rho^2 + h^2 = 2 r h
    plan = run().plan
    np.testing.assert_allclose(np.asarray(plan.rcm_world), RCM, atol=1e-12)
    assert float(plan.depth_mm[0]) == pytest.approx(Z0, abs=1e-12)
    assert float(plan.theta_ini_deg) == pytest.approx(r2d(TI), abs=1e-12)


def test_bend_angle_seed_value():
    b = r2d(float(bend_angle_rad(0.5, Instrument())))
    assert abs(b - 1.91) < 0.01  # seed Eq. (error2): 1.91 deg
    assert b == pytest.approx(r2d(np.arctan(0.5 / 15.0)), abs=1e-12)
    assert r2d(float(bend_angle_rad(-0.8, Instrument(50.0, 20.0)))) == pytest.approx(
        r2d(np.arctan(-0.8 / 30.0)), abs=1e-12)


@pytest.mark.parametrize("delta", [1.5, -3.0])
def test_joint_offset_theta2(delta):
    # error = theta2 - (r2 - delta) with r2 = theta2: exactly delta. The executed direction
    # u' = F roty(delta) (0, 0, -1); the robot x axis is world X and p_x = 0, so the chord is
    # -2 p.u' = Z0 cos(delta) and the landing point is Z0 sin(delta) from the target.
    e2, e4, ez, tip, gap = out_scalars(run(joint_offset_theta2_deg=delta))
    d = d2r(delta)
    assert e2 == pytest.approx(delta, abs=1e-10)
    assert e4 == pytest.approx(0.0, abs=1e-10) and ez == pytest.approx(0.0, abs=1e-10)
    assert tip == pytest.approx(Z0 * abs(np.sin(d)), abs=1e-10)
    assert gap == pytest.approx(Z0 * (np.cos(d) - 1.0), abs=1e-10)


def test_joint_offset_theta4():
    delta = 2.0
    e2, e4, ez, tip, gap = out_scalars(run(joint_offset_theta4_deg=delta))
    d = d2r(delta)
    frame = rotx(-TI)
    u = frame @ rotx(d) @ np.array([0, 0, -1.0])
    s = -2 * RCM @ u
    assert e4 == pytest.approx(delta, abs=1e-10)
    assert e2 == pytest.approx(0.0, abs=1e-10) and ez == pytest.approx(0.0, abs=1e-10)
    assert gap == pytest.approx(s - Z0, abs=1e-10)
    assert tip == pytest.approx(np.linalg.norm(RCM + s * u - POLE), abs=1e-10)


@pytest.mark.parametrize("delta, wrapped", [(179.0, 179.0), (200.0, -160.0), (-250.0, 110.0)])
def test_joint_errors_are_wrapped_to_plus_minus_180(delta, wrapped):
    # The errors are the angle of (sin, cos)(commanded - true) (docs/model.md section 9):
    # planned minus required is the offset itself, wrapped to (-180, 180] deg.
    e2, e4, *_ = out_scalars(run(joint_offset_theta4_deg=delta))
    assert e4 == pytest.approx(wrapped, abs=1e-9)
    e2, *_ = out_scalars(run(joint_offset_theta2_deg=delta))
    assert e2 == pytest.approx(wrapped, abs=1e-9)


def test_joint_offset_depth():
    e2, e4, ez, tip, gap = out_scalars(run(joint_offset_depth_mm=0.7))
    assert ez == pytest.approx(0.7, abs=1e-12)
    assert gap == pytest.approx(-0.7, abs=1e-10)  # the command would pierce by 0.7 mm
    assert tip == pytest.approx(0.0, abs=1e-9)
    assert e2 == pytest.approx(0.0, abs=1e-10) and e4 == pytest.approx(0.0, abs=1e-10)


def test_instrument_offsets_are_joint_offsets():
    bend = r2d(np.arctan(0.5 / 15.0))
    e2, e4, _, tip, _ = out_scalars(run(instrument_offset_x_mm=0.5))
    assert e2 == pytest.approx(bend, abs=1e-10) and e4 == pytest.approx(0.0, abs=1e-10)
    assert tip == pytest.approx(Z0 * np.sin(d2r(bend)), abs=1e-10)
    e2, e4, _, _, _ = out_scalars(run(instrument_offset_y_mm=-0.5))
    assert e4 == pytest.approx(-bend, abs=1e-10) and e2 == pytest.approx(0.0, abs=1e-10)


@pytest.mark.parametrize("roll", [3.0, -5.0])
def test_trocar_roll_gives_theta4_error(roll):
    # The ring tangent at the untilted main trocar is +X, so the registered frame is
    # rotx(roll) F = rotx(roll - theta_ini): the chord, straight down F's -z, has
    # theta4 = -roll in it and the planned theta4 = 0 is off by +roll.
    e2, e4, ez, _, _ = out_scalars(run(trocar_roll_deg=roll))
    assert e4 == pytest.approx(roll, abs=1e-10)
    assert e2 == pytest.approx(0.0, abs=1e-10) and ez == pytest.approx(0.0, abs=1e-10)


def test_trocar_yaw_mainly_theta2():
    yaw = d2r(4.0)
    n = RCM / R
    w = rotx(TI) @ rodrigues(n, -yaw) @ (POLE - RCM)  # F'^T v with F' = rot(n, yaw) F
    r2, r4 = np.arcsin(-w[0] / Z0), np.arctan2(w[1], -w[2])
    e2, e4, ez, _, _ = out_scalars(run(trocar_yaw_deg=4.0))
    assert e2 == pytest.approx(-r2d(r2), abs=1e-10)
    assert e4 == pytest.approx(-r2d(r4), abs=1e-10)
    assert ez == pytest.approx(0.0, abs=1e-10)
    assert abs(e2) > 5 * abs(e4)  # the seed's finding (4b)


@pytest.mark.parametrize("az", [2.0, -6.0])
def test_robot_alignment_about_z(az):
    # rotz(-az) v = (-rho sin az, -rho cos az, -h); in F (rotx(theta_ini)):
    # w_x = -rho sin az, w_y = rho h (1 - cos az) / Z0, -w_z = (rho^2 cos az + h^2) / Z0.
    a = d2r(az)
    r2 = np.arcsin(RHO * np.sin(a) / Z0)
    r4 = np.arctan2(RHO * H * (1 - np.cos(a)), RHO**2 * np.cos(a) + H**2)
    e2, e4, ez, _, _ = out_scalars(run(robot_alignment_z_deg=az))
    assert e2 == pytest.approx(-r2d(r2), abs=1e-10)
    assert e4 == pytest.approx(-r2d(r4), abs=1e-10)
    assert ez == pytest.approx(0.0, abs=1e-10)
    # the seed's finding (1): theta2 only, to first order (theta4 grows as 1 - cos az)
    assert abs(e4) < 0.1 * abs(e2)


@pytest.mark.parametrize("field, delta", [("eye_tilt_x_deg", 2.0), ("eye_tilt_y_deg", -3.0)])
def test_eye_tilt_error_with_exact_detection(field, delta):
    # The detector reports the achieved pose, so the plan is made in the true world: no joint
    # or tip error. The view centre moves by -delta in the world while the target moves by
    # +delta: they are 2 r sin(delta) apart.
    trial = run(**{field: delta})
    for v in out_scalars(trial):
        assert abs(v) < 1e-9
    assert float(trial.outcome.visible_centre_error_mm) == pytest.approx(
        2 * R * abs(np.sin(d2r(delta))), abs=1e-10)


@pytest.mark.parametrize("field", ["microscope_level_x_deg", "microscope_level_y_deg"])
def test_microscope_level_moves_only_the_view(field):
    trial = run(**{field: 1.5})
    for v in out_scalars(trial):
        assert abs(v) < 1e-9
    # the view axis turns by 1.5 deg about the eye centre: chord 2 r sin(0.75 deg)
    assert float(trial.outcome.visible_centre_error_mm) == pytest.approx(
        2 * R * np.sin(d2r(0.75)), abs=1e-10)


def test_eye_detection_error():
    # The planner believes alpha_b = delta: rotx(delta) turns the chord's angle from the
    # vertical to theta_ini - delta, so the frame is rotx(-(theta_ini - delta)). In the true
    # (untilted) world the chord in that frame is -Z0 (0, sin delta, cos delta): r4 = -delta.
    delta = 2.0
    trial = run(eye_detection_x_deg=delta)
    assert float(trial.plan.theta_ini_deg) == pytest.approx(r2d(TI) - delta, abs=1e-10)
    e2, e4, ez, _, _ = out_scalars(trial)
    assert e4 == pytest.approx(delta, abs=1e-10)
    assert e2 == pytest.approx(0.0, abs=1e-10) and ez == pytest.approx(0.0, abs=1e-10)
    # the instrument follows the believed chord: from p along -(0, sin(ti - d), cos(ti - d))
    u = -np.array([0.0, np.sin(TI - d2r(delta)), np.cos(TI - d2r(delta))])
    s = -2 * RCM @ u
    assert float(trial.outcome.tip_error_mm[0]) == pytest.approx(
        np.linalg.norm(RCM + s * u - POLE), abs=1e-10)


def test_eye_radius_error_with_polar_targets():
    dr = 0.4
    r1 = R + dr
    z1 = np.sqrt(r1**2 - RHO**2)
    v = np.array([0.0, -RHO, -(r1 + z1)])  # true chord: true trocar to the true pole
    w = rotx(TI) @ v
    r4 = np.arctan2(w[1], -w[2])
    e2, e4, ez, _, _ = out_scalars(run(eye_radius_mm=dr))
    assert e2 == pytest.approx(0.0, abs=1e-10)
    assert e4 == pytest.approx(-r2d(r4), abs=1e-10)
    assert ez == pytest.approx(Z0 - np.linalg.norm(v), abs=1e-10)


def test_trocar_placement_alone_is_seen_by_the_planner():
    # Placement moves the world and the (correct) detection alike: the plan changes but lands.
    trial = run(trocar_placement_ring_mm=0.6, trocar_placement_meridian_mm=-0.4)
    assert not np.allclose(np.asarray(trial.plan.rcm_world), RCM, atol=1e-3)
    for v in out_scalars(trial):
        assert abs(v) < 1e-9
    # detection of the same size is not: the joints are off
    e2, e4, _, tip, _ = out_scalars(run(trocar_detection_ring_mm=0.6))
    assert abs(e2) + abs(e4) > 0.1 and tip > 0.05


def test_instrument_pointing_out_of_the_eye_misses():
    # theta4 offset of 180 deg with theta2 = 0 reverses the direction (rotx(pi) (0,0,-1) =
    # (0,0,1)): the line leaves the eye, s_hit := Ze = Z0, and the tip ends at p - Z0 u,
    # 2 Z0 from the target.
    trial = run(joint_offset_theta4_deg=180.0)
    assert bool(trial.outcome.misses_retina[0])
    assert float(trial.outcome.tip_gap_mm[0]) == pytest.approx(0.0, abs=1e-12)
    assert float(trial.outcome.tip_error_mm[0]) == pytest.approx(2 * Z0, abs=1e-9)
    assert not bool(run(joint_offset_theta4_deg=5.0).outcome.misses_retina[0])


def test_landing_offset_is_the_tip_error():
    sc = make_scenario([[160.0, 40.0]], [165.0, 10.0])
    trial = SIM(sc, Perturbation(trocar_yaw_deg=3.0, eye_detection_y_deg=1.0))
    o = trial.outcome
    np.testing.assert_allclose(np.linalg.norm(np.asarray(o.landing_offset_mm), axis=1),
                               np.asarray(o.tip_error_mm), atol=1e-12)
    assert np.all(np.asarray(o.tip_error_mm) > 1e-3)


def _hit_point(rcm, u):
    return rcm - 2 * (rcm @ u) * u


def test_soft_selection_nominal_lands_between_trocars():
    # Centre (156, 180): after the limited tilt (beta = 10) c'_x = r sin 14 = 2.93 mm lies
    # near the middle of the main trocar (1.45) and the +20 one (4.40) along X, so the soft
    # weights are about (0, 0.46, 0.54).
    sc = make_scenario([[156.0, 180.0]], [156.0, 180.0],
                       planner=PlannerConfig(trocar_selection="soft"))
    trial = simulate(sc)  # eager: the only soft-selection run of the suite
    w = np.asarray(trial.plan.trocar_weights)
    assert w[1] > 0.2 and w[2] > 0.2  # the blend is real here
    rcm = np.asarray(trial.plan.rcm_world)
    assert np.linalg.norm(rcm) < R - 0.05  # the blended RCM is inside the eye (12.004 mm)
    assert float(trial.outcome.tip_error_mm[0]) < 1e-9
    assert abs(float(trial.outcome.tip_gap_mm[0])) < 1e-9
