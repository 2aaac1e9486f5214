"""Functions 2-5 (errorlab.model.scene, errorlab.model.plan) against values worked out by hand.

The expected values come from docs/model.md sections 2, 5-8 written out here in NumPy
(``plan_by_hand``), from closed forms (theta_ini for the posterior pole, the tilt that brings a
target on an axis to the view centre) and from hand-made vectors in the robot frame.
"""

import dataclasses

import jax
import numpy as np
import pytest
from helpers import rotx, roty, rotz

from errorlab.model.eye import polar_to_point
from errorlab.model.plan import (
    PlannerConfig,
    eye_tilt,
    instrument_direction,
    joint_angles,
    robot_frame,
    select_trocar,
    visible_centre_body,
)
from errorlab.model.robot import LEVER_MM
from errorlab.model.scene import (
    Perturbation,
    TrocarLayout,
    displace_on_sphere,
    displaced_trocars,
    tilt_matrix,
    trocar_frame,
    trocar_positions,
)
from errorlab.model.workflow import make_scenario, simulate
from errorlab.seed.paper import paper_rows

R = 12.1
RHO = 3.0 / np.sin(np.radians(20.0))
ZT = np.sqrt(R**2 - RHO**2)
CFG = PlannerConfig()
d2r, r2d = np.radians, np.degrees

# One compiled simulate per scenario structure (jax caches the compilation across jit
# wrappers of simulate, here, in the other test modules and in errorlab.seed.paper). Every run has
# one target, so this module compiles it twice (sides 3 and 9).
SIM = jax.jit(simulate)
PER_TARGET = ("theta2_deg", "theta4_deg", "theta2_sincos", "theta4_sincos", "depth_mm",
              "outside_working_angle", "outside_visible", "depth_out_of_range")


def plan_of(sc):
    """The plan of a scenario, run target by target: the targets do not interact (Functions
    3-4 depend on the centre only), so the per-target fields are concatenated and the others
    must agree exactly between the runs."""
    plans = [SIM(dataclasses.replace(sc, targets_deg=sc.targets_deg[j:j + 1]),
                 Perturbation()).plan for j in range(sc.targets_deg.shape[0])]
    fields = {}
    for name in plans[0]._fields:
        vals = [np.asarray(getattr(p, name)) for p in plans]
        if name in PER_TARGET:
            fields[name] = np.concatenate(vals)
        else:
            for v in vals[1:]:
                np.testing.assert_array_equal(v, vals[0], err_msg=name)
            fields[name] = vals[0]
    return plans[0]._replace(**fields)


def polar(theta_deg, phi_deg, r=R):
    t, p = d2r(theta_deg), d2r(phi_deg)
    return r * np.array([-np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)])


def plan_by_hand(targets_deg, centre_deg, side=3, tilt_limit=10.0):
    """Functions 3-5 for the nominal case, written from docs/model.md sections 5-8."""
    c = polar(*centre_deg)
    ts = np.array([polar(*t) for t in targets_deg])
    a_req = 0.5 * np.arcsin(-c[1] / R)
    b_req = 0.5 * np.arcsin(c[0] / (R * np.cos(2 * a_req)))
    lim = d2r(tilt_limit)
    a, b = np.clip(a_req, -lim, lim), np.clip(b_req, -lim, lim)
    rot = roty(b) @ rotx(a)
    phi_side = 90.0 if side == 3 else 270.0
    phis = d2r(phi_side + np.array([-20.0, 0.0, 20.0]))
    tro = np.stack([-RHO * np.cos(phis), RHO * np.sin(phis), np.full(3, ZT)], axis=1)
    tro_w, c_w, t_w = tro @ rot.T, rot @ c, ts @ rot.T
    sel = int(np.argmin(np.abs(tro_w[:, 0] - c_w[0])))
    rcm = tro_w[sel]
    v = c_w - rcm
    psi = 0.0 if side == 3 else np.pi
    vs = rotz(-psi) @ v
    ti_req = np.arctan2(-vs[1], -vs[2])
    ti = np.clip(ti_req, d2r(15.0), d2r(31.0))
    frame = rotz(psi) @ rotx(-ti)

    def joints(vec):
        w = frame.T @ vec
        k = np.linalg.norm(w)
        return np.arcsin(-w[0] / k), np.arctan2(w[1], -w[2]), k

    gamma = joints(v)[0]
    j = np.array([joints(t - rcm) for t in t_w])
    return dict(alpha=r2d(a), beta=r2d(b), alpha_req=r2d(a_req), beta_req=r2d(b_req),
                sel=sel, rcm=rcm, theta_ini_req=r2d(ti_req), theta_ini=r2d(ti), gamma=r2d(gamma),
                theta2=r2d(j[:, 0]), theta4=r2d(j[:, 1]), depth=j[:, 2], frame=frame,
                limited=bool(abs(a_req) > lim or abs(b_req) > lim))


