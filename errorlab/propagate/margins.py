"""Margins of the reachability flags: how far a trial is from raising a flag, as a
fraction of the limit the flag compares with (>= 0 where the flag is not raised).

The flags of ``errorlab.outputs`` are booleans, steps without a derivative; the design
kind constrains their rates through these margins (smoothed by
``errorlab.propagate.smooth``). A flag is raised exactly when one of its margins is
negative (tested against ``trial_arrays`` on random perturbations):

* ``outside_working_angle`` (planner, docs/model.md section 8): theta2 inside
  [theta2_min(s0), theta2_max(s0)] and |theta4| <= arctan(S / L):
  (theta2 - theta2_min) / h, (theta2_max - theta2) / h with h the half-width of the
  working angle, and (theta4_limit - |theta4|) / theta4_limit;
* ``outside_visible`` (truth, section 9): (half-angle - angle(target, true view
  centre)) / half-angle, with the true tilt, the true eye and the microscope's levelness;
* ``depth_out_of_range`` (planner): (max_depth - Z) / max_depth and Z / max_depth.
"""

from __future__ import annotations

import jax.numpy as jnp

from ..model.fastmath import atan2, sincos
from ..model.plan import eye_tilt, visible_centre_body
from ..model.rotations import dot3, norm3, rotate_x, rotate_y
from ..model.scene import Perturbation, tilt_apply
from ..model.workflow import Scenario, Trial, belief_targets, true_targets
from ..types import PerTarget

MARGIN_FLAGS = ("outside_working_angle", "outside_visible", "depth_out_of_range")
MARGIN_COUNT = {"outside_working_angle": 3, "outside_visible": 1, "depth_out_of_range": 2}


def working_angle_margins(trial: Trial) -> jnp.ndarray:
    """(T, 3) margins of ``outside_working_angle`` from the plan's joints and limits."""
    p = trial.plan
    half = 0.5 * (p.theta2_max_deg - p.theta2_min_deg)
    return jnp.stack([(p.theta2_deg - p.theta2_min_deg) / half,
                      (p.theta2_max_deg - p.theta2_deg) / half,
                      (p.theta4_limit_deg - jnp.abs(p.theta4_deg)) / p.theta4_limit_deg],
                     axis=-1)


def depth_margins(trial: Trial, max_depth_mm) -> jnp.ndarray:
    """(T, 2) margins of ``depth_out_of_range``: 0 < Z <= max_depth_mm."""
    z = trial.plan.depth_mm
    return jnp.stack([(max_depth_mm - z) / max_depth_mm, z / max_depth_mm], axis=-1)


def true_view_angle_rad(scenario: Scenario, perturbation: Perturbation) -> PerTarget:
    """Angle (about the eye centre) between each true target and the true centre of the
    visible area, as the execution places them (``execute.true_visible_centre``): the
    eye tilted by the planned tilt plus its tilt error, the true radius, the microscope's
    levelness errors."""
    radians = jnp.radians
    radius_true = scenario.eye.radius_mm + perturbation.eye_radius_mm
    tilt = eye_tilt(belief_targets(scenario, perturbation)[-1], scenario.eye.radius_mm,
                    scenario.planner)
    alpha = tilt.alpha_rad + radians(perturbation.eye_tilt_x_deg)
    beta = tilt.beta_rad + radians(perturbation.eye_tilt_y_deg)
    targets = tilt_apply(alpha, beta, true_targets(scenario, perturbation)[:-1])
    view = tilt_apply(alpha, beta, visible_centre_body(alpha, beta, radius_true))
    view = rotate_x(sincos(radians(perturbation.microscope_level_x_deg)),
                    rotate_y(sincos(radians(perturbation.microscope_level_y_deg)), view))
    cross = jnp.cross(targets, view[None, :])
    return atan2(norm3(cross), dot3(targets, view[None, :]))


def visible_margins(scenario: Scenario, perturbation: Perturbation) -> jnp.ndarray:
    """(T, 1) margin of ``outside_visible``."""
    half = jnp.radians(scenario.planner.visible_half_angle_deg)
    return ((half - true_view_angle_rad(scenario, perturbation)) / half)[:, None]


def flag_margins(scenario: Scenario, perturbation: Perturbation, trial: Trial,
                 flags: tuple[str, ...]) -> jnp.ndarray:
    """(T, M) margins of ``flags`` (names from MARGIN_FLAGS), their columns in order
    (MARGIN_COUNT columns per flag)."""
    parts = []
    for flag in flags:
        if flag == "outside_working_angle":
            parts.append(working_angle_margins(trial))
        elif flag == "outside_visible":
            parts.append(visible_margins(scenario, perturbation))
        elif flag == "depth_out_of_range":
            parts.append(depth_margins(trial, scenario.planner.max_depth_mm))
        else:
            raise ValueError(f"flag {flag!r} has no margin (allowed: {', '.join(MARGIN_FLAGS)})")
    if not parts:
        return jnp.zeros(trial.plan.depth_mm.shape + (0,))
    return jnp.concatenate(parts, axis=-1)
