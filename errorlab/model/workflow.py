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

from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np

from ..traced import cached
from ..types import ArrayLike, Points, PolarDeg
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


def make_scenario(targets_deg: ArrayLike, centre_deg: ArrayLike | None = None,
                  **kwargs: Any) -> Scenario:
    """Checked constructor: targets on the posterior retina; centre defaults to the
    normalised mean direction of the targets."""
    targets = np.atleast_2d(np.asarray(targets_deg, dtype=float))
    if targets.shape[-1] != 2:
        raise ValueError(f"targets_deg has shape {targets.shape}; allowed: (T, 2) of (theta, phi)")
    check_polar(targets[:, 0], targets[:, 1])
    if centre_deg is None:
        mean = np.asarray(polar_to_point(np.radians(targets[:, 0]), np.radians(targets[:, 1]),
                                         1.0)).mean(0)
        centre_deg = np.degrees([np.arctan2(np.hypot(mean[0], mean[1]), mean[2]),
                                 np.mod(np.arctan2(mean[1], -mean[0]), 2 * np.pi)])
    centre = np.asarray(centre_deg, dtype=float)
    check_polar(centre[0], centre[1])
    scenario = Scenario(targets_deg=jnp.asarray(targets), centre_deg=jnp.asarray(centre),
                        **kwargs)
    check_image(scenario.image)
    if scenario.through_image and is_concrete(scenario.image):
        _check_clicks_in_image(scenario)
    return scenario


def _check_clicks_in_image(scenario: Scenario) -> None:
    """The clicks must fall inside the image disc (Function 1 is undefined outside)."""
    image = scenario.image
    pixels = np.asarray(_clicks_jit(scenario))
    dist = np.hypot(pixels[:, 0] - image.centre_x_px, pixels[:, 1] - image.centre_y_px)
    if np.any(dist > image.d_pixel / 2):
        i = int(np.argmax(dist))
        count = scenario.targets_deg.shape[0]
        what = "the centre" if i == count else f"target {i}"
        polar = np.asarray(scenario.centre_deg if i == count else scenario.targets_deg[i])
        raise ValueError(
            f"{what} (theta, phi) = ({polar[0]:g}, {polar[1]:g}) deg images {dist[i]:.4g} px "
            f"from the image centre, outside the fundus image (allowed: <= D_pixel/2 "
            f"= {float(image.d_pixel) / 2:g} px; a wider fov_deg than "
            f"{float(image.fov_deg):g} deg shows more of the retina)"
        )


def _polar_points(polar_deg: ArrayLike, radius_mm: ArrayLike) -> Points:
    polar_deg = jnp.asarray(polar_deg)
    return polar_to_point(jnp.radians(polar_deg[..., 0]), jnp.radians(polar_deg[..., 1]),
                          radius_mm)


def _targets_and_centre_deg(scenario: Scenario) -> PolarDeg:
    return jnp.concatenate([scenario.targets_deg, scenario.centre_deg[None, :]], axis=0)


def _clicks(scenario: Scenario) -> Points:
    """Pixels of the targets and the centre (last row), imaged by the nominal eye."""
    points = _polar_points(_targets_and_centre_deg(scenario), scenario.eye.radius_mm)
    return point_to_pixel(points, scenario.image, scenario.eye, compensate_kappa=True)


# One compiled program for the check at construction, instead of dispatching each of the
# imaging steps' operations one by one (a second of a study's start-up).
_clicks_jit = cached(_clicks, "clicks")


class Trial(NamedTuple):
    """One trial: the plan made on the belief and its outcome in the world."""

    plan: Plan
    outcome: Outcome


def belief_targets(scenario: Scenario, perturbation: Perturbation) -> Points:
    """Function 1 on the belief: (T+1, 3) body points, the centre last."""
    if not scenario.through_image:
        return _polar_points(_targets_and_centre_deg(scenario), scenario.eye.radius_mm)
    d_pixel = scenario.image.d_pixel * (1.0 + perturbation.d_pixel_percent / 100.0)
    image = replace(scenario.image, d_pixel=d_pixel)
    return pixel_to_point(_clicks(scenario), image, scenario.eye,
                          scenario.planner.compensate_kappa)


