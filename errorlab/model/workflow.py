"""The whole workflow for one trial: belief and world from a perturbation, the plan
(Functions 1, 3-5 on the belief) and its execution in the world.

``simulate(scenario, perturbation)`` is pure and written for ONE perturbation;
propagation vmaps it over samples. How each error source enters (docs/model.md,
section "Error sources"):

========================  =========  ==================================================
source                    side       effect
========================  =========  ==================================================
eye_radius_mm, kappa_deg  world      the true eye differs from the planner's model
d_pixel_percent           belief     the detected image diameter D_pixel is off
eye_tilt_{x,y}_deg        both       the eye ends up tilted off the command; a correct
                                     detector reports the achieved pose
eye_detection_{x,y}_deg   belief     the detected eye pose is off
trocar_placement_*_mm     both       the trocar is planted off its layout position
trocar_detection_*_mm     belief     the detected trocar position is off
trocar_roll/yaw_deg       world      the trocar frame the robot registers to is off
robot_alignment_z_deg     world      the robot is turned about the microscope axis
instrument_offset_*_mm    world      the instrument bends (Eq. (error2))
joint_offset_*            world      kinematic error of the robot
microscope_level_*_deg    world      the view centre moves (visible area only)
========================  =========  ==================================================
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .checks import is_concrete
from .execute import Instrument, Outcome, World, bend_sincos, execute
from .eye import (
    EyeGeometry,
    FundusImage,
    check_image,
    check_polar,
    pixel_to_point,
    point_to_pixel,
    polar_to_point,
)
from .plan import Plan, PlannerConfig, eye_tilt, plan_robot
from .pytree import pytree_dataclass, replace, static_field
from .robot import RobotModel
from .scene import Perturbation, TrocarLayout, displaced_trocars


@pytree_dataclass
class Scenario:
    """A planning problem: targets and every nominal parameter.

    targets_deg : (T, 2) polar (theta, phi) of the targets [deg], theta from the
        anterior pole (180 = posterior pole), phi the clock angle (0 at 12 o'clock,
        90 at 3 o'clock, clockwise as seen from the microscope).
    centre_deg : (2,) the "centre of the target" Functions 3-4 aim at.
    through_image : if True the targets are clicks on ``image`` (made from the polar
        angles with the nominal eye) and go through Function 1, so the reconstruction
        sources (kappa, radius, D_pixel) act; if False they are given directly in
        polar coordinates, as in the seed's Function 3-5 experiment and sweep.
    """

    targets_deg: jnp.ndarray
    centre_deg: jnp.ndarray
    eye: EyeGeometry = EyeGeometry()
    image: FundusImage = FundusImage(d_pixel=1000.0, fov_deg=45.0)
    layout: TrocarLayout = TrocarLayout()
    planner: PlannerConfig = PlannerConfig()
    robot: RobotModel = RobotModel()
    instrument: Instrument = Instrument()
    through_image: bool = static_field(default=False)


def make_scenario(targets_deg, centre_deg=None, **kwargs) -> Scenario:
    """Checked constructor: targets on the posterior retina; centre defaults to the
    normalised mean direction of the targets."""
    t = np.atleast_2d(np.asarray(targets_deg, dtype=float))
    if t.shape[-1] != 2:
        raise ValueError(f"targets_deg has shape {t.shape}; allowed: (T, 2) of (theta, phi)")
    check_polar(t[:, 0], t[:, 1])
    if centre_deg is None:
        p = np.asarray(polar_to_point(np.radians(t[:, 0]), np.radians(t[:, 1]), 1.0)).mean(0)
        centre_deg = np.degrees([np.arctan2(np.hypot(p[0], p[1]), p[2]),
                                 np.mod(np.arctan2(p[1], -p[0]), 2 * np.pi)])
    c = np.asarray(centre_deg, dtype=float)
    check_polar(c[0], c[1])
    sc = Scenario(targets_deg=jnp.asarray(t), centre_deg=jnp.asarray(c), **kwargs)
    check_image(sc.image)
    if sc.through_image and is_concrete(sc.image):
        # The clicks must fall inside the image disc (Function 1 is undefined outside).
        px = np.asarray(_clicks(sc))
        d = np.hypot(px[:, 0] - sc.image.centre_x_px, px[:, 1] - sc.image.centre_y_px)
        if np.any(d > sc.image.d_pixel / 2):
            i = int(np.argmax(d))
            what = "the centre" if i == len(t) else f"target {i}"
            tp = c if i == len(t) else t[i]
            raise ValueError(
                f"{what} (theta, phi) = ({tp[0]:g}, {tp[1]:g}) deg images {d[i]:.4g} px "
                f"from the image centre, outside the fundus image (allowed: <= D_pixel/2 "
                f"= {float(sc.image.d_pixel) / 2:g} px; a wider fov_deg than "
                f"{float(sc.image.fov_deg):g} deg shows more of the retina)"
            )
    return sc


def _polar_points(deg, radius_mm):
    deg = jnp.asarray(deg)
    return polar_to_point(jnp.radians(deg[..., 0]), jnp.radians(deg[..., 1]), radius_mm)


def _all_points(sc: Scenario):
    return jnp.concatenate([sc.targets_deg, sc.centre_deg[None, :]], axis=0)


def _clicks(sc: Scenario):
    """Pixels of the targets and the centre (last row), imaged by the nominal eye."""
    pts = _polar_points(_all_points(sc), sc.eye.radius_mm)
    return point_to_pixel(pts, sc.image, sc.eye, compensate_kappa=True)


class Trial(NamedTuple):
    plan: Plan
    outcome: Outcome


def belief_targets(sc: Scenario, p: Perturbation):
    """Function 1 on the belief: (T+1, 3) body points, the centre last."""
    if not sc.through_image:
        return _polar_points(_all_points(sc), sc.eye.radius_mm)
    image = replace(sc.image, d_pixel=sc.image.d_pixel * (1.0 + p.d_pixel_percent / 100.0))
    return pixel_to_point(_clicks(sc), image, sc.eye, sc.planner.compensate_kappa)


def true_targets(sc: Scenario, p: Perturbation):
    radius = sc.eye.radius_mm + p.eye_radius_mm
    if not sc.through_image:
        return _polar_points(_all_points(sc), radius)
    eye = EyeGeometry(radius_mm=radius, kappa_deg=sc.eye.kappa_deg + p.kappa_deg,
                      nodal_mm=sc.eye.nodal_mm)
    return pixel_to_point(_clicks(sc), sc.image, eye, compensate_kappa=True)


def simulate(sc: Scenario, p: Perturbation = Perturbation()) -> Trial:
    """One trial of the workflow under perturbation ``p`` (pure; vmap over ``p``)."""
    r_nom = sc.eye.radius_mm
    r_true = r_nom + p.eye_radius_mm
    rad = jnp.radians

    bel_pts = belief_targets(sc, p)
    tru_pts = true_targets(sc, p)

    # Function 3 on the belief, then the eye is tilted (with error) and detected.
    tilt = eye_tilt(bel_pts[-1], r_nom, sc.planner)
    a_true = tilt.alpha + rad(p.eye_tilt_x_deg)
    b_true = tilt.beta + rad(p.eye_tilt_y_deg)
    a_bel = a_true + rad(p.eye_detection_x_deg)
    b_bel = b_true + rad(p.eye_detection_y_deg)

    # Function 2: trocar poses, planted (world and belief) and detected (belief).
    tro_true = displaced_trocars(sc.layout, r_true, p.trocar_placement_ring_mm,
                                 p.trocar_placement_meridian_mm)
    tro_bel = displaced_trocars(
        sc.layout, r_nom,
        p.trocar_placement_ring_mm + p.trocar_detection_ring_mm,
        p.trocar_placement_meridian_mm + p.trocar_detection_meridian_mm,
    )

    plan = plan_robot(bel_pts[:-1], bel_pts[-1], tro_bel, tilt, r_nom, sc.planner, sc.robot,
                      sc.layout.side, tilt_for_robot=(a_bel, b_bel))
    world = World(
        radius_mm=r_true, alpha=a_true, beta=b_true, trocars_body=tro_true,
        targets_body=tru_pts[:-1], centre_body=tru_pts[-1],
        robot_alignment_z=rad(p.robot_alignment_z_deg),
        trocar_roll=rad(p.trocar_roll_deg), trocar_yaw=rad(p.trocar_yaw_deg),
        bend_x=bend_sincos(p.instrument_offset_x_mm, sc.instrument),
        bend_y=bend_sincos(p.instrument_offset_y_mm, sc.instrument),
        joint_offset_theta2=rad(p.joint_offset_theta2_deg),
        joint_offset_theta4=rad(p.joint_offset_theta4_deg),
        joint_offset_depth_mm=p.joint_offset_depth_mm,
        microscope_level_x=rad(p.microscope_level_x_deg),
        microscope_level_y=rad(p.microscope_level_y_deg),
    )
    out = execute(plan, world, rad(sc.planner.visible_half_angle_deg), sc.layout.side)
    return Trial(plan, out)


_simulate_jit = jax.jit(simulate)


def simulate_jit(sc: Scenario, p: Perturbation = Perturbation()) -> Trial:
    """``simulate`` compiled (cached by the scenario's structure and static fields)."""
    return _simulate_jit(sc, p)


def nominal_plan(sc: Scenario) -> Plan:
    """The plan with no error (the world equals the belief)."""
    return simulate_jit(sc).plan
