"""The truth model: where the instrument tip really goes when the world differs from
the planner's belief, and the two error measures.

The robot docks on the *true* trocar (the instrument physically passes through it;
``scenario.belief.rcm = "believed_trocar"`` docks it where the planner believes the
trocar is instead, docs/model.md section 9a), its RCM offset from the dock by the RCM
offset sources, with the planned initial tilt, turned by the robot-eye alignment error
about the microscope axis and by the error of the trocar frame the robot registers to
(roll about the ring tangent t, pitch about b = n x t, yaw about the sclera normal
n). It then executes the planned joints, offset by its kinematic error and by the
bend of an instrument that is not aligned with the trocar (seed Eq. (error2)):

    theta_error = arctan(x_error / (l_instrument - l_insert)),

added to theta2 for an offset along the robot's X and to theta4 for one along Y
(the seed: "this error can occur both in theta2 and theta4").

Outputs (per target):
* joint-space error: planned (theta2, theta4, Z) minus the commands that would truly
  reach the true target (the seed's measure);
* tip_error_mm: distance from the true target to where the instrument's line meets
  the true retina (the surgeon finishes the approach under OCT, seed Sec. workflow);
* tip_gap_mm: distance along the instrument from the commanded tip to the retina,
  positive when the tip stops short, negative when the command would pierce it.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from ..types import ArrayLike, PerTarget, Scalar, SinCos, TargetPoints, Vec3
from . import fastmath
from .fastmath import sincos
from .plan import (
    JointSinCos,
    Plan,
    from_robot,
    instrument_local,
    joint_sincos_local,
    to_robot,
    visible_centre_body,
    wider_than,
)
from .pytree import pytree_dataclass
from .rotations import (
    angle_sum,
    dot3,
    negated,
    norm3,
    rotate,
    rotate_x,
    rotate_y,
    rotate_z,
)
from .scene import tilt_apply, trocar_frame


@pytree_dataclass
class Instrument:
    """Instrument of seed Eq. (error2): length and insertion depth at the bend [mm]."""

    length_mm: float = 35.0
    insert_mm: float = 20.0


def bend_angle_rad(offset_mm: ArrayLike, instrument: Instrument) -> Scalar:
    """theta_error = arctan(x_error / (l_instrument - l_insert)), seed Eq. (error2)."""
    return fastmath.atan(offset_mm / (instrument.length_mm - instrument.insert_mm))


def bend_sincos(offset_mm: ArrayLike, instrument: Instrument) -> SinCos:
    """(sin, cos) of ``bend_angle_rad``: (t, 1) / sqrt(1 + t^2), t = x_error / (l - l_ins).
    The execution only rotates by the bend, so it needs no arctan."""
    tan_bend = offset_mm / (instrument.length_mm - instrument.insert_mm)
    cos_bend = 1.0 / jnp.sqrt(1.0 + tan_bend * tan_bend)
    return SinCos(tan_bend * cos_bend, cos_bend)


@pytree_dataclass
class World:
    """The true state of one trial (radians and mm)."""

    radius_mm: Scalar
    alpha_rad: Scalar  # true eye tilt about X
    beta_rad: Scalar  # true eye tilt about Y
    trocar_mm: Vec3  # the true chosen trocar, world orientation, from the true eye centre
    dock_mm: Vec3  # where the robot docks (the true trocar or the believed one), same frame
    rcm_offset_mm: Vec3  # RCM minus dock along (n, t, b) of the dock: axial, ring, meridian
    targets_body: TargetPoints  # [mm]
    centre_body: Vec3  # [mm]
    robot_alignment_z_rad: Scalar
    trocar_roll_rad: Scalar  # 0 with the placement reading (the roll moved the trocar)
    trocar_yaw_rad: Scalar  # idem
    trocar_pitch_rad: Scalar
    bend_x_sincos: SinCos  # of the instrument bend added to theta2
    bend_y_sincos: SinCos  # ... added to theta4
    joint_offset_theta2_rad: Scalar
    joint_offset_theta4_rad: Scalar
    joint_offset_depth_mm: Scalar  # depth joint error + instrument attachment error
    microscope_level_x_rad: Scalar
    microscope_level_y_rad: Scalar


class Outcome(NamedTuple):
    """The errors of one trial (docs/model.md section 9)."""

    theta2_error_deg: PerTarget  # planned - required
    theta4_error_deg: PerTarget
    depth_error_mm: PerTarget
    tip_error_mm: PerTarget  # on the retina
    landing_offset_mm: TargetPoints  # landing point minus target (world frame)
    tip_gap_mm: PerTarget
    misses_retina: PerTarget  # bool: the instrument's line points out of the eye
    visible_centre_error_mm: Scalar  # true visible centre to target centre
    visible_offset_mm: Vec3  # true visible centre minus target centre (world)
    outside_visible: PerTarget  # bool, with the true tilt and microscope
    rcm_error_mm: Scalar  # the insertion error: RCM to the true trocar


class TrueRobotFrame(NamedTuple):
    """The true robot frame F_w = rotz(alignment) rot(n, yaw) rot(t, roll) F
    (docs/model.md section 9) as its rotations, each angle by its (sin, cos): applied
    to vectors one rotation at a time (elementwise, no 3x3 products), and inverted by
    the negated angles without more trigonometry."""

    theta_ini: SinCos  # the planned initial tilt of F
    tangent: Vec3  # t of the trocar frame at the dock
    binormal: Vec3  # b = n x t
    normal: Vec3  # n of the trocar frame at the dock
    roll: SinCos  # about t
    pitch: SinCos  # about b
    yaw: SinCos  # about n
    alignment: SinCos  # about the microscope axis


def true_robot_frame(plan: Plan, world: World) -> TrueRobotFrame:
    """F_w of the robot docked at ``world.dock_mm`` with the planned initial tilt, its
    registration turned by roll (about t), pitch (about b) and yaw (about n) of the
    trocar frame there."""
    tangent, binormal, normal = trocar_frame(world.dock_mm)
    roll, yaw = sincos(world.trocar_roll_rad), sincos(world.trocar_yaw_rad)
    pitch = sincos(world.trocar_pitch_rad)
    alignment = sincos(world.robot_alignment_z_rad)
    return TrueRobotFrame(SinCos.unstack(plan.theta_ini_sincos), tangent, binormal, normal,
                          roll, pitch, yaw, alignment)


def from_true_robot(frame: TrueRobotFrame, side: int, w: Vec3) -> Vec3:
    """F_w w: a robot-frame vector in the world (F_w = rotz(alignment) rot(n, yaw)
    rot(b, pitch) rot(t, roll) F)."""
    v = from_robot(frame.theta_ini, side, w)
    v = rotate(frame.tangent, frame.roll, v)
    v = rotate(frame.binormal, frame.pitch, v)
    v = rotate(frame.normal, frame.yaw, v)
    return rotate_z(frame.alignment, v)


def to_true_robot(frame: TrueRobotFrame, side: int, v: Vec3) -> Vec3:
    """F_w^T v: a world vector in the true robot frame."""
    v = rotate_z(negated(frame.alignment), v)
    v = rotate(frame.normal, negated(frame.yaw), v)
    v = rotate(frame.binormal, negated(frame.pitch), v)
    v = rotate(frame.tangent, negated(frame.roll), v)
    return to_robot(frame.theta_ini, side, v)


def rcm_point(world: World, frame: TrueRobotFrame) -> Vec3:
    """The RCM: the dock moved by the RCM offset along n (axial), t (ring), b (meridian)."""
    axial, ring, meridian = (world.rcm_offset_mm[..., i] for i in range(3))
    return (world.dock_mm + axial[..., None] * frame.normal + ring[..., None] * frame.tangent
            + meridian[..., None] * frame.binormal)


def commanded_joints(plan: Plan, world: World) -> JointSinCos:
    """The executed joints: planned + kinematic offset + bend (theta2, theta4) and
    planned + offset (depth).

    By their (sin, cos): the planned angles are known that way
    (``joint_sincos_local``) and the bend by ``bend_sincos``, so only the two
    offsets need a sincos per sample.
    """
    theta2 = angle_sum(SinCos.unstack(plan.theta2_sincos), sincos(world.joint_offset_theta2_rad),
                       world.bend_x_sincos)
    theta4 = angle_sum(SinCos.unstack(plan.theta4_sincos), sincos(world.joint_offset_theta4_rad),
                       world.bend_y_sincos)
    return JointSinCos(theta2, theta4, plan.depth_mm + world.joint_offset_depth_mm)


def line_leaves_sphere(rcm_world: Vec3, u: TargetPoints, radius_mm: ArrayLike,
                       depth_mm: PerTarget) -> tuple[PerTarget, PerTarget]:
    """(s_hit, misses_retina): where the line rcm + s u leaves the sphere |p| = r.

    The larger root of s^2 + 2 (rcm.u) s + |rcm|^2 - r^2 = 0. For an RCM on the sphere
    this is -2 rcm.u; the general form also serves the soft trocar blend, which lies
    inside the eye. A line that does not enter the eye (s_hit <= 1e-9) misses the
    retina, and its s_hit is the commanded depth.
    """
    rcm_dot_u = dot3(rcm_world, u)
    discriminant = jnp.maximum(rcm_dot_u**2 + radius_mm**2 - dot3(rcm_world, rcm_world), 0.0)
    s_hit = -rcm_dot_u + jnp.sqrt(discriminant)
    misses = s_hit <= 1e-9
    return jnp.where(misses, depth_mm, s_hit), misses


def true_visible_centre(world: World) -> Vec3:
    """The centre of the true visible area in the world: p_fov2 of the true tilt on the
    true eye, tilted, and turned by the microscope's levelness errors."""
    visible_body = visible_centre_body(world.alpha_rad, world.beta_rad, world.radius_mm)
    tilted = tilt_apply(world.alpha_rad, world.beta_rad, visible_body)
    levelled_y = rotate_y(sincos(world.microscope_level_y_rad), tilted)
    return rotate_x(sincos(world.microscope_level_x_rad), levelled_y)


