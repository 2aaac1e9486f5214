"""Functions 3-5 of the seed: eye tilt, trocar and robot set-up, joint targets.

All vectors here are in the world (microscope) frame after the eye is tilted, except
where a name ends in ``_body`` (the eye's own frame, before tilting). See
docs/model.md for the frames, the sign of every angle and the departures from the
seed's printed equations (numbered D1...; cited below).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..types import (
    ArrayLike,
    Matrix3,
    PerTarget,
    Scalar,
    SinCos,
    StackedSinCos,
    TargetPoints,
    TrocarPoints,
    TrocarWeights,
    Vec3,
)
from . import fastmath
from .checks import check_interval, check_positive
from .fastmath import sincos
from .pytree import pytree_dataclass, static_field
from .robot import (
    RobotModel,
    initial_position_sincos,
    theta4_limit_rad,
    working_angle_rad,
    working_angle_sin,
)
from .rotations import (
    atan2_sincos,
    blend,
    dot3,
    negated,
    norm3,
    rotate_x,
    rotx,
    roty,
    rotz,
)
from .scene import side_rotation_rad, tilt_apply

E_INSTRUMENT = (0.0, 0.0, -1.0)  # the seed's v_z-unit: the instrument points down its axis


@pytree_dataclass
class PlannerConfig:
    """Limits and choices of the planner (seed Secs. strategy, Function3-5).

    tilt_limit_deg : |alpha|, |beta| limit of the eye tilt (10 deg).
    theta_ini_deg, theta_ini_range_deg : the robot's initial tilt range, 23 +- 8 deg,
        measured from the microscope axis (D2).
    visible_half_angle_deg : half-angle (about the eye centre) of the visible area
        around its centre; not stated by the seed, 20 deg assumed.
    max_depth_mm : deepest insertion from the RCM (35 mm instrument, 30 mm usable).
    trocar_selection : "nearest" (the seed's argmin along X) or "soft" (softmax
        weights exp(-(dx / T)^2) over trocars, smooth for autodiff).
    selection_temperature_mm : T of the soft selection.
    compensate_kappa : apply the fovea compensation of Function 1 (the seed's
        experiments did not).
    """

    tilt_limit_deg: float = 10.0
    theta_ini_deg: float = 23.0
    theta_ini_range_deg: float = 8.0
    visible_half_angle_deg: float = 20.0
    max_depth_mm: float = 30.0
    selection_temperature_mm: float = 0.3
    trocar_selection: str = static_field(default="nearest")
    compensate_kappa: bool = static_field(default=True)

    def __post_init__(self):
        check_interval("tilt_limit_deg", self.tilt_limit_deg, 0.0, 45.0, unit="deg")
        check_interval("theta_ini_deg", self.theta_ini_deg, 0.0, 89.0, unit="deg")
        check_interval("theta_ini_range_deg", self.theta_ini_range_deg, 0.0, 89.0, unit="deg")
        check_interval("visible_half_angle_deg", self.visible_half_angle_deg, 0.0, 90.0,
                       closed=(False, True), unit="deg")
        check_positive("max_depth_mm", self.max_depth_mm, unit="mm")
        check_positive("selection_temperature_mm", self.selection_temperature_mm, unit="mm")
        if self.trocar_selection not in ("nearest", "soft"):
            raise ValueError(f"trocar_selection = {self.trocar_selection!r} is not allowed "
                             "(allowed: 'nearest', 'soft')")


class EyeTilt(NamedTuple):
    """Function 3 result (radians inside; see ``Plan`` for degrees)."""

    alpha_required_rad: Scalar  # Eq. (insertionvector), before the limit
    beta_required_rad: Scalar
    alpha_rad: Scalar  # commanded, within +-tilt_limit
    beta_rad: Scalar
    limited: Scalar  # bool: the limit binds
    visible_centre_body: Vec3  # Eq. (RCMshift) at the commanded tilt [mm]


def visible_centre_body(alpha_rad: ArrayLike, beta_rad: ArrayLike, radius_mm: ArrayLike) -> Vec3:
    """p_fov2 = roty(-2 beta) rotx(-2 alpha) (0, 0, -r), seed Eq. (RCMshift).

    Lives in the eye's body frame: it is the retinal point that appears at the centre
    of the view once the eye is tilted by (alpha, beta) (D6).
    """
    r = jnp.asarray(radius_mm)
    # Double angles from sincos(alpha), sincos(beta), which tilt_apply needs anyway.
    alpha2 = _double_angle(sincos(alpha_rad))
    beta2 = _double_angle(sincos(beta_rad))
    return r * jnp.stack([beta2.sin * alpha2.cos, -alpha2.sin, -alpha2.cos * beta2.cos], axis=-1)


def _double_angle(angle: SinCos) -> SinCos:
    """(sin, cos) of 2a from those of a: (2 s c, (c - s)(c + s))."""
    s, c = angle
    return SinCos(2.0 * s * c, (c - s) * (c + s))


def eye_tilt(centre_body: Vec3, radius_mm: ArrayLike, config: PlannerConfig) -> EyeTilt:
    """Function 3: tilt (alpha, beta) that brings the visible centre onto the target.

    Seed Eq. (insertionvector): alpha = 1/2 arcsin(-y / r),
    beta = 1/2 arcsin(x / (r cos 2 alpha)), then limited to +-``tilt_limit_deg``; the
    visible centre actually reached is returned for the limited tilt.
    """
    x, y = centre_body[..., 0], centre_body[..., 1]
    alpha_required_rad = 0.5 * fastmath.asin(jnp.clip(-y / radius_mm, -1.0, 1.0))
    beta_required_rad = 0.5 * fastmath.asin(
        jnp.clip(x / (radius_mm * fastmath.cos(2 * alpha_required_rad)), -1.0, 1.0))
    limit_rad = jnp.radians(config.tilt_limit_deg)
    alpha_rad = jnp.clip(alpha_required_rad, -limit_rad, limit_rad)
    beta_rad = jnp.clip(beta_required_rad, -limit_rad, limit_rad)
    limited = (jnp.abs(alpha_required_rad) > limit_rad) | (jnp.abs(beta_required_rad) > limit_rad)
    return EyeTilt(alpha_required_rad, beta_required_rad, alpha_rad, beta_rad, limited,
                   visible_centre_body(alpha_rad, beta_rad, radius_mm))


def robot_frame(theta_ini_rad: ArrayLike, side: int) -> Matrix3:
    """Columns are the robot's x, y, z axes in the world: rotz(psi_side) rotx(-theta_ini).

    The robot's z axis points back up the instrument, so the initial instrument
    direction is -z = rotz(psi) (0, -sin theta_ini, -cos theta_ini); the seed's
    Eq. (reverserotate) rotx(theta_ini) v is the transpose of this for the 3 o'clock side.
    """
    return rotz(jnp.asarray(side_rotation_rad(side))) @ rotx(-theta_ini_rad)


def turn_to_side(side: int, v: Vec3) -> Vec3:
    """rotz(psi_side) v, which equals rotz(-psi_side) v: psi_side is 0 or pi, so this is
    v or (-x, -y, z), exactly (in floating point sin(pi) is 1.2e-16, not 0)."""
    if side_rotation_rad(side) == 0.0:
        return v
    return v * jnp.asarray([-1.0, -1.0, 1.0], dtype=v.dtype)


def to_robot(theta_ini: SinCos, side: int, v_world: Vec3) -> Vec3:
    """F^T v = rotx(theta_ini) rotz(-psi_side) v, without forming F (elementwise), for
    theta_ini given by its (sin, cos)."""
    return rotate_x(theta_ini, turn_to_side(side, v_world))


def from_robot(theta_ini: SinCos, side: int, w: Vec3) -> Vec3:
    """F w = rotz(psi_side) rotx(-theta_ini) w."""
    return turn_to_side(side, rotate_x(negated(theta_ini), w))


class JointSinCos(NamedTuple):
    """Joint targets by their (sin, cos), and the depth (docs/model.md section 8)."""

    theta2: SinCos
    theta4: SinCos
    depth_mm: Scalar


def joint_sincos_local(w: Vec3) -> JointSinCos:
    """((sin, cos) theta2, (sin, cos) theta4, Z) of a robot-frame vector w, without
    inverse trigonometry.

    From w = Z (-sin t2, cos t2 sin t4, -cos t2 cos t4) (see ``joint_angles``):
    Z = |w|, sin t2 = -w_x / Z, cos t2 = rho / Z >= 0 (theta2 in [-90, 90] deg) with
    rho = |(w_y, w_z)|, and (sin, cos) t4 = (w_y, -w_z) / rho. The planner's joint
    angles only ever enter the execution through their sin and cos (and the flags
    through monotone comparisons), so the hot path never evaluates the angles.
    """
    x, y, z = w[..., 0], w[..., 1], w[..., 2]
    rho_squared = y * y + z * z
    k = jnp.sqrt(x * x + rho_squared)
    theta4 = atan2_sincos(y, -z)
    return JointSinCos(SinCos(-x / k, jnp.sqrt(rho_squared) / k), theta4, k)


def instrument_local(theta2: SinCos, theta4: SinCos) -> Vec3:
    """rotx(theta4) roty(theta2) (0, 0, -1) = (-s2, c2 s4, -c2 c4), elementwise, for
    the angles given by their (sin, cos)."""
    s2, c2 = theta2
    s4, c4 = theta4
    return jnp.stack([-s2, c2 * s4, -c2 * c4], axis=-1)


def joint_angles(v_world: Vec3, frame: Matrix3) -> tuple[Scalar, Scalar, Scalar]:
    """(theta2, theta4, Z) with frame^T v = Z rotx(theta4) roty(theta2) (0, 0, -1).

    rotx(theta4) roty(theta2) (0,0,-1) = (-sin t2, cos t2 sin t4, -cos t2 cos t4), so
    theta2 = arcsin(-v_x / k), theta4 = atan2(v_y, -v_z), Z = k = |v|: theta2 is the
    rotation about the robot's Y axis and theta4 about X, as the seed's Eq. (targetangle)
    and Sec. exfunction3-5 define them (D1: its Eq. (finalangle) swaps the two).
    """
    v = jnp.einsum("...ji,...j->...i", frame, v_world)
    k = jnp.linalg.norm(v, axis=-1)
    theta2_rad = fastmath.asin(jnp.clip(-v[..., 0] / k, -1.0, 1.0))
    theta4_rad = fastmath.atan2(v[..., 1], -v[..., 2])
    return theta2_rad, theta4_rad, k


def instrument_direction(frame: Matrix3, theta2_rad: ArrayLike, theta4_rad: ArrayLike) -> Vec3:
    """World direction of the instrument for joint angles (theta2, theta4) [rad]."""
    axis = jnp.asarray(E_INSTRUMENT)
    local = jnp.einsum("...ij,j->...i", rotx(theta4_rad) @ roty(theta2_rad), axis)
    return jnp.einsum("...ij,...j->...i", frame, local)


class TrocarChoice(NamedTuple):
    """Function 4's trocar: its index, its weights and the RCM."""

    index: Scalar  # int: argmin trocar (also reported for the soft choice)
    weights: TrocarWeights  # one-hot for "nearest", softmax weights for "soft"
    rcm_world: Vec3  # the chosen trocar after tilting, the RCM [mm]