# --- Function 3 --------------------------------------------------------------------------
@pytest.mark.parametrize(
    "theta, phi, alpha, beta",
    [
        # target on +Y (3 o'clock) 12 deg from the pole: y = r sin 12, so
        # alpha = 1/2 arcsin(-sin 12) = -6 deg, beta = 1/2 arcsin(0) = 0.
        (168.0, 90.0, -6.0, 0.0),
        (168.0, 270.0, 6.0, 0.0),  # -Y: alpha = +6
        # +X (6 o'clock): x = r sin 12, alpha = 0, beta = 1/2 arcsin(sin 12) = +6.
        (168.0, 180.0, 0.0, 6.0),
        (168.0, 0.0, 0.0, -6.0),  # -X (12 o'clock)
        (180.0, 0.0, 0.0, 0.0),  # posterior pole: no tilt
    ],
)
def test_eye_tilt_on_axes(theta, phi, alpha, beta):
    c = np.asarray(polar_to_point(d2r(theta), d2r(phi), R))
    tilt = eye_tilt(c, R, CFG)
    assert r2d(float(tilt.alpha_rad)) == pytest.approx(alpha, abs=1e-10)
    assert r2d(float(tilt.beta_rad)) == pytest.approx(beta, abs=1e-10)
    assert not bool(tilt.limited)
    np.testing.assert_allclose(np.asarray(tilt.visible_centre_body), c, atol=1e-10)


def test_visible_centre_matrix_form():
    # p_fov2 = roty(-2 beta) rotx(-2 alpha) (0, 0, -r), model.md section 6.
    for a, b in [(0.07, -0.12), (-0.15, 0.03), (0.0, 0.17)]:
        np.testing.assert_allclose(np.asarray(visible_centre_body(a, b, R)),
                                   roty(-2 * b) @ rotx(-2 * a) @ np.array([0, 0, -R]), atol=1e-12)


def test_eye_tilt_reaches_general_targets():
    # Any target within 2 * 10 deg (per axis) of the pole is brought to the view centre.
    rng = np.random.default_rng(5)
    for _ in range(20):
        a, b = rng.uniform(-0.16, 0.16, 2)
        c = roty(-2 * b) @ rotx(-2 * a) @ np.array([0, 0, -R])
        tilt = eye_tilt(c, R, CFG)
        assert float(tilt.alpha_rad) == pytest.approx(a, abs=1e-12)
        assert float(tilt.beta_rad) == pytest.approx(b, abs=1e-12)
        np.testing.assert_allclose(np.asarray(tilt.visible_centre_body), c, atol=1e-10)


