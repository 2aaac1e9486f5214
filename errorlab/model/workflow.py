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

import jax
import jax.numpy as jnp
import numpy as np

from ..traced import cached
from ..types import ArrayLike, Points, PolarDeg, Scalar, TrocarPoints, Vec3
from . import fastmath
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
from .fastmath import sincos
from .plan import Plan, PlannerConfig, eye_tilt, plan_in_world
from .pytree import pytree_dataclass, replace, static_field
from .robot import RobotModel
from .rotations import blend
from .scene import (
    BeliefModel,
    BeliefSwitches,
    Perturbation,
    TrocarLayout,
    displace_on_sphere,
    displaced_trocars,
    reconstruction_error,
    tilt_apply,
    turn_about_centre,
)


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
    belief: BeliefModel | BeliefSwitches = BeliefModel()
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
        # eye.polar_to_point's unit vectors, in NumPy: host-side arithmetic of a default,
        # where the model's own (JAX) functions would each be a small program to trace,
        # lower and look up in every run (19 of them)
        th, ph = np.radians(targets[:, 0]), np.radians(targets[:, 1])
        mean = np.stack([-np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)],
                        axis=-1).mean(0)
        centre_deg = np.degrees([np.arctan2(np.hypot(mean[0], mean[1]), mean[2]),
                                 np.mod(np.arctan2(mean[1], -mean[0]), 2 * np.pi)])
    centre = np.asarray(centre_deg, dtype=float)
    check_polar(centre[0], centre[1])
    # put on the device, not converted: jnp.asarray would first trace, lower and look up
    # a conversion program (tens of ms of every run's start)
    scenario = Scenario(targets_deg=jax.device_put(targets), centre_deg=jax.device_put(centre),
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
_clicks_jit = cached(_clicks, "clicks", keep_results=True)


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


def _vector(x, y, z) -> Vec3:
    return jnp.stack(jnp.broadcast_arrays(x, y, z), axis=-1)


class Poses(NamedTuple):
    """The eye poses of one trial (docs/model.md section 9): true and believed tilt,
    true and believed centre in the world frame."""

    alpha_true_rad: Scalar
    beta_true_rad: Scalar
    alpha_believed_rad: Scalar
    beta_believed_rad: Scalar
    centre_true_mm: Vec3
    centre_believed_mm: Vec3


def _choose(on, if_on, if_off):
    """A belief choice (``BeliefModel.switch``, ``BeliefSwitches``): ``if_on()`` or
    ``if_off()`` where it is static, so only that branch is traced (the program of each
    choice is the one the choice alone makes); both, selected leaf by leaf, where it is a
    traced boolean."""
    if isinstance(on, (bool, np.bool_)):
        return if_on() if on else if_off()
    return jax.tree.map(lambda a, b: jnp.where(on, a, b), if_on(), if_off())


def eye_poses(scenario: Scenario, perturbation: Perturbation, tilt) -> Poses:
    """The commanded tilt executed with error and detected with error; the eye centre
    displaced in the world and in the belief (referenced to the limbus, a rotation error
    also moves the believed centre)."""
    radians = jnp.radians
    p = perturbation
    alpha_true = tilt.alpha_rad + radians(p.eye_tilt_x_deg)
    beta_true = tilt.beta_rad + radians(p.eye_tilt_y_deg)
    alpha_believed = alpha_true + radians(p.eye_detection_x_deg)
    beta_believed = beta_true + radians(p.eye_detection_y_deg)
    centre_true = _vector(p.eye_centre_x_mm, p.eye_centre_y_mm, p.eye_centre_z_mm)
    centre_believed = _vector(p.eye_centre_detection_x_mm, p.eye_centre_detection_y_mm,
                              p.eye_centre_detection_z_mm)
    def about_limbus():
        limbus = _vector(0.0, 0.0, scenario.eye.radius_mm)
        return centre_believed + (tilt_apply(alpha_true, beta_true, limbus)
                                  - tilt_apply(alpha_believed, beta_believed, limbus))

    centre_believed = _choose(scenario.belief.switch("limbus"), about_limbus,
                              lambda: centre_believed)
    return Poses(alpha_true, beta_true, alpha_believed, beta_believed, centre_true,
                 centre_believed)


def true_trocars_body(scenario: Scenario, perturbation: Perturbation) -> TrocarPoints:
    """The trocars where they are, in the true eye's body frame: the layout on the true
    sphere, moved by the placement errors and (placement reading) turned about the
    centre by trocar roll and yaw."""
    p = perturbation
    trocars = displaced_trocars(scenario.layout, scenario.eye.radius_mm + p.eye_radius_mm,
                                p.trocar_placement_ring_mm, p.trocar_placement_meridian_mm)
    return _choose(scenario.belief.switch("placement_angles"),
                   lambda: turn_about_centre(trocars, sincos(jnp.radians(p.trocar_roll_deg)),
                                             sincos(jnp.radians(p.trocar_yaw_deg))),
                   lambda: trocars)


def believed_trocars_world(scenario: Scenario, perturbation: Perturbation, poses: Poses,
                           trocars_true: TrocarPoints) -> TrocarPoints:
    """Where the planner believes the trocars are, in the world (section 9a,
    ``trocar_position``)."""
    p, belief = perturbation, scenario.belief

    def tracked():
        seen = displace_on_sphere(trocars_true, p.trocar_detection_ring_mm,
                                  p.trocar_detection_meridian_mm)
        return poses.centre_true_mm + tilt_apply(poses.alpha_true_rad, poses.beta_true_rad,
                                                 seen)

    def from_eye_pose():
        known = _choose(belief.switch("placement_known"), lambda: 1.0, lambda: 0.0)
        body = displaced_trocars(scenario.layout, scenario.eye.radius_mm,
                                 known * p.trocar_placement_ring_mm + p.trocar_detection_ring_mm,
                                 known * p.trocar_placement_meridian_mm
                                 + p.trocar_detection_meridian_mm)
        return poses.centre_believed_mm + tilt_apply(poses.alpha_believed_rad,
                                                     poses.beta_believed_rad, body)

    return _choose(belief.switch("tracked"), tracked, from_eye_pose)


class _Planned(NamedTuple):
    """The plan and what the execution needs of the world it was made in."""

    plan: Plan
    poses: Poses
    trocars_true: TrocarPoints
    true_points: Points


def _planned(scenario: Scenario, perturbation: Perturbation) -> _Planned:
    """Functions 1-5 on the belief under ``perturbation`` (the first half of
    ``simulate``)."""
    radius_nominal_mm = scenario.eye.radius_mm
    radians = jnp.radians
    p = perturbation

    belief_points = belief_targets(scenario, perturbation)
    true_points = true_targets(scenario, perturbation)
    believed_targets = reconstruction_error(belief_points[:-1],
                                            radians(scenario.targets_deg[:, 1]),
                                            radians(p.target_theta_deg),
                                            radians(p.target_phi_deg))

    # Function 3 on the belief, then the eye is tilted (with error) and detected.
    tilt = eye_tilt(belief_points[-1], radius_nominal_mm, scenario.planner)
    poses = eye_poses(scenario, perturbation, tilt)

    # Function 2: trocar poses, where they are and where the planner believes them.
    trocars_true = true_trocars_body(scenario, perturbation)
    trocars_believed = believed_trocars_world(scenario, perturbation, poses, trocars_true)

    def believed_world(v):
        return poses.centre_believed_mm + tilt_apply(poses.alpha_believed_rad,
                                                     poses.beta_believed_rad, v)

    plan = plan_in_world(believed_targets, believed_world(believed_targets),
                         believed_world(belief_points[-1]), trocars_believed, tilt,
                         scenario.planner, scenario.robot, scenario.layout.side)
    return _Planned(plan, poses, trocars_true, true_points)


def planned(scenario: Scenario, perturbation: Perturbation = Perturbation()) -> Plan:
    """The plan the workflow makes under ``perturbation``: ``simulate(...).plan`` without
    the execution (pure; vmap over it)."""
    return _planned(scenario, perturbation).plan


def simulate(scenario: Scenario, perturbation: Perturbation = Perturbation()) -> Trial:
    """One trial of the workflow under ``perturbation`` (pure; vmap over it)."""
    radius_true_mm = scenario.eye.radius_mm + perturbation.eye_radius_mm
    radians = jnp.radians
    p, belief = perturbation, scenario.belief
    plan, poses, trocars_true, true_points = _planned(scenario, perturbation)
    # The execution works from the true eye centre (section 9, "Execution").
    trocar = tilt_apply(poses.alpha_true_rad, poses.beta_true_rad,
                        blend(plan.trocar_weights, trocars_true))
    dock = _choose(belief.switch("believed_rcm"), lambda: plan.rcm_world - poses.centre_true_mm,
                   lambda: trocar)
    registration = _choose(belief.switch("placement_angles"), lambda: 0.0, lambda: 1.0)
    world = World(
        radius_mm=radius_true_mm, alpha_rad=poses.alpha_true_rad, beta_rad=poses.beta_true_rad,
        trocar_mm=trocar, dock_mm=dock,
        rcm_offset_mm=_vector(p.rcm_offset_axial_mm, p.rcm_offset_ring_mm,
                              p.rcm_offset_meridian_mm),
        targets_body=true_points[:-1], centre_body=true_points[-1],
        robot_alignment_z_rad=radians(p.robot_alignment_z_deg),
        trocar_roll_rad=registration * radians(p.trocar_roll_deg),
        trocar_yaw_rad=registration * radians(p.trocar_yaw_deg),
        trocar_pitch_rad=radians(p.trocar_pitch_deg),
        bend_x_sincos=bend_sincos(p.instrument_offset_x_mm, scenario.instrument),
        bend_y_sincos=bend_sincos(p.instrument_offset_y_mm, scenario.instrument),
        joint_offset_theta2_rad=radians(p.joint_offset_theta2_deg),
        joint_offset_theta4_rad=radians(p.joint_offset_theta4_deg),
        joint_offset_depth_mm=p.joint_offset_depth_mm + p.instrument_attachment_mm,
        microscope_level_x_rad=radians(p.microscope_level_x_deg),
        microscope_level_y_rad=radians(p.microscope_level_y_deg),
    )
    outcome = execute(plan, world, radians(scenario.planner.visible_half_angle_deg),
                      scenario.layout.side)
    return Trial(plan, outcome)


_simulate_jit = cached(simulate, "simulate")


def simulate_jit(scenario: Scenario, perturbation: Perturbation = Perturbation()) -> Trial:
    """``simulate`` compiled (cached by the scenario's structure and static fields)."""
    return _simulate_jit(scenario, perturbation)


def _planned_native(scenario: Scenario, perturbation: Perturbation) -> Plan:
    with fastmath.native():  # one point: XLA's own sin, cos and atan2 (fastmath)
        return planned(scenario, perturbation)


# The nominal plan has a program of its own, the planner's half of ``simulate``, of one
# point and so with XLA's own trigonometry: a run needs the plan with no error, not its
# execution, and a program loaded from the compilation cache costs time and resident
# memory in proportion to its size.
_planned_jit = cached(_planned_native, "planned", keep_results=True)


def nominal_plan(scenario: Scenario) -> Plan:
    """The plan with no error (the world equals the belief): ``simulate(scenario).plan``
    from the planner's half of the model alone, traced with XLA's own sin, cos and atan2
    (``fastmath.native``); it equals the vectorised model's plan to rounding (tested
    to 1e-12) and makes the same discrete choices."""
    return _planned_jit(scenario, Perturbation())