def select_trocar(trocars_world: TrocarPoints, centre_world: Vec3,
                  config: PlannerConfig) -> TrocarChoice:
    """Function 4, trocar selection: the trocar closest to the target centre along X
    after tilting (seed Eq. (trocarshift) and Sec. Trocar selection).

    The argmin is a discrete switch (zero derivative, jumps at ties); "soft" replaces
    the one-hot weights by softmax(-(dx/T)^2), whose blend of trocar positions is
    differentiable but is not a real trocar: use it for gradients only.
    """
    dx = trocars_world[..., 0] - centre_world[..., None, 0]
    index = jnp.argmin(jnp.abs(dx), axis=-1)
    if config.trocar_selection == "soft":
        weights = jax.nn.softmax(-((dx / config.selection_temperature_mm) ** 2), axis=-1)
    else:
        weights = jax.nn.one_hot(index, dx.shape[-1], dtype=trocars_world.dtype)
    rcm = blend(weights, trocars_world)
    return TrocarChoice(index, weights, rcm)


class Plan(NamedTuple):
    """Everything the planner decides for one set of targets (angles in degrees)."""

    alpha_deg: Scalar
    beta_deg: Scalar
    alpha_required_deg: Scalar
    beta_required_deg: Scalar
    tilt_limited: Scalar  # bool
    visible_centre_body: Vec3  # [mm]
    trocar_index: Scalar  # int
    trocar_weights: TrocarWeights
    rcm_world: Vec3  # [mm]
    robot_frame: Matrix3
    theta_ini_required_deg: Scalar
    theta_ini_deg: Scalar
    theta_ini_sincos: StackedSinCos  # (sin, cos) of theta_ini, exact from the geometry
    theta_ini_limited: Scalar  # bool
    gamma_deg: Scalar
    initial_position_mm: Scalar
    initial_position_at_limit: Scalar  # bool
    theta2_min_deg: Scalar
    theta2_max_deg: Scalar
    theta4_limit_deg: Scalar
    theta2_deg: PerTarget
    theta4_deg: PerTarget
    theta2_sincos: StackedSinCos  # (T, 2): (sin, cos) of theta2 (what execute uses)
    theta4_sincos: StackedSinCos  # (T, 2)
    depth_mm: PerTarget
    outside_working_angle: PerTarget  # bool
    outside_visible: PerTarget  # bool
    depth_out_of_range: PerTarget  # bool