@pytest.mark.parametrize(
    "phi, alpha_req, beta_req, vis",
    [
        # (150, 90): 30 deg toward +Y. alpha_req = 1/2 arcsin(-sin 30) = -15 -> limited to -10;
        # the view centre reached is rotx(+20 deg) (0, 0, -r) = r (0, sin 20, -cos 20).
        (90.0, -15.0, 0.0, (0.0, R * np.sin(d2r(20)), -R * np.cos(d2r(20)))),
        # (150, 180): 30 deg toward +X. beta_req = 15 -> 10; roty(-20) (0, 0, -r).
        (180.0, 0.0, 15.0, (R * np.sin(d2r(20)), 0.0, -R * np.cos(d2r(20)))),
    ],
)
def test_eye_tilt_limit_binds(phi, alpha_req, beta_req, vis):
    tilt = eye_tilt(np.asarray(polar_to_point(d2r(150.0), d2r(phi), R)), R, CFG)
    assert r2d(float(tilt.alpha_required_rad)) == pytest.approx(alpha_req, abs=1e-10)
    assert r2d(float(tilt.beta_required_rad)) == pytest.approx(beta_req, abs=1e-10)
    assert r2d(float(tilt.alpha_rad)) == pytest.approx(np.clip(alpha_req, -10, 10), abs=1e-10)
    assert r2d(float(tilt.beta_rad)) == pytest.approx(np.clip(beta_req, -10, 10), abs=1e-10)
    assert bool(tilt.limited)
    np.testing.assert_allclose(np.asarray(tilt.visible_centre_body), vis, atol=1e-10)


# --- Function 2: poses -------------------------------------------------------------------
def test_trocar_positions_side3():
    p = np.asarray(trocar_positions(TrocarLayout(side=3), R))
    assert RHO == pytest.approx(8.7714, abs=1e-4)
    np.testing.assert_allclose(p[1], [0.0, RHO, ZT], atol=1e-12)  # main trocar on +Y
    # +-20 deg along the ring: x = -rho cos(90 +- 20) = +-rho sin 20 = +-3 mm
    np.testing.assert_allclose(p[:, 0], [-3.0, 0.0, 3.0], atol=1e-12)
    np.testing.assert_allclose(p[[0, 2], 1], RHO * np.cos(d2r(20)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(p, axis=1), R, atol=1e-12)
    # the ring lies arcsin(rho / r) = 46.5 deg from the anterior pole
    assert r2d(np.arcsin(RHO / R)) == pytest.approx(46.5, abs=0.05)


def test_trocar_positions_side9():
    p = np.asarray(trocar_positions(TrocarLayout(side=9), R))
    np.testing.assert_allclose(p[1], [0.0, -RHO, ZT], atol=1e-12)  # main trocar on -Y
    # phi = 270 + 20: x = -rho cos 290 = -3 (toward 12 o'clock), per scene.py's comment
    np.testing.assert_allclose(p[:, 0], [3.0, 0.0, -3.0], atol=1e-12)


def test_trocar_frame():
    t, b, n = (np.asarray(v) for v in trocar_frame(np.array([0.0, RHO, ZT])))
    np.testing.assert_allclose(t, [1.0, 0.0, 0.0], atol=1e-12)  # +X for the 3 o'clock trocar
    np.testing.assert_allclose(n, np.array([0.0, RHO, ZT]) / R, atol=1e-12)
    np.testing.assert_allclose(b, np.cross(n, t), atol=1e-12)
    t9, _, _ = trocar_frame(np.array([0.0, -RHO, ZT]))
    np.testing.assert_allclose(np.asarray(t9), [-1.0, 0.0, 0.0], atol=1e-12)


def test_displace_on_sphere():
    p = np.array([0.0, RHO, ZT])
    q = np.asarray(displace_on_sphere(p, 0.5, 0.0))
    # along the ring: same height and ring radius, arc 0.5 mm toward +t = +X
    assert q[2] == pytest.approx(ZT, abs=1e-12) and np.hypot(q[0], q[1]) == pytest.approx(RHO)
    assert q[0] == pytest.approx(RHO * np.sin(0.5 / RHO), abs=1e-12)
    q = np.asarray(displace_on_sphere(p, 0.0, 0.4))
    # along the meridian: stays in the YZ plane, on the sphere, 0.4 mm of arc toward the
    # posterior pole (z decreases)
    assert q[0] == pytest.approx(0.0, abs=1e-12)
    assert np.linalg.norm(q) == pytest.approx(R, abs=1e-12)
    assert q[2] < ZT
    assert np.arccos(np.dot(p, q) / R**2) * R == pytest.approx(0.4, abs=1e-10)
    ang0 = np.arctan2(RHO, ZT)  # polar angle from the anterior pole
    assert np.arctan2(np.hypot(q[0], q[1]), q[2]) == pytest.approx(ang0 + 0.4 / R, abs=1e-12)


@pytest.mark.parametrize("side", [3, 9])
def test_displaced_trocars_equal_displacing_each(side):
    # The shared-angle form equals moving every trocar on its own, for random arcs,
    # radii and layouts (including the degenerate eye smaller than the ring: z = 0).
    rng = np.random.default_rng(side)
    for radius in (12.1, 11.3, 8.0):
        lay = TrocarLayout(side=side, offsets_deg=(-25.0, 0.0, 15.0, 40.0),
                           ring_radius_mm=float(rng.uniform(7.5, 9.5)))
        for ring, meridian in rng.normal(0.0, 0.8, size=(5, 2)):
            want = displace_on_sphere(trocar_positions(lay, radius), ring, meridian)
            got = displaced_trocars(lay, radius, ring, meridian)
            np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=0, atol=1e-13)


