"""The truth model: where the instrument tip really goes when the world differs from
the planner's belief, and the two error measures.

The robot docks its RCM on the *true* trocar (the instrument physically passes
through it) with the planned initial tilt, turned by the robot-eye alignment error
about the microscope axis and by the error of the trocar frame the robot registers to
(roll about the ring tangent t, yaw about the sclera normal n). It then executes the
planned joints, offset by its kinematic error and by the bend of an instrument that
is not aligned with the trocar (seed Eq. (error2)):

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

from ..types import SinCos
from . import fastmath
from .fastmath import sincos
from .plan import (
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
    blend,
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


def bend_angle_rad(offset_mm, instrument: Instrument):
    """theta_error = arctan(x_error / (l_instrument - l_insert)), seed Eq. (error2)."""
    return fastmath.atan(offset_mm / (instrument.length_mm - instrument.insert_mm))


def bend_sincos(offset_mm, instrument: Instrument) -> SinCos:
    """(sin, cos) of ``bend_angle_rad``: (t, 1) / sqrt(1 + t^2), t = x_error / (l - l_ins).
    The execution only rotates by the bend, so it needs no arctan."""
    tan_bend = offset_mm / (instrument.length_mm - instrument.insert_mm)
    cos_bend = 1.0 / jnp.sqrt(1.0 + tan_bend * tan_bend)
    return SinCos(tan_bend * cos_bend, cos_bend)


@pytree_dataclass
class World:
    """The true state of one trial (radians and mm)."""

    radius_mm: jnp.ndarray
    alpha_rad: jnp.ndarray  # true eye tilt about X
    beta_rad: jnp.ndarray  # true eye tilt about Y
    trocars_body: jnp.ndarray  # (N, 3) [mm]
    targets_body: jnp.ndarray  # (T, 3) [mm]
    centre_body: jnp.ndarray  # (3,) [mm]
    robot_alignment_z_rad: jnp.ndarray
    trocar_roll_rad: jnp.ndarray
    trocar_yaw_rad: jnp.ndarray
    bend_x_sincos: SinCos  # of the instrument bend added to theta2
    bend_y_sincos: SinCos  # ... added to theta4
    joint_offset_theta2_rad: jnp.ndarray
    joint_offset_theta4_rad: jnp.ndarray
    joint_offset_depth_mm: jnp.ndarray
    microscope_level_x_rad: jnp.ndarray
    microscope_level_y_rad: jnp.ndarray


class Outcome(NamedTuple):
    theta2_error_deg: jnp.ndarray  # (T,) planned - required
    theta4_error_deg: jnp.ndarray
    depth_error_mm: jnp.ndarray
    tip_error_mm: jnp.ndarray  # (T,) on the retina
    landing_offset_mm: jnp.ndarray  # (T, 3) landing point minus target (world frame)
    tip_gap_mm: jnp.ndarray  # (T,)
    misses_retina: jnp.ndarray  # (T,) bool: the instrument's line points out of the eye
    visible_centre_error_mm: jnp.ndarray  # scalar: true visible centre to target centre
    visible_offset_mm: jnp.ndarray  # (3,) true visible centre minus target centre (world)
    outside_visible: jnp.ndarray  # (T,) bool, with the true tilt and microscope


def execute(plan: Plan, world: World, visible_half_angle_rad, side: int = 3) -> Outcome:
    """Run the plan in the true world (see the module docstring)."""
    a, b = world.alpha_rad, world.beta_rad
    # The chosen trocar is a (one-hot or soft) blend of the trocars; tilting is linear.
    rcm = tilt_apply(a, b, blend(plan.trocar_weights, world.trocars_body))
    targets_w = tilt_apply(a, b, world.targets_body)
    # The true robot frame F_w = rotz(dpsi) rot(n, yaw) rot(t, roll) F (docs/model.md 9)
    # applied to vectors one rotation at a time: elementwise, no 3x3 products.
    t_ax, _, n_ax = trocar_frame(rcm)
    # Each angle's (sin, cos) once: the inverse frame rotates by the negated angles.
    ini = plan.theta_ini_sincos
    roll, yaw = sincos(world.trocar_roll_rad), sincos(world.trocar_yaw_rad)
    dpsi = sincos(world.robot_alignment_z_rad)

    def frame_apply(w):
        v = from_robot(ini, side, w)
        v = rotate(t_ax, roll, v)
        v = rotate(n_ax, yaw, v)
        return rotate_z(dpsi, v)

    def frame_apply_t(v):
        v = rotate_z(negated(dpsi), v)
        v = rotate(n_ax, negated(yaw), v)
        v = rotate(t_ax, negated(roll), v)
        return to_robot(ini, side, v)

    # Commanded joints = planned + kinematic offset + bend, by their (sin, cos): the
    # planned angles are known that way (plan.joint_sincos_local), so only the two
    # offsets need a sincos per sample.
    cmd2 = angle_sum(plan.theta2_sincos, sincos(world.joint_offset_theta2_rad),
                     world.bend_x_sincos)
    cmd4 = angle_sum(plan.theta4_sincos, sincos(world.joint_offset_theta4_rad),
                     world.bend_y_sincos)
    depth = plan.depth_mm + world.joint_offset_depth_mm
    u = frame_apply(instrument_local(cmd2, cmd4))
    # Where the line rcm + s u leaves the sphere |p| = r: the larger root of
    # s^2 + 2 (rcm.u) s + |rcm|^2 - r^2 = 0. For an RCM on the sphere this is -2 rcm.u;
    # the general form also serves the soft trocar blend, which lies inside the eye.
    pu = dot3(rcm, u)
    disc = jnp.maximum(pu**2 + world.radius_mm**2 - dot3(rcm, rcm), 0.0)
    s_hit = -pu + jnp.sqrt(disc)
    misses = s_hit <= 1e-9
    s_hit = jnp.where(misses, depth, s_hit)
    hit = rcm + s_hit[:, None] * u
    offset = hit - targets_w
    tip_error = norm3(offset)
    gap = s_hit - depth

    # The joint-space error, planned minus required = (planned + offsets) - true joint
    # angle = commanded - true: the angle of the pair cmd (-) true, in (-180, 180] deg.
    true2, true4, true_depth = joint_sincos_local(frame_apply_t(targets_w - rcm))
    err2 = fastmath.atan2(*angle_sum(cmd2, negated(true2)))
    err4 = fastmath.atan2(*angle_sum(cmd4, negated(true4)))
    needz = true_depth - world.joint_offset_depth_mm

    vis_body = visible_centre_body(world.alpha_rad, world.beta_rad, world.radius_mm)
    vis_tilted = tilt_apply(a, b, vis_body)
    vis_levelled_y = rotate_y(sincos(world.microscope_level_y_rad), vis_tilted)
    vis_w = rotate_x(sincos(world.microscope_level_x_rad), vis_levelled_y)
    centre_w = tilt_apply(a, b, world.centre_body)
    outside = wider_than(targets_w, vis_w[None, :], visible_half_angle_rad)
    return Outcome(
        theta2_error_deg=jnp.degrees(err2),
        theta4_error_deg=jnp.degrees(err4),
        depth_error_mm=plan.depth_mm - needz,
        tip_error_mm=tip_error,
        landing_offset_mm=offset,
        tip_gap_mm=gap,
        misses_retina=misses,
        visible_centre_error_mm=norm3(vis_w - centre_w),
        visible_offset_mm=vis_w - centre_w,
        outside_visible=outside,
    )