def wider_than(a: Vec3, b: Vec3, half_angle_rad: ArrayLike) -> Scalar:
    """angle(a, b) > half_angle, as a.b < cos(half) |a| |b| (no inverse trig: this
    flag is evaluated for every sample and target)."""
    return dot3(a, b) < jnp.cos(half_angle_rad) * norm3(a) * norm3(b)


class InitialTilt(NamedTuple):
    """The robot's initial tilt theta_ini (Function 4, Eq. (RCMandFOV1), D2)."""

    required_rad: Scalar  # of v_trocar2target, before the limit
    limited_rad: Scalar  # within theta_ini_deg +- theta_ini_range_deg
    sincos: SinCos  # of the limited tilt, exact from the geometry
    limited: Scalar  # bool: the limit binds


def initial_tilt(centre_from_rcm: Vec3, side: int, config: PlannerConfig) -> InitialTilt:
    """theta_ini = atan2(-v_y, -v_z) of v = rotz(-psi_side) (centre - rcm), measured from
    the microscope axis (D2) and limited to theta_ini_deg +- theta_ini_range_deg.

    Its (sin, cos) is that of v itself within the range and that of the limit outside
    it: what the execution rotates by, with no sincos of the angle per sample.
    """
    v_side = turn_to_side(side, centre_from_rcm)
    required_rad = fastmath.atan2(-v_side[1], -v_side[2])
    low_rad = jnp.radians(config.theta_ini_deg - config.theta_ini_range_deg)
    high_rad = jnp.radians(config.theta_ini_deg + config.theta_ini_range_deg)
    limited_rad = jnp.clip(required_rad, low_rad, high_rad)
    below, above = required_rad < low_rad, required_rad > high_rad
    in_range = atan2_sincos(-v_side[1], -v_side[2])
    pair = SinCos(*(jnp.where(below, at_low, jnp.where(above, at_high, free))
                    for at_low, at_high, free
                    in zip(sincos(low_rad), sincos(high_rad), in_range, strict=True)))
    return InitialTilt(required_rad, limited_rad, pair, below | above)