def test_tilt_matrix():
    a, b = 0.11, -0.07
    np.testing.assert_allclose(np.asarray(tilt_matrix(a, b)), roty(b) @ rotx(a), atol=1e-15)


# --- Function 4 --------------------------------------------------------------------------
@pytest.mark.parametrize("side", [3, 9])
def test_theta_ini_posterior_pole(side):
    # The chord from the trocar to the posterior pole: tan(theta_ini) = rho / (r + z_t);
    # by the inscribed angle theorem it is half the trocar's central angle from the anterior
    # pole, 1/2 arcsin(rho / r).
    by_chord = r2d(np.arctan(RHO / (R + ZT)))
    by_inscribed = 0.5 * r2d(np.arcsin(RHO / R))
    assert by_chord == pytest.approx(by_inscribed, abs=1e-12)
    assert by_chord == pytest.approx(23.2, abs=0.05)
    sc = make_scenario([[180.0, 0.0]], [180.0, 0.0], layout=TrocarLayout(side=side))
    plan = plan_of(sc)
    assert float(plan.theta_ini_deg) == pytest.approx(by_chord, abs=1e-10)
    assert not bool(plan.theta_ini_limited)
    assert int(plan.trocar_index) == 1  # the main trocar (x = 0, like the pole)
    assert float(plan.gamma_deg) == pytest.approx(0.0, abs=1e-10)
    np.testing.assert_allclose(np.asarray(plan.theta2_deg), 0.0, atol=1e-10)
    np.testing.assert_allclose(np.asarray(plan.theta4_deg), 0.0, atol=1e-10)
    np.testing.assert_allclose(np.asarray(plan.depth_mm), np.hypot(RHO, R + ZT), atol=1e-10)
    # gamma = 0: exact root s0 = -b = -0.172 mm; the grid point with the closer centre is
    # -0.2 (u = s0 + b = -0.028) rather than -0.1 (u = +0.072).
    assert float(plan.initial_position_mm) == pytest.approx(-0.2, abs=1e-12)


def test_select_trocar_ties_and_soft_weights():
    # Two trocars 3 mm either side of the centre along X: a tie, the first index wins.
    tro = np.array([[-3.0, RHO, ZT], [3.0, RHO, ZT]])
    c = np.array([0.0, 0.0, -R])
    ch = select_trocar(tro, c, PlannerConfig())
    assert int(ch.index) == 0
    np.testing.assert_allclose(np.asarray(ch.rcm_world), tro[0], atol=1e-15)
    # soft: w_i = softmax(-(dx_i / T)^2); dx = (-1, 0.5) mm, T = 0.3 mm by hand
    c = np.array([2.0, 0.0, -R])
    tro3 = np.array([[1.0, RHO, ZT], [2.5, RHO, ZT]])
    ch = select_trocar(tro3, c, PlannerConfig(trocar_selection="soft"))
    e = np.exp(-np.array([(-1.0 / 0.3) ** 2, (0.5 / 0.3) ** 2]))
    np.testing.assert_allclose(np.asarray(ch.weights), e / e.sum(), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(ch.rcm_world), (e / e.sum()) @ tro3, rtol=1e-12)
    assert int(ch.index) == 1