def true_targets(scenario: Scenario, perturbation: Perturbation) -> Points:
    """Function 1 in the world: (T+1, 3) body points of the true eye, the centre last."""
    radius = scenario.eye.radius_mm + perturbation.eye_radius_mm
    if not scenario.through_image:
        return _polar_points(_targets_and_centre_deg(scenario), radius)
    eye = EyeGeometry(radius_mm=radius, kappa_deg=scenario.eye.kappa_deg + perturbation.kappa_deg,
                      nodal_mm=scenario.eye.nodal_mm)
    return pixel_to_point(_clicks(scenario), scenario.image, eye, compensate_kappa=True)


def simulate(scenario: Scenario, perturbation: Perturbation = Perturbation()) -> Trial:
    """One trial of the workflow under ``perturbation`` (pure; vmap over it)."""
    radius_nominal_mm = scenario.eye.radius_mm
    radius_true_mm = radius_nominal_mm + perturbation.eye_radius_mm
    radians = jnp.radians

    belief_points = belief_targets(scenario, perturbation)
    true_points = true_targets(scenario, perturbation)

    # Function 3 on the belief, then the eye is tilted (with error) and detected.
    tilt = eye_tilt(belief_points[-1], radius_nominal_mm, scenario.planner)
    alpha_true_rad = tilt.alpha_rad + radians(perturbation.eye_tilt_x_deg)
    beta_true_rad = tilt.beta_rad + radians(perturbation.eye_tilt_y_deg)
    alpha_believed_rad = alpha_true_rad + radians(perturbation.eye_detection_x_deg)
    beta_believed_rad = beta_true_rad + radians(perturbation.eye_detection_y_deg)

    # Function 2: trocar poses, planted (world and belief) and detected (belief).
    trocars_true = displaced_trocars(scenario.layout, radius_true_mm,
                                     perturbation.trocar_placement_ring_mm,
                                     perturbation.trocar_placement_meridian_mm)
    trocars_believed = displaced_trocars(
        scenario.layout, radius_nominal_mm,
        perturbation.trocar_placement_ring_mm + perturbation.trocar_detection_ring_mm,
        perturbation.trocar_placement_meridian_mm + perturbation.trocar_detection_meridian_mm,
    )

    plan = plan_robot(belief_points[:-1], belief_points[-1], trocars_believed, tilt,
                      alpha_believed_rad, beta_believed_rad, scenario.planner, scenario.robot,
                      scenario.layout.side)
    world = World(
        radius_mm=radius_true_mm, alpha_rad=alpha_true_rad, beta_rad=beta_true_rad,
        trocars_body=trocars_true, targets_body=true_points[:-1], centre_body=true_points[-1],
        robot_alignment_z_rad=radians(perturbation.robot_alignment_z_deg),
        trocar_roll_rad=radians(perturbation.trocar_roll_deg),
        trocar_yaw_rad=radians(perturbation.trocar_yaw_deg),
        bend_x_sincos=bend_sincos(perturbation.instrument_offset_x_mm, scenario.instrument),
        bend_y_sincos=bend_sincos(perturbation.instrument_offset_y_mm, scenario.instrument),
        joint_offset_theta2_rad=radians(perturbation.joint_offset_theta2_deg),
        joint_offset_theta4_rad=radians(perturbation.joint_offset_theta4_deg),
        joint_offset_depth_mm=perturbation.joint_offset_depth_mm,
        microscope_level_x_rad=radians(perturbation.microscope_level_x_deg),
        microscope_level_y_rad=radians(perturbation.microscope_level_y_deg),
    )
    outcome = execute(plan, world, radians(scenario.planner.visible_half_angle_deg),
                      scenario.layout.side)
    return Trial(plan, outcome)


_simulate_jit = cached(simulate, "simulate")


def simulate_jit(scenario: Scenario, perturbation: Perturbation = Perturbation()) -> Trial:
    """``simulate`` compiled (cached by the scenario's structure and static fields)."""
    return _simulate_jit(scenario, perturbation)


def nominal_plan(scenario: Scenario) -> Plan:
    """The plan with no error (the world equals the belief)."""
    return simulate_jit(scenario).plan