def outside_working_angle(robot: RobotModel, position_mm: ArrayLike, joints: JointSinCos,
                          theta4_half_range_rad: ArrayLike) -> PerTarget:
    """theta2 outside [theta2_min(s0), theta2_max(s0)] or |theta4| > the half-range
    (``robot.theta4_limit_rad``), by sines.

    theta2 < theta2_min as sin theta2 < sin theta2_min (both in [-90, 90] deg), and
    |theta4| > limit as cos theta4 < cos limit (the limit in [0, 90) deg): the same
    flags as the angles give, without arcsin.
    """
    sin_min, sin_max = working_angle_sin(robot, position_mm)
    return ((joints.theta2.sin < sin_min) | (joints.theta2.sin > sin_max)
            | (joints.theta4.cos < fastmath.cos(theta4_half_range_rad)))


def plan_robot(targets_body: TargetPoints, centre_body: Vec3, trocars_body: TrocarPoints,
               tilt: EyeTilt, believed_alpha_rad: ArrayLike, believed_beta_rad: ArrayLike,
               config: PlannerConfig, robot: RobotModel, side: int) -> Plan:
    """Functions 4 and 5 for the eye tilted by (believed_alpha, believed_beta) [rad].

    The believed tilt is the eye pose the planner detects after the commanded ``tilt``
    (Function 2); with no error the two are equal.

    Function 4: select the trocar (Eq. (trocarshift)); the robot's initial tilt
    theta_ini (``initial_tilt``); gamma, the signed theta2 of the target centre (Eq.
    (RCMandFOV2), D5); the initial actuator position that centres the working angle
    on gamma (robot.initial_position). Function 5: theta2, theta4, Z for each target
    (Eqs. (reverserotate), (targetangle), (finalangle), (accessibility)).
    """
    return plan_in_world(targets_body,
                         tilt_apply(believed_alpha_rad, believed_beta_rad, targets_body),
                         tilt_apply(believed_alpha_rad, believed_beta_rad, centre_body),
                         tilt_apply(believed_alpha_rad, believed_beta_rad, trocars_body),
                         tilt, config, robot, side)