@pytest.mark.parametrize("side, expected", [(3, 2), (9, 0)])
def test_trocar_selection_toward_6_oclock(side, expected):
    # Centre (150, 180): 30 deg toward +X (6 o'clock), so beta = 10 (limited). After tilting,
    # c'_x = r sin(30 - 10) = 4.14 mm; the trocars move to x = z_t sin 10 = 1.45 (main) and
    # +-3 cos 10 + 1.45 = 4.40 / -1.51 mm. The one at 4.40 is closest: index 2 on the 3
    # o'clock side (offset +20) and index 0 on the 9 o'clock side (offset -20).
    s10, c10 = np.sin(d2r(10.0)), np.cos(d2r(10.0))
    dx = np.abs(np.array([-3 * c10, 0.0, 3 * c10]) + ZT * s10 - R * np.sin(d2r(20.0)))
    assert int(np.argmin(dx)) == 2
    plan = plan_of(make_scenario([[150.0, 180.0]], [150.0, 180.0],
                                 layout=TrocarLayout(side=side)))
    assert int(plan.trocar_index) == expected
    assert plan_by_hand([[150.0, 180.0]], [150.0, 180.0], side)["sel"] == expected
    # 20 deg toward +X: c'_x = r sin 10 = 2.10 is closer to the main trocar (1.45)
    plan = plan_of(make_scenario([[160.0, 180.0]], [160.0, 180.0],
                                 layout=TrocarLayout(side=side)))
    assert int(plan.trocar_index) == 1


def test_robot_frame_initial_direction():
    ti = d2r(23.0)
    for side, sign in [(3, -1.0), (9, 1.0)]:
        f = np.asarray(robot_frame(ti, side))
        np.testing.assert_allclose(f, rotz(0.0 if side == 3 else np.pi) @ rotx(-ti), atol=1e-15)
        # -z leans from the trocar side toward the far side and down
        np.testing.assert_allclose(-f[:, 2], [0.0, sign * np.sin(ti), -np.cos(ti)], atol=1e-15)


SCENARIOS = [
    # (targets, centre, side)
    ([[150.0, 140.0], [155.0, 130.0], [145.0, 150.0], [158.0, 140.0]], [150.0, 140.0], 3),
    ([[150.0, 140.0], [155.0, 130.0], [145.0, 150.0], [158.0, 140.0]], [150.0, 140.0], 9),
    ([[170.0, 0.0], [170.0, 90.0], [170.0, 180.0], [170.0, 270.0]], [180.0, 0.0], 3),
    ([[165.0, 20.0], [172.0, 300.0], [160.0, 45.0], [177.0, 200.0]], [166.0, 10.0], 9),
    ([[135.0, 100.0], [140.0, 260.0], [160.0, 200.0], [175.0, 0.0]], [140.0, 230.0], 3),
]


@pytest.mark.parametrize("targets, centre, side", SCENARIOS)
def test_plan_against_hand_pipeline(targets, centre, side):
    plan = plan_of(make_scenario(targets, centre, layout=TrocarLayout(side=side)))
    h = plan_by_hand(targets, centre, side)
    assert float(plan.alpha_deg) == pytest.approx(h["alpha"], abs=1e-9)
    assert float(plan.beta_deg) == pytest.approx(h["beta"], abs=1e-9)
    assert bool(plan.tilt_limited) == h["limited"]
    assert int(plan.trocar_index) == h["sel"]
    np.testing.assert_allclose(np.asarray(plan.rcm_world), h["rcm"], atol=1e-9)
    assert float(plan.theta_ini_required_deg) == pytest.approx(h["theta_ini_req"], abs=1e-9)
    assert float(plan.theta_ini_deg) == pytest.approx(h["theta_ini"], abs=1e-9)
    assert float(plan.gamma_deg) == pytest.approx(h["gamma"], abs=1e-9)
    np.testing.assert_allclose(np.asarray(plan.robot_frame), h["frame"], atol=1e-12)
    np.testing.assert_allclose(np.asarray(plan.theta2_deg), h["theta2"], atol=1e-9)
    np.testing.assert_allclose(np.asarray(plan.theta4_deg), h["theta4"], atol=1e-9)
    np.testing.assert_allclose(np.asarray(plan.depth_mm), h["depth"], atol=1e-9)


