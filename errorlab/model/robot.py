"""The robot's working angle versus its initial actuator position (seed Sec. exfunction3-5).

The seed's theta2 joint is driven by two linear actuators along the robot's X axis;
the instrument pivots about the remote centre of motion (RCM). errorlab models the
binding actuator as one lever: an instrument angle theta about the RCM moves it by
``lever_mm * tan(theta)`` from its initial position ``s0``. With the stroke
``|s| <= stroke_mm`` and a mechanical offset ``stroke_offset_mm`` of the stroke centre,

    theta2_min(s0) = arctan((-S - s0 - b) / L),  theta2_max(s0) = arctan((S - s0 - b) / L),

and the centre of the working angle is their mean. L and b are calibrated by least
squares (``calibrate_robot``) to five rows: the seed's four measured working-angle
limits and the working-angle centre its planner gave for the chosen 5.90 mm; the
stroke S = 13.5 mm is the seed's. theta4 is assumed to use the same lever and stroke,
centred (its initial position is not adjusted by the seed).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from ..types import ArrayLike, Grid, Scalar, SinCos
from . import fastmath
from .checks import check_positive
from .fastmath import sincos
from .pytree import pytree_dataclass, static_field

# Seed Sec. exfunction3-5: working angle of theta2 measured at the default (centre)
# initial position and after moving to 5.90 mm, in degrees.
MEASURED_WORKING_ANGLES = (
    # (initial position [mm], theta2 min [deg], theta2 max [deg])
    (0.0, -9.86, 9.51),
    (5.90, -13.88, 5.39),
)

# Seed Sec. exfunction3-5: the planner chose 5.90 mm for gamma = -4.19 deg, i.e. its
# model put the working-angle centre at -4.19 deg (+- half a grid step) there.
PLANNED_CENTRE = (5.90, -4.19)  # (initial position [mm], centre [deg])

# Result of calibrate_robot() on the five rows above (tests recompute it).
LEVER_MM = 79.1793
STROKE_OFFSET_MM = 0.17213


@pytree_dataclass
class RobotModel:
    """Geometry of the theta2 actuation and the search for the initial position.

    lever_mm : L, distance from the RCM to the binding actuator along the instrument.
    stroke_mm : S, half stroke of each linear actuator (seed: +-13.5 mm).
    stroke_offset_mm : b, offset of the mechanical stroke centre (fitted).
    grid_step_mm : step of the seed's grid search of the initial position (0.1 mm).
    initial_position : "grid" (the seed's search, exact argmin over the grid) or
        "exact" (continuous solve, smooth for autodiff).
    """

    lever_mm: float = LEVER_MM
    stroke_mm: float = 13.5
    stroke_offset_mm: float = STROKE_OFFSET_MM
    grid_step_mm: float = 0.1
    initial_position: str = static_field(default="grid")

    def __post_init__(self) -> None:
        check_positive("stroke_mm", self.stroke_mm, unit="mm")
        check_positive("lever_mm", self.lever_mm, unit="mm")
        check_positive("grid_step_mm", self.grid_step_mm, unit="mm")
        if self.initial_position not in ("grid", "exact"):
            raise ValueError(
                f"initial_position = {self.initial_position!r} is not allowed "
                "(allowed: 'grid', 'exact')"
            )


def working_angle_rad(robot: RobotModel, s0_mm: ArrayLike) -> tuple[Scalar, Scalar]:
    """(theta2_min, theta2_max) [rad] reachable from the initial position s0 [mm]."""
    u = s0_mm + robot.stroke_offset_mm
    theta2_min_rad = fastmath.atan((-robot.stroke_mm - u) / robot.lever_mm)
    theta2_max_rad = fastmath.atan((robot.stroke_mm - u) / robot.lever_mm)
    return theta2_min_rad, theta2_max_rad


def working_angle_sin(robot: RobotModel, s0_mm: ArrayLike) -> tuple[Scalar, Scalar]:
    """sin of (theta2_min, theta2_max), as sin(arctan t) = t / sqrt(1 + t^2): the
    planner's reachability flag compares sines (no inverse trigonometry per sample)."""
    u = s0_mm + robot.stroke_offset_mm
    tan_min = (-robot.stroke_mm - u) / robot.lever_mm
    tan_max = (robot.stroke_mm - u) / robot.lever_mm
    return tan_min / jnp.sqrt(1.0 + tan_min * tan_min), tan_max / jnp.sqrt(1.0 + tan_max * tan_max)


def working_centre_rad(robot: RobotModel, s0_mm: ArrayLike) -> Scalar:
    """Centre of the working angle, (theta2_min + theta2_max) / 2 [rad], at s0 [mm]."""
    theta2_min_rad, theta2_max_rad = working_angle_rad(robot, s0_mm)
    return 0.5 * (theta2_min_rad + theta2_max_rad)


def theta4_limit_rad(robot: RobotModel) -> Scalar:
    """Half-range of theta4 (same lever and stroke, centred initial position)."""
    return fastmath.atan(robot.stroke_mm / robot.lever_mm)


def _unclipped_position_mm(robot: RobotModel, gamma: SinCos) -> Scalar:
    """s0 whose working-angle centre equals gamma (unclipped), from (sin, cos) gamma.

    With a = (S - u)/L and c = (-S - u)/L, tan(atan a + atan c) = (a + c)/(1 - a c)
    = tan(2 gamma) gives t u^2 - 2 L u - t (L^2 + S^2) = 0 (t = tan 2 gamma), whose root
    continuous through gamma = 0 is u = -t (L^2 + S^2) / (L + sqrt(L^2 + t^2 (L^2 + S^2))).
    """
    lever, stroke = robot.lever_mm, robot.stroke_mm
    # tan 2 gamma from (sin, cos) gamma: XLA's float64 tan runs one element at a time.
    sin, cos = gamma
    t = 2.0 * sin * cos / ((cos - sin) * (cos + sin))
    lever_stroke_squared = lever**2 + stroke**2
    u = -t * lever_stroke_squared / (lever + jnp.sqrt(lever**2 + t**2 * lever_stroke_squared))
    return u - robot.stroke_offset_mm


def grid_positions(robot: RobotModel) -> Grid:
    """The seed's search grid -S, -S + step, ..., +S (271 points for 13.5 mm / 0.1 mm)."""
    half_count = int(np.floor(float(robot.stroke_mm) / float(robot.grid_step_mm) + 1e-9))
    return jnp.arange(-half_count, half_count + 1) * robot.grid_step_mm


def initial_position_bruteforce(robot: RobotModel, gamma_rad: ArrayLike) -> Scalar:
    """The seed's grid search evaluated on every grid point (reference, O(grid) cost)."""
    grid = grid_positions(robot)
    centre_error_rad = jnp.abs(working_centre_rad(robot, grid) - gamma_rad[..., None])
    return grid[jnp.argmin(centre_error_rad, axis=-1)]


class InitialPosition(NamedTuple):
    """The initial actuator position s0 and whether the stroke limits it."""

    position_mm: Scalar
    at_stroke_limit: Scalar  # bool: gamma is beyond what the stroke can centre


def _exact_position_mm(robot: RobotModel, gamma: SinCos) -> tuple[Scalar, Scalar]:
    """The continuous solution within the stroke, and whether the stroke clipped it."""
    stroke = robot.stroke_mm
    exact = _unclipped_position_mm(robot, gamma)
    at_limit = jnp.abs(exact) > stroke
    return jnp.clip(exact, -stroke, stroke), at_limit


def _nearest_grid_position_mm(robot: RobotModel, clipped_mm: Scalar,
                              gamma_rad: ArrayLike) -> Scalar:
    """The seed's grid argmin: the one of the two grid points bracketing the continuous
    solution ``clipped_mm`` whose working-angle centre is closer to gamma."""
    step = robot.grid_step_mm
    half_count = jnp.floor(robot.stroke_mm / step + 1e-9)
    lower_index = jnp.clip(jnp.floor(clipped_mm / step), -half_count, half_count)
    upper_index = jnp.clip(lower_index + 1.0, -half_count, half_count)
    lower_mm, upper_mm = lower_index * step, upper_index * step
    lower_error_rad = jnp.abs(working_centre_rad(robot, lower_mm) - gamma_rad)
    upper_error_rad = jnp.abs(working_centre_rad(robot, upper_mm) - gamma_rad)
    # Ties go to the lower grid point, as argmin over an increasing grid does.
    return jnp.where(upper_error_rad < lower_error_rad, upper_mm, lower_mm)


def initial_position(robot: RobotModel, gamma_rad: ArrayLike) -> InitialPosition:
    """Initial actuator position whose working-angle centre is closest to gamma [rad].

    "grid": the seed's search over -13.5 ... 13.5 mm in 0.1 mm steps. The centre is
    strictly decreasing in s0, so the grid argmin is one of the two grid points
    bracketing the continuous solution (or the end of the grid); errorlab evaluates
    those two instead of all 271 (``initial_position_bruteforce`` is the literal
    search and the tests check that both agree). "exact": the continuous solution,
    differentiable in gamma and in the robot's parameters.
    """
    clipped, at_limit = _exact_position_mm(robot, sincos(gamma_rad))
    if robot.initial_position == "exact":
        return InitialPosition(clipped, at_limit)
    return InitialPosition(_nearest_grid_position_mm(robot, clipped, gamma_rad), at_limit)


def initial_position_sincos(robot: RobotModel, gamma: SinCos) -> InitialPosition:
    """``initial_position`` of the angle gamma given by its (sin, cos), which the planner
    has from the geometry (the exact solution needs no angle; the grid search takes
    atan2 of the pair)."""
    clipped, at_limit = _exact_position_mm(robot, gamma)
    if robot.initial_position == "exact":
        return InitialPosition(clipped, at_limit)
    gamma_rad = fastmath.atan2(gamma.sin, gamma.cos)
    return InitialPosition(_nearest_grid_position_mm(robot, clipped, gamma_rad), at_limit)


class RobotFit(NamedTuple):
    """Result of ``calibrate_robot``."""

    lever_mm: float
    stroke_offset_mm: float
    residuals_deg: np.ndarray  # model - measured for (min, max) at each position
    rms_deg: float


def calibrate_robot(measured: Sequence[tuple[float, float, float]] = MEASURED_WORKING_ANGLES,
                    planned_centre: tuple[float, float] | None = PLANNED_CENTRE,
                    stroke_mm: float = 13.5) -> RobotFit:
    """Least-squares fit of (lever_mm, stroke_offset_mm), all residuals in degrees.

    Rows: the four measured theta2 limits (min, max at 0 and 5.90 mm) and, if
    ``planned_centre`` is given, the centre the seed's planner assigned to its chosen
    position (-4.19 deg at 5.90 mm). The last row disagrees with the measured centre
    there (-4.25 deg), so no parameters fit all five exactly; the residuals say by how
    much. Residuals are ordered (min0, max0, min1, max1[, planned centre]).
    """
    from scipy.optimize import least_squares

    data = np.asarray(measured, dtype=float)

    def limits_deg(params, s0):
        lever, b = params
        u = s0 + b
        theta2_min_deg = np.degrees(np.arctan((-stroke_mm - u) / lever))
        theta2_max_deg = np.degrees(np.arctan((stroke_mm - u) / lever))
        return theta2_min_deg, theta2_max_deg

    def model(params):
        theta2_min_deg, theta2_max_deg = limits_deg(params, data[:, 0])
        rows = [np.stack([theta2_min_deg, theta2_max_deg], axis=1).ravel()]
        if planned_centre is not None:
            centre_min, centre_max = limits_deg(params, np.asarray([planned_centre[0]]))
            rows.append(0.5 * (centre_min + centre_max))
        return np.concatenate(rows)

    target = data[:, 1:].ravel()
    if planned_centre is not None:
        target = np.append(target, planned_centre[1])
    fit = least_squares(lambda params: model(params) - target, x0=[80.0, 0.0])
    residuals = model(fit.x) - target
    return RobotFit(float(fit.x[0]), float(fit.x[1]), residuals,
                    float(np.sqrt(np.mean(residuals**2))))