def plan_in_world(targets_body: TargetPoints, targets_world: TargetPoints, centre_world: Vec3,
                  trocars_world: TrocarPoints, tilt: EyeTilt, config: PlannerConfig,
                  robot: RobotModel, side: int) -> Plan:
    """Functions 4 and 5 on believed points already in the world (microscope) frame:
    the targets, their centre and the trocars as the planner believes them (section 9:
    the believed eye pose and centre applied to the body points, or tracked trocars).
    ``targets_body`` only serves the plan's visibility flag (Function 3's frame)."""
    choice = select_trocar(trocars_world, centre_world, config)

    centre_from_rcm = centre_world - choice.rcm_world
    theta_ini = initial_tilt(centre_from_rcm, side, config)
    frame = robot_frame(theta_ini.limited_rad, side)

    gamma = joint_sincos_local(to_robot(theta_ini.sincos, side, centre_from_rcm)).theta2
    position = initial_position_sincos(robot, gamma)
    theta2_min_rad, theta2_max_rad = working_angle_rad(robot, position.position_mm)
    theta4_half_range_rad = theta4_limit_rad(robot)

    targets_from_rcm = targets_world - choice.rcm_world
    joints = joint_sincos_local(to_robot(theta_ini.sincos, side, targets_from_rcm))
    outside_working = outside_working_angle(robot, position.position_mm, joints,
                                            theta4_half_range_rad)
    visible_half_angle_rad = jnp.radians(config.visible_half_angle_deg)
    outside_visible = wider_than(targets_body, tilt.visible_centre_body, visible_half_angle_rad)
    depth = joints.depth_mm
    depth_out_of_range = (depth > config.max_depth_mm) | (depth <= 0.0)
    degrees = jnp.degrees
    return Plan(
        alpha_deg=degrees(tilt.alpha_rad), beta_deg=degrees(tilt.beta_rad),
        alpha_required_deg=degrees(tilt.alpha_required_rad),
        beta_required_deg=degrees(tilt.beta_required_rad),
        tilt_limited=tilt.limited, visible_centre_body=tilt.visible_centre_body,
        trocar_index=choice.index, trocar_weights=choice.weights, rcm_world=choice.rcm_world,
        robot_frame=frame, theta_ini_required_deg=degrees(theta_ini.required_rad),
        theta_ini_deg=degrees(theta_ini.limited_rad), theta_ini_sincos=theta_ini.sincos.stack(),
        theta_ini_limited=theta_ini.limited, gamma_deg=degrees(fastmath.atan2(*gamma)),
        initial_position_mm=position.position_mm,
        initial_position_at_limit=position.at_stroke_limit,
        theta2_min_deg=degrees(theta2_min_rad), theta2_max_deg=degrees(theta2_max_rad),
        theta4_limit_deg=degrees(theta4_half_range_rad),
        theta2_deg=degrees(fastmath.atan2(*joints.theta2)),
        theta4_deg=degrees(fastmath.atan2(*joints.theta4)),
        theta2_sincos=joints.theta2.stack(), theta4_sincos=joints.theta4.stack(), depth_mm=depth,
        outside_working_angle=outside_working, outside_visible=outside_visible,
        depth_out_of_range=depth_out_of_range,
    )