def test_seed_example_gamma_and_position():
    # Seed Sec. exfunction3-5: gamma = -4.19 deg and 5.90 mm for the centre (150, 140).
    h = plan_by_hand([[150.0, 140.0]], [150.0, 140.0], 3)
    assert abs(h["gamma"] - (-4.19)) < 0.1
    plan = plan_of(make_scenario([[150.0, 140.0]], [150.0, 140.0]))
    assert float(plan.gamma_deg) == pytest.approx(h["gamma"], abs=1e-9)
    assert float(plan.initial_position_mm) == pytest.approx(5.90, abs=1e-12)
    # the working angle reported for that position (model.md 7)
    u = 5.90 + 0.17213
    assert float(plan.theta2_min_deg) == pytest.approx(r2d(np.arctan((-13.5 - u) / LEVER_MM)),
                                                       abs=1e-4)
    assert float(plan.theta2_max_deg) == pytest.approx(r2d(np.arctan((13.5 - u) / LEVER_MM)),
                                                       abs=1e-4)


def test_theta_ini_limit_binds():
    # Centre (120, 270): toward 9 o'clock, 60 deg from the pole, seen from the 3 o'clock side:
    # alpha = +10 (limited) and the instrument must lean far across the eye.
    targets, centre = [[120.0, 270.0]], [120.0, 270.0]
    h = plan_by_hand(targets, centre, 3)
    assert h["theta_ini_req"] > 31.0  # the hand pipeline says the limit binds
    plan = plan_of(make_scenario(targets, centre))
    assert bool(plan.theta_ini_limited)
    assert float(plan.theta_ini_required_deg) == pytest.approx(h["theta_ini_req"], abs=1e-9)
    assert float(plan.theta_ini_deg) == pytest.approx(31.0, abs=1e-12)


# --- Function 5 --------------------------------------------------------------------------
@pytest.mark.parametrize(
    "t2, t4, k",
    [(10.0, 0.0, 17.0), (0.0, 10.0, 17.0), (-7.0, 12.0, 19.5), (4.0, -9.0, 8.0), (0.0, 0.0, 5.0)],
)
@pytest.mark.parametrize("side, ti", [(3, 23.0), (9, 18.5)])
def test_joint_angles_hand_vectors(t2, t4, k, side, ti):
    # model.md 8: w = k (-sin t2, cos t2 sin t4, -cos t2 cos t4) in the robot frame.
    a2, a4 = d2r(t2), d2r(t4)
    w = k * np.array([-np.sin(a2), np.cos(a2) * np.sin(a4), -np.cos(a2) * np.cos(a4)])
    np.testing.assert_allclose(w, k * (rotx(a4) @ roty(a2) @ np.array([0, 0, -1.0])), atol=1e-12)
    frame = rotz(0.0 if side == 3 else np.pi) @ rotx(-d2r(ti))
    g2, g4, gk = joint_angles(frame @ w, frame)
    assert r2d(float(g2)) == pytest.approx(t2, abs=1e-10)
    assert r2d(float(g4)) == pytest.approx(t4, abs=1e-10)
    assert float(gk) == pytest.approx(k, abs=1e-12)
    u = np.asarray(instrument_direction(frame, a2, a4))
    np.testing.assert_allclose(u * k, frame @ w, atol=1e-12)


def test_joint_angle_signs_in_the_robot_frame():
    # Straight down the robot's -z: no rotation. A tip moved toward the robot's -x needs a
    # positive theta2 (theta2 = arcsin(-w_x / k)); toward +y a positive theta4.
    frame = np.eye(3)
    for w, e2, e4 in [((0, 0, -1.0), 0.0, 0.0), ((-1.0, 0, -1.0), 45.0, 0.0),
                      ((1.0, 0, -1.0), -45.0, 0.0), ((0, 1.0, -1.0), 0.0, 45.0)]:
        g2, g4, _ = joint_angles(np.array(w), frame)
        assert r2d(float(g2)) == pytest.approx(e2, abs=1e-12)
        assert r2d(float(g4)) == pytest.approx(e4, abs=1e-12)