def execute(plan: Plan, world: World, visible_half_angle_rad: ArrayLike,
            side: int = 3) -> Outcome:
    """Run the plan in the true world (see the module docstring)."""
    alpha_rad, beta_rad = world.alpha_rad, world.beta_rad
    # Every world point here is relative to the true eye centre (docs/model.md section 9).
    targets_world = tilt_apply(alpha_rad, beta_rad, world.targets_body)
    frame = true_robot_frame(plan, world)
    rcm_world = rcm_point(world, frame)

    commanded = commanded_joints(plan, world)
    u = from_true_robot(frame, side, instrument_local(commanded.theta2, commanded.theta4))
    s_hit, misses_retina = line_leaves_sphere(rcm_world, u, world.radius_mm,
                                              commanded.depth_mm)
    hit = rcm_world + s_hit[:, None] * u
    landing_offset = hit - targets_world
    tip_error = norm3(landing_offset)
    tip_gap = s_hit - commanded.depth_mm

    # The joint-space error, planned minus required = (planned + offsets) - true joint
    # angle = commanded - required: the angle of the pair commanded (-) required, in
    # (-180, 180] deg.
    required = joint_sincos_local(to_true_robot(frame, side, targets_world - rcm_world))
    theta2_error_rad = fastmath.atan2(*angle_sum(commanded.theta2, negated(required.theta2)))
    theta4_error_rad = fastmath.atan2(*angle_sum(commanded.theta4, negated(required.theta4)))
    needz = required.depth_mm - world.joint_offset_depth_mm

    visible_centre_world = true_visible_centre(world)
    centre_world = tilt_apply(alpha_rad, beta_rad, world.centre_body)
    outside_visible = wider_than(targets_world, visible_centre_world[None, :],
                                 visible_half_angle_rad)
    return Outcome(
        theta2_error_deg=jnp.degrees(theta2_error_rad),
        theta4_error_deg=jnp.degrees(theta4_error_rad),
        depth_error_mm=plan.depth_mm - needz,
        tip_error_mm=tip_error,
        landing_offset_mm=landing_offset,
        tip_gap_mm=tip_gap,
        misses_retina=misses_retina,
        visible_centre_error_mm=norm3(visible_centre_world - centre_world),
        visible_offset_mm=visible_centre_world - centre_world,
        outside_visible=outside_visible,
        rcm_error_mm=norm3(rcm_world - world.trocar_mm),
    )