def test_outside_visible_flag():
    # Centre at the pole: the view centre is the pole; 15 deg is inside the 20 deg half-angle,
    # 25 deg is outside.
    plan = plan_of(make_scenario([[165.0, 0.0], [155.0, 0.0], [161.0, 200.0], [159.0, 90.0]],
                                 [180.0, 0.0]))
    np.testing.assert_array_equal(np.asarray(plan.outside_visible), [False, True, False, True])


def test_depth_and_working_angle_flags():
    targets = [[150.0, 140.0], [125.0, 200.0], [178.0, 10.0], [110.0, 100.0]]
    sc = make_scenario(targets, [150.0, 140.0], planner=PlannerConfig(max_depth_mm=18.0))
    plan = plan_of(sc)
    h = plan_by_hand(targets, [150.0, 140.0], 3)
    np.testing.assert_array_equal(np.asarray(plan.depth_out_of_range), h["depth"] > 18.0)
    assert np.any(h["depth"] > 18.0) and np.any(h["depth"] <= 18.0)
    u = float(plan.initial_position_mm) + 0.17213
    lo, hi = r2d(np.arctan((-13.5 - u) / LEVER_MM)), r2d(np.arctan((13.5 - u) / LEVER_MM))
    t4lim = r2d(np.arctan(13.5 / LEVER_MM))
    expected = (h["theta2"] < lo) | (h["theta2"] > hi) | (np.abs(h["theta4"]) > t4lim)
    np.testing.assert_array_equal(np.asarray(plan.outside_working_angle), expected)
    assert np.any(expected) and not np.all(expected)


def test_default_centre_is_mean_direction():
    # One target: its mean direction is itself.
    sc = make_scenario([[150.0, 140.0]])
    np.testing.assert_allclose(np.asarray(sc.centre_deg), [150.0, 140.0], atol=1e-9)


def test_default_centre_theta_is_mean_direction():
    # theta of the default centre does not depend on the phi convention; two targets
    # symmetric about 3 o'clock give the mean direction at theta = arctan2(sin 20 cos 10, -cos 20)
    sc = make_scenario([[160.0, 80.0], [160.0, 100.0]])
    m = (polar(160.0, 80.0, 1.0) + polar(160.0, 100.0, 1.0)) / 2
    assert float(sc.centre_deg[0]) == pytest.approx(r2d(np.arctan2(np.hypot(m[0], m[1]), m[2])),
                                                    abs=1e-9)


# --- the paper table -----------------------------------------------------------------------
def test_paper_rows():
    rows = {r["quantity"]: r for r in paper_rows()}
    for r in rows.values():
        assert r["difference"] == pytest.approx(r["errorlab"] - r["seed"], abs=2e-6)

    def row(prefix):
        (key,) = [k for k in rows if k.startswith(prefix)]
        return rows[key]

    assert row("kappa2")["seed"] == 6.77
    assert abs(row("kappa2")["errorlab"] - 6.77) < 0.01
    assert row("theta_error")["seed"] == 1.91
    assert abs(row("theta_error")["errorlab"] - 1.91) < 0.01
    assert abs(row("gamma for the target centre")["errorlab"] - (-4.19)) < 0.1
    assert row("initial position for that target")["errorlab"] == pytest.approx(5.90, abs=1e-9)
    # with the seed's own gamma the calibrated grid picks 5.80 (see test_robot)
    assert row("initial position for gamma = -4.19")["errorlab"] == pytest.approx(5.80, abs=1e-9)
    # the calibrated rows sit at the residuals docs/model.md section 10 prints
    for prefix, res in [("theta2 working angle min, default", 0.063),
                        ("theta2 working angle max, default", 0.045),
                        ("theta2 working angle min at 5.90", -0.004),
                        ("theta2 working angle max at 5.90", -0.031)]:
        assert row(prefix)["difference"] == pytest.approx(res, abs=5e-4 + 1e-6)
    assert row("robot initial tilt")["errorlab"] == pytest.approx(
        0.5 * r2d(np.arcsin(RHO / R)), abs=1e-6)
